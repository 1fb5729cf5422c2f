//! The tests that drive whole missions through the `slp` binary (or the simulator with the full
//! control stack), in one test binary. cargo runs test binaries one after another and each of
//! these keeps about one core busy, so as separate binaries they left the second core idle for
//! most of `cargo test`; here libtest runs them side by side.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Output};

/// `slp ARGS` to its end, with iceoryx2's own log quiet below errors.
fn slp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(args)
        .env("IOX2_LOG_LEVEL", "Error")
        .output()
        .unwrap()
}

/// A finished process's standard error as text.
fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

mod faults;
mod learn;
// `slp run`'s own tests, the longest: early in libtest's order, which is by name.
mod mission;
mod node_restart;
mod perceive;
mod record_replay;
mod soak;
