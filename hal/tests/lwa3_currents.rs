//! The LWA3 driver's motor currents on the emulated bus: the round robin of ACT_FCUR reads in
//! the streaming cycle (sequential and pipelined), the joint torque it reports as effort
//! against the torque the emulator was given, stale currents as NaN, the configuration it
//! refuses, and a lost or corrupted current reply halting the arm and naming the module. That
//! these cycles allocate nothing is `lwa3_rt_alloc.rs`.
#![allow(clippy::unwrap_used)]

mod common;
use common::limits;

use slp_hal::lwa3::codec::ParamId;
use slp_hal::lwa3::consts::state;
use slp_hal::lwa3::{
    EmulatedBus, EmulatedPacing, EmulatorConfig, Fault, Lwa3, Lwa3Config, Lwa3Error, MotorTable,
};
use slp_hal::{Arm, ArmCommand, ArmState, Error, ErrorKind, JointVec, Lifecycle, SimClock};

const RATE_HZ: f64 = 250.0;

fn q0() -> JointVec {
    JointVec::from_column_slice(&[0.1, 0.5, -0.2, 1.0, 0.0, 0.6, 0.3])
}

/// Joint velocities well outside the friction dead band.
fn moving() -> JointVec {
    JointVec::from_column_slice(&[0.3, -0.2, 0.25, 0.1, -0.3, 0.2, 0.4])
}

/// Joint torques of the order of each module's effort limit.
fn torques() -> JointVec {
    JointVec::from_column_slice(&[120.0, -85.0, 40.0, -22.5, 6.0, -3.5, 1.25])
}

fn config(tweak: impl FnOnce(&mut Lwa3Config)) -> Lwa3Config {
    let mut cfg = Lwa3Config::new(
        core::array::from_fn(|i| format!("arm_{}_joint", i + 1)),
        limits(),
    );
    cfg.control_rate_hz = RATE_HZ;
    tweak(&mut cfg);
    cfg
}

fn bus() -> EmulatedBus<SimClock> {
    bus_with_watchdog(100_000_000)
}

fn bus_with_watchdog(timeout_ns: u64) -> EmulatedBus<SimClock> {
    let mut emu = EmulatorConfig::lwa3(&limits(), &q0());
    emu.watchdog_timeout_ns = timeout_ns;
    EmulatedBus::new(
        emu,
        SimClock::new(),
        EmulatedPacing::Lockstep {
            period_ns: (1e9 / RATE_HZ) as u64,
        },
    )
}

fn active(tweak: impl FnOnce(&mut Lwa3Config)) -> Lwa3<EmulatedBus<SimClock>> {
    let mut a = Lwa3::new(bus(), config(tweak)).unwrap();
    a.configure().unwrap();
    a.activate().unwrap();
    a
}

fn cycle(a: &mut Lwa3<EmulatedBus<SimClock>>, qd: &JointVec, st: &mut ArmState) {
    a.write(&ArmCommand::velocity(*qd)).unwrap();
    a.read(st).unwrap();
}

fn finite(st: &ArmState) -> Vec<bool> {
    st.effort_nm.iter().map(|v| v.is_finite()).collect()
}

#[test]
fn after_seven_cycles_at_one_read_each_every_joint_reports_the_torque_it_was_given() {
    let motors = MotorTable::bundled().unwrap();
    for (pipelined, qd) in [
        (false, JointVec::zeros()),
        (false, moving()),
        (true, JointVec::zeros()),
        (true, moving()),
    ] {
        let mut a = active(|c| c.pipelined = pipelined);
        let mut st = ArmState::default();
        // Up to speed first: the friction the driver removes uses its measured velocity.
        for _ in 0..40 {
            cycle(&mut a, &qd, &mut st);
        }
        let tau = torques();
        assert!(a.bus_mut().emulator_mut().set_joint_torques(&tau, &motors));
        for _ in 0..7 {
            cycle(&mut a, &qd, &mut st);
        }
        for i in 0..7 {
            // f32 currents (a relative 6e-8), and the friction at the driver's velocity, which
            // it differences from f32 positions at the acks' arrival times (within 1 mrad/s of
            // the emulator's).
            let tol = 1e-6 * tau[i].abs() + 1e-3 * motors.modules()[i].viscous_friction_nm_s_rad;
            assert!(
                (st.effort_nm[i] - tau[i]).abs() < tol,
                "pipelined {pipelined}, qd {}: joint {i}: {} vs {}",
                qd[i],
                st.effort_nm[i],
                tau[i]
            );
        }
        // Moving, the motor carried the friction too: the raw current is larger than the
        // torque alone needs.
        if qd != JointVec::zeros() {
            let m = &motors.modules()[0];
            let raw = a.currents_a()[0] * m.nm_per_a();
            assert!((raw - tau[0] - m.friction_nm(qd[0])).abs() < 1e-3, "{raw}");
            assert!(raw > tau[0] + m.coulomb_friction_nm);
        }
    }
}

#[test]
fn the_round_robin_reads_the_configured_modules_in_order() {
    for (per_cycle, pipelined) in [(1u8, false), (1, true), (3, false), (3, true), (7, false)] {
        let mut a = active(|c| {
            c.current_reads_per_cycle = per_cycle;
            c.pipelined = pipelined;
        });
        let mut st = ArmState::default();
        let n = usize::from(per_cycle);
        let mut prev = *a.current_stamps_ns();
        for k in 0..10 {
            let sent0 = a.bus().frames_sent();
            let cycle_no = a.cycles();
            cycle(&mut a, &moving(), &mut st);
            let now = *a.current_stamps_ns();
            let read: Vec<usize> = (0..7).filter(|&i| now[i] != prev[i]).collect();
            let mut want: Vec<usize> = (0..n).map(|j| (k * n + j) % 7).collect();
            want.sort_unstable();
            assert_eq!(
                read, want,
                "{per_cycle} per cycle, pipelined {pipelined}, cycle {k}"
            );
            // Seven motion commands, the current requests, STARTMOVE, WATCHDOG when due.
            let sent = a.bus().frames_sent() - sent0;
            assert!(
                sent == 8 + n as u64 || sent == 9 + n as u64,
                "{sent} frames in cycle {} with {per_cycle} reads",
                cycle_no
            );
            prev = now;
        }
    }
    // None: no request goes out and every effort is NaN.
    let mut a = active(|c| c.current_reads_per_cycle = 0);
    let mut st = ArmState::default();
    for _ in 0..10 {
        cycle(&mut a, &moving(), &mut st);
    }
    assert_eq!(a.current_stamps_ns(), &[0; 7]);
    assert!(
        st.effort_nm.iter().all(|v| v.is_nan()),
        "{:?}",
        st.effort_nm
    );
}

#[test]
fn joints_not_yet_read_report_nan_then_fill_in_one_per_cycle() {
    let mut a = active(|_| {});
    let mut st = ArmState::default();
    a.read(&mut st).unwrap();
    assert!(st.effort_nm.iter().all(|v| v.is_nan()));
    for k in 1..=7 {
        cycle(&mut a, &JointVec::zeros(), &mut st);
        let want: Vec<bool> = (0..7).map(|i| i < k).collect();
        assert_eq!(finite(&st), want, "after cycle {k}");
    }
}

#[test]
fn a_current_older_than_its_bound_reports_nan_effort() {
    let max_age_ns = 40_000_000;
    // The idle host stops refreshing the watchdog; not what this test is about.
    let mut a = Lwa3::new(
        bus_with_watchdog(10_000_000_000),
        config(|c| c.current_max_age_ns = Some(max_age_ns)),
    )
    .unwrap();
    a.configure().unwrap();
    a.activate().unwrap();
    assert_eq!(a.current_max_age_ns(), max_age_ns);
    let mut st = ArmState::default();
    for _ in 0..7 {
        cycle(&mut a, &JointVec::zeros(), &mut st);
    }
    assert!(st.effort_nm.iter().all(|v| v.is_finite()));
    // The host stops streaming: each read polls the positions, the currents age; each joint
    // turns NaN exactly past its bound.
    let (mut saw_fresh, mut saw_stale) = (false, false);
    for _ in 0..12 {
        a.bus_mut().idle_ns(5_000_000);
        a.read(&mut st).unwrap();
        for i in 0..7 {
            let age = st.stamp_ns - a.current_stamps_ns()[i];
            let fresh = age <= max_age_ns;
            assert_eq!(
                st.effort_nm[i].is_finite(),
                fresh,
                "joint {i}, age {age} ns"
            );
            saw_fresh |= fresh;
            saw_stale |= !fresh;
        }
    }
    assert!(saw_fresh && saw_stale);
    assert!(
        st.effort_nm.iter().all(|v| v.is_nan()),
        "{:?}",
        st.effort_nm
    );
    // Streaming again refreshes them.
    for _ in 0..7 {
        cycle(&mut a, &JointVec::zeros(), &mut st);
    }
    assert!(st.effort_nm.iter().all(|v| v.is_finite()));
    // The default bound: two rounds and a period at the control rate.
    let d = active(|c| c.current_reads_per_cycle = 1);
    assert_eq!(d.current_max_age_ns(), 15 * 4_000_000);
    let d = active(|c| c.current_reads_per_cycle = 3);
    assert_eq!(d.current_max_age_ns(), 7 * 4_000_000);
}

#[test]
fn bad_current_settings_are_refused_with_what_was_wrong() {
    let e = Lwa3::new(bus(), config(|c| c.current_reads_per_cycle = 8))
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "8 current reads per cycle; the arm has 7 modules (0..=7)"
    );
    assert_eq!(e.kind(), ErrorKind::Configuration);
    let e = Lwa3::new(bus(), config(|c| c.current_max_age_ns = Some(10_000_000)))
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "a current max age of 10000 us is shorter than the 28000 us it takes to read every module's current once"
    );
    // A table for other module ids.
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/lwa3-motors.toml"
    ))
    .unwrap()
    .replace("id = 7", "id = 9");
    let other = MotorTable::parse(&text, "m", &[1, 2, 3, 4, 5, 6, 9]).unwrap();
    let e = Lwa3::new(bus(), config(|c| c.motors = Some(other)))
        .err()
        .unwrap();
    assert_eq!(e, Lwa3Error::NoMotorConstants { module: 7 });
    assert_eq!(
        e.to_string(),
        "module 7: no motor constants in the given table"
    );
    // With currents off, a short bound does not matter.
    assert!(
        Lwa3::new(
            bus(),
            config(|c| {
                c.current_reads_per_cycle = 0;
                c.current_max_age_ns = Some(1);
            })
        )
        .is_ok()
    );
}

#[test]
fn a_table_of_ones_own_is_used_for_the_conversion() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/lwa3-motors.toml"
    ))
    .unwrap()
    .replace("gear_ratio = 160.0", "gear_ratio = 80.0");
    let own = MotorTable::parse(&text, "own.toml", &[1, 2, 3, 4, 5, 6, 7]).unwrap();
    let mut a = active(|c| {
        c.motors = Some(own);
        c.current_reads_per_cycle = 7;
    });
    assert_eq!(a.motors()[0].gear_ratio, 80.0);
    // The emulator converts with the bundled constants: the driver, with half the gear ratio
    // on joints 1-4, reads half their torque.
    let bundled = MotorTable::bundled().unwrap();
    assert!(
        a.bus_mut()
            .emulator_mut()
            .set_joint_torques(&torques(), &bundled)
    );
    let mut st = ArmState::default();
    cycle(&mut a, &JointVec::zeros(), &mut st);
    for i in 0..7 {
        let want = if i < 4 { 0.5 } else { 1.0 } * torques()[i];
        assert!(
            (st.effort_nm[i] - want).abs() < 1e-4,
            "joint {i}: {}",
            st.effort_nm[i]
        );
    }
}

fn all_halted(a: &Lwa3<EmulatedBus<SimClock>>) -> bool {
    (1..=7).all(|id| {
        let m = a.bus().emulator().module(id).unwrap();
        (m.state.has(state::HALTED) || m.state.has(state::ERROR)) && m.qd_rad_s == 0.0
    })
}

#[test]
fn a_lost_or_corrupted_current_reply_halts_the_arm_and_names_the_module() {
    for pipelined in [false, true] {
        for corrupt in [false, true] {
            let mut a = active(|c| c.pipelined = pipelined);
            let mut st = ArmState::default();
            // Seven cycles: the round robin is back at module 1.
            for _ in 0..21 {
                cycle(&mut a, &moving(), &mut st);
            }
            let (module, param, count) = (4, ParamId::ActFCur, 1);
            let fault = if corrupt {
                Fault::CorruptParamReplies {
                    module,
                    param,
                    count,
                }
            } else {
                Fault::DropParamReplies {
                    module,
                    param,
                    count,
                }
            };
            assert!(a.bus_mut().inject(fault));
            let mut ok_cycles = 0;
            let e = loop {
                match a.write(&ArmCommand::velocity(moving())) {
                    Ok(()) => ok_cycles += 1,
                    Err(e) => break e,
                }
                assert!(ok_cycles < 7, "the fault never struck");
            };
            let case = format!("pipelined {pipelined}, corrupt {corrupt}: {e}");
            // Modules 1, 2, 3 are read first; module 4's current fails the fourth cycle.
            assert_eq!(ok_cycles, 3, "{case}");
            if corrupt {
                assert!(
                    matches!(e, Lwa3Error::Malformed { module: 4, .. }),
                    "{case}"
                );
                assert_eq!(e.kind(), ErrorKind::Communication);
            } else {
                assert_eq!(
                    e,
                    Lwa3Error::NoReply {
                        module: 4,
                        command: 0x0A,
                        param: 0x4D,
                        timeout_us: 5000,
                    },
                    "{case}"
                );
                assert_eq!(e.kind(), ErrorKind::Timeout);
            }
            assert!(e.to_string().contains("module 4"), "{case}");
            assert_eq!(a.lifecycle(), Lifecycle::Halted, "{case}");
            assert!(all_halted(&a), "{case}");
            assert_eq!(
                a.write(&ArmCommand::stop()).unwrap_err().kind(),
                ErrorKind::Halted
            );
        }
    }
}
