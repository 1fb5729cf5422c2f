//! Real-time discipline of the LWA3 driver: once the arm is active, its streaming cycle
//! (`Arm::read`, then `Arm::write`: seven motion commands and their acks, the motor-current
//! reads, the WATCHDOG and STARTMOVE broadcasts), the polled read, and the halt on a fault
//! (a lost motion ack or current reply) allocate nothing. Counted by
//! the counting global allocator of `slp_hal::alloc_count`, on the calling thread only:
//! - on the in-process emulated bus (lockstep on a simulated clock), where the emulated modules
//!   run on the same thread, so the count covers driver, bus and emulator;
//! - over a pair of in-process bus endpoints with the emulated modules serving from their own
//!   thread, as the modules answer on hardware: the count covers the driver and its end of the
//!   bus.
//!
//! The count is checked to see allocations: a bus that allocates once per frame must be caught.
#![allow(clippy::unwrap_used)]

mod common;
use common::limits;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use slp_hal::alloc_count::{CountingAlloc, counting};
use slp_hal::lwa3::bus::{Bus, BusError, pair};
use slp_hal::lwa3::codec::{Frame, ParamId};
use slp_hal::lwa3::{
    EmulatedBus, EmulatedPacing, Emulator, EmulatorConfig, Fault, Lwa3, Lwa3Config, MotorTable,
};
use slp_hal::{
    Arm, ArmCommand, ArmState, Error as _, ErrorKind, JointVec, MonotonicClock, SimClock,
    TimestampNs,
};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn q0() -> JointVec {
    JointVec::from_column_slice(&[0.1, 0.5, -0.2, 1.0, 0.0, 0.6, 0.3])
}

fn moving() -> JointVec {
    JointVec::from_column_slice(&[0.3, -0.2, 0.25, 0.1, -0.3, 0.2, 0.4])
}

const RATE_HZ: f64 = 250.0;

fn driver_cfg(pipelined: bool, step: bool, current_reads: u8) -> Lwa3Config {
    let mut cfg = Lwa3Config::new(
        core::array::from_fn(|i| format!("arm_{}_joint", i + 1)),
        limits(),
    );
    cfg.control_rate_hz = RATE_HZ;
    cfg.pipelined = pipelined;
    cfg.step_modules = [step; 7];
    cfg.current_reads_per_cycle = current_reads;
    cfg
}

/// The LWA3 on the in-process emulated bus, configured and active, its emulated joints loaded
/// with torques (so the currents read are not zeros).
fn active_emulated(pipelined: bool, step: bool, current_reads: u8) -> Lwa3<EmulatedBus<SimClock>> {
    let mut bus = EmulatedBus::new(
        EmulatorConfig::lwa3(&limits(), &q0()),
        SimClock::new(),
        EmulatedPacing::Lockstep {
            period_ns: (1e9 / RATE_HZ) as u64,
        },
    );
    let tau = JointVec::from_column_slice(&[50.0, -40.0, 20.0, -10.0, 4.0, -2.0, 1.0]);
    assert!(
        bus.emulator_mut()
            .set_joint_torques(&tau, &MotorTable::bundled().unwrap())
    );
    let mut a = Lwa3::new(bus, driver_cfg(pipelined, step, current_reads)).unwrap();
    a.configure().unwrap();
    a.activate().unwrap();
    a
}

/// `cycles` streaming cycles after a warm-up, the velocity reversing every 50 cycles (the
/// watchdog broadcast is due every 10th cycle at 250 Hz), with a polled read (a read with no
/// cycle since the last one) every 100th: the allocations they made on this thread.
fn steady_state_allocations<B: Bus>(a: &mut Lwa3<B>, cycles: usize) -> u64 {
    let mut st = ArmState::default();
    for _ in 0..10 {
        a.read(&mut st).unwrap();
        a.write(&ArmCommand::velocity(moving())).unwrap();
    }
    let cycles_before = a.cycles();
    let ((), n) = counting(|| {
        for k in 0..cycles {
            let qd = if k % 100 < 50 { moving() } else { -moving() };
            a.read(&mut st).unwrap();
            if k % 100 == 99 {
                a.read(&mut st).unwrap();
            }
            a.write(&ArmCommand::velocity(qd)).unwrap();
        }
    });
    assert_eq!(a.cycles() - cycles_before, cycles as u64);
    n
}

#[test]
fn the_cycle_on_the_emulated_bus_allocates_nothing() {
    for (pipelined, step) in [(false, false), (false, true), (true, false), (true, true)] {
        for reads in [0, 1, 7] {
            let mut a = active_emulated(pipelined, step, reads);
            let n = steady_state_allocations(&mut a, 1000);
            assert_eq!(
                n, 0,
                "pipelined {pipelined}, step {step}, {reads} current reads: {n} allocations"
            );
            if reads > 0 {
                let mut st = ArmState::default();
                a.read(&mut st).unwrap();
                assert!(st.effort_nm.iter().all(|v| v.is_finite() && *v != 0.0));
            }
        }
    }
}

#[test]
fn a_failing_cycle_and_its_halt_allocate_nothing() {
    // A dropped ack: the cycle times out, the driver halts every module and returns the error
    // (`Copy`, no `String`); the next write is refused as halted.
    let lost_current = Fault::DropParamReplies {
        module: 4,
        param: ParamId::ActFCur,
        count: 1,
    };
    for (pipelined, fault) in [
        (
            false,
            Fault::DropReplies {
                module: 4,
                count: 1,
            },
        ),
        (
            true,
            Fault::DropReplies {
                module: 4,
                count: 1,
            },
        ),
        (false, lost_current),
        (true, lost_current),
    ] {
        let mut a = active_emulated(pipelined, false, 7);
        assert_eq!(steady_state_allocations(&mut a, 20), 0);
        a.bus_mut().inject(fault);
        let (r, n) = counting(|| {
            let first = a.write(&ArmCommand::velocity(moving()));
            let again = a.write(&ArmCommand::velocity(moving()));
            (first, again)
        });
        assert_eq!(r.0.unwrap_err().kind(), ErrorKind::Timeout);
        assert_eq!(r.1.unwrap_err().kind(), ErrorKind::Halted);
        assert_eq!(n, 0, "pipelined {pipelined}, {fault:?}: {n} allocations");
    }
}

/// A bus that allocates (and frees) a buffer for every frame it sends.
struct AllocatingBus<B: Bus>(B);

impl<B: Bus> Bus for AllocatingBus<B> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let copy = std::hint::black_box(frame.payload().to_vec());
        drop(copy);
        self.0.send(frame)
    }
    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        self.0.receive(timeout_ns)
    }
    fn now_ns(&self) -> TimestampNs {
        self.0.now_ns()
    }
}

#[test]
fn a_bus_that_allocates_per_frame_is_caught() {
    let bus = AllocatingBus(EmulatedBus::new(
        EmulatorConfig::lwa3(&limits(), &q0()),
        SimClock::new(),
        EmulatedPacing::Lockstep {
            period_ns: (1e9 / RATE_HZ) as u64,
        },
    ));
    let mut a = Lwa3::new(bus, driver_cfg(false, false, 0)).unwrap();
    a.configure().unwrap();
    a.activate().unwrap();
    let n = steady_state_allocations(&mut a, 10);
    // Eight or nine frames a cycle (seven commands, STARTMOVE, WATCHDOG when due): at least an
    // allocation and a free for each.
    assert!(n >= 2 * 10 * 8, "only {n} allocations counted");
}

/// The steady-state allocations of the driver's thread, the modules serving on their own thread
/// at the other end of an in-process bus on the wall clock.
fn allocations_with_modules_on_their_thread(pipelined: bool, step: bool, reads: u8) -> u64 {
    let (host, mut device) = pair(&MonotonicClock);
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let mut cfg = EmulatorConfig::lwa3(&limits(), &q0());
        // Two threads on a shared machine stall for tens of ms at times; a 100 ms watchdog
        // would then (rightly) stop the modules. Not what this test is about.
        cfg.watchdog_timeout_ns = 10_000_000_000;
        let mut emu = Emulator::new(cfg, MonotonicClock::read_ns());
        emu.serve(&mut device, &stop2)
            .map(|()| emu.frames_handled())
    });
    let mut cfg = driver_cfg(pipelined, step, reads);
    // Thread wake-ups on a loaded machine: generous, this is not a timing test.
    cfg.ack_timeout_ns = 1_000_000_000;
    let mut a = Lwa3::new(host, cfg).unwrap();
    a.configure().unwrap();
    a.activate().unwrap();
    let n = steady_state_allocations(&mut a, 200);
    a.deactivate().unwrap();
    stop.store(true, Ordering::Relaxed);
    let handled = server.join().unwrap().unwrap();
    assert!(handled > 200 * 8, "the modules handled {handled} frames");
    n
}

#[test]
fn the_cycle_against_modules_on_another_thread_allocates_nothing() {
    for (pipelined, step, reads) in [(false, false, 1), (true, true, 7)] {
        let n = allocations_with_modules_on_their_thread(pipelined, step, reads);
        assert_eq!(
            n, 0,
            "pipelined {pipelined}, step {step}, {reads} current reads: {n} allocations"
        );
    }
}
