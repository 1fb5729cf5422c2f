//! The module emulator, frame by frame as the spec says: acks and their layout, parameters,
//! HALT and RESET, SYNC_MOTION with STARTMOVE, homing, limits, the watchdog, and the in-process
//! bus's timing (wire time with stuffing, reply latency). Also the in-process endpoints as a
//! transport.
#![allow(clippy::unwrap_used)]

use slp_hal::lwa3::bus::{Bus, pair, wire_time_ns};
use slp_hal::lwa3::codec::{
    BroadcastCommand, Command, Frame, M5Frame, ModuleId, Motion, ParamId, ParamValue, Reply,
    decode, encode,
};
use slp_hal::lwa3::consts::{config, motion, short, state};
use slp_hal::lwa3::{EmulatedBus, EmulatedPacing, EmulatorConfig, Fault, MotorTable};
use slp_hal::{Clock, JointLimits, JointVec, SimClock};

fn limits() -> JointLimits {
    JointLimits {
        pos_min_rad: JointVec::repeat(-1.0),
        pos_max_rad: JointVec::repeat(1.0),
        vel_max_rad_s: JointVec::repeat(2.0),
        effort_max_nm: JointVec::repeat(10.0),
    }
}

fn bus_with(f: impl FnOnce(&mut EmulatorConfig)) -> EmulatedBus<SimClock> {
    let mut cfg = EmulatorConfig::lwa3(&limits(), &JointVec::zeros());
    f(&mut cfg);
    EmulatedBus::new(cfg, SimClock::new(), EmulatedPacing::FreeRunning)
}

fn m(id: u8) -> ModuleId {
    ModuleId::new(id).unwrap()
}

fn send(bus: &mut EmulatedBus<SimClock>, frame: M5Frame) {
    bus.send(&encode(&frame).unwrap()).unwrap();
}

fn reply(bus: &mut EmulatedBus<SimClock>) -> Option<M5Frame> {
    bus.receive(2_000_000).unwrap().map(|f| decode(&f).unwrap())
}

fn cmd(bus: &mut EmulatedBus<SimClock>, id: u8, command: Command) -> Option<M5Frame> {
    send(
        bus,
        M5Frame::Command {
            module: m(id),
            command,
        },
    );
    reply(bus)
}

fn get(bus: &mut EmulatedBus<SimClock>, id: u8, param: ParamId) -> ParamValue {
    send(
        bus,
        M5Frame::Get {
            module: m(id),
            param,
        },
    );
    match reply(bus) {
        Some(M5Frame::Reply {
            module,
            reply: Reply::Param { param: p, value },
        }) if module == m(id) && p == param => value,
        other => panic!("no reply to get {param:?}: {other:?}"),
    }
}

fn state_of(bus: &mut EmulatedBus<SimClock>, id: u8) -> u32 {
    get(bus, id, ParamId::ActState).as_u32().unwrap()
}

fn vel(v: f32) -> Command {
    Command::Move {
        motion: Motion::FVel { vel_rad_s: v },
        acked: true,
    }
}

fn start(bus: &mut EmulatedBus<SimClock>) {
    send(
        bus,
        M5Frame::Broadcast {
            command: BroadcastCommand::StartMove,
            param: 0,
        },
    );
}

#[test]
fn parameters_answer_with_their_types_and_values() {
    let mut bus = bus_with(|_| {});
    assert_eq!(
        get(&mut bus, 3, ParamId::DefVersion),
        ParamValue::U16(0x3523)
    );
    assert_eq!(get(&mut bus, 3, ParamId::ActFMaxPos), ParamValue::F32(1.0));
    assert_eq!(get(&mut bus, 3, ParamId::ActFMinPos), ParamValue::F32(-1.0));
    assert_eq!(get(&mut bus, 3, ParamId::ActFMaxVel), ParamValue::F32(2.0));
    let c = get(&mut bus, 3, ParamId::ActConfig).as_u32().unwrap();
    assert!(c & config::SYNC_MOTION != 0 && c & config::WATCHDOG_ENABLE != 0);
    let s = state_of(&mut bus, 3);
    assert!(
        s & state::HOME_OK != 0 && s & state::BRAKEACTIVE != 0,
        "{s:#x}"
    );
    // A module that does not exist does not answer.
    send(
        &mut bus,
        M5Frame::Get {
            module: m(9),
            param: ParamId::ActFPos,
        },
    );
    assert_eq!(reply(&mut bus), None);
}

#[test]
fn extended_motion_acks_carry_the_position_before_and_the_short_state() {
    let mut bus = bus_with(|_| {});
    let r = cmd(&mut bus, 2, vel(0.5)).unwrap();
    let M5Frame::Reply {
        module,
        reply:
            Reply::Motion {
                motion_id,
                pos_rad,
                state,
                ..
            },
    } = r
    else {
        panic!("{r:?}")
    };
    assert_eq!((module, motion_id, pos_rad), (m(2), motion::FVEL_EXT, 0.0));
    assert_eq!(state.0 & short::ERROR, 0);
    // A plain (unacknowledged) motion gets no reply.
    send(
        &mut bus,
        M5Frame::Command {
            module: m(2),
            command: Command::Move {
                motion: Motion::FVel { vel_rad_s: 0.5 },
                acked: false,
            },
        },
    );
    assert_eq!(reply(&mut bus), None);
}

#[test]
fn sync_motion_waits_for_startmove_and_the_brake_releases() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 1, vel(0.5));
    bus.idle_ns(100_000_000);
    assert_eq!(
        bus.emulator().module(1).unwrap().qd_rad_s,
        0.0,
        "moved before STARTMOVE"
    );
    start(&mut bus);
    bus.idle_ns(200_000_000);
    let v = bus.emulator().module(1).unwrap();
    assert!((v.qd_rad_s - 0.5).abs() < 1e-9, "{v:?}");
    assert!(!v.state.has(state::BRAKEACTIVE));
    let s = state_of(&mut bus, 1);
    assert!(s & state::MOTION != 0, "{s:#x}");
    // Without SYNC_MOTION the motion starts at once.
    let mut bus = bus_with(|c| c.modules[0].config &= !config::SYNC_MOTION);
    cmd(&mut bus, 1, vel(0.5));
    bus.idle_ns(200_000_000);
    assert!((bus.emulator().module(1).unwrap().qd_rad_s - 0.5).abs() < 1e-9);
}

fn current_of(bus: &mut EmulatedBus<SimClock>, id: u8) -> f64 {
    f64::from(get(bus, id, ParamId::ActFCur).as_f32().unwrap())
}

#[test]
fn act_fcur_reports_the_current_of_the_torque_or_current_a_caller_set() {
    let motors = MotorTable::bundled().unwrap();
    let mut bus = bus_with(|_| {});
    // Unloaded by default.
    for id in 1..=7 {
        assert_eq!(current_of(&mut bus, id), 0.0);
    }
    // Released and at rest: I = tau / (k_t N), no friction at rest.
    cmd(&mut bus, 1, vel(0.0));
    cmd(&mut bus, 2, vel(0.0));
    start(&mut bus);
    let m1 = *motors.for_module(1).unwrap();
    assert!(bus.emulator_mut().set_joint_torque(1, 37.0, &m1));
    let i = current_of(&mut bus, 1);
    assert!((i - 37.0 / m1.nm_per_a()).abs() < 1e-5, "{i}");
    assert_eq!(bus.emulator().module(1).unwrap().current_a, i);
    // Moving at 0.5 rad/s: the motor also pays Coulomb and viscous friction.
    cmd(&mut bus, 1, vel(0.5));
    start(&mut bus);
    bus.idle_ns(200_000_000);
    let i = current_of(&mut bus, 1);
    let want = (37.0 + m1.coulomb_friction_nm + 0.5 * m1.viscous_friction_nm_s_rad) / m1.nm_per_a();
    assert!((i - want).abs() < 1e-5, "{i} vs {want}");
    assert!((m1.joint_torque_nm(i, 0.5) - 37.0).abs() < 1e-4);
    // A current set directly, and every module at once from a torque vector.
    assert!(bus.emulator_mut().set_current_a(2, -1.25));
    assert_eq!(current_of(&mut bus, 2), -1.25);
    let tau = JointVec::from_column_slice(&[1.0, -2.0, 3.0, -4.0, 0.5, -0.25, 0.125]);
    assert!(bus.emulator_mut().set_joint_torques(&tau, &motors));
    let i2 = current_of(&mut bus, 2);
    assert!((i2 - (-2.0 / motors.modules()[1].nm_per_a())).abs() < 1e-5);
    // Braked (halted): the brake carries the load.
    let i3 = current_of(&mut bus, 3);
    assert_eq!(i3, 0.0, "module 3 never released its brake");
    cmd(&mut bus, 2, Command::Halt);
    assert_eq!(current_of(&mut bus, 2), 0.0);
    // Unknown ids and an incomplete table are refused.
    assert!(!bus.emulator_mut().set_current_a(9, 1.0));
    assert!(!bus.emulator_mut().set_joint_torque(9, 1.0, &m1));
    let other = MotorTable::parse(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/lwa3-motors.toml"
        ))
        .unwrap()
        .replace("id = 7", "id = 8"),
        "m",
        &[1, 2, 3, 4, 5, 6, 8],
    )
    .unwrap();
    assert!(!bus.emulator_mut().set_joint_torques(&tau, &other));
}

#[test]
fn acceleration_and_velocity_are_limited() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 1, vel(10.0));
    start(&mut bus);
    bus.idle_ns(100_000_000);
    let v = bus.emulator().module(1).unwrap().qd_rad_s;
    // 8 rad/s^2 for ~0.1 s.
    assert!((v - 0.8).abs() < 0.01, "{v}");
    bus.idle_ns(200_000_000);
    assert!((bus.emulator().module(1).unwrap().qd_rad_s - 2.0).abs() < 1e-9);
}

#[test]
fn a_step_reaches_its_target_in_its_time() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 4, vel(0.0));
    start(&mut bus);
    let r = cmd(
        &mut bus,
        4,
        Command::Move {
            motion: Motion::FStep {
                pos_rad: 0.1,
                time_ms: 500,
            },
            acked: true,
        },
    );
    assert!(matches!(
        r,
        Some(M5Frame::Reply {
            reply: Reply::Motion {
                motion_id: motion::FSTEP_EXT,
                ..
            },
            ..
        })
    ));
    start(&mut bus);
    bus.idle_ns(250_000_000);
    let q = bus.emulator().module(4).unwrap().q_rad;
    assert!(q > 0.03 && q < 0.07, "half way at {q}");
    bus.idle_ns(400_000_000);
    let q = bus.emulator().module(4).unwrap().q_rad;
    assert!((q - 0.1).abs() < 1e-3, "{q}");
}

#[test]
fn a_ramp_uses_the_ramp_parameters() {
    let mut bus = bus_with(|_| {});
    cmd(
        &mut bus,
        5,
        Command::SetParam {
            param: ParamId::FRampVel,
            value: ParamValue::F32(0.4),
        },
    );
    let r = cmd(
        &mut bus,
        5,
        Command::Move {
            motion: Motion::FRamp { pos_rad: 0.5 },
            acked: true,
        },
    );
    assert!(r.is_some());
    start(&mut bus);
    bus.idle_ns(1_000_000_000);
    let v = bus.emulator().module(5).unwrap();
    assert!(v.qd_rad_s <= 0.4 + 1e-9, "{v:?}");
    bus.idle_ns(4_000_000_000);
    let q = bus.emulator().module(5).unwrap().q_rad;
    assert!((q - 0.5).abs() < 1e-3, "{q}");
}

#[test]
fn halt_stops_at_once_and_motion_is_refused_until_reset() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 1, vel(0.5));
    start(&mut bus);
    bus.idle_ns(100_000_000);
    let r = cmd(&mut bus, 1, Command::Halt);
    assert_eq!(
        r,
        Some(M5Frame::Reply {
            module: m(1),
            reply: Reply::Ack { command: 0x02 }
        })
    );
    let s = state_of(&mut bus, 1);
    assert!(
        s & state::HALTED != 0 && s & state::BRAKEACTIVE != 0,
        "{s:#x}"
    );
    cmd(&mut bus, 1, vel(0.5));
    start(&mut bus);
    bus.idle_ns(100_000_000);
    assert_eq!(bus.emulator().module(1).unwrap().qd_rad_s, 0.0);
    cmd(&mut bus, 1, Command::Reset);
    assert_eq!(state_of(&mut bus, 1) & state::HALTED, 0);
    cmd(&mut bus, 1, vel(0.5));
    start(&mut bus);
    bus.idle_ns(100_000_000);
    assert!(bus.emulator().module(1).unwrap().qd_rad_s > 0.4);
}

#[test]
fn homing_sets_home_ok_after_its_time_and_unhomed_modules_refuse_motion() {
    let mut bus = bus_with(|c| {
        c.modules[2].homed = false;
        c.modules[2].homing_ns = 1_000_000_000;
    });
    assert_eq!(state_of(&mut bus, 3) & state::HOME_OK, 0);
    cmd(&mut bus, 3, vel(0.5));
    start(&mut bus);
    bus.idle_ns(50_000_000);
    assert_eq!(bus.emulator().module(3).unwrap().qd_rad_s, 0.0);
    cmd(&mut bus, 3, Command::Home);
    let s = state_of(&mut bus, 3);
    assert!(
        s & state::INPROGRESS != 0 && s & state::HOME_OK == 0,
        "{s:#x}"
    );
    bus.idle_ns(1_000_000_000);
    let s = state_of(&mut bus, 3);
    assert!(
        s & state::HOME_OK != 0 && s & state::INPROGRESS == 0,
        "{s:#x}"
    );
}

#[test]
fn crossing_a_soft_limit_stops_with_beyond_soft() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 6, vel(2.0));
    start(&mut bus);
    bus.idle_ns(2_000_000_000);
    let v = bus.emulator().module(6).unwrap();
    assert_eq!(v.q_rad, 1.0);
    assert_eq!(v.qd_rad_s, 0.0);
    assert!(
        v.state.has(state::BEYOND_SOFT | state::ERROR),
        "{}",
        v.state
    );
    // The ack now carries the short state's ERROR bit.
    let Some(M5Frame::Reply {
        reply: Reply::Motion { state, .. },
        ..
    }) = cmd(&mut bus, 6, vel(0.0))
    else {
        panic!()
    };
    assert!(state.error());
}

#[test]
fn watchdog_expiry_sets_comm_error_and_stops() {
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 7, vel(0.3));
    send(
        &mut bus,
        M5Frame::Broadcast {
            command: BroadcastCommand::Watchdog,
            param: 0,
        },
    );
    start(&mut bus);
    bus.idle_ns(90_000_000);
    assert!(bus.emulator().module(7).unwrap().qd_rad_s > 0.2);
    bus.idle_ns(20_000_000);
    let v = bus.emulator().module(7).unwrap();
    assert!(v.state.has(state::COMM_ERROR | state::ERROR), "{}", v.state);
    assert_eq!(v.qd_rad_s, 0.0);
    // Never armed: no expiry.
    let mut bus = bus_with(|_| {});
    cmd(&mut bus, 7, vel(0.3));
    start(&mut bus);
    bus.idle_ns(500_000_000);
    assert!(
        !bus.emulator()
            .module(7)
            .unwrap()
            .state
            .has(state::COMM_ERROR)
    );
}

#[test]
fn the_short_state_variant_flags_halted_modules_as_errors() {
    let mut bus = bus_with(|c| c.short_error_on_halt_or_unhomed = true);
    cmd(&mut bus, 1, Command::Halt);
    let Some(M5Frame::Reply {
        reply: Reply::Motion { state, .. },
        ..
    }) = cmd(&mut bus, 1, vel(0.0))
    else {
        panic!()
    };
    assert!(state.error());
}

#[test]
fn replies_cost_latency_plus_wire_time() {
    let mut bus = bus_with(|_| {});
    let req = encode(&M5Frame::Get {
        module: m(1),
        param: ParamId::ActFPos,
    })
    .unwrap();
    let t0 = bus.clock().now_ns();
    bus.send(&req).unwrap();
    let r = bus.receive(10_000_000).unwrap().unwrap();
    let took = bus.clock().now_ns() - t0;
    assert_eq!(took, wire_time_ns(&req) + 100_000 + wire_time_ns(&r));
    bus.inject(Fault::Latency {
        module: 1,
        ns: 1_000_000,
    });
    let t0 = bus.clock().now_ns();
    bus.send(&req).unwrap();
    bus.receive(10_000_000).unwrap().unwrap();
    assert_eq!(
        bus.clock().now_ns() - t0,
        wire_time_ns(&req) + 1_000_000 + wire_time_ns(&r)
    );
    let st = bus.stats();
    assert_eq!(st.frames, 4);
    assert_eq!(
        st.bits,
        2 * u64::from(req.wire_bits()) + 2 * u64::from(r.wire_bits())
    );
}

#[test]
fn bus_off_fails_every_call() {
    let mut bus = bus_with(|_| {});
    bus.set_bus_off(true);
    let f = Frame::data_frame(0x0E1, &[0]).unwrap();
    assert_eq!(bus.send(&f), Err(slp_hal::lwa3::BusError::BusOff));
    assert_eq!(bus.receive(0), Err(slp_hal::lwa3::BusError::BusOff));
}

#[test]
fn garbage_is_ignored_by_the_modules() {
    let mut bus = bus_with(|_| {});
    for bytes in [&[0x0B_u8, 0x11, 1][..], &[0x77], &[]] {
        bus.send(&Frame::data_frame(0x0E1, bytes).unwrap()).unwrap();
        assert_eq!(bus.receive(2_000_000).unwrap(), None);
    }
}

#[test]
fn endpoints_carry_frames_both_ways_in_order_and_time_out() {
    let clock = SimClock::new();
    let (mut a, mut b) = pair(&clock);
    let f1 = Frame::data_frame(0x0E1, &[1, 2, 3]).unwrap();
    let f2 = Frame::data_frame(0x0E2, &[4]).unwrap();
    a.send(&f1).unwrap();
    a.send(&f2).unwrap();
    assert_eq!(b.receive(1_000_000).unwrap(), Some(f1));
    assert_eq!(b.receive(1_000_000).unwrap(), Some(f2));
    // Serialised on one wire: the second arrives after both wire times.
    assert_eq!(clock.now_ns(), wire_time_ns(&f1) + wire_time_ns(&f2));
    b.send(&f2).unwrap();
    assert_eq!(a.receive(1_000_000).unwrap(), Some(f2));
    let t = clock.now_ns();
    assert_eq!(a.receive(1_000_000).unwrap(), None);
    assert_eq!(clock.now_ns(), t + 1_000_000);
    drop(b);
    assert!(a.receive(0).is_err());
}
