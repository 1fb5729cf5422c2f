//! `slp can` pieces: probe on the emulated bus lists seven modules; the bench's bus figures are
//! computed from the frames actually on the wire (checked against the protocol's frame count and
//! the stuffing bounds, not against wall-clock numbers).
#![allow(clippy::unwrap_used)]

use slp::cli::can::{MeteredBus, bench_arm};
use slp::runtime::rig::{emulated_arm, emulated_arm_realtime, lwa3_model};
use slp_hal::lwa3::{EmulatedBus, EmulatedPacing, EmulatorConfig, Lwa3, Lwa3Config};
use slp_hal::{Arm, JointVec, SimClock};

#[test]
fn probe_of_the_emulated_arm_lists_seven_modules_with_the_urdf_limits() {
    let model = lwa3_model().unwrap();
    let (mut arm, _clock) = emulated_arm(&model, &JointVec::zeros(), 250.0, None).unwrap();
    arm.configure().unwrap();
    for (i, p) in arm.probes().iter().enumerate() {
        assert_eq!(usize::from(p.id), i + 1);
        assert!((f64::from(p.max_pos_rad) - model.limits.pos_max_rad[i]).abs() < 1e-6);
    }
}

#[test]
fn bench_counts_the_frames_and_bits_actually_sent() {
    let model = lwa3_model().unwrap();
    let mut bus_clock_us = Vec::new();
    for reads in [0u8, 1, 7] {
        // On the simulated clock: the figures that depend on wire time are exact.
        let bus = EmulatedBus::new(
            EmulatorConfig::lwa3(&model.limits, &JointVec::zeros()),
            SimClock::new(),
            EmulatedPacing::FreeRunning,
        );
        let mut cfg = Lwa3Config::new(model.joint_names(), model.limits);
        cfg.control_rate_hz = 500.0;
        cfg.current_reads_per_cycle = reads;
        let mut arm = Lwa3::new(MeteredBus::new(bus), cfg).unwrap();
        arm.configure().unwrap();
        arm.activate().unwrap();
        let r = bench_arm(&mut arm, 200, "emulated").unwrap();
        assert_eq!(r.current_reads_per_cycle, reads);
        // Per cycle: 7 MoveVelExt (6 bytes) + 7 acks (8 bytes) + STARTMOVE (2 bytes), a
        // GETPARAM ACT_FCUR (2 bytes) and its reply (6 bytes) per current read, plus a
        // WATCHDOG broadcast every 40 ms of the bus clock.
        let n = f64::from(reads);
        assert!(
            r.frames_per_cycle > 15.0 + 2.0 * n && r.frames_per_cycle < 15.2 + 2.0 * n,
            "{r:?}"
        );
        let (min_bits, max_bits) = (
            7.0 * (47.0 + 48.0) + 7.0 * (47.0 + 64.0) + 47.0 + 16.0 + n * (63.0 + 95.0),
            7.0 * (47.0 + 48.0 + 20.0)
                + 7.0 * (47.0 + 64.0 + 24.0)
                + 2.0 * (47.0 + 16.0 + 12.0)
                + n * (63.0 + 12.0 + 95.0 + 20.0),
        );
        assert!(
            r.bits_per_cycle >= min_bits && r.bits_per_cycle <= max_bits,
            "{reads} reads: {} bits per cycle",
            r.bits_per_cycle
        );
        assert!((r.bus_limit_hz - 1e6 / r.bits_per_cycle).abs() < 1e-6);
        assert!((r.wire_us_per_cycle - r.bits_per_cycle).abs() < 1e-6);
        // The ack latency on the bus clock: command wire time + 100 us + ack wire time, and for
        // the first module of a cycle also the queue behind the previous cycle's broadcasts
        // (sends do not wait for the wire).
        assert!(r.ack_latency_us_p50 > 100.0 + 95.0 + 111.0 - 1.0, "{r:?}");
        assert!(
            r.ack_latency_us_p99 < 100.0 + 115.0 + 135.0 + 2.0 * 75.0 + 1.0,
            "{r:?}"
        );
        // Sequential: each read costs its two frames' wire time and a 100 us reply latency on
        // the bus clock, on top of the cycle without reads.
        assert!(r.bus_clock_us_per_cycle >= r.wire_us_per_cycle, "{r:?}");
        assert_eq!(arm.cycles(), 200);
        bus_clock_us.push(r.bus_clock_us_per_cycle);
    }
    for (k, reads) in [(1, 1.0), (2, 7.0)] {
        let extra = bus_clock_us[k] - bus_clock_us[0];
        assert!(
            extra >= reads * (158.0 + 100.0) - 1.0 && extra <= reads * (190.0 + 100.0) + 20.0,
            "{reads} reads add {extra} us per cycle"
        );
    }
}

#[test]
fn the_realtime_emulated_arm_runs_under_the_realtime_runner() {
    use slp_control::controller::ControllerConfig;
    use slp_control::ik::{IkConfig, IkSolver, IkTarget};
    use slp_control::kinematics::Kinematics;
    use slp_control::rt::RtRequest;
    use slp_control::runner::{Pacing, Runner, RunnerCommand, RunnerConfig};
    let model = lwa3_model().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(&IkTarget::at(nalgebra::Vector3::new(0.4, 0.0, 0.2)), None)
        .unwrap()
        .q;
    // A generous watchdog: this shared machine stalls threads for tens of ms at times.
    let (arm, clock) = emulated_arm_realtime(&model, &q0, 250.0, 2_000, None).unwrap();
    let mut arm = slp_hal::Limited::new(arm);
    arm.configure().unwrap();
    arm.activate().unwrap();
    let rc = RunnerConfig {
        pacing: Pacing::Realtime {
            spin_ns: 200_000,
            rt: RtRequest::none(),
        },
        period_ns: arm.info().period_ns(),
        status_every: 1000,
        max_ticks: 50,
        settle_ticks: 0,
    };
    let (_tx, mut rx) = crossbeam_channel::bounded::<RunnerCommand>(1);
    let (mut stx, _srx) = crossbeam_channel::bounded(1000);
    let controller = slp_control::Controller::new(ik, ControllerConfig::default(), &q0);
    let (arm, s) = Runner::new(arm, clock, controller, rc)
        .run(&mut rx, &mut stx)
        .unwrap();
    assert_eq!(s.fault, None, "{s:?}");
    assert_eq!(s.ticks, 50);
    assert!(arm.inner().cycles() >= 50);
}

/// `slp ARGS` with its exit status and standard error.
fn slp(args: &[&str]) -> (Option<i32>, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The bundled motor constants with module 1's torque constant doubled, written to a file of
/// this test's own.
fn doubled_motors_file(tag: &str) -> (std::path::PathBuf, slp_hal::lwa3::MotorTable) {
    let text = include_str!("../config/lwa3-motors.toml").replacen(
        "torque_constant_nm_a = 0.23125",
        "torque_constant_nm_a = 0.4625",
        1,
    );
    let path = std::env::temp_dir().join(format!("slp-motors-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, &text).unwrap();
    let table =
        slp_hal::lwa3::MotorTable::load(&path, &slp_hal::lwa3::consts::LWA3_MODULE_IDS).unwrap();
    (path, table)
}

/// A lab's motor constants reach the driver the rig builds (here: the emulated arm's).
#[test]
fn a_motors_table_reaches_the_driver() {
    let model = lwa3_model().unwrap();
    let (path, table) = doubled_motors_file("rig");
    let (arm, _clock) = emulated_arm(&model, &JointVec::zeros(), 250.0, Some(table)).unwrap();
    assert_eq!(arm.motors(), table.modules());
    let (bundled, _clock) = emulated_arm(&model, &JointVec::zeros(), 250.0, None).unwrap();
    assert_eq!(
        arm.motors()[0].torque_constant_nm_a,
        2.0 * bundled.motors()[0].torque_constant_nm_a
    );
    let _ = std::fs::remove_file(path);
}

/// `--motors FILE` on the commands that drive an LWA3: a good file runs the scripted push on the
/// emulated arm; a missing or broken file, or the flag beside the simulator, is bad input
/// (exit 2) with the reason.
#[test]
fn motors_files_are_taken_by_the_lwa3_commands_and_bad_ones_refused() {
    let (good, _) = doubled_motors_file("cli");
    let good = good.to_str().unwrap();
    let (code, err) = slp(&[
        "track",
        "--scenario",
        "one-box",
        "--json",
        "--backend",
        "lwa3",
        "--motors",
        good,
    ]);
    assert_eq!(code, Some(0), "{err}");
    let broken =
        std::env::temp_dir().join(format!("slp-motors-broken-{}.toml", std::process::id()));
    std::fs::write(
        &broken,
        include_str!("../config/lwa3-motors.toml").replacen(
            "gear_ratio = 160.0",
            "gear_ratio = -1.0",
            1,
        ),
    )
    .unwrap();
    let broken = broken.to_str().unwrap();
    let lwa3 = ["--backend", "lwa3", "--motors"];
    for (args, says) in [
        (
            vec!["track", lwa3[0], lwa3[1], lwa3[2], "/no/such/motors.toml"],
            "/no/such/motors.toml",
        ),
        (
            vec!["track", lwa3[0], lwa3[1], lwa3[2], broken],
            "gear_ratio",
        ),
        (
            vec!["run", "--scripted", lwa3[0], lwa3[1], lwa3[2], broken],
            "gear_ratio",
        ),
        (
            vec!["node", "control", lwa3[0], lwa3[1], lwa3[2], broken],
            "gear_ratio",
        ),
        (
            vec!["can", "bench", "--emulated", "--motors", broken],
            "gear_ratio",
        ),
        (vec!["track", "--motors", good], "--backend lwa3"),
        (vec!["run", "--motors", good], "--backend lwa3"),
        (vec!["node", "control", "--motors", good], "--backend lwa3"),
    ] {
        let (code, err) = slp(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let _ = std::fs::remove_file(good);
    let _ = std::fs::remove_file(broken);
}
