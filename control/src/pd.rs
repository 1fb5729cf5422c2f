//! The PD joint loop for velocity-servoed joints (the LWA3 modules, and the simulated arm): a
//! position error and a velocity error become a joint velocity command, on top of the
//! interpolator's velocity feed-forward.

use slp_hal::{JointVec, N_JOINTS};

/// Gains of the PD joint loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdGains {
    /// Position gain, 1/s: a position error of e rad adds `kp * e` rad/s.
    pub kp_per_s: JointVec,
    /// Velocity gain (dimensionless): a velocity error of e rad/s adds `kd * e` rad/s. Small,
    /// because the module's own servo already closes the velocity loop.
    pub kd: JointVec,
}

impl Default for PdGains {
    fn default() -> Self {
        // 40/s closes the position loop at ~6 Hz, well inside the modules' velocity bandwidth and
        // fast enough that a 5 cm/s push lags by well under a millimetre after feed-forward.
        Self {
            kp_per_s: JointVec::repeat(40.0),
            kd: JointVec::repeat(0.05),
        }
    }
}

/// The PD loop.
///
/// # Real-time
/// [`PdLoop::step`] is pure arithmetic on fixed-size vectors: no allocation, no locks, no
/// system calls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdLoop {
    gains: PdGains,
    vel_max_rad_s: JointVec,
}

impl PdLoop {
    /// A loop with `gains`, whose output is clamped to `vel_max_rad_s` per joint.
    #[must_use]
    pub fn new(gains: PdGains, vel_max_rad_s: JointVec) -> Self {
        Self {
            gains,
            vel_max_rad_s,
        }
    }

    /// The gains.
    #[must_use]
    pub fn gains(&self) -> &PdGains {
        &self.gains
    }

    /// One step: `qd_ff + kp (q_ref - q) + kd (qd_ref - qd)`, clamped to the velocity limits.
    /// Returns the command and whether any joint was clamped.
    #[must_use]
    pub fn step(
        &self,
        q_ref: &JointVec,
        qd_ref: &JointVec,
        q: &JointVec,
        qd: &JointVec,
    ) -> (JointVec, bool) {
        let mut out = JointVec::zeros();
        let mut clamped = false;
        for i in 0..N_JOINTS {
            let raw = qd_ref[i]
                + self.gains.kp_per_s[i] * (q_ref[i] - q[i])
                + self.gains.kd[i] * (qd_ref[i] - qd[i]);
            let v = raw.clamp(-self.vel_max_rad_s[i], self.vel_max_rad_s[i]);
            clamped |= v != raw;
            out[i] = v;
        }
        (out, clamped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A velocity-servoed joint: the measured velocity follows the command with a first-order lag
    /// (time constant `tau_s`), as a module's inner servo does. Integrated with small steps.
    struct ServoJoint {
        q: f64,
        qd: f64,
        tau_s: f64,
    }

    impl ServoJoint {
        fn advance(&mut self, cmd: f64, dt: f64) {
            let sub = 10;
            let h = dt / f64::from(sub);
            for _ in 0..sub {
                self.qd += (cmd - self.qd) * h / self.tau_s;
                self.q += self.qd * h;
            }
        }
    }

    fn run(target: f64, ff: impl Fn(f64) -> (f64, f64), seconds: f64) -> (Vec<f64>, ServoJoint) {
        let pd = PdLoop::new(PdGains::default(), JointVec::repeat(2.0));
        let mut j = ServoJoint {
            q: 0.0,
            qd: 0.0,
            tau_s: 0.01,
        };
        let dt = 0.001;
        let mut err = Vec::new();
        let steps = (seconds / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            let (q_ref, qd_ref) = ff(t);
            let q_ref = if target.is_nan() { q_ref } else { target };
            let (cmd, _) = pd.step(
                &JointVec::repeat(q_ref),
                &JointVec::repeat(qd_ref),
                &JointVec::repeat(j.q),
                &JointVec::repeat(j.qd),
            );
            err.push(q_ref - j.q);
            j.advance(cmd[0], dt);
        }
        (err, j)
    }

    #[test]
    fn converges_to_a_step_without_ringing() {
        let (err, j) = run(0.5, |_| (0.0, 0.0), 1.0);
        assert!(
            err.last().copied().unwrap_or(1.0).abs() < 1e-6,
            "final error {:?}",
            err.last()
        );
        assert!(j.qd.abs() < 1e-5);
        // Never overshoots by more than 1 % of the step.
        assert!(
            err.iter().all(|e| *e > -0.005),
            "overshoot {:?}",
            err.iter().cloned().fold(0.0, f64::min)
        );
    }

    #[test]
    fn feed_forward_tracks_a_ramp_with_small_lag() {
        // Reference moving at 0.3 rad/s.
        let (err, _) = run(f64::NAN, |t| (0.3 * t, 0.3), 2.0);
        let tail_max = err[1000..].iter().fold(0.0f64, |m, e| m.max(e.abs()));
        assert!(tail_max < 1e-6, "steady tracking error {tail_max} rad");
    }

    #[test]
    fn output_is_clamped_to_the_velocity_limit() {
        let pd = PdLoop::new(PdGains::default(), JointVec::repeat(2.0));
        let (cmd, clamped) = pd.step(
            &JointVec::repeat(3.0),
            &JointVec::zeros(),
            &JointVec::zeros(),
            &JointVec::zeros(),
        );
        assert!(clamped);
        assert!(cmd.iter().all(|v| *v == 2.0));
    }
}
