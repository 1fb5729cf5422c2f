//! The LWA3 driver on the emulated bus: probing and refusals at configure, activation (reset,
//! homing, brakes), streaming in velocity and step mode, and every injected fault: the arm halts
//! within the failing call, the error names the module and the cause, nothing panics. That the
//! read/write path allocates nothing is `lwa3_rt_alloc.rs`.
#![allow(clippy::unwrap_used)]

mod common;
use common::limits;

use slp_hal::lwa3::codec::StateWord;
use slp_hal::lwa3::consts::state;
use slp_hal::lwa3::driver::LimitName;
use slp_hal::lwa3::{
    EmulatedBus, EmulatedPacing, EmulatorConfig, Fault, Lwa3, Lwa3Config, Lwa3Error,
};
use slp_hal::{Arm, ArmCommand, ArmState, Error, ErrorKind, JointVec, Lifecycle, SimClock};

fn names() -> [String; 7] {
    core::array::from_fn(|i| format!("arm_{}_joint", i + 1))
}

fn q0() -> JointVec {
    JointVec::from_column_slice(&[0.1, 0.5, -0.2, 1.0, 0.0, 0.6, 0.3])
}

const RATE_HZ: f64 = 250.0;

fn emu_cfg() -> EmulatorConfig {
    EmulatorConfig::lwa3(&limits(), &q0())
}

fn arm_with(
    emu: EmulatorConfig,
    tweak: impl FnOnce(&mut Lwa3Config),
) -> Lwa3<EmulatedBus<SimClock>> {
    let bus = EmulatedBus::new(
        emu,
        SimClock::new(),
        EmulatedPacing::Lockstep {
            period_ns: (1e9 / RATE_HZ) as u64,
        },
    );
    let mut cfg = Lwa3Config::new(names(), limits());
    cfg.control_rate_hz = RATE_HZ;
    tweak(&mut cfg);
    Lwa3::new(bus, cfg).unwrap()
}

fn active() -> Lwa3<EmulatedBus<SimClock>> {
    let mut a = arm_with(emu_cfg(), |_| {});
    a.configure().unwrap();
    a.activate().unwrap();
    a
}

fn run(a: &mut Lwa3<EmulatedBus<SimClock>>, qd: &JointVec, n: usize, st: &mut ArmState) {
    for _ in 0..n {
        a.read(st).unwrap();
        a.write(&ArmCommand::velocity(*qd)).unwrap();
    }
    a.read(st).unwrap();
}

fn all_halted(a: &Lwa3<EmulatedBus<SimClock>>) -> bool {
    (1..=7).all(|id| {
        let m = a.bus().emulator().module(id).unwrap();
        m.state.has(state::HALTED) || m.state.has(state::ERROR)
    }) && (1..=7).all(|id| a.bus().emulator().module(id).unwrap().qd_rad_s == 0.0)
}

fn moving() -> JointVec {
    JointVec::from_column_slice(&[0.3, -0.2, 0.25, 0.1, -0.3, 0.2, 0.4])
}

#[test]
fn configure_probes_every_module() {
    let mut a = arm_with(emu_cfg(), |_| {});
    a.configure().unwrap();
    assert_eq!(a.lifecycle(), Lifecycle::Inactive);
    for (i, p) in a.probes().iter().enumerate() {
        assert_eq!(p.id as usize, i + 1);
        assert_eq!(p.version, 0x3523);
        assert_eq!(p.serial, 0x0005_1000 + i as u32);
        assert!((f64::from(p.max_pos_rad) - limits().pos_max_rad[i]).abs() < 1e-6);
        assert!(p.state.has(state::HOME_OK));
    }
    let mut st = ArmState::default();
    a.read(&mut st).unwrap();
    assert!((st.q_rad - q0()).amax() < 1e-6);
}

#[test]
fn configure_refuses_a_module_in_error_naming_it() {
    let mut a = arm_with(emu_cfg(), |_| {});
    a.bus_mut().inject(Fault::Raise {
        module: 4,
        flags: state::POWERFAULT,
        sticky: false,
    });
    let e = a.configure().unwrap_err();
    assert!(
        matches!(e, Lwa3Error::ModuleInError { module: 4, state } if state.has(state::POWERFAULT)),
        "{e}"
    );
    assert_eq!(e.kind(), ErrorKind::DeviceFault);
    assert!(
        e.to_string().contains("module 4") && e.to_string().contains("POWERFAULT"),
        "{e}"
    );
    assert_eq!(a.lifecycle(), Lifecycle::Unconfigured);
    // The operator acknowledges it; a non-sticky fault clears.
    a.acknowledge_faults().unwrap();
    a.configure().unwrap();
}

#[test]
fn configure_refuses_limits_that_disagree_with_the_description() {
    let mut emu = emu_cfg();
    emu.modules[5].max_vel_rad_s = 1.5;
    let mut a = arm_with(emu, |_| {});
    let e = a.configure().unwrap_err();
    assert!(
        matches!(
            e,
            Lwa3Error::LimitMismatch {
                module: 6,
                limit: LimitName::MaxVelocity,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.kind(), ErrorKind::Configuration);
    assert!(e.to_string().contains("module 6"), "{e}");
    let mut emu = emu_cfg();
    emu.modules[1].min_pos_rad = -1.5;
    let e = arm_with(emu, |_| {}).configure().unwrap_err();
    assert!(
        matches!(
            e,
            Lwa3Error::LimitMismatch {
                module: 2,
                limit: LimitName::MinPosition,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn activation_homes_unhomed_modules_and_releases_brakes() {
    let mut emu = emu_cfg();
    emu.modules[2].homed = false;
    emu.modules[2].homing_ns = 1_500_000_000;
    let mut a = arm_with(emu, |_| {});
    a.configure().unwrap();
    assert!(!a.probes()[2].state.has(state::HOME_OK));
    let t0 = a.bus().clock().clone();
    let before = slp_hal::Clock::now_ns(&t0);
    a.activate().unwrap();
    let took = slp_hal::Clock::now_ns(&t0) - before;
    assert!(took >= 1_500_000_000, "homing took {took} ns");
    for id in 1..=7 {
        let m = a.bus().emulator().module(id).unwrap();
        assert!(m.state.has(state::HOME_OK), "module {id}: {}", m.state);
        assert!(!m.state.has(state::BRAKEACTIVE), "module {id}: {}", m.state);
        assert!(!m.state.has(state::HALTED), "module {id}: {}", m.state);
    }
}

#[test]
fn homing_that_never_finishes_times_out_and_halts() {
    let mut emu = emu_cfg();
    emu.modules[6].homed = false;
    emu.modules[6].homing_ns = u64::MAX / 4;
    let mut a = arm_with(emu, |c| c.homing_timeout_ns = 3_000_000_000);
    a.configure().unwrap();
    let e = a.activate().unwrap_err();
    assert_eq!(e, Lwa3Error::HomingTimeout { module: 7 });
    assert_eq!(a.lifecycle(), Lifecycle::Halted);
}

#[test]
fn velocity_streaming_tracks_within_the_module_limits() {
    let mut a = active();
    let mut st = ArmState::default();
    a.read(&mut st).unwrap();
    let q_start = st.q_rad;
    let qd = moving();
    run(&mut a, &qd, 125, &mut st); // 0.5 s
    assert!((st.qd_rad_s - qd).amax() < 1e-3, "{:?}", st.qd_rad_s);
    // Accelerating at 8 rad/s^2 costs v^2 / (2 a) of distance against the ideal.
    let expected = q_start + qd * 0.5;
    for i in 0..7 {
        let lag = (expected[i] - st.q_rad[i]).abs();
        assert!(
            lag < qd[i].abs() * qd[i].abs() / 16.0 + 0.005,
            "joint {i}: lag {lag}"
        );
    }
    // The acceleration limit holds: one cycle after a full reversal the speed changed by at
    // most a * dt.
    run(&mut a, &(-qd), 1, &mut st);
    for i in 0..7 {
        assert!(
            (st.qd_rad_s[i] - qd[i]).abs() <= 8.0 * 0.004 + 1e-3,
            "joint {i}"
        );
    }
    // Velocities beyond the module limit are clamped to it.
    let mut fast = JointVec::zeros();
    fast[0] = 5.0;
    run(&mut a, &fast, 200, &mut st);
    assert!((st.qd_rad_s[0] - 2.0).abs() < 1e-3, "{}", st.qd_rad_s[0]);
}

#[test]
fn step_streaming_tracks_velocity_too() {
    let mut a = arm_with(emu_cfg(), |c| {
        c.step_modules = [true, true, true, false, true, true, true]
    });
    a.configure().unwrap();
    a.activate().unwrap();
    let mut st = ArmState::default();
    let qd = moving();
    run(&mut a, &qd, 250, &mut st);
    for i in 0..7 {
        assert!(
            (st.qd_rad_s[i] - qd[i]).abs() < 0.01,
            "joint {i}: {} for {}",
            st.qd_rad_s[i],
            qd[i]
        );
    }
    run(&mut a, &JointVec::zeros(), 125, &mut st);
    assert!(st.qd_rad_s.amax() < 0.01, "{:?}", st.qd_rad_s);
}

#[test]
fn stamps_come_from_the_bus_clock_one_period_apart() {
    let mut a = active();
    let mut st = ArmState::default();
    // Two cycles to leave the activation's traffic behind.
    for _ in 0..2 {
        a.write(&ArmCommand::stop()).unwrap();
    }
    let mut stamps = [0u64; 4];
    for s in &mut stamps {
        a.write(&ArmCommand::stop()).unwrap();
        a.read(&mut st).unwrap();
        *s = st.stamp_ns;
    }
    for w in stamps.windows(2) {
        assert_eq!(w[1] - w[0], 4_000_000, "{stamps:?}");
    }
    // A read with no cycle in between polls the modules: a newer stamp, not the cached one.
    a.read(&mut st).unwrap();
    assert!(st.stamp_ns > stamps[3]);
}

#[test]
fn deactivate_stops_then_brakes_and_activate_again_works() {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 50, &mut st);
    a.deactivate().unwrap();
    assert_eq!(a.lifecycle(), Lifecycle::Inactive);
    for id in 1..=7 {
        let m = a.bus().emulator().module(id).unwrap();
        assert_eq!(m.qd_rad_s, 0.0);
        assert!(
            m.state.has(state::HALTED | state::BRAKEACTIVE),
            "{}",
            m.state
        );
    }
    a.activate().unwrap();
    run(&mut a, &moving(), 10, &mut st);
}

/// Drives the arm for a while, injects `fault`, runs one more cycle and checks that it failed,
/// that every module is stopped, and returns the error.
fn fault_in_motion(fault: Option<Fault>, bus_off: bool) -> Lwa3Error {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 50, &mut st);
    if let Some(f) = fault {
        assert!(a.bus_mut().inject(f));
    }
    a.bus_mut().set_bus_off(bus_off);
    let e = a.write(&ArmCommand::velocity(moving())).unwrap_err();
    assert_eq!(a.lifecycle(), Lifecycle::Halted, "{e}");
    if !bus_off {
        assert!(all_halted(&a), "not every module stopped after: {e}");
    }
    // Further writes are refused, reads still work (or report the bus).
    assert_eq!(
        a.write(&ArmCommand::stop()).unwrap_err().kind(),
        ErrorKind::Halted
    );
    e
}

#[test]
fn a_raised_fault_mid_motion_halts_and_names_module_and_cause() {
    for (flag, name) in [
        (state::TOW_ERROR, "TOW_ERROR"),
        (state::BEYOND_SOFT, "BEYOND_SOFT"),
        (state::POWERFAULT, "POWERFAULT"),
        (0, "ERROR"),
    ] {
        let e = fault_in_motion(
            Some(Fault::Raise {
                module: 5,
                flags: flag,
                sticky: false,
            }),
            false,
        );
        assert!(
            matches!(e, Lwa3Error::ModuleFault { module: 5, state } if state.has(flag | state::ERROR)),
            "{e}"
        );
        assert_eq!(e.kind(), ErrorKind::DeviceFault);
        let text = e.to_string();
        assert!(text.contains("module 5") && text.contains(name), "{text}");
    }
}

#[test]
fn a_fault_scheduled_on_the_bus_clock_lands_on_its_cycle_and_halts() {
    // TOW_ERROR on module 3 at 0.2 s: 250 Hz cycles, so the cycle after t = 0.2 s fails.
    let mut a = active();
    let mut st = ArmState::default();
    a.read(&mut st).unwrap();
    let t0 = st.stamp_ns;
    assert!(a.bus_mut().schedule(
        t0 + 200_000_000,
        Some(Fault::Raise {
            module: 3,
            flags: state::TOW_ERROR,
            sticky: false,
        }),
    ));
    let mut cycles = 0u32;
    let e = loop {
        cycles += 1;
        assert!(cycles < 1000, "the scheduled fault never came");
        if let Err(e) = a.read(&mut st) {
            break e;
        }
        if let Err(e) = a.write(&ArmCommand::velocity(moving())) {
            break e;
        }
    };
    assert!(
        matches!(e, Lwa3Error::ModuleFault { module: 3, state } if state.has(state::TOW_ERROR)),
        "{e}"
    );
    assert!(
        st.stamp_ns >= t0 + 196_000_000,
        "too early: {}",
        st.stamp_ns - t0
    );
    assert!((50..=52).contains(&cycles), "failed on cycle {cycles}");
    assert_eq!(a.lifecycle(), Lifecycle::Halted);
    assert!(all_halted(&a));
    // Bus-off scheduled the same way, and a full schedule says so.
    let mut b = active();
    b.read(&mut st).unwrap();
    assert!(b.bus_mut().schedule(st.stamp_ns + 40_000_000, None));
    let e = loop {
        if let Err(e) = b
            .read(&mut st)
            .and_then(|()| b.write(&ArmCommand::velocity(moving())))
        {
            break e;
        }
    };
    assert_eq!(e.kind(), ErrorKind::Communication, "{e}");
    for _ in 0..slp_hal::lwa3::SCHEDULE_CAPACITY {
        assert!(b.bus_mut().schedule(u64::MAX, None));
    }
    assert!(
        !b.bus_mut().schedule(u64::MAX, None),
        "the schedule must be bounded"
    );
}

#[test]
fn a_dropped_reply_halts_with_a_timeout_naming_the_module() {
    let e = fault_in_motion(
        Some(Fault::DropReplies {
            module: 2,
            count: 1,
        }),
        false,
    );
    assert!(
        matches!(
            e,
            Lwa3Error::NoReply {
                module: 2,
                command: 0x0B,
                param: 0x11,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.kind(), ErrorKind::Timeout);
}

#[test]
fn a_silent_module_halts_the_arm() {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 50, &mut st);
    a.bus_mut().inject(Fault::Silent {
        module: 7,
        on: true,
    });
    let e = a.write(&ArmCommand::velocity(moving())).unwrap_err();
    assert!(matches!(e, Lwa3Error::NoReply { module: 7, .. }), "{e}");
    assert!(e.to_string().contains("module 7"), "{e}");
    assert_eq!(a.lifecycle(), Lifecycle::Halted);
    // The others are halted now; the silent one cannot hear the HALT, and its own watchdog
    // stops it once the refreshes are missing.
    for id in 1..=6 {
        assert!(
            a.bus()
                .emulator()
                .module(id)
                .unwrap()
                .state
                .has(state::HALTED)
        );
    }
    a.bus_mut().idle_ns(150_000_000);
    let m7 = a.bus().emulator().module(7).unwrap();
    assert_eq!(m7.qd_rad_s, 0.0);
    assert!(m7.state.has(state::COMM_ERROR), "{}", m7.state);
}

#[test]
fn a_late_reply_is_a_timeout() {
    let e = fault_in_motion(
        Some(Fault::Latency {
            module: 3,
            ns: 20_000_000,
        }),
        false,
    );
    assert!(matches!(e, Lwa3Error::NoReply { module: 3, .. }), "{e}");
}

#[test]
fn a_corrupted_reply_halts_as_malformed() {
    let e = fault_in_motion(
        Some(Fault::CorruptReplies {
            module: 6,
            count: 1,
        }),
        false,
    );
    assert!(matches!(e, Lwa3Error::Malformed { module: 6, .. }), "{e}");
    assert_eq!(e.kind(), ErrorKind::Communication);
}

#[test]
fn a_reply_to_a_request_never_sent_halts_as_unexpected() {
    let e = fault_in_motion(
        Some(Fault::SpuriousReplies {
            module: 3,
            count: 1,
        }),
        false,
    );
    assert_eq!(
        e,
        Lwa3Error::UnexpectedReply {
            module: 3,
            from: 3,
            command: 0x0A,
            param: 0x3C
        }
    );
    assert_eq!(e.kind(), ErrorKind::Communication);
    assert!(e.to_string().contains("module 3"), "{e}");
}

#[test]
fn bus_off_fails_the_cycle_and_marks_the_arm_halted() {
    let e = fault_in_motion(None, true);
    assert!(
        matches!(
            e,
            Lwa3Error::Bus {
                module: 1,
                error: slp_hal::lwa3::BusError::BusOff
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("bus-off"), "{e}");
}

#[test]
fn the_watchdog_stops_modules_when_the_host_stops_streaming() {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 20, &mut st);
    // The host stalls for longer than the module timeout (emulator: 100 ms).
    a.bus_mut().idle_ns(150_000_000);
    for id in 1..=7 {
        let m = a.bus().emulator().module(id).unwrap();
        assert!(m.state.has(state::COMM_ERROR | state::ERROR), "{}", m.state);
        assert_eq!(m.qd_rad_s, 0.0);
    }
    let e = a.write(&ArmCommand::velocity(moving())).unwrap_err();
    assert!(
        matches!(e, Lwa3Error::ModuleFault { module: 1, state } if state.has(state::COMM_ERROR)),
        "{e}"
    );
    // Refreshed every 40 ms, the watchdog never trips during normal streaming.
    let mut a = active();
    run(&mut a, &moving(), 500, &mut st);
}

#[test]
fn halted_modules_refuse_motion_until_reset() {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 10, &mut st);
    a.halt().unwrap();
    assert_eq!(a.lifecycle(), Lifecycle::Halted);
    assert!(all_halted(&a));
    let q_halt = a.bus().emulator().module(1).unwrap().q_rad;
    assert_eq!(
        a.write(&ArmCommand::velocity(moving())).unwrap_err(),
        Lwa3Error::Halted
    );
    a.bus_mut().idle_ns(10_000_000);
    assert_eq!(a.bus().emulator().module(1).unwrap().q_rad, q_halt);
    a.configure().unwrap();
    a.activate().unwrap();
    run(&mut a, &moving(), 10, &mut st);
    assert!(a.bus().emulator().module(1).unwrap().q_rad > q_halt);
}

#[test]
fn a_sticky_fault_keeps_configure_refusing() {
    let mut a = active();
    let mut st = ArmState::default();
    run(&mut a, &moving(), 5, &mut st);
    a.bus_mut().inject(Fault::Raise {
        module: 3,
        flags: state::HALLERR,
        sticky: true,
    });
    let e = a.write(&ArmCommand::velocity(moving())).unwrap_err();
    assert!(matches!(e, Lwa3Error::ModuleFault { module: 3, .. }), "{e}");
    a.acknowledge_faults().unwrap();
    let e = a.configure().unwrap_err();
    assert!(
        matches!(e, Lwa3Error::ModuleInError { module: 3, state } if state.has(state::HALLERR)),
        "{e}"
    );
}

#[test]
fn non_finite_commands_halt_and_position_mode_is_refused() {
    let mut a = active();
    let mut qd = JointVec::zeros();
    qd[2] = f64::NAN;
    let e = a.write(&ArmCommand::velocity(qd)).unwrap_err();
    assert_eq!(e, Lwa3Error::NotANumber { joint: 2 });
    assert!(all_halted(&a));
    let mut a = active();
    let cmd = ArmCommand {
        mode: slp_hal::CommandMode::Position,
        q_rad: q0(),
        qd_rad_s: JointVec::zeros(),
    };
    assert_eq!(a.write(&cmd).unwrap_err().kind(), ErrorKind::Configuration);
}

#[test]
fn state_word_names_its_flags() {
    let w = StateWord(state::ERROR | state::COMM_ERROR | state::HOME_OK);
    assert_eq!(w.to_string(), "ERROR|HOME_OK|COMM_ERROR");
}

/// What a fault's error must look like.
type ErrorCheck = fn(&Lwa3Error) -> bool;

fn active_pipelined() -> Lwa3<EmulatedBus<SimClock>> {
    let mut a = arm_with(emu_cfg(), |c| c.pipelined = true);
    a.configure().unwrap();
    a.activate().unwrap();
    a
}

#[test]
fn pipelined_cycles_track_the_same_and_cost_one_latency_not_seven() {
    let mut seq = arm_with(emu_cfg(), |_| {});
    seq.configure().unwrap();
    seq.activate().unwrap();
    let mut pip = active_pipelined();
    let (mut s1, mut s2) = (ArmState::default(), ArmState::default());
    let qd = moving();
    run(&mut seq, &qd, 100, &mut s1);
    run(&mut pip, &qd, 100, &mut s2);
    assert!((s1.qd_rad_s - s2.qd_rad_s).amax() < 1e-3);
    assert!(
        (s1.q_rad - s2.q_rad).amax() < 2e-3,
        "{:?} vs {:?}",
        s1.q_rad,
        s2.q_rad
    );
    // One cycle's bus time, free-running on the simulated clock (no lockstep wait).
    let cycle_ns = |pipelined: bool| {
        let bus = EmulatedBus::new(emu_cfg(), SimClock::new(), EmulatedPacing::FreeRunning);
        let mut cfg = Lwa3Config::new(names(), limits());
        cfg.pipelined = pipelined;
        let mut a = Lwa3::new(bus, cfg).unwrap();
        a.configure().unwrap();
        a.activate().unwrap();
        a.write(&ArmCommand::velocity(qd)).unwrap();
        let t0 = slp_hal::Clock::now_ns(a.bus().clock());
        a.write(&ArmCommand::velocity(qd)).unwrap();
        // Let the last (broadcast) frames leave the wire.
        a.bus_mut().idle_ns(0);
        slp_hal::Clock::now_ns(a.bus().clock()) - t0
    };
    let (t_seq, t_pip) = (cycle_ns(false), cycle_ns(true));
    // Sequential: seven times (command + 100 us + ack); pipelined: the frames back to back plus
    // about one latency. Both at least the wire time of 7 commands and 7 acks.
    let wire_min = 7 * (95_000 + 111_000);
    assert!(t_seq >= wire_min + 7 * 100_000, "{t_seq}");
    assert!(
        t_pip >= wire_min && t_pip < wire_min + 2 * 100_000 + 200_000,
        "{t_pip}"
    );
    assert!(
        t_pip * 10 < t_seq * 8,
        "pipelined {t_pip} ns vs sequential {t_seq} ns"
    );
}

#[test]
fn pipelined_faults_halt_and_name_the_module() {
    let cases: [(Fault, ErrorCheck); 5] = [
        (
            Fault::SpuriousReplies {
                module: 5,
                count: 1,
            },
            |e| {
                matches!(
                    e,
                    Lwa3Error::UnexpectedReply {
                        from: 5,
                        command: 0x0A,
                        ..
                    }
                )
            },
        ),
        (
            Fault::DropReplies {
                module: 3,
                count: 1,
            },
            |e| matches!(e, Lwa3Error::NoReply { module: 3, .. }),
        ),
        (
            Fault::Silent {
                module: 6,
                on: true,
            },
            |e| matches!(e, Lwa3Error::NoReply { module: 6, .. }),
        ),
        (
            Fault::CorruptReplies {
                module: 2,
                count: 1,
            },
            |e| matches!(e, Lwa3Error::Malformed { module: 2, .. }),
        ),
        (
            Fault::Raise {
                module: 4,
                flags: state::TOW_ERROR,
                sticky: false,
            },
            |e| matches!(e, Lwa3Error::ModuleFault { module: 4, state } if state.has(state::TOW_ERROR)),
        ),
    ];
    for (fault, ok) in cases {
        let mut a = active_pipelined();
        let mut st = ArmState::default();
        run(&mut a, &moving(), 30, &mut st);
        a.bus_mut().inject(fault);
        let e = a.write(&ArmCommand::velocity(moving())).unwrap_err();
        assert!(ok(&e), "{fault:?}: {e}");
        assert_eq!(a.lifecycle(), Lifecycle::Halted);
        for id in 1..=7u8 {
            if matches!(fault, Fault::Silent { module, .. } if module == id) {
                continue;
            }
            let m = a.bus().emulator().module(id).unwrap();
            assert!(
                m.state.has(state::HALTED),
                "{fault:?}: module {id} {}",
                m.state
            );
            assert_eq!(m.qd_rad_s, 0.0);
        }
    }
}

/// Driven into a soft limit through the limits wrapper, a joint stops short of it: the module
/// raises BEYOND_SOFT and stops the arm when it passes its soft limit by any amount, and its
/// servo decelerates at its own rate, so the arm's limits lie inside the modules'.
#[test]
fn a_joint_driven_to_its_soft_limit_stops_short_without_faulting_the_module() {
    let mut a = slp_hal::Limited::new(active());
    let hi = limits().pos_max_rad[3];
    let margin = a.inner().config().soft_limit_margin_rad;
    assert!((a.info().limits.pos_max_rad[3] - (hi - margin)).abs() < 1e-12);
    let mut toward = JointVec::zeros();
    toward[3] = 0.5;
    let mut st = ArmState::default();
    // 0.97 rad at 0.5 rad/s: 2 s to the limit, 3 s of pressing against it.
    for _ in 0..1250 {
        a.read(&mut st).unwrap();
        a.write(&ArmCommand::velocity(toward)).unwrap();
    }
    let view = a.inner().bus().emulator().module(4).unwrap();
    assert!(!view.state.has(state::ERROR), "{:?}", view.state);
    assert!(
        view.q_rad < hi && view.q_rad > hi - 2.0 * margin,
        "{}",
        view.q_rad
    );
    assert!(st.qd_rad_s[3].abs() < 1e-3, "{}", st.qd_rad_s[3]);
}

/// The arm's acceleration limits are the modules' ACT_FMAXACC, read when configured (before,
/// unknown); a module that reports none leaves them unknown.
#[test]
fn the_arms_acceleration_limits_are_the_modules_probed_ones() {
    let mut emu = emu_cfg();
    for (i, m) in emu.modules.iter_mut().enumerate() {
        m.max_acc_rad_s2 = 2.0 + i as f32;
    }
    let mut a = arm_with(emu.clone(), |_| {});
    assert_eq!(a.info().acceleration_max_rad_s2, None, "not probed yet");
    a.configure().unwrap();
    let acc = a.info().acceleration_max_rad_s2.unwrap();
    for i in 0..slp_hal::N_JOINTS {
        assert!((acc[i] - (2.0 + i as f64)).abs() < 1e-6, "{acc:?}");
    }
    emu.modules[5].max_acc_rad_s2 = 0.0;
    let mut a = arm_with(emu, |_| {});
    a.configure().unwrap();
    assert_eq!(a.info().acceleration_max_rad_s2, None);
}
