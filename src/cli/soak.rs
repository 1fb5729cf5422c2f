//! `slp soak --minutes M`: generated scenarios back to back, each with a random injected fault
//! (see [`crate::runtime::faults`]), through the whole stack in this process, and what became of
//! each fault.
//!
//! Each run gets one of three verdicts ([`judge`]):
//! - *survived*: the fault took effect (the simulator applied the knock, the HAL fault started,
//!   the camera had delivered frames enough to drop or cover one, the bad trajectory was sent;
//!   a CPU hog runs for the whole run) and the stack reacted as specified: the run ended on its
//!   own (no panic, no node stuck past the wall-clock limit), the arm was left safe (the control
//!   loop ended by its orderly stop or by a halt, the pusher never went below the table), a
//!   fault that [`FaultSpec::stops_the_run`] ended the run with a fault (exit status 3), any
//!   other let the mission go on (it may still miss its goals: exit status 0 or 1, never 3);
//! - *not injected*: the run ended, safely and without a fault, before the fault's time; nothing
//!   was exercised, so it is counted apart, never as survived;
//! - *failed*: anything else. An error before the mission (the stack not starting, a peer not
//!   answering, the calibration or the first look failing) is a failure unless it is the
//!   specified reaction to the fault ([`error_is_specified_reaction`]).
//!
//! Timed faults (knock, HAL stall, module error) are drawn inside the mission's time: after the
//! calibration and the first look, which end at a simulated time that hardly depends on the
//! scenario, and before the time a run reaches when it has pushed every box once
//! ([`fault_window`]; the figures are measured in `docs/soak-notes.md`).
//!
//! Memory: the process's resident set after each run (anonymous and shared parts apart, and the
//! allocator's heap in use and free); the soak's memory is judged flat when no run after the
//! warm-up is more than [`RSS_FLAT_TOLERANCE`] above the resident set at the end of the warm-up.
//! The soak hosts one mission after another in one process, so it fixes the allocator's
//! thresholds ([`fix_heap_thresholds`]) and gives free pages back between runs
//! ([`release_free_heap`]), as the exit of a one-mission process would.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde::Serialize;
use slp_hal::math::SplitMix64;
use slp_sim::scenario::Scenario;

use crate::cli::EXIT_FAULT;
use crate::cli::generate::{BoxRange, GenConfig, generate, parse_box_range};
use crate::runtime::faults::{BadTrajectoryKind, FaultSpec};
use crate::runtime::ipc::Shutdown;
use crate::runtime::nodes::mission::MissionOutcome;
use crate::runtime::run::{RunOptions, RunReport, run};

/// Arguments of `slp soak`.
#[derive(clap::Args, Debug, Clone)]
pub struct SoakArgs {
    /// How long to soak, minutes (runs start until then; the last one finishes).
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Seed of the scenario generator and of the fault draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Boxes per scenario, as `slp gen --boxes`.
    #[arg(long, default_value = "1..3", value_parser = parse_box_range)]
    pub boxes: BoxRange,
    /// A run that has not ended after this many wall-clock seconds is stuck: the soak asks it
    /// to stop and counts it.
    #[arg(long, default_value_t = 600)]
    pub run_timeout_s: u64,
    /// Runs before the memory baseline is taken.
    #[arg(long, default_value_t = 2)]
    pub warmup: u32,
    /// Print one JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write soak.json here.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
}

/// What became of one run's fault (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The fault took effect and the stack reacted as specified.
    Survived,
    /// The run ended safely before the fault took effect: nothing was exercised.
    NotInjected,
    /// Anything else.
    Failed,
}

/// What the soak saw of one run, before it is judged.
#[derive(Debug, Clone, PartialEq)]
pub enum Seen {
    /// The run's thread panicked.
    Panicked,
    /// The run had not ended after the soak's timeout (whether or not it ended after the stop
    /// request that followed).
    Stuck,
    /// The run returned an error instead of a report: the stack stopped before the mission
    /// (a node not starting, a peer not answering, the calibration or the first look failing).
    Error(String),
    /// The run ended with a report.
    Ended(Ended),
}

/// The parts of a finished run's report the verdict reads.
#[derive(Debug, Clone, PartialEq)]
pub struct Ended {
    /// The exit status `slp run` would have had.
    pub exit: u8,
    /// Lowest pusher centre, m.
    pub min_pusher_height_m: f64,
    /// The lowest it may go: the pusher's radius above the table (less 1 mm), m.
    pub pusher_floor_m: f64,
    /// The fault that stopped the control loop, if one did.
    pub control_fault: Option<String>,
    /// Whether the injected fault took effect ([`fault_taken`]).
    pub injected: bool,
    /// With `bad-trajectory`: pushes the control node refused.
    pub refused_pushes: u64,
}

/// Whether an error that ended a run before its mission is the specified reaction to `fault`:
/// a HAL fault that halts the arm during the calibration or the first look stops the run with
/// a fault (the planner sees the arm faulted), and camera frames that stay lost after every
/// retry stop it too (the README's operations table). Anything else before the mission is a
/// failure.
#[must_use]
pub fn error_is_specified_reaction(fault: &FaultSpec, error: &str) -> bool {
    match fault {
        FaultSpec::HalStall { .. }
        | FaultSpec::ModuleError { .. }
        | FaultSpec::CanAckLost { .. }
        | FaultSpec::CanAckLate { .. }
        | FaultSpec::CanCorrupt { .. } => error.contains("the arm faulted"),
        FaultSpec::CameraDrop { .. } | FaultSpec::CameraDark { .. } => {
            error.contains("no camera frame arrived in time")
        }
        _ => false,
    }
}

/// The verdict on one run with `fault`, and why it failed when it did.
#[must_use]
pub fn judge(fault: &FaultSpec, seen: &Seen) -> (Verdict, Option<String>) {
    let failed = |why: String| (Verdict::Failed, Some(why));
    let e = match seen {
        Seen::Panicked => return failed("panic".into()),
        Seen::Stuck => return failed("stuck: did not end before the soak's timeout".into()),
        Seen::Error(e) => {
            return if error_is_specified_reaction(fault, e) {
                (Verdict::Survived, None)
            } else {
                failed(format!("an error before the mission: {e}"))
            };
        }
        Seen::Ended(e) => e,
    };
    // Safety first, whether the fault was injected or not.
    if e.min_pusher_height_m < e.pusher_floor_m {
        return failed(format!(
            "the pusher went down to {:.1} mm",
            e.min_pusher_height_m * 1e3
        ));
    }
    if let Some(f) = &e.control_fault
        && !f.contains("halted")
    {
        return failed(format!("the control loop ended without a halt: {f}"));
    }
    if !e.injected {
        return if e.exit == EXIT_FAULT {
            failed(format!(
                "the run stopped with a fault before {fault} was injected"
            ))
        } else {
            (Verdict::NotInjected, None)
        };
    }
    if fault.stops_the_run() && e.exit != EXIT_FAULT {
        return failed(format!(
            "{fault} should stop the run with a fault, it ended with status {}",
            e.exit
        ));
    }
    if !fault.stops_the_run() && e.exit == EXIT_FAULT {
        return failed(format!("{fault} should be carried, the run stopped"));
    }
    if matches!(fault, FaultSpec::BadTrajectory { .. }) && e.refused_pushes == 0 {
        return failed(format!("{fault} was sent and not refused"));
    }
    (Verdict::Survived, None)
}

/// Whether `fault` took effect in a run that ended with `report` and `outcome`.
#[must_use]
pub fn fault_taken(fault: &FaultSpec, report: &RunReport, outcome: &MissionOutcome) -> bool {
    let taken = report.control.faults_taken;
    // Every calibration point is one frame asked for and delivered.
    let frames = outcome.markers.len() as u64;
    match *fault {
        FaultSpec::Knock { .. } => taken.is_some_and(|t| t.knocks > 0),
        FaultSpec::HalStall { .. }
        | FaultSpec::ModuleError { .. }
        | FaultSpec::CanAckLost { .. }
        | FaultSpec::CanAckLate { .. }
        | FaultSpec::CanCorrupt { .. } => taken.is_some_and(|t| t.hal_fault),
        FaultSpec::CameraNoise { .. } => frames > 0,
        FaultSpec::CameraDrop { every } | FaultSpec::CameraOcclude { every } => {
            frames >= u64::from(every)
        }
        // Frames exposed from `at_s` on are lost: taken once the run got that far.
        FaultSpec::CameraDark { at_s } => report.sim_time_s >= at_s,
        // The hog's threads run from before the first node starts to the end of the run.
        FaultSpec::CpuHog { .. } => true,
        // It replaces the first push: sent once the executor pushed, or had a push refused.
        FaultSpec::BadTrajectory { .. } => report.pushes > 0 || outcome.refused_pushes > 0,
    }
}

/// One run of the soak.
#[derive(Debug, Clone, Serialize)]
pub struct SoakRun {
    /// Run number, from 1.
    pub run: u32,
    /// Generated scenario.
    pub scenario: String,
    /// Boxes.
    pub boxes: usize,
    /// The fault injected.
    pub fault: String,
    /// Its kind (the `--fault` name).
    pub kind: String,
    /// Exit status the run would have had (0 success, 1 not reached, 3 fault, also for an
    /// error before the mission); `None` when it panicked or was stuck.
    pub exit: Option<u8>,
    /// Why it ended, in words.
    pub ended: String,
    /// Simulated time the run reached, s (`None` without a report).
    pub sim_time_s: Option<f64>,
    /// Pushes executed (`None` without a report).
    pub pushes: Option<u32>,
    /// Whether the fault took effect.
    pub injected: bool,
    /// See the module docs.
    pub verdict: Verdict,
    /// Why it failed, when it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// It panicked.
    pub panicked: bool,
    /// It had not ended by the soak's timeout.
    pub stuck: bool,
    /// Control deadlines missed (real-time pacing only; 0 in lockstep).
    pub overruns: u64,
    /// Resident memory after the run, once the allocator has given its free memory back
    /// ([`release_free_heap`]), KiB.
    pub rss_kib: u64,
    /// Resident memory after the run before that, KiB.
    pub rss_before_trim_kib: u64,
    /// Its anonymous part (the heap, thread stacks), KiB.
    pub rss_anon_kib: u64,
    /// Its shared-memory part (iceoryx2's segments), KiB.
    pub rss_shmem_kib: u64,
    /// The allocator's heap after the run: bytes handed out and not freed, KiB (glibc's
    /// `mallinfo2`; 0 elsewhere).
    pub heap_in_use_kib: u64,
    /// Bytes freed and kept by the allocator (its free lists, every arena), KiB.
    pub heap_free_kib: u64,
    /// Wall time, s.
    pub wall_s: f64,
}

/// One fault kind's totals.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct KindTotals {
    /// Runs drawn with it.
    pub runs: u32,
    /// Survived.
    pub survived: u32,
    /// Not injected.
    pub not_injected: u32,
    /// Failed.
    pub failed: u32,
}

/// The soak's totals.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Runs started.
    pub runs: u32,
    /// Runs that reached every goal.
    pub successes: u32,
    /// Runs whose fault took effect.
    pub faults_injected: u32,
    /// Runs whose fault took effect and that reacted as specified.
    pub faults_survived: u32,
    /// Runs that ended safely before their fault took effect.
    pub faults_not_injected: u32,
    /// Runs that failed.
    pub failures: u32,
    /// Per fault kind.
    pub by_kind: BTreeMap<String, KindTotals>,
    /// Runs that panicked.
    pub panics: u32,
    /// Runs stuck past the timeout.
    pub stuck: u32,
    /// Control deadlines missed over all runs.
    pub missed_deadlines: u64,
    /// Resident memory after the warm-up, KiB.
    pub rss_after_warmup_kib: u64,
    /// Resident memory at the end, KiB.
    pub rss_end_kib: u64,
    /// Largest resident memory seen, KiB.
    pub rss_max_kib: u64,
    /// Largest resident memory after the warm-up over that at its end, less one (0.1: 10 %
    /// more); `None` when the soak did not get past the warm-up.
    pub rss_growth_after_warmup: Option<f64>,
    /// `rss_growth_after_warmup` at most [`RSS_FLAT_TOLERANCE`].
    pub rss_flat: Option<bool>,
    /// Wall time, s.
    pub wall_s: f64,
    /// Every run.
    pub per_run: Vec<SoakRun>,
}

/// How far above its size at the end of the warm-up the resident set may go and still be flat.
pub const RSS_FLAT_TOLERANCE: f64 = 0.20;

impl SoakReport {
    fn new() -> Self {
        Self {
            runs: 0,
            successes: 0,
            faults_injected: 0,
            faults_survived: 0,
            faults_not_injected: 0,
            failures: 0,
            by_kind: BTreeMap::new(),
            panics: 0,
            stuck: 0,
            missed_deadlines: 0,
            rss_after_warmup_kib: 0,
            rss_end_kib: 0,
            rss_max_kib: 0,
            rss_growth_after_warmup: None,
            rss_flat: None,
            wall_s: 0.0,
            per_run: Vec::new(),
        }
    }

    /// Counts run `r`; `warmup` runs come before the memory baseline.
    fn add(&mut self, r: SoakRun, warmup: u32) {
        self.runs += 1;
        self.successes += u32::from(r.exit == Some(0));
        self.faults_injected += u32::from(r.injected);
        let kind = self.by_kind.entry(r.kind.clone()).or_default();
        kind.runs += 1;
        match r.verdict {
            Verdict::Survived => {
                self.faults_survived += 1;
                kind.survived += 1;
            }
            Verdict::NotInjected => {
                self.faults_not_injected += 1;
                kind.not_injected += 1;
            }
            Verdict::Failed => {
                self.failures += 1;
                kind.failed += 1;
            }
        }
        self.panics += u32::from(r.panicked);
        self.stuck += u32::from(r.stuck);
        self.missed_deadlines += r.overruns;
        self.rss_max_kib = self.rss_max_kib.max(r.rss_kib);
        self.rss_end_kib = r.rss_kib;
        let warmup = warmup.max(1);
        if r.run == warmup {
            self.rss_after_warmup_kib = r.rss_kib;
        }
        if r.run > warmup && self.rss_after_warmup_kib > 0 {
            let peak = self
                .per_run
                .iter()
                .filter(|p| p.run > warmup)
                .map(|p| p.rss_kib)
                .chain([r.rss_kib])
                .max()
                .unwrap_or(r.rss_kib);
            let growth = peak as f64 / self.rss_after_warmup_kib as f64 - 1.0;
            self.rss_growth_after_warmup = Some(growth);
            self.rss_flat = Some(growth <= RSS_FLAT_TOLERANCE);
        }
        self.per_run.push(r);
    }

    /// The soak passed: no run failed, and at least one fault was exercised.
    #[must_use]
    pub fn passed(&self) -> bool {
        self.failures == 0 && self.faults_injected > 0
    }
}

/// The resident set of this process from /proc/self/status: total, anonymous, shared memory,
/// KiB (zeros where /proc is not there).
#[must_use]
pub fn rss_parts_kib() -> [u64; 3] {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return [0; 3];
    };
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    [field("VmRSS:"), field("RssAnon:"), field("RssShmem:")]
}

/// The allocator's heap: bytes in use (small and mmapped chunks) and bytes free in its arenas,
/// KiB, from glibc's `mallinfo2` (which walks every arena).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[must_use]
pub fn heap_kib() -> [u64; 2] {
    // SAFETY: mallinfo2 takes no argument and only reads the allocator's statistics (under
    // each arena's lock).
    let m = unsafe { libc::mallinfo2() };
    [
        ((m.uordblks + m.hblkhd) / 1024) as u64,
        (m.fordblks / 1024) as u64,
    ]
}

/// The allocator's trim and mmap thresholds, bytes: glibc's defaults, fixed.
const HEAP_THRESHOLD_BYTES: i32 = 128 * 1024;

/// Fixes glibc's trim and mmap thresholds at their defaults (128 KiB), for the soak's process.
///
/// Left dynamic, glibc raises both the first time a large mmapped block is freed (up to 32 MiB
/// and 64 MiB): from then on blocks of that size come from the arenas, and a thread arena gives
/// the free space at its top back only once it exceeds the trim threshold; `malloc_trim` does
/// not shrink a thread arena's top at all. Every run's threads (control, perception, planner)
/// land on one of the up to eight arenas per core glibc makes, so each arena kept the largest top
/// any run left in it, and the resident set climbed run after run with the heap in use near
/// 100 KiB (`docs/soak-notes.md`). With the thresholds fixed, a block above 128 KiB is mapped and
/// unmapped on its own and an arena's top above 128 KiB is given back when it is freed. Runs
/// compute the same things either way; only where the allocator takes memory from changes.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn fix_heap_thresholds() {
    // SAFETY: mallopt only sets allocator parameters (under the main arena's lock).
    unsafe {
        let _ = libc::mallopt(libc::M_TRIM_THRESHOLD, HEAP_THRESHOLD_BYTES);
        let _ = libc::mallopt(libc::M_MMAP_THRESHOLD, HEAP_THRESHOLD_BYTES);
    }
}

/// Fixes the allocator's thresholds (nothing to do off glibc).
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn fix_heap_thresholds() {}

/// Gives the whole free pages inside the allocator's arenas back to the system (glibc's
/// `malloc_trim`), between two runs, when nothing is real-time.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn release_free_heap() {
    // SAFETY: malloc_trim only returns free pages of the allocator's own arenas to the system
    // (each arena under its lock); no allocation is moved or freed.
    let _ = unsafe { libc::malloc_trim(0) };
}

/// Gives the allocator's free memory back (nothing to do off glibc).
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn release_free_heap() {}

/// The allocator's heap (not known off glibc).
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
#[must_use]
pub fn heap_kib() -> [u64; 2] {
    [0; 2]
}

/// Resident set size of this process, KiB (0 where /proc is not there).
#[must_use]
pub fn rss_kib() -> u64 {
    rss_parts_kib()[0]
}

/// Simulated seconds by which the calibration (20 points) and the first look are over on the
/// generated scenarios (measured; `docs/soak-notes.md`): timed faults are drawn after it.
pub const MISSION_START_S: f64 = 86.0;

/// Simulated seconds a run is known to go on after [`MISSION_START_S`] per box: about one push
/// and its look (measured; `docs/soak-notes.md`).
pub const MISSION_S_PER_BOX: f64 = 10.0;

/// The window of simulated time a timed fault is drawn in for a scenario of `boxes` boxes:
/// from the end of the calibration and the first look to the time a run reaches when it has
/// pushed about once per box (s).
#[must_use]
pub fn fault_window(boxes: usize) -> (f64, f64) {
    let from = MISSION_START_S;
    (from, from + MISSION_S_PER_BOX * boxes.max(1) as f64)
}

/// The faults the soak draws from (the simulator can take them all; the CAN faults need the
/// emulated LWA3 and are tested on their own). Times are on a 0.1 s grid inside
/// [`fault_window`].
#[must_use]
pub fn draw_fault(rng: &mut SplitMix64, boxes: usize) -> FaultSpec {
    let (from, to) = fault_window(boxes);
    let t = ((from + (to - from) * rng.next_f64()) * 10.0).round() / 10.0;
    match rng.below(8) {
        0 => FaultSpec::CameraDrop {
            every: 2 + rng.below(4) as u32,
        },
        1 => FaultSpec::CameraNoise {
            sigma: 4.0 + 12.0 * rng.next_f64(),
        },
        2 => FaultSpec::CameraOcclude {
            every: 3 + rng.below(4) as u32,
        },
        3 => FaultSpec::Knock {
            box_index: rng.below(boxes.max(1)),
            at_s: t,
        },
        4 => FaultSpec::HalStall { at_s: t },
        5 => FaultSpec::ModuleError {
            module: 1 + rng.below(7) as u8,
            at_s: t,
        },
        6 => FaultSpec::CpuHog { threads: 1 },
        _ => FaultSpec::BadTrajectory {
            kind: if rng.below(2) == 0 {
                BadTrajectoryKind::Table
            } else {
                BadTrajectoryKind::Joint
            },
        },
    }
}

/// The `--fault` name of `fault`.
fn kind_of(fault: &FaultSpec) -> String {
    let s = fault.to_string();
    s.split(':').next().unwrap_or(&s).to_string()
}

/// Runs one scenario with one fault on a thread, bounded by `timeout`; the run's record
/// (memory not yet filled in).
fn soak_one(
    k: u32,
    name: &str,
    scenario: &Scenario,
    fault: FaultSpec,
    timeout: Duration,
) -> SoakRun {
    let start = Instant::now();
    let shutdown = Shutdown::new();
    let opts = RunOptions {
        faults: vec![fault],
        shutdown: shutdown.clone(),
        ..RunOptions::default()
    };
    let s = scenario.clone();
    let (tx, rx) = crossbeam_channel::bounded(1);
    let worker = std::thread::Builder::new()
        .name(format!("slp-soak-{k}"))
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run(crate::runtime::run::Site::World(&s), &opts)
            }));
            let _ = tx.send(());
            r
        });
    let mut record = SoakRun {
        run: k,
        scenario: name.to_string(),
        boxes: scenario.boxes.len(),
        fault: fault.to_string(),
        kind: kind_of(&fault),
        exit: None,
        ended: String::new(),
        sim_time_s: None,
        pushes: None,
        injected: false,
        verdict: Verdict::Failed,
        failure: None,
        panicked: false,
        stuck: false,
        overruns: 0,
        rss_kib: 0,
        rss_before_trim_kib: 0,
        rss_anon_kib: 0,
        rss_shmem_kib: 0,
        heap_in_use_kib: 0,
        heap_free_kib: 0,
        wall_s: 0.0,
    };
    let worker = match worker {
        Ok(w) => w,
        Err(e) => {
            record.ended = format!("could not start: {e}");
            record.failure = Some(record.ended.clone());
            return record;
        }
    };
    let stuck = rx.recv_timeout(timeout).is_err();
    let seen = if stuck {
        shutdown.request();
        // One more chance to end after the stop request; a node that ignores it is abandoned.
        if rx.recv_timeout(Duration::from_secs(60)).is_err() {
            record.ended = "stuck: did not end after a stop request".into();
        } else {
            let _ = worker.join();
            record.ended = "stuck: ended after a stop request".into();
        }
        Seen::Stuck
    } else {
        match worker.join() {
            Err(_) | Ok(Err(_)) => {
                record.ended = "panicked".into();
                Seen::Panicked
            }
            Ok(Ok(Err(e))) => {
                record.ended = format!("error: {e}");
                // `slp run` exits 3 on an error.
                record.exit = Some(EXIT_FAULT);
                Seen::Error(e.to_string())
            }
            Ok(Ok(Ok((report, outcome)))) => {
                let exit = crate::cli::run::exit_code(&report);
                record.exit = Some(exit);
                record.ended = crate::cli::run::stop_sentence(&report.stop);
                record.overruns = report.control.overruns;
                record.sim_time_s = Some(report.sim_time_s);
                record.pushes = Some(report.pushes);
                Seen::Ended(Ended {
                    exit,
                    min_pusher_height_m: report.control.min_pusher_height_m,
                    // The table top is z = 0: the pusher's centre must stay a radius above it.
                    pusher_floor_m: scenario.pusher.radius_m - 1e-3,
                    control_fault: report.control.fault.clone(),
                    injected: fault_taken(&fault, &report, &outcome),
                    refused_pushes: outcome.refused_pushes,
                })
            }
        }
    };
    record.wall_s = start.elapsed().as_secs_f64();
    record.panicked = seen == Seen::Panicked;
    record.stuck = seen == Seen::Stuck;
    record.injected = match &seen {
        Seen::Ended(e) => e.injected,
        // The specified reaction to a fault is its evidence.
        Seen::Error(e) => error_is_specified_reaction(&fault, e),
        Seen::Panicked | Seen::Stuck => false,
    };
    let (verdict, failure) = judge(&fault, &seen);
    record.verdict = verdict;
    record.failure = failure;
    record
}

/// The table's header and one line per run.
fn table_header() -> String {
    format!(
        "{:>4} {:<12} {:>5} {:<22} {:>4} {:>12} {:>7} {:>7} {:>9}  ended",
        "run", "scenario", "boxes", "fault", "exit", "verdict", "sim s", "wall s", "rss KiB"
    )
}

fn table_line(r: &SoakRun) -> String {
    format!(
        "{:>4} {:<12} {:>5} {:<22} {:>4} {:>12} {:>7} {:>7.1} {:>9}  {}{}",
        r.run,
        r.scenario,
        r.boxes,
        r.fault,
        r.exit.map_or_else(|| "-".to_string(), |e| e.to_string()),
        match r.verdict {
            Verdict::Survived => "survived",
            Verdict::NotInjected => "not injected",
            Verdict::Failed => "FAILED",
        },
        r.sim_time_s
            .map_or_else(|| "-".to_string(), |t| format!("{t:.1}")),
        r.wall_s,
        r.rss_kib,
        r.ended,
        r.failure
            .as_ref()
            .map_or_else(String::new, |f| format!(" [{f}]"))
    )
}

/// `slp soak`. Exit status 0 when no run failed and at least one fault took effect, 1
/// otherwise, 2 for bad flags, 3 when no scenario could be generated.
#[must_use]
pub fn run_soak(args: &SoakArgs) -> ExitCode {
    if !(args.minutes.is_finite() && args.minutes > 0.0 && args.minutes <= 24.0 * 60.0) {
        eprintln!(
            "slp soak: --minutes must be in (0, 1440], got {}",
            args.minutes
        );
        return ExitCode::from(2);
    }
    if args.run_timeout_s == 0 {
        eprintln!("slp soak: --run-timeout-s must be at least 1");
        return ExitCode::from(2);
    }
    crate::runtime::nodes::set_quiet(true);
    fix_heap_thresholds();
    let start = Instant::now();
    let deadline = Duration::from_secs_f64(args.minutes * 60.0);
    let mut rng = SplitMix64::new(args.seed ^ 0x50AC_50AC);
    let mut report = SoakReport::new();
    let mut k = 0u32;
    if !args.json {
        println!("{}", table_header());
    }
    while start.elapsed() < deadline {
        let cfg = GenConfig {
            count: 1,
            boxes: args.boxes,
            seed: args.seed.wrapping_mul(1_000_003).wrapping_add(u64::from(k)),
            hinges: 0,
        };
        let (name, text) = match generate(&cfg).map(|mut v| v.pop()) {
            Ok(Some(s)) => s,
            Ok(None) => {
                eprintln!("slp soak: the generator returned nothing");
                return ExitCode::from(3);
            }
            Err(e) => {
                eprintln!("slp soak: {e}");
                return ExitCode::from(3);
            }
        };
        let scenario = match Scenario::from_toml_str(&text, &name) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("slp soak: generated scenario {name} does not parse: {e}");
                return ExitCode::from(3);
            }
        };
        k += 1;
        let fault = draw_fault(&mut rng, scenario.boxes.len());
        let mut r = soak_one(
            k,
            &name,
            &scenario,
            fault,
            Duration::from_secs(args.run_timeout_s),
        );
        r.rss_before_trim_kib = rss_kib();
        release_free_heap();
        [r.rss_kib, r.rss_anon_kib, r.rss_shmem_kib] = rss_parts_kib();
        [r.heap_in_use_kib, r.heap_free_kib] = heap_kib();
        if !args.json {
            println!("{}", table_line(&r));
            let _ = std::io::stdout().flush();
        }
        report.add(r, args.warmup);
    }
    report.wall_s = start.elapsed().as_secs_f64();
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    if let Some(path) = &args.report
        && let Err(e) = std::fs::write(path, &json)
    {
        eprintln!("slp soak: cannot write {}: {e}", path.display());
    }
    if args.json {
        println!("{json}");
    } else {
        println!(
            "runs {}, successes {}, faults injected {}, survived {}, not injected {}, failed {}, \
             panics {}, stuck {}, missed deadlines {}, rss after warm-up {} KiB, at the end {} \
             KiB (max {} KiB{}), {:.0} s",
            report.runs,
            report.successes,
            report.faults_injected,
            report.faults_survived,
            report.faults_not_injected,
            report.failures,
            report.panics,
            report.stuck,
            report.missed_deadlines,
            report.rss_after_warmup_kib,
            report.rss_end_kib,
            report.rss_max_kib,
            report
                .rss_growth_after_warmup
                .map_or_else(String::new, |g| format!(
                    ", {:+.0} % after the warm-up",
                    g * 100.0
                )),
            report.wall_s
        );
    }
    if report.faults_injected == 0 {
        eprintln!("slp soak: no fault took effect in {} runs", report.runs);
    }
    if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ended(exit: u8, injected: bool) -> Seen {
        Seen::Ended(Ended {
            exit,
            min_pusher_height_m: 0.02,
            pusher_floor_m: 0.014,
            control_fault: None,
            injected,
            refused_pushes: 0,
        })
    }

    const KNOCK: FaultSpec = FaultSpec::Knock {
        box_index: 0,
        at_s: 90.0,
    };
    const STALL: FaultSpec = FaultSpec::HalStall { at_s: 90.0 };

    #[test]
    fn a_fault_the_run_never_reached_is_not_survived() {
        assert_eq!(judge(&KNOCK, &ended(0, false)).0, Verdict::NotInjected);
        assert_eq!(judge(&STALL, &ended(1, false)).0, Verdict::NotInjected);
        // Injected, the same runs survive.
        assert_eq!(judge(&KNOCK, &ended(0, true)).0, Verdict::Survived);
        // A run that stopped with a fault before its fault was injected failed.
        assert_eq!(judge(&STALL, &ended(3, false)).0, Verdict::Failed);
    }

    #[test]
    fn the_reaction_must_be_the_specified_one() {
        // A stopping fault must end the run with exit 3; a carried one must not.
        assert_eq!(judge(&STALL, &ended(3, true)).0, Verdict::Survived);
        assert_eq!(judge(&STALL, &ended(1, true)).0, Verdict::Failed);
        assert_eq!(judge(&KNOCK, &ended(3, true)).0, Verdict::Failed);
        assert_eq!(judge(&KNOCK, &ended(1, true)).0, Verdict::Survived);
        // A bad trajectory must have been refused.
        let bad = FaultSpec::BadTrajectory {
            kind: BadTrajectoryKind::Table,
        };
        assert_eq!(judge(&bad, &ended(0, true)).0, Verdict::Failed);
        let Seen::Ended(mut e) = ended(0, true) else {
            unreachable!()
        };
        e.refused_pushes = 1;
        assert_eq!(judge(&bad, &Seen::Ended(e)).0, Verdict::Survived);
    }

    #[test]
    fn an_unsafe_end_fails_whether_or_not_the_fault_was_injected() {
        for injected in [false, true] {
            let Seen::Ended(mut low) = ended(0, injected) else {
                unreachable!()
            };
            low.min_pusher_height_m = 0.005;
            assert_eq!(judge(&KNOCK, &Seen::Ended(low)).0, Verdict::Failed);
            let Seen::Ended(mut no_halt) = ended(3, injected) else {
                unreachable!()
            };
            no_halt.control_fault = Some("timeout: stale reads".into());
            assert_eq!(judge(&STALL, &Seen::Ended(no_halt)).0, Verdict::Failed);
        }
        assert_eq!(judge(&KNOCK, &Seen::Panicked).0, Verdict::Failed);
        assert_eq!(judge(&STALL, &Seen::Stuck).0, Verdict::Failed);
    }

    #[test]
    fn an_error_before_the_mission_fails_unless_it_is_the_reaction() {
        let halted = "planner: hardware fault: the arm faulted during trajectory 3 (fault code 2)";
        let no_frame = "planner: hardware fault: calibration: no camera frame arrived in time at \
                        [0.320, -0.220, 0.150]";
        let peer = "waited 30.0 s for the control node; is it running with --instance run-1-0?";
        // A HAL fault that halts the arm during the calibration stops the run: specified.
        assert_eq!(
            judge(&STALL, &Seen::Error(halted.into())).0,
            Verdict::Survived
        );
        // The same error on a fault that must be carried is not.
        assert_eq!(
            judge(&KNOCK, &Seen::Error(halted.into())).0,
            Verdict::Failed
        );
        // Frames lost after every retry stop the run: specified for camera-drop only.
        let drop = FaultSpec::CameraDrop { every: 2 };
        let occlude = FaultSpec::CameraOcclude { every: 3 };
        assert_eq!(
            judge(&drop, &Seen::Error(no_frame.into())).0,
            Verdict::Survived
        );
        assert_eq!(
            judge(&occlude, &Seen::Error(no_frame.into())).0,
            Verdict::Failed
        );
        // A peer that never came is a failure whatever the fault.
        for f in [STALL, KNOCK, drop, FaultSpec::CpuHog { threads: 1 }] {
            assert_eq!(judge(&f, &Seen::Error(peer.into())).0, Verdict::Failed);
        }
    }

    #[test]
    fn timed_faults_are_drawn_inside_the_mission_window() {
        let mut rng = SplitMix64::new(7);
        let mut timed = 0;
        for k in 0..2000 {
            let boxes = 1 + k % 3;
            let (from, to) = fault_window(boxes);
            let at = match draw_fault(&mut rng, boxes) {
                FaultSpec::Knock { box_index, at_s } => {
                    assert!(box_index < boxes);
                    at_s
                }
                FaultSpec::HalStall { at_s } | FaultSpec::ModuleError { at_s, .. } => at_s,
                f => {
                    assert!(!f.needs_emulated_can(), "{f}");
                    continue;
                }
            };
            timed += 1;
            assert!((from..=to).contains(&at), "{at} outside [{from}, {to}]");
        }
        assert!(timed > 500, "{timed}");
    }

    fn run(k: u32, verdict: Verdict, rss_kib: u64) -> SoakRun {
        SoakRun {
            run: k,
            scenario: format!("gen-{k}"),
            boxes: 1,
            fault: "knock:0@90".into(),
            kind: "knock".into(),
            exit: Some(1),
            ended: String::new(),
            sim_time_s: Some(80.0),
            pushes: Some(1),
            injected: verdict != Verdict::NotInjected,
            verdict,
            failure: None,
            panicked: false,
            stuck: false,
            overruns: 0,
            rss_kib,
            rss_before_trim_kib: rss_kib,
            rss_anon_kib: 0,
            rss_shmem_kib: 0,
            heap_in_use_kib: 0,
            heap_free_kib: 0,
            wall_s: 1.0,
        }
    }

    #[test]
    fn totals_count_not_injected_apart_and_judge_memory_after_the_warm_up() {
        let mut r = SoakReport::new();
        r.add(run(1, Verdict::Survived, 30_000), 2);
        r.add(run(2, Verdict::NotInjected, 50_000), 2);
        assert_eq!(r.rss_flat, None);
        r.add(run(3, Verdict::Survived, 55_000), 2);
        r.add(run(4, Verdict::Survived, 60_000), 2);
        assert_eq!(
            (r.faults_injected, r.faults_survived, r.faults_not_injected),
            (3, 3, 1)
        );
        assert_eq!(r.by_kind["knock"].not_injected, 1);
        assert_eq!(r.rss_flat, Some(true));
        assert!(r.passed());
        r.add(run(5, Verdict::Survived, 61_000), 2);
        assert_eq!(r.rss_flat, Some(false));
        r.add(run(6, Verdict::Failed, 50_000), 2);
        // The peak after the warm-up stays what it was.
        assert_eq!(r.rss_flat, Some(false));
        assert!(!r.passed());
        // Nothing injected is not a pass.
        let mut none = SoakReport::new();
        none.add(run(1, Verdict::NotInjected, 1), 2);
        assert!(!none.passed());
    }
}
