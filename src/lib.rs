//! The slp application: the CLI's commands as library functions, so the integration tests in
//! `tests/` drive exactly what the binary runs.

pub mod cli_bench;
pub mod cli_can;
pub mod cli_gen;
pub mod cli_learn;
pub mod cli_perceive;
pub mod cli_plan;
pub mod cli_soak;
pub mod faults;
pub mod ipc;
pub mod nodes;
pub mod plot;
pub mod reach;
pub mod record;
pub mod replay;
pub mod report_png;
pub mod run;
pub mod track;
