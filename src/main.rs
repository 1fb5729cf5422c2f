//! `slp`: the command-line entry point (the commands are in `slp::cli`).
//!
//! Exit status: 0 success, 1 goal not reached, 2 bad input, 3 hardware or runtime fault, 130 and
//! 143 stopped by SIGINT and SIGTERM (after the arm was halted).

fn main() -> std::process::ExitCode {
    slp::cli::main()
}
