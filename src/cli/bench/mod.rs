//! `slp bench ...`: the benchmarks, one file each, and the subcommand that runs them.
//!
//! - [`ipc`]: round trips of slp's messages through iceoryx2 and crossbeam (`slp bench ipc`).
//! - [`loop_`]: the control thread alone at its rate (`slp bench loop`).
//! - [`e2e`]: end to end through the real control node (`slp bench e2e`).
//! - [`stamped`]: the HAL wrapper that stamps the control thread's arm calls, which the loop
//!   and end-to-end benchmarks measure with.
//! - [`hist`]: the figures of a latency distribution (one nearest-rank percentile for every
//!   benchmark) and its histogram picture.
//!
//! `slp bench plan` is `crate::cli::plan`'s.

pub mod e2e;
mod error;
pub mod hist;
pub mod ipc;
pub mod loop_;
pub mod stamped;

use std::process::ExitCode;

pub use error::BenchError;
pub use ipc::{
    CaseReport, IpcArgs, IpcCmd, IpcReport, Job, PayloadKind, PeerArgs, PeerLauncher, Wait,
    parse_peer_args, peer_args_from_env, run_ipc, run_ipc_with_samples, run_peer,
};
pub use loop_::{LoopArgs, LoopCmd, LoopReport, run_loop, run_loop_with_samples};
pub use stamped::{StampedArm, StampedSim, Stamps, stamped_sim_arm};

/// `slp bench ...`.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum BenchCommand {
    /// Round-trip latency of slp's messages through iceoryx2 (threads, processes) and crossbeam.
    Ipc(IpcCmd),
    /// The echo side of `slp bench ipc` in another process (started by it).
    #[command(hide = true)]
    IpcPeer(PeerArgs),
    /// The control thread alone at its rate over the simulator, holding position: period error,
    /// compute time, overruns, and what scheduling it got.
    Loop(LoopCmd),
    /// End to end through the real control node: planner publish -> first joint command, and
    /// HAL joint state -> a subscriber in another process.
    E2e(e2e::E2eArgs),
    /// The subscriber side of `slp bench e2e` in another process (started by it).
    #[command(hide = true)]
    E2ePeer(e2e::E2ePeerArgs),
    /// The RRT planner alone on a scenario's starts and goals with the viscous model fixed:
    /// success rate, time to first solution, tree nodes, propagations, pushes (p50, p90, max over
    /// K seeds).
    Plan(crate::cli::plan::BenchPlanArgs),
}

/// `slp bench ...` as the CLI runs it: 0; 2 for bad input (`e2e`) or a loop that cannot run;
/// 3 when a benchmark fails.
#[must_use]
pub fn run(cmd: BenchCommand) -> ExitCode {
    match cmd {
        BenchCommand::Plan(a) => crate::cli::plan::bench_plan(&a),
        BenchCommand::Ipc(c) => ipc::main(&c),
        BenchCommand::IpcPeer(p) => ipc::peer_main(&p),
        BenchCommand::Loop(c) => loop_::main(&c),
        BenchCommand::E2e(a) => e2e::main(&a),
        BenchCommand::E2ePeer(p) => e2e::peer_main(&p),
    }
}
