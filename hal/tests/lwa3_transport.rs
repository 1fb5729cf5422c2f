//! Transport tests, written once over `Bus` and run for every transport: the in-process
//! endpoints (always) and SocketCAN on the interface named by `SLP_VCAN` (e.g. `vcan0`; the VM
//! of `.ci/vm-tests.sh` sets it and runs them with `--ignored`; elsewhere they are ignored,
//! which libtest reports as skipped, not passed).
//!
//! Each transport must: carry every DLC both ways with the exact bytes, in order; time out with
//! `None` no earlier than asked; and carry a whole driver session against the emulator serving
//! on the other end from its own thread (configure, activate, stream, deactivate).
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use slp_hal::lwa3::bus::{Bus, pair};
use slp_hal::lwa3::codec::Frame;
use slp_hal::lwa3::{Emulator, EmulatorConfig, Lwa3, Lwa3Config};
use slp_hal::{Arm, ArmCommand, ArmState, JointLimits, JointVec, MonotonicClock};

fn limits() -> JointLimits {
    JointLimits {
        pos_min_rad: JointVec::repeat(-1.5),
        pos_max_rad: JointVec::repeat(1.5),
        vel_max_rad_s: JointVec::repeat(2.0),
        effort_max_nm: JointVec::repeat(10.0),
    }
}

fn carries_every_dlc_both_ways_in_order<A: Bus, B: Bus>(a: &mut A, b: &mut B) {
    let frames: Vec<Frame> = (0..=8u8)
        .map(|n| {
            let data: Vec<u8> = (0..n).map(|k| k.wrapping_mul(37) ^ n).collect();
            Frame::data_frame(0x0E0 + u16::from(n), &data).unwrap()
        })
        .collect();
    for f in &frames {
        a.send(f).unwrap();
    }
    for f in &frames {
        assert_eq!(b.receive(1_000_000_000).unwrap().as_ref(), Some(f));
    }
    for f in frames.iter().rev() {
        b.send(f).unwrap();
    }
    for f in frames.iter().rev() {
        assert_eq!(a.receive(1_000_000_000).unwrap().as_ref(), Some(f));
    }
}

fn times_out_with_none<A: Bus>(a: &mut A) {
    for timeout_ns in [0u64, 300_000, 20_000_000] {
        let t0 = a.now_ns();
        assert_eq!(a.receive(timeout_ns).unwrap(), None);
        assert!(
            a.now_ns() - t0 >= timeout_ns,
            "returned early for {timeout_ns} ns"
        );
    }
}

fn carries_a_driver_session<A: Bus + 'static, B: Bus + 'static>(host: A, mut device: B) {
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let mut cfg = EmulatorConfig::lwa3(&limits(), &JointVec::zeros());
        // Two threads on a shared machine stall for tens of ms at times; a 100 ms watchdog
        // would then (rightly) stop the modules. Not what this test is about.
        cfg.watchdog_timeout_ns = 10_000_000_000;
        let mut emu = Emulator::new(cfg, MonotonicClock::read_ns());
        emu.serve(&mut device, &stop2)
            .map(|()| emu.frames_handled())
    });
    let mut cfg = Lwa3Config::new(core::array::from_fn(|i| format!("j{i}")), limits());
    // Thread wake-ups on a loaded machine: generous, this is not a timing test.
    cfg.ack_timeout_ns = 1_000_000_000;
    let mut arm = Lwa3::new(host, cfg).unwrap();
    arm.configure().unwrap();
    arm.activate().unwrap();
    let mut st = ArmState::default();
    let qd = JointVec::repeat(0.2);
    for _ in 0..50 {
        arm.read(&mut st).unwrap();
        arm.write(&ArmCommand::velocity(qd)).unwrap();
    }
    arm.read(&mut st).unwrap();
    assert!(st.q_rad.iter().all(|&q| q > 0.0), "{:?}", st.q_rad);
    arm.deactivate().unwrap();
    stop.store(true, Ordering::Relaxed);
    let handled = server.join().unwrap().unwrap();
    assert!(handled > 50 * 8, "{handled}");
}

#[test]
fn in_process_endpoints_carry_every_dlc() {
    let (mut a, mut b) = pair(&MonotonicClock);
    carries_every_dlc_both_ways_in_order(&mut a, &mut b);
}

#[test]
fn in_process_endpoints_time_out() {
    let (mut a, _b) = pair(&MonotonicClock);
    times_out_with_none(&mut a);
}

#[test]
fn in_process_endpoints_carry_a_driver_session() {
    let (a, b) = pair(&MonotonicClock);
    carries_a_driver_session(a, b);
}

#[cfg(all(feature = "socketcan", target_os = "linux"))]
mod socketcan {
    use super::*;
    use slp_hal::lwa3::socketcan::SocketCanBus;

    /// The interface in `SLP_VCAN`. These tests are ignored (reported as skipped) where no CAN
    /// interface exists; asked for with `--ignored` and none named, they fail, never pass.
    fn interface() -> String {
        match std::env::var("SLP_VCAN") {
            Ok(i) if !i.is_empty() => i,
            _ => panic!("SLP_VCAN names no CAN interface (.ci/vm-tests.sh runs these in a VM)"),
        }
    }

    #[test]
    #[ignore = "skipped: needs a CAN interface named in SLP_VCAN (.ci/vm-tests.sh: a VM with vcan0)"]
    fn socketcan_carries_every_dlc() {
        let i = interface();
        let mut a = SocketCanBus::open(&i).unwrap();
        let mut b = SocketCanBus::open(&i).unwrap();
        carries_every_dlc_both_ways_in_order(&mut a, &mut b);
    }

    #[test]
    #[ignore = "skipped: needs a CAN interface named in SLP_VCAN (.ci/vm-tests.sh: a VM with vcan0)"]
    fn socketcan_times_out() {
        let i = interface();
        let mut a = SocketCanBus::open(&i).unwrap();
        times_out_with_none(&mut a);
    }

    #[test]
    #[ignore = "skipped: needs a CAN interface named in SLP_VCAN (.ci/vm-tests.sh: a VM with vcan0)"]
    fn socketcan_carries_a_driver_session() {
        let i = interface();
        let a = SocketCanBus::open(&i).unwrap();
        let b = SocketCanBus::open(&i).unwrap();
        carries_a_driver_session(a, b);
    }

    #[test]
    fn opening_a_missing_interface_is_an_error() {
        assert!(SocketCanBus::open("slp-no-such-can").is_err());
    }
}
