//! The Schunk LWA3 over CAN: the AMTEC/PowerCube "M5" protocol of its seven modules.
//!
//! - [`consts`]: every id, bit and constant of the protocol, in one place;
//! - [`codec`]: every frame as a typed value, encode and decode;
//! - [`bus`]: the transport trait ([`Bus`]) and the in-process bus;
//! - [`emulator`]: seven emulated modules with dynamics and injectable faults, their joints ideal
//!   servos or a [`JointPlant`] (a simulated lab's physics);
//! - [`motors`]: the modules' motor constants (from `config/lwa3-motors.toml`): current to
//!   joint torque;
//! - [`driver`]: [`Lwa3`], the [`crate::Arm`] implementation;
//! - `socketcan` (feature `socketcan`, Linux): the SocketCAN transport.
//!
//! The protocol lives behind this module so that a CANopen (LWA4) or SMP codec can sit beside it.
//! Spec: `../shared/docs/lwa3-hardware.md`; items it marks unverified are configuration fields.

pub mod bus;
pub mod codec;
pub mod consts;
pub mod driver;
pub mod emulator;
pub mod motors;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan;

pub use bus::{Bus, BusClock, BusError, ScaledBus};
pub use driver::{Lwa3, Lwa3Config, Lwa3Error, ModuleProbe};
pub use emulator::{
    EmulatedBus, EmulatedPacing, Emulator, EmulatorConfig, Fault, IdealServos, JointPlant,
    PlantJoints, SCHEDULE_CAPACITY,
};
pub use motors::{MotorConstants, MotorTable, MotorTableError};

use crate::JointVec;

/// The LWA3 driver with `cfg` on an in-process emulated chain at `q0` (modules with
/// `cfg.expected_limits`), on `clock`, in lockstep at `cfg.control_rate_hz` (each cycle takes
/// one period of the clock, as if the host slept to its deadline). What `slp track --backend
/// lwa3 --can emulated` and the tests use. The arm is returned unconfigured.
///
/// # Errors
/// As the driver's constructor (never with [`Lwa3Config::new`]'s settings).
pub fn emulated_lwa3<C: BusClock + Send>(
    cfg: Lwa3Config,
    q0: &JointVec,
    clock: C,
) -> Result<Lwa3<EmulatedBus<C>>, Lwa3Error> {
    let period_ns = (1e9 / cfg.control_rate_hz).round() as u64;
    let bus = EmulatedBus::new(
        EmulatorConfig::lwa3(&cfg.expected_limits, q0),
        clock,
        EmulatedPacing::Lockstep { period_ns },
    );
    Lwa3::new(bus, cfg)
}

/// [`emulated_lwa3`] with the chain's joints moved by `plant` (its arm at `q0`, e.g. a
/// simulated lab's world), the modules reporting the plant's torques as the currents that the
/// driver's motor constants (`cfg.motors`, or the bundled ones) say deliver them.
///
/// # Errors
/// As the driver's constructor ([`Lwa3Config::motor_table`]'s error among them).
pub fn emulated_lwa3_on<C: BusClock + Send, P: JointPlant>(
    cfg: Lwa3Config,
    q0: &JointVec,
    clock: C,
    plant: P,
) -> Result<Lwa3<EmulatedBus<C, P>>, Lwa3Error> {
    let period_ns = (1e9 / cfg.control_rate_hz).round() as u64;
    let emulator = Emulator::with_plant(
        EmulatorConfig::lwa3(&cfg.expected_limits, q0),
        clock.now_ns(),
        plant,
        Some(cfg.motor_table()?),
    );
    let bus = EmulatedBus::with_emulator(emulator, clock, EmulatedPacing::Lockstep { period_ns });
    Lwa3::new(bus, cfg)
}
