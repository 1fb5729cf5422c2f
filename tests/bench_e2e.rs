//! `slp bench e2e` through the binary: a short run reports ordered percentiles over positive
//! counts, bad flags exit 2 with a clear message, `--report` writes PNGs of the right size. No
//! figure is asserted (a shared, noisy machine): the figures are `slp bench e2e`'s.
#![allow(clippy::unwrap_used)]

use slp_hal::alloc_count::CountingAlloc;
use std::path::Path;
use std::process::Command;

use slp::cli::bench::{StampedArm, Stamps, stamped_sim_arm};
use slp_hal::{Arm, ArmCommand, ArmState};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Allocations made by this thread in `ticks` read/write cycles of `arm` (after two warm-up
/// cycles).
fn cycle_allocations(arm: &mut impl Arm, ticks: usize) -> u64 {
    let mut state = ArmState::default();
    let stop = ArmCommand::stop();
    for _ in 0..2 {
        arm.read(&mut state).unwrap();
        arm.write(&stop).unwrap();
    }
    let ((), n) = slp_hal::alloc_count::counting(|| {
        for _ in 0..ticks {
            arm.read(&mut state).unwrap();
            arm.write(&stop).unwrap();
        }
    });
    n
}

/// The HAL wrapper that stamps the control thread's reads and writes adds no allocation to
/// them, and stamps with CLOCK_MONOTONIC by tick.
#[test]
fn stamped_arm_allocates_nothing_and_stamps_by_tick() {
    let scenario = slp_sim::scenario::Scenario::resolve("three-boxes").unwrap();
    let stamps = Stamps::new(64);
    let (stamped, ..) = stamped_sim_arm(&scenario, stamps.clone()).unwrap();
    let mut bare = stamped.into_inner();
    // rapier allocates on every step. While the boxes settle on their supports (about 0.2 s)
    // the count differs between windows (7600 against 7603 without this warm-up), so both
    // windows are counted after that.
    cycle_allocations(&mut bare, 500);
    let bare_count = cycle_allocations(&mut bare, 200);
    let mut stamped = StampedArm::new(bare, stamps.clone());
    let stamped_count = cycle_allocations(&mut stamped, 200);
    assert_eq!(stamped_count, bare_count, "the wrapper allocates");
    assert_eq!(stamps.writes(), 202);
    let (r, w) = stamps.tick(202).unwrap();
    assert!(r > 0 && r <= w);
    assert!(w <= slp_hal::MonotonicClock::read_ns());
    assert!(
        stamps.tick(202 - 64).is_none(),
        "overwritten slots are not reported"
    );
    let mut state = ArmState::default();
    let before = slp_hal::MonotonicClock::read_ns();
    stamped.read(&mut state).unwrap();
    assert!(state.stamp_ns >= before && state.stamp_ns <= slp_hal::MonotonicClock::read_ns());
    assert!(stamps.sched().starts_with("SCHED_"), "{}", stamps.sched());
}

fn slp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_slp"))
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("slp-bench-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn assert_ordered(name: &str, s: &serde_json::Value, signed: bool) {
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{name}.{k} in {s}"));
    let n = s["samples"].as_u64().unwrap();
    assert!(n > 0, "{name}: no samples");
    let (min, p50, p90, p99, p999, max) = (
        f("min_us"),
        f("p50_us"),
        f("p90_us"),
        f("p99_us"),
        f("p999_us"),
        f("max_us"),
    );
    assert!(
        min <= p50 && p50 <= p90 && p90 <= p99 && p99 <= p999 && p999 <= max,
        "{name}: {s}"
    );
    if !signed {
        assert!(min >= 0.0, "{name}: {s}");
    }
}

fn pngs_decode(dir: &Path, names: &[&str]) {
    for n in names {
        let p = dir.join(format!("{n}.png"));
        let img = image::open(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .to_rgb8();
        assert_eq!(
            img.dimensions(),
            (slp::cli::bench::hist::WIDTH, slp::cli::bench::hist::HEIGHT),
            "{}",
            p.display()
        );
    }
}

#[test]
fn e2e_reports_ordered_percentiles_and_pictures() {
    let dir = temp_dir("run");
    let out = slp()
        .args(["bench", "e2e", "--samples", "40", "--json", "--report"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["samples"], 40);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("accepted"),
        "the control node's log lines leak into the benchmark: {err}"
    );
    for k in [
        "planner_to_command",
        "publish_to_io_received",
        "io_received_to_checked",
        "checked_to_handed",
        "handed_to_command",
        "publish_to_ack",
        "started_tick_read_to_write",
        "publish_to_started_status",
        "hal_to_subscriber",
    ] {
        assert_ordered(k, &r[k], false);
    }
    assert_ordered("handed_to_tick_start", &r["handed_to_tick_start"], true);
    // The steps are stamps of one clock along one path: they add up to the whole.
    let p50 = |k: &str| r[k]["p50_us"].as_f64().unwrap();
    let max = |k: &str| r[k]["max_us"].as_f64().unwrap();
    let steps = [
        "publish_to_io_received",
        "io_received_to_checked",
        "checked_to_handed",
        "handed_to_command",
    ];
    assert!(steps.iter().all(|k| p50(k) <= max("planner_to_command")));
    assert!(steps.iter().map(|k| max(k)).sum::<f64>() >= max("planner_to_command") - 1e-6);
    assert_eq!(r["wait"], "event");
    assert_eq!(r["planner_to_command"]["samples"], 40);
    assert_eq!(r["hal_to_subscriber"]["samples"], 40);
    assert!(r["ticks"].as_u64().unwrap() > 0);
    assert!(r["control_sched"].as_str().unwrap().starts_with("SCHED_"));
    pngs_decode(
        &dir,
        &[
            "e2e-planner-to-command",
            "e2e-publish-to-io-received",
            "e2e-io-received-to-checked",
            "e2e-checked-to-handed",
            "e2e-handed-to-command",
            "e2e-handed-to-tick-start",
            "e2e-publish-to-ack",
            "e2e-started-tick-read-to-write",
            "e2e-publish-to-started-status",
            "e2e-hal-to-subscriber",
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_flags_exit_2_with_a_clear_message() {
    for args in [
        &["bench", "e2e", "--samples", "0"][..],
        &["bench", "e2e", "--samples", "-3"][..],
        &["bench", "e2e", "--poll-us", "0"][..],
        &["bench", "e2e", "--scenario", "no-such-scenario"][..],
    ] {
        let out = slp().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let flag = args[2];
        assert!(
            err.contains(flag) || err.contains(args[3]),
            "{args:?}: {err}"
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}

#[test]
fn loop_and_ipc_reports_write_pictures() {
    let dir = temp_dir("loop");
    let out = slp()
        .args([
            "bench",
            "loop",
            "--seconds",
            "0.3",
            "--no-rt",
            "--json",
            "--report",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    pngs_decode(&dir, &["loop-period-error", "loop-compute"]);
    let out = slp()
        .args([
            "bench",
            "ipc",
            "--samples",
            "200",
            "--warmup",
            "10",
            "--only",
            "threads event",
            "--json",
            "--report",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    pngs_decode(
        &dir,
        &[
            "ipc-iceoryx2-threads-event-joint_state",
            "ipc-crossbeam-threads-event-joint_state",
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}
