//! [`LabPlant`]: the simulated lab, the rapier world behind the LWA3's M5 protocol.
//!
//! The module emulator (`slp_hal::lwa3::Emulator`) keeps M5's semantics (velocity, step and
//! ramp moves, halt and reset, the brake, the watchdog, the error bits) and computes each
//! joint's servo velocity; this plant moves the simulated arm by those velocities one physics
//! step at a time and hands back the multibody's joints: positions, velocities and the servo
//! torques that the emulated modules report as motor currents. The boxes, the table and the
//! camera's scene are the simulator's, so the LWA3 driver on this bus pushes real (simulated)
//! boxes, and the stack above it cannot tell the lab from a real one except by its camera.

use slp_hal::lwa3::{JointPlant, PlantJoints};
use slp_hal::{ArmState, JointVec, TimestampNs};

use crate::Sim;
use crate::scenario::Scenario;
use crate::tap::{SceneTap, TapScene};

/// The simulator as the joints of an emulated LWA3 chain (see the module docs).
///
/// # Real-time
/// A step allocates inside rapier, as [`Sim::step`] does: the lab is a plant, not the hardware
/// path.
#[derive(Debug)]
pub struct LabPlant {
    sim: Sim,
    state: ArmState,
    tap: Option<(SceneTap, Vec<f64>)>,
}

impl LabPlant {
    /// The plant of a built world (its arm where the emulated modules start).
    #[must_use]
    pub fn new(sim: Sim) -> Self {
        Self {
            sim,
            state: ArmState::default(),
            tap: None,
        }
    }

    /// Publishes the world's camera view to `tap` now (stamped `t0_ns` on the emulator's clock)
    /// and after every step (stamped with the step's end on that clock, which the camera's
    /// requesters read), box heights from `scenario`.
    #[must_use]
    pub fn with_tap(mut self, mut tap: SceneTap, scenario: &Scenario, t0_ns: TimestampNs) -> Self {
        let heights: Vec<f64> = scenario.boxes.iter().map(|b| b.size_m[2]).collect();
        let mut scene = TapScene::of(&self.sim, &heights);
        scene.stamp_ns = t0_ns;
        tap.write(&scene);
        self.tap = Some((tap, heights));
        self
    }

    /// The world (truth for tests and reports; the stack never reads it).
    #[must_use]
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The world, mutably (e.g. to schedule a knock).
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    /// Gives the world back.
    #[must_use]
    pub fn into_sim(self) -> Sim {
        self.sim
    }
}

impl JointPlant for LabPlant {
    fn period_ns(&self) -> u64 {
        self.sim.period_ns()
    }

    fn step(&mut self, t_ns: TimestampNs, qd_servo_rad_s: &JointVec, joints: &mut PlantJoints) {
        self.sim.step(qd_servo_rad_s);
        self.sim.joint_state(&mut self.state);
        joints.q_rad = self.state.q_rad;
        joints.qd_rad_s = self.state.qd_rad_s;
        joints.torque_nm = self.sim.motor_effort_nm();
        if let Some((tap, heights)) = &mut self.tap {
            let mut scene = TapScene::of(&self.sim, heights);
            scene.stamp_ns = t_ns;
            tap.write(&scene);
        }
    }
}
