//! Running the slp binary from an integration test.
#![allow(dead_code)] // each test uses what it needs

use std::process::{Command, Output};

/// `slp ARGS`, run to its end.
pub fn slp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(args)
        .output()
        .expect("the slp binary runs")
}

/// A finished process's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes `text` to `name` in a directory of this test binary and process; returns its path.
pub fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "slp-{}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("a temporary directory");
    let p = dir.join(name);
    std::fs::write(&p, text).expect("a temporary file");
    p
}
