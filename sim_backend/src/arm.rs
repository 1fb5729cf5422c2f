//! [`SimArm`]: the simulated LWA3 behind the hal [`Arm`] trait.

use slp_control::RobotModel;
use slp_hal::{Arm, ArmCommand, ArmInfo, ArmState, CommandMode, JointVec, Lifecycle};

use crate::scenario::Scenario;
use crate::tap::{SceneTap, TapScene};
use crate::{Sim, SimConfig, SimError};

/// The simulated arm: owns the [`Sim`] and steps it in lockstep, one physics step per `write`.
///
/// Lifecycle, modelled on the LWA3 modules:
/// - `Unconfigured` → `configure` → `Inactive` (`read` works, `write` does not).
/// - `Inactive` → `activate` → `Active` (`write` accepted). `deactivate` returns to `Inactive`.
/// - `halt` from anywhere → `Halted`: motion refused (`write`, `activate` fail with
///   [`SimError::Halted`]) until `configure` again, like the modules after HALT until RESET.
///
/// Outside `Active` physics does not run unless the owner steps the world through
/// [`SimArm::sim_mut`]; `deactivate` and `halt` themselves do not step (simulated time advances
/// only with physics). To let time pass while not active, call [`SimArm::step_idle`]: a step at
/// zero velocity, in which the servos hold the joints' set-points, so the arm stays where it
/// stopped instead of falling.
#[derive(Debug)]
pub struct SimArm {
    sim: Sim,
    lifecycle: Lifecycle,
    tap: Option<(SceneTap, Vec<f64>)>,
}

impl SimArm {
    /// Wraps a built world. The arm starts `Unconfigured`.
    #[must_use]
    pub fn new(sim: Sim) -> Self {
        Self {
            sim,
            lifecycle: Lifecycle::Unconfigured,
            tap: None,
        }
    }

    /// Publishes the world's camera view to `tap` now and after every physics step (box heights
    /// from `scenario`), for a simulated camera in another thread.
    #[must_use]
    pub fn with_tap(mut self, mut tap: SceneTap, scenario: &Scenario) -> Self {
        let heights: Vec<f64> = scenario.boxes.iter().map(|b| b.size_m[2]).collect();
        tap.write(&TapScene::of(&self.sim, &heights));
        self.tap = Some((tap, heights));
        self
    }

    fn publish_tap(&mut self) {
        if let Some((tap, heights)) = &mut self.tap {
            tap.write(&TapScene::of(&self.sim, heights));
        }
    }

    /// Builds the world (see [`Sim::new`]) and wraps it.
    ///
    /// # Errors
    /// As [`Sim::new`].
    pub fn build(
        model: &RobotModel,
        scenario: &Scenario,
        cfg: &SimConfig,
        q_initial: &JointVec,
    ) -> Result<Self, SimError> {
        Ok(Self::new(Sim::new(model, scenario, cfg, q_initial)?))
    }

    /// The world (truth accessors, the clock).
    #[must_use]
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The world, mutably (tests, scenario set-up, stepping while not active).
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    /// Advances physics one period with every joint commanded to zero velocity (the servos hold
    /// their set-points), in any lifecycle state: the boxes keep moving, the arm holds still.
    ///
    /// # Real-time
    /// As [`Sim::step`].
    pub fn step_idle(&mut self) {
        self.sim.step(&JointVec::zeros());
        self.publish_tap();
    }

    /// Gives the world back.
    #[must_use]
    pub fn into_sim(self) -> Sim {
        self.sim
    }
}

impl Arm for SimArm {
    type Error = SimError;

    fn info(&self) -> &ArmInfo {
        self.sim.info()
    }

    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle
    }

    fn configure(&mut self) -> Result<(), SimError> {
        match self.lifecycle {
            Lifecycle::Active => Err(SimError::InvalidState {
                operation: "configure",
                state: self.lifecycle,
            }),
            Lifecycle::Unconfigured | Lifecycle::Inactive | Lifecycle::Halted => {
                self.lifecycle = Lifecycle::Inactive;
                Ok(())
            }
        }
    }

    fn activate(&mut self) -> Result<(), SimError> {
        match self.lifecycle {
            Lifecycle::Inactive | Lifecycle::Active => {
                self.lifecycle = Lifecycle::Active;
                Ok(())
            }
            Lifecycle::Halted => Err(SimError::Halted {
                operation: "activate",
            }),
            Lifecycle::Unconfigured => Err(SimError::InvalidState {
                operation: "activate",
                state: self.lifecycle,
            }),
        }
    }

    fn deactivate(&mut self) -> Result<(), SimError> {
        if self.lifecycle == Lifecycle::Active {
            self.lifecycle = Lifecycle::Inactive;
        }
        Ok(())
    }

    fn halt(&mut self) -> Result<(), SimError> {
        self.lifecycle = Lifecycle::Halted;
        Ok(())
    }

    fn read(&mut self, state: &mut ArmState) -> Result<(), SimError> {
        if self.lifecycle == Lifecycle::Unconfigured {
            return Err(SimError::InvalidState {
                operation: "read",
                state: self.lifecycle,
            });
        }
        self.sim.joint_state(state);
        Ok(())
    }

    fn write(&mut self, command: &ArmCommand) -> Result<(), SimError> {
        match self.lifecycle {
            Lifecycle::Active => {}
            Lifecycle::Halted => return Err(SimError::Halted { operation: "write" }),
            state => {
                return Err(SimError::InvalidState {
                    operation: "write",
                    state,
                });
            }
        }
        if command.mode != CommandMode::Velocity {
            return Err(SimError::UnsupportedMode { mode: command.mode });
        }
        if let Some(joint) = command.first_non_finite_joint() {
            return Err(SimError::NotANumber { joint });
        }
        self.sim.step(&command.qd_rad_s);
        self.publish_tap();
        Ok(())
    }
}
