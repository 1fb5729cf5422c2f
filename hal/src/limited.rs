//! `Limited<A>`: joint position and velocity limits as a wrapper implementing [`Arm`], so the
//! safety layer cannot be forgotten by a caller and is tested once.

use crate::{
    Arm, ArmCommand, ArmInfo, ArmState, CommandMode, Error, ErrorKind, JointVec, Lifecycle,
    N_JOINTS,
};

/// Errors of [`Limited`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LimitedError<E: Error> {
    /// The wrapped arm failed.
    #[error("arm: {0}")]
    Inner(E),
    /// A command held NaN or infinity; the arm was told to stop instead.
    #[error("command for joint {joint} is not finite; the arm was stopped")]
    NotANumber {
        /// Index of the first offending joint (0-based).
        joint: usize,
    },
    /// A measured joint state was not finite.
    #[error("measured state of joint {joint} is not finite")]
    BadReading {
        /// Index of the first offending joint (0-based).
        joint: usize,
    },
    /// The arm does not accept this command mode.
    #[error("the arm does not accept {mode:?} commands")]
    UnsupportedMode {
        /// The rejected mode.
        mode: CommandMode,
    },
}

impl<E: Error> Error for LimitedError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Inner(e) => e.kind(),
            Self::NotANumber { .. } => ErrorKind::NotANumber,
            Self::BadReading { .. } => ErrorKind::Communication,
            Self::UnsupportedMode { .. } => ErrorKind::Configuration,
        }
    }
}

/// Wraps an arm and enforces its joint limits on every command:
/// - a command with NaN or infinity is rejected and replaced by a stop;
/// - velocities are clamped to `vel_max_rad_s`;
/// - in velocity mode a joint may not be driven past its position limit within one control
///   period from the last measured position (the velocity is reduced so that it stops at the
///   limit); in position mode targets are clamped into the limits.
///
/// Clamping is counted ([`Limited::clamp_count`]) rather than reported as an error, because it is
/// the safe outcome the wrapper exists for.
///
/// # Real-time
/// Allocation-free; adds a few comparisons per joint to `write`.
pub struct Limited<A: Arm> {
    inner: A,
    last_q_rad: Option<JointVec>,
    period_s: f64,
    clamp_count: u64,
}

impl<A: Arm> Limited<A> {
    /// Wraps `inner`.
    pub fn new(inner: A) -> Self {
        let period_s = 1.0 / inner.info().control_rate_hz;
        Self {
            inner,
            last_q_rad: None,
            period_s,
            clamp_count: 0,
        }
    }

    /// The wrapped arm.
    pub fn inner(&self) -> &A {
        &self.inner
    }

    /// The wrapped arm, mutably (for backend-specific calls outside the loop).
    pub fn inner_mut(&mut self) -> &mut A {
        &mut self.inner
    }

    /// Unwraps.
    pub fn into_inner(self) -> A {
        self.inner
    }

    /// How many commands had at least one joint clamped.
    pub fn clamp_count(&self) -> u64 {
        self.clamp_count
    }

    /// Applies the limits to `command`, returning the command to send and whether it changed.
    ///
    /// # Errors
    /// [`LimitedError::NotANumber`] for a non-finite command (nothing is changed then).
    pub fn limit(
        &self,
        command: &ArmCommand,
    ) -> Result<(ArmCommand, bool), LimitedError<A::Error>> {
        if let Some(joint) = command.first_non_finite_joint() {
            return Err(LimitedError::NotANumber { joint });
        }
        let limits = &self.inner.info().limits;
        let mut out = *command;
        let mut clamped = false;
        for i in 0..N_JOINTS {
            let vmax = limits.vel_max_rad_s[i];
            let mut qd = out.qd_rad_s[i].clamp(-vmax, vmax);
            match out.mode {
                CommandMode::Velocity => {
                    if let Some(q) = self.last_q_rad {
                        // Largest velocity that stops at the limit within one period.
                        let up = ((limits.pos_max_rad[i] - q[i]) / self.period_s).max(0.0);
                        let down = ((limits.pos_min_rad[i] - q[i]) / self.period_s).min(0.0);
                        qd = qd.clamp(down, up);
                    }
                }
                CommandMode::Position => {
                    let q = out.q_rad[i].clamp(limits.pos_min_rad[i], limits.pos_max_rad[i]);
                    if q != out.q_rad[i] {
                        clamped = true;
                        out.q_rad[i] = q;
                    }
                }
            }
            if qd != out.qd_rad_s[i] {
                clamped = true;
                out.qd_rad_s[i] = qd;
            }
        }
        Ok((out, clamped))
    }
}

impl<A: Arm> Arm for Limited<A> {
    type Error = LimitedError<A::Error>;

    fn info(&self) -> &ArmInfo {
        self.inner.info()
    }

    fn lifecycle(&self) -> Lifecycle {
        self.inner.lifecycle()
    }

    fn configure(&mut self) -> Result<(), Self::Error> {
        self.inner.configure().map_err(LimitedError::Inner)
    }

    fn activate(&mut self) -> Result<(), Self::Error> {
        self.inner.activate().map_err(LimitedError::Inner)
    }

    fn deactivate(&mut self) -> Result<(), Self::Error> {
        self.inner.deactivate().map_err(LimitedError::Inner)
    }

    fn halt(&mut self) -> Result<(), Self::Error> {
        self.inner.halt().map_err(LimitedError::Inner)
    }

    fn read(&mut self, state: &mut ArmState) -> Result<(), Self::Error> {
        self.inner.read(state).map_err(LimitedError::Inner)?;
        if let Some(joint) =
            (0..N_JOINTS).find(|&i| !state.q_rad[i].is_finite() || !state.qd_rad_s[i].is_finite())
        {
            self.last_q_rad = None;
            return Err(LimitedError::BadReading { joint });
        }
        self.last_q_rad = Some(state.q_rad);
        Ok(())
    }

    fn write(&mut self, command: &ArmCommand) -> Result<(), Self::Error> {
        if !self.inner.info().command_modes.supports(command.mode) {
            return Err(LimitedError::UnsupportedMode { mode: command.mode });
        }
        match self.limit(command) {
            Ok((limited, clamped)) => {
                self.clamp_count += u64::from(clamped);
                self.inner.write(&limited).map_err(LimitedError::Inner)
            }
            Err(e) => {
                // Never pass garbage on; stop the arm instead.
                self.inner
                    .write(&ArmCommand::stop())
                    .map_err(LimitedError::Inner)?;
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandModes, JointLimits};

    /// A recording arm: integrates velocity commands exactly, so the wrapper's effect on the
    /// joints is visible. Only the wrapper is under test here; the simulator and the LWA3 driver
    /// run the conformance suite in `tests/`.
    struct Recorder {
        info: ArmInfo,
        q: JointVec,
        last: Option<ArmCommand>,
    }

    fn recorder() -> Recorder {
        let limits = JointLimits {
            pos_min_rad: JointVec::repeat(-1.0),
            pos_max_rad: JointVec::repeat(1.0),
            vel_max_rad_s: JointVec::repeat(2.0),
            effort_max_nm: JointVec::repeat(10.0),
        };
        Recorder {
            info: ArmInfo {
                joint_names: core::array::from_fn(|i| format!("j{}", i + 1)),
                limits,
                command_modes: CommandModes {
                    velocity: true,
                    position: false,
                },
                control_rate_hz: 100.0,
                acceleration_max_rad_s2: None,
            },
            q: JointVec::zeros(),
            last: None,
        }
    }

    impl Arm for Recorder {
        type Error = ErrorKind;
        fn info(&self) -> &ArmInfo {
            &self.info
        }
        fn lifecycle(&self) -> Lifecycle {
            Lifecycle::Active
        }
        fn configure(&mut self) -> Result<(), ErrorKind> {
            Ok(())
        }
        fn activate(&mut self) -> Result<(), ErrorKind> {
            Ok(())
        }
        fn deactivate(&mut self) -> Result<(), ErrorKind> {
            Ok(())
        }
        fn halt(&mut self) -> Result<(), ErrorKind> {
            Ok(())
        }
        fn read(&mut self, state: &mut ArmState) -> Result<(), ErrorKind> {
            state.q_rad = self.q;
            state.qd_rad_s = JointVec::zeros();
            Ok(())
        }
        fn write(&mut self, command: &ArmCommand) -> Result<(), ErrorKind> {
            self.q += command.qd_rad_s * 0.01;
            self.last = Some(*command);
            Ok(())
        }
    }

    #[test]
    fn nan_is_rejected_and_the_arm_is_stopped() {
        let mut arm = Limited::new(recorder());
        let mut qd = JointVec::repeat(0.5);
        qd[3] = f64::NAN;
        let err = arm.write(&ArmCommand::velocity(qd)).unwrap_err();
        assert_eq!(err, LimitedError::NotANumber { joint: 3 });
        assert_eq!(err.kind(), ErrorKind::NotANumber);
        assert_eq!(arm.inner().last, Some(ArmCommand::stop()));
    }

    #[test]
    fn velocity_is_clamped() {
        let mut arm = Limited::new(recorder());
        let mut st = ArmState::default();
        arm.read(&mut st).unwrap();
        let mut qd = JointVec::zeros();
        qd[0] = 5.0;
        qd[1] = -7.0;
        arm.write(&ArmCommand::velocity(qd)).unwrap();
        let sent = arm.inner().last.unwrap().qd_rad_s;
        assert_eq!(sent[0], 2.0);
        assert_eq!(sent[1], -2.0);
        assert_eq!(arm.clamp_count(), 1);
    }

    #[test]
    fn joints_never_pass_their_position_limit() {
        let mut arm = Limited::new(recorder());
        let mut st = ArmState::default();
        for _ in 0..200 {
            arm.read(&mut st).unwrap();
            arm.write(&ArmCommand::velocity(JointVec::repeat(1.7)))
                .unwrap();
        }
        arm.read(&mut st).unwrap();
        for i in 0..N_JOINTS {
            assert!(st.q_rad[i] <= 1.0 + 1e-12, "joint {i} at {}", st.q_rad[i]);
            assert!(
                st.q_rad[i] > 0.99,
                "joint {i} should reach the limit, at {}",
                st.q_rad[i]
            );
        }
        // Moving back out of the limit is allowed at full speed.
        arm.write(&ArmCommand::velocity(JointVec::repeat(-1.7)))
            .unwrap();
        assert_eq!(arm.inner().last.unwrap().qd_rad_s[0], -1.7);
    }

    #[test]
    fn unsupported_mode_is_refused() {
        let mut arm = Limited::new(recorder());
        let cmd = ArmCommand {
            mode: CommandMode::Position,
            q_rad: JointVec::zeros(),
            qd_rad_s: JointVec::zeros(),
        };
        assert_eq!(
            arm.write(&cmd).unwrap_err(),
            LimitedError::UnsupportedMode {
                mode: CommandMode::Position
            }
        );
    }

    proptest::proptest! {
        #[test]
        fn limited_commands_are_always_within_limits(
            q in proptest::array::uniform7(-1.0f64..1.0),
            qd in proptest::array::uniform7(-100.0f64..100.0),
        ) {
            let mut arm = Limited::new(recorder());
            arm.inner_mut().q = JointVec::from_column_slice(&q);
            let mut st = ArmState::default();
            arm.read(&mut st).unwrap();
            let (out, _) = arm.limit(&ArmCommand::velocity(JointVec::from_column_slice(&qd))).unwrap();
            for (i, qi) in q.iter().enumerate() {
                proptest::prop_assert!(out.qd_rad_s[i].abs() <= 2.0);
                let next = qi + out.qd_rad_s[i] * 0.01;
                proptest::prop_assert!((-1.0 - 1e-12..=1.0 + 1e-12).contains(&next));
            }
        }
    }
}
