//! The Schunk LWA3 over CAN: the AMTEC/PowerCube "M5" protocol of its seven modules.
//!
//! - [`consts`]: every id, bit and constant of the protocol, in one place;
//! - [`codec`]: every frame as a typed value, encode and decode;
//! - [`bus`]: the transport trait ([`Bus`]) and the in-process bus;
//! - [`emulator`]: seven emulated modules with dynamics and injectable faults;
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

pub use bus::{Bus, BusClock, BusError};
pub use driver::{Lwa3, Lwa3Config, Lwa3Error, ModuleProbe};
pub use emulator::{
    EmulatedBus, EmulatedPacing, Emulator, EmulatorConfig, Fault, SCHEDULE_CAPACITY,
};
pub use motors::{MotorConstants, MotorTable, MotorTableError};

use crate::{JointLimits, JointVec, N_JOINTS};

/// The LWA3 driver on an in-process emulated chain at `q0`, on `clock`, in lockstep at
/// `rate_hz` (each cycle takes one period of the clock, as if the host slept to its deadline).
/// What `slp track --backend lwa3 --can emulated` and the tests use. The arm is returned
/// unconfigured.
///
/// # Errors
/// Never with the default module ids; the `Result` is the driver constructor's.
pub fn emulated_lwa3<C: BusClock + Send>(
    joint_names: [String; N_JOINTS],
    limits: JointLimits,
    q0: &JointVec,
    clock: C,
    rate_hz: f64,
) -> Result<Lwa3<EmulatedBus<C>>, Lwa3Error> {
    let period_ns = (1e9 / rate_hz).round() as u64;
    let bus = EmulatedBus::new(
        EmulatorConfig::lwa3(&limits, q0),
        clock,
        EmulatedPacing::Lockstep { period_ns },
    );
    let mut cfg = Lwa3Config::new(joint_names, limits);
    cfg.control_rate_hz = rate_hz;
    Lwa3::new(bus, cfg)
}
