//! Fault injection for `slp run --fault NAME[:PARAM]` (several allowed) and for tests: what can
//! be made to go wrong, where it is injected, and (in the README's operations section) what the
//! stack does about it.
//!
//! | fault | parameter | injected in | reaction |
//! |---|---|---|---|
//! | `camera-drop` | every Nth frame (default 3; 1: every frame) | the perception node's camera ([`FaultyCamera`]) | perception waits for the next frame (within its frame timeout); a request left without a frame is answered `NO_FRAME` and asked again by the planner (3 times); an observation: the executor looks 3 times; then the run stops with a fault |
//! | `camera-dark` | T s (default 20) | the perception node's camera: every frame exposed at or after T is lost | as `camera-drop:1`, after a calibration that saw the camera |
//! | `camera-noise` | sigma, grey levels (default 12) | every frame | perception works through it; outliers are not learned from |
//! | `camera-occlude` | every Nth frame (default 4) | a dark band over the left half, top three quarters | a box under it is missing (`BOX_MISSING`) or a marker is not found (`NO_MARKER`): the planner asks again (3 times, then the executor looks 3 times) |
//! | `knock` | `BOX@T` (default `0@40`) | the simulator: box BOX given 0.35 m/s and 1 rad/s at T s | the observation disagrees with the plan: not learned from, replanned |
//! | `hal-stall` | T s (default 20) | the HAL (any backend): reads return a frozen state | the control thread's watchdog halts the arm; the mission stops (exit 3) |
//! | `module-error` | `MODULE@T` (default `4@20`) | the emulated LWA3 (`--backend lwa3 --can emulated`): TOW_ERROR; on the simulator a device fault | the arm halts in that cycle; the mission stops (exit 3) |
//! | `can-ack-lost` | `MODULE@T` | the emulated LWA3: the module's next replies are lost | the driver's ack timeout halts every module; exit 3 |
//! | `can-ack-late` | `MODULE@T` | the emulated LWA3: replies 20 ms late | as lost: a late ack is a timeout |
//! | `can-corrupt` | `MODULE@T` | the emulated LWA3: malformed replies | the driver halts on the malformed frame; exit 3 |
//! | `cpu-hog` | threads (default 1) | busy threads beside the stack for the whole run | the loop keeps its rate as far as the host allows; overruns are counted; nothing is unsafe |
//! | `bad-trajectory` | `table` or `joint` | the planner's first push is replaced by one through the table (or out of reach) | the control node refuses it before it starts, the arm holds; the executor counts a refused push and replans |
//!
//! Times are simulated seconds from the start of the run (lockstep: every run with one seed
//! injects on the same tick).

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use slp_hal::math::SplitMix64;
use slp_hal::{Camera, CameraInfo, ErrorKind, GrayFrame, TimestampNs};

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultSpec {
    /// Every `every`-th frame the camera delivers is lost.
    CameraDrop {
        /// Period, frames (>= 1; 1 loses every frame).
        every: u32,
    },
    /// Every frame exposed at or after `at_s` is lost: the camera goes dark mid-mission (a
    /// cable pulled), after the calibration has seen it.
    CameraDark {
        /// When, simulated seconds.
        at_s: f64,
    },
    /// Gaussian noise on every pixel.
    CameraNoise {
        /// Standard deviation, grey levels.
        sigma: f64,
    },
    /// Every `every`-th frame has a dark band over its left half (a person's arm, a cable).
    CameraOcclude {
        /// Period, frames (>= 2).
        every: u32,
    },
    /// A box is knocked (simulator only).
    Knock {
        /// Which box.
        box_index: usize,
        /// When, simulated seconds.
        at_s: f64,
    },
    /// The HAL stops answering: reads return a frozen state.
    HalStall {
        /// When, seconds.
        at_s: f64,
    },
    /// A module raises an error (TOW_ERROR on the emulated LWA3; a device fault on the
    /// simulator).
    ModuleError {
        /// Module id 1..=7 (joint = module - 1).
        module: u8,
        /// When, seconds.
        at_s: f64,
    },
    /// The module's replies are lost (emulated LWA3).
    CanAckLost {
        /// Module id.
        module: u8,
        /// When, seconds.
        at_s: f64,
    },
    /// The module's replies come 20 ms late (emulated LWA3).
    CanAckLate {
        /// Module id.
        module: u8,
        /// When, seconds.
        at_s: f64,
    },
    /// The module's replies are corrupted (emulated LWA3).
    CanCorrupt {
        /// Module id.
        module: u8,
        /// When, seconds.
        at_s: f64,
    },
    /// Busy threads beside the stack.
    CpuHog {
        /// How many.
        threads: u32,
    },
    /// The planner's first push is replaced by a trajectory the control node must refuse.
    BadTrajectory {
        /// Which limit it breaks.
        kind: BadTrajectoryKind,
    },
}

/// What an injected bad trajectory breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadTrajectoryKind {
    /// It dips below the table.
    Table,
    /// It leaves the arm's reach (a joint would pass its limit).
    Joint,
}

/// The names `--fault` accepts, in the order of the module's table.
pub const FAULT_NAMES: [&str; 12] = [
    "camera-drop",
    "camera-dark",
    "camera-noise",
    "camera-occlude",
    "knock",
    "hal-stall",
    "module-error",
    "can-ack-lost",
    "can-ack-late",
    "can-corrupt",
    "cpu-hog",
    "bad-trajectory",
];

/// A `--fault` value that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--fault {given:?}: {why}")]
pub struct FaultParseError {
    /// The value given.
    pub given: String,
    /// What is wrong with it.
    pub why: String,
}

/// The latest a fault may be scheduled, simulated seconds (a run is shorter).
const MAX_AT_S: f64 = 3600.0;

/// A fault's time: seconds from the start of the run, 0 to [`MAX_AT_S`].
fn parse_time(p: &str) -> Result<f64, String> {
    match p.parse::<f64>() {
        Ok(t) if t.is_finite() && (0.0..=MAX_AT_S).contains(&t) => Ok(t),
        _ => Err(format!(
            "{p:?} is not a time: seconds from the start, 0 to {MAX_AT_S}"
        )),
    }
}

/// `INDEX@T` with either part optional (`3`, `3@12.5`, `@12.5`; no parameter at all gives
/// `default`), the index at most `max_index`; `what` names the index in the error.
fn parse_at(
    param: Option<&str>,
    default: (usize, f64),
    max_index: usize,
    what: &str,
) -> Result<(usize, f64), String> {
    let Some(p) = param else {
        return Ok(default);
    };
    let (i, t) = match p.split_once('@') {
        Some((i, t)) => (i.trim(), Some(t.trim())),
        None => (p, None),
    };
    let index = if i.is_empty() {
        default.0
    } else {
        match i.parse::<usize>() {
            Ok(n) if n <= max_index => n,
            _ => {
                return Err(format!(
                    "{i:?} is not a {what} (an integer up to {max_index}); the parameter is \
                     {what}@SECONDS"
                ));
            }
        }
    };
    let t = match t {
        Some(t) => parse_time(t)?,
        None => default.1,
    };
    Ok((index, t))
}

impl FaultSpec {
    /// Parses `NAME[:PARAM]`.
    ///
    /// # Errors
    /// An unknown name or a bad parameter, with what was expected.
    pub fn parse(s: &str) -> Result<Self, FaultParseError> {
        let bad = |why: String| FaultParseError {
            given: s.to_string(),
            why,
        };
        let (name, param) = match s.split_once(':') {
            Some((n, p)) => (n.trim(), Some(p.trim())),
            None => (s.trim(), None),
        };
        let period = |default: u32, min: u32| -> Result<u32, FaultParseError> {
            match param {
                None => Ok(default),
                Some(p) => match p.parse::<u32>() {
                    Ok(n) if n >= min => Ok(n),
                    _ => Err(bad(format!(
                        "the parameter is a period in frames, an integer >= {min}, not {p:?}"
                    ))),
                },
            }
        };
        let time = |p: &str| parse_time(p).map_err(bad);
        let at = |default_index: usize, default_t: f64, max_index: usize, what: &str| {
            parse_at(param, (default_index, default_t), max_index, what).map_err(bad)
        };
        let module_at = |what: &str| -> Result<(u8, f64), FaultParseError> {
            let (m, t) = at(4, 20.0, 7, what)?;
            if m == 0 {
                return Err(bad("modules are numbered 1 to 7".into()));
            }
            Ok((m as u8, t))
        };
        Ok(match name {
            "camera-drop" => Self::CameraDrop {
                every: period(3, 1)?,
            },
            "camera-dark" => Self::CameraDark {
                at_s: match param {
                    None => 20.0,
                    Some(p) => time(p)?,
                },
            },
            "camera-noise" => Self::CameraNoise {
                sigma: match param {
                    None => 12.0,
                    Some(p) => match p.parse::<f64>() {
                        Ok(v) if v.is_finite() && v > 0.0 && v <= 128.0 => v,
                        _ => {
                            return Err(bad(format!(
                                "the parameter is a noise sigma in grey levels, in (0, 128], \
                                 not {p:?}"
                            )));
                        }
                    },
                },
            },
            "camera-occlude" => Self::CameraOcclude {
                every: period(4, 2)?,
            },
            "knock" => {
                let (b, t) = at(0, 40.0, 63, "box index")?;
                Self::Knock {
                    box_index: b,
                    at_s: t,
                }
            }
            "hal-stall" => Self::HalStall {
                at_s: match param {
                    None => 20.0,
                    Some(p) => time(p)?,
                },
            },
            "module-error" => {
                let (module, at_s) = module_at("module")?;
                Self::ModuleError { module, at_s }
            }
            "can-ack-lost" => {
                let (module, at_s) = module_at("module")?;
                Self::CanAckLost { module, at_s }
            }
            "can-ack-late" => {
                let (module, at_s) = module_at("module")?;
                Self::CanAckLate { module, at_s }
            }
            "can-corrupt" => {
                let (module, at_s) = module_at("module")?;
                Self::CanCorrupt { module, at_s }
            }
            "cpu-hog" => Self::CpuHog {
                threads: match param {
                    None => 1,
                    Some(p) => match p.parse::<u32>() {
                        Ok(n) if (1..=16).contains(&n) => n,
                        _ => {
                            return Err(bad(format!(
                                "the parameter is a number of threads, 1 to 16, not {p:?}"
                            )));
                        }
                    },
                },
            },
            "bad-trajectory" => Self::BadTrajectory {
                kind: match param {
                    None | Some("table") => BadTrajectoryKind::Table,
                    Some("joint") => BadTrajectoryKind::Joint,
                    Some(p) => {
                        return Err(bad(format!(
                            "the parameter is \"table\" or \"joint\", not {p:?}"
                        )));
                    }
                },
            },
            "" => return Err(bad("no fault name".into())),
            other => {
                return Err(bad(format!(
                    "unknown fault {other:?}; known: {}",
                    FAULT_NAMES.join(", ")
                )));
            }
        })
    }

    /// True for the faults only the emulated LWA3 can take.
    #[must_use]
    pub fn needs_emulated_can(&self) -> bool {
        matches!(
            self,
            Self::CanAckLost { .. } | Self::CanAckLate { .. } | Self::CanCorrupt { .. }
        )
    }

    /// True for the faults of the camera.
    #[must_use]
    pub fn is_camera(&self) -> bool {
        matches!(
            self,
            Self::CameraDrop { .. }
                | Self::CameraDark { .. }
                | Self::CameraNoise { .. }
                | Self::CameraOcclude { .. }
        )
    }

    /// True when the specified reaction ends the run with a fault (exit status 3), false when
    /// the mission is expected to carry on.
    #[must_use]
    pub fn stops_the_run(&self) -> bool {
        matches!(
            self,
            Self::CameraDrop { every: 1 }
                | Self::CameraDark { .. }
                | Self::HalStall { .. }
                | Self::ModuleError { .. }
                | Self::CanAckLost { .. }
                | Self::CanAckLate { .. }
                | Self::CanCorrupt { .. }
        )
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::CameraDrop { every } => write!(f, "camera-drop:{every}"),
            Self::CameraDark { at_s } => write!(f, "camera-dark:{at_s}"),
            Self::CameraNoise { sigma } => write!(f, "camera-noise:{sigma}"),
            Self::CameraOcclude { every } => write!(f, "camera-occlude:{every}"),
            Self::Knock { box_index, at_s } => write!(f, "knock:{box_index}@{at_s}"),
            Self::HalStall { at_s } => write!(f, "hal-stall:{at_s}"),
            Self::ModuleError { module, at_s } => write!(f, "module-error:{module}@{at_s}"),
            Self::CanAckLost { module, at_s } => write!(f, "can-ack-lost:{module}@{at_s}"),
            Self::CanAckLate { module, at_s } => write!(f, "can-ack-late:{module}@{at_s}"),
            Self::CanCorrupt { module, at_s } => write!(f, "can-corrupt:{module}@{at_s}"),
            Self::CpuHog { threads } => write!(f, "cpu-hog:{threads}"),
            Self::BadTrajectory { kind } => write!(
                f,
                "bad-trajectory:{}",
                match kind {
                    BadTrajectoryKind::Table => "table",
                    BadTrajectoryKind::Joint => "joint",
                }
            ),
        }
    }
}

/// What the faults are injected into.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The simulator, with `boxes` boxes.
    Sim {
        /// Boxes of the scenario.
        boxes: usize,
    },
    /// The in-process emulated LWA3 (no boxes, no camera).
    EmulatedLwa3,
    /// The LWA3 driver on the simulated lab, with `boxes` boxes: every fault can be injected.
    SimLab {
        /// Boxes of the scenario.
        boxes: usize,
    },
    /// A real arm on a CAN interface: nothing may be injected.
    RealArm,
}

/// Checks that every fault can be injected into `target`, before anything starts.
///
/// # Errors
/// The first fault that cannot, with why.
pub fn check_target(faults: &[FaultSpec], target: Target) -> Result<(), FaultParseError> {
    for f in faults {
        let why = match (target, f) {
            (Target::RealArm, _) => Some(
                "faults are injected into the simulator and the emulated LWA3 only, never \
                 into a real arm"
                    .to_string(),
            ),
            (Target::Sim { .. }, f) if f.needs_emulated_can() => {
                Some("needs the emulated LWA3: --backend lwa3 --can emulated".to_string())
            }
            (
                Target::Sim { boxes } | Target::SimLab { boxes },
                FaultSpec::Knock { box_index, .. },
            ) if *box_index >= boxes => Some(format!(
                "there is no box {box_index}: the scenario has {boxes} (ids from 0)"
            )),
            (Target::EmulatedLwa3, FaultSpec::Knock { .. }) => {
                Some("needs the simulator: the emulated LWA3 has no boxes".to_string())
            }
            _ => None,
        };
        if let Some(why) = why {
            return Err(FaultParseError {
                given: f.to_string(),
                why,
            });
        }
    }
    Ok(())
}

/// Seconds to the clock's nanoseconds.
#[must_use]
pub fn at_ns(at_s: f64) -> u64 {
    (at_s * 1e9).round() as u64
}

/// The speed a knocked box is given, m/s, along the table's +y: it slides v^2 / (2 mu g), 1.2 cm
/// at mu = 0.5, 3.1 cm at mu = 0.2, 0.8 cm at mu = 0.8 (and turns).
pub const KNOCK_SPEED_M_S: f64 = 0.35;

/// The rate of turn a knocked box is given, rad/s.
pub const KNOCK_TURN_RAD_S: f64 = 1.0;

/// The error of [`FaultyCamera`]: the wrapped camera's, or an injected drop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FaultyCameraError<E> {
    /// The wrapped camera failed on its own.
    #[error("{error}")]
    Camera {
        /// Its error.
        error: E,
    },
    /// An injected `camera-drop`: the frame was captured and thrown away.
    #[error("injected fault: frame {frame} (exposed at {stamp_ns} ns) dropped")]
    Dropped {
        /// The frame's number among those the wrapper passed on or dropped, from 1.
        frame: u64,
        /// Its exposure, ns on the camera's clock.
        stamp_ns: TimestampNs,
    },
}

impl<E: slp_hal::Error> slp_hal::Error for FaultyCameraError<E> {
    /// A drop is a [`ErrorKind::Timeout`], as a frame lost on the way is: the frame did not come,
    /// the next one may.
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Camera { error } => error.kind(),
            Self::Dropped { .. } => ErrorKind::Timeout,
        }
    }
}

/// A camera with the camera faults of `faults` applied to another camera's frames, as
/// [`slp_hal::Faulty`] injects faults into an arm: it implements the same trait as what it wraps.
/// Deterministic: noise comes from a seeded generator, drops and occlusions from a frame count.
pub struct FaultyCamera<C> {
    inner: C,
    drop_every: Option<u32>,
    /// Frames exposed at or after this, ns on the camera's clock, are all dropped.
    dark_from_ns: Option<TimestampNs>,
    occlude_every: Option<u32>,
    noise_sigma: Option<f64>,
    frames: u64,
    rng: SplitMix64,
    /// Frames dropped, occluded and noised so far.
    pub injected: [u64; 3],
}

impl<C: Camera> FaultyCamera<C> {
    /// Wraps `inner` with the camera faults among `faults` (others are ignored).
    pub fn new(inner: C, faults: &[FaultSpec], seed: u64) -> Self {
        let mut s = Self {
            inner,
            drop_every: None,
            dark_from_ns: None,
            occlude_every: None,
            noise_sigma: None,
            frames: 0,
            rng: SplitMix64::new(seed ^ 0x5DEE_CE66_D1CE_B00C),
            injected: [0; 3],
        };
        for f in faults {
            match *f {
                FaultSpec::CameraDrop { every } => s.drop_every = Some(every),
                FaultSpec::CameraDark { at_s } => s.dark_from_ns = Some(at_ns(at_s)),
                FaultSpec::CameraOcclude { every } => s.occlude_every = Some(every),
                FaultSpec::CameraNoise { sigma } => s.noise_sigma = Some(sigma),
                _ => {}
            }
        }
        s
    }

    fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    fn gaussian(&mut self) -> f64 {
        // Box-Muller on two uniforms in (0, 1].
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl<C: Camera> FaultyCamera<C> {
    /// The wrapped camera.
    pub fn inner(&self) -> &C {
        &self.inner
    }

    /// The wrapped camera, mutably (to hand a simulated camera its scene, say).
    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.inner
    }

    /// Applies the faults to a frame the wrapped camera delivered: the frame count decides
    /// drops and occlusions (a dropped frame is neither occluded nor noised), the frame's
    /// exposure time a dark camera, the seeded generator the noise.
    fn inject(&mut self, frame: &mut GrayFrame) -> Result<(), FaultyCameraError<C::Error>> {
        self.frames += 1;
        let nth =
            |every: Option<u32>| every.is_some_and(|e| self.frames.is_multiple_of(u64::from(e)));
        let dark = self.dark_from_ns.is_some_and(|t| frame.stamp_ns >= t);
        if dark || nth(self.drop_every) {
            self.injected[0] += 1;
            return Err(FaultyCameraError::Dropped {
                frame: self.frames,
                stamp_ns: frame.stamp_ns,
            });
        }
        let w = frame.width_px as usize;
        if nth(self.occlude_every) && w > 0 {
            self.injected[1] += 1;
            // A dark band over the left half, the top three quarters: like an arm reaching in.
            let h = frame.pixels.len() / w;
            for row in frame.pixels.chunks_exact_mut(w).take(h * 3 / 4) {
                for p in &mut row[..w / 2] {
                    *p = 12;
                }
            }
        }
        if let Some(sigma) = self.noise_sigma {
            self.injected[2] += 1;
            for i in 0..frame.pixels.len() {
                let v = f64::from(frame.pixels[i]) + sigma * self.gaussian();
                frame.pixels[i] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        Ok(())
    }
}

impl<C: Camera> Camera for FaultyCamera<C> {
    type Error = FaultyCameraError<C::Error>;

    fn info(&self) -> CameraInfo {
        self.inner.info()
    }

    /// The wrapped camera's next frame, dropped, occluded or noised as the faults say.
    ///
    /// # Errors
    /// [`FaultyCameraError::Camera`] when the wrapped camera fails (the frame is not counted);
    /// [`FaultyCameraError::Dropped`] (kind `Timeout`) for a dropped frame.
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        self.inner
            .capture(frame)
            .map_err(|error| FaultyCameraError::Camera { error })?;
        self.inject(frame)
    }

    /// The wrapped camera's frame at or after `not_before_ns`, with the faults applied.
    ///
    /// # Errors
    /// As [`FaultyCamera::capture`].
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        self.inner
            .capture_after(not_before_ns, timeout, frame)
            .map_err(|error| FaultyCameraError::Camera { error })?;
        self.inject(frame)
    }
}

/// Busy threads that load the machine until dropped.
pub struct CpuHog {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<u64>>,
}

impl CpuHog {
    /// Starts `n` spinning threads.
    #[must_use]
    pub fn start(n: u32) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..n)
            .filter_map(|i| {
                let stop = Arc::clone(&stop);
                std::thread::Builder::new()
                    .name(format!("slp-cpu-hog-{i}"))
                    .spawn(move || {
                        let mut x = 0u64;
                        while !stop.load(Ordering::Relaxed) {
                            x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005))
                                .wrapping_add(1);
                        }
                        x
                    })
                    .ok()
            })
            .collect();
        Self { stop, threads }
    }

    /// The hog `faults` asks for (`cpu-hog`), if any.
    #[must_use]
    pub fn for_faults(faults: &[FaultSpec]) -> Option<Self> {
        faults.iter().find_map(|f| match *f {
            FaultSpec::CpuHog { threads } => Some(Self::start(threads)),
            _ => None,
        })
    }

    /// How many threads are spinning.
    #[must_use]
    pub fn threads(&self) -> usize {
        self.threads.len()
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn every_name_parses_with_its_defaults_and_round_trips_through_display() {
        for name in FAULT_NAMES {
            let f = FaultSpec::parse(name).unwrap();
            assert_eq!(FaultSpec::parse(&f.to_string()).unwrap(), f, "{name}");
            assert!(f.to_string().starts_with(name));
        }
        assert_eq!(
            FaultSpec::parse("knock:2@12.5").unwrap(),
            FaultSpec::Knock {
                box_index: 2,
                at_s: 12.5
            }
        );
        assert_eq!(
            FaultSpec::parse("module-error:@3").unwrap(),
            FaultSpec::ModuleError {
                module: 4,
                at_s: 3.0
            }
        );
        assert_eq!(
            FaultSpec::parse("camera-drop:5").unwrap(),
            FaultSpec::CameraDrop { every: 5 }
        );
        assert_eq!(
            FaultSpec::parse("camera-drop:1").unwrap(),
            FaultSpec::CameraDrop { every: 1 }
        );
        assert_eq!(
            FaultSpec::parse("camera-dark:100").unwrap(),
            FaultSpec::CameraDark { at_s: 100.0 }
        );
        assert!(FaultSpec::parse("camera-dark").unwrap().is_camera());
        assert!(
            FaultSpec::parse("can-corrupt:2@1")
                .unwrap()
                .needs_emulated_can()
        );
        assert!(FaultSpec::parse("hal-stall").unwrap().stops_the_run());
        assert!(FaultSpec::parse("camera-dark").unwrap().stops_the_run());
        assert!(FaultSpec::parse("camera-drop:1").unwrap().stops_the_run());
        assert!(!FaultSpec::parse("camera-drop:2").unwrap().stops_the_run());
        assert!(!FaultSpec::parse("knock").unwrap().stops_the_run());
        assert!(!FaultSpec::parse("bad-trajectory").unwrap().stops_the_run());
    }

    #[test]
    fn garbage_is_refused_with_what_was_expected() {
        for (given, says) in [
            ("", "no fault name"),
            ("wobble", "unknown fault \"wobble\"; known: camera-drop"),
            ("camera-drop:0", "integer >= 1"),
            ("camera-drop:x", "integer >= 1"),
            ("camera-occlude:1", "integer >= 2"),
            ("camera-dark:-1", "not a time"),
            ("camera-noise:-3", "(0, 128]"),
            ("camera-noise:nan", "(0, 128]"),
            ("knock:a@3", "not a box index"),
            ("knock:1@-2", "not a time"),
            ("knock:1@inf", "not a time"),
            ("hal-stall:1e9", "not a time"),
            ("module-error:0@2", "numbered 1 to 7"),
            ("module-error:9", "not a module"),
            ("cpu-hog:0", "1 to 16"),
            ("bad-trajectory:moon", "\"table\" or \"joint\""),
        ] {
            let e = FaultSpec::parse(given).unwrap_err().to_string();
            assert!(e.contains(says), "{given:?}: {e}");
            assert!(e.starts_with("--fault"), "{e}");
        }
    }

    #[test]
    fn faults_are_checked_against_what_they_are_injected_into() {
        let knock3 = FaultSpec::parse("knock:3@10").unwrap();
        let can = FaultSpec::parse("can-ack-lost").unwrap();
        let stall = FaultSpec::parse("hal-stall").unwrap();
        assert!(check_target(&[knock3, stall], Target::Sim { boxes: 4 }).is_ok());
        let e = check_target(&[stall, knock3], Target::Sim { boxes: 3 }).unwrap_err();
        assert!(
            e.to_string().contains("no box 3: the scenario has 3"),
            "{e}"
        );
        let e = check_target(&[can], Target::Sim { boxes: 3 }).unwrap_err();
        assert!(
            e.to_string().contains("--backend lwa3 --can emulated"),
            "{e}"
        );
        assert!(check_target(&[can, stall], Target::EmulatedLwa3).is_ok());
        let e = check_target(&[knock3], Target::EmulatedLwa3).unwrap_err();
        assert!(e.to_string().contains("no boxes"), "{e}");
        let e = check_target(&[stall], Target::RealArm).unwrap_err();
        assert!(e.to_string().contains("never into a real arm"), "{e}");
        assert!(check_target(&[], Target::RealArm).is_ok());
    }

    /// A camera of flat grey frames, each stamped one later than the one before.
    struct Flat(u64);

    impl Camera for Flat {
        type Error = ErrorKind;

        fn info(&self) -> CameraInfo {
            CameraInfo {
                width_px: 8,
                height_px: 4,
            }
        }

        fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), ErrorKind> {
            self.0 += 1;
            *frame = GrayFrame {
                width_px: 8,
                height_px: 4,
                stamp_ns: self.0,
                pixels: vec![100; 32],
            };
            Ok(())
        }

        fn capture_after(
            &mut self,
            _: TimestampNs,
            _: Duration,
            frame: &mut GrayFrame,
        ) -> Result<(), ErrorKind> {
            self.capture(frame)
        }
    }

    fn frame_of<C: Camera>(cam: &mut C) -> Result<GrayFrame, C::Error> {
        let mut f = GrayFrame::default();
        cam.capture_after(0, Duration::ZERO, &mut f).map(|()| f)
    }

    #[test]
    fn camera_faults_drop_occlude_and_noise_the_frames_they_say() {
        let faults = [
            FaultSpec::CameraDrop { every: 3 },
            FaultSpec::CameraOcclude { every: 2 },
        ];
        let mut cam = FaultyCamera::new(Flat(0), &faults, 1);
        let mut outcomes = Vec::new();
        for _ in 0..6 {
            outcomes.push(match frame_of(&mut cam) {
                Err(e @ FaultyCameraError::Dropped { .. }) => {
                    assert_eq!(slp_hal::Error::kind(&e), ErrorKind::Timeout);
                    'd'
                }
                Ok(f) if f.pixels[0] == 12 && f.pixels[7] == 100 && f.pixels[31] == 100 => 'o',
                Ok(f) if f.pixels.iter().all(|&p| p == 100) => 'c',
                Ok(f) => panic!("unexpected frame {:?}", f.pixels),
                Err(e) => panic!("unexpected error {e}"),
            });
        }
        // Frame 6 is both dropped and occluded: the drop wins.
        assert_eq!(outcomes.iter().collect::<String>(), "codocd");
        assert_eq!(cam.injected, [2, 2, 0]);

        let mut noisy = FaultyCamera::new(Flat(0), &[FaultSpec::CameraNoise { sigma: 10.0 }], 7);
        let f = frame_of(&mut noisy).unwrap();
        let n = f.pixels.len() as f64;
        let mean = f.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let sd = (f
            .pixels
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt();
        assert!(
            (mean - 100.0).abs() < 6.0 && (4.0..18.0).contains(&sd),
            "{mean} {sd}"
        );
        // Seeded: the same seed gives the same noise.
        let mut again = FaultyCamera::new(Flat(0), &[FaultSpec::CameraNoise { sigma: 10.0 }], 7);
        assert_eq!(frame_of(&mut again).unwrap().pixels, f.pixels);
    }

    #[test]
    fn a_dark_camera_loses_every_frame_from_its_time_on_and_none_before() {
        // Frames stamped 1, 2, 3, ... ns; dark from 4 ns: three frames, then none.
        let mut cam = FaultyCamera::new(Flat(0), &[FaultSpec::CameraDark { at_s: 4e-9 }], 1);
        for stamp in 1..=3 {
            assert_eq!(frame_of(&mut cam).unwrap().stamp_ns, stamp);
        }
        for _ in 0..5 {
            let e = frame_of(&mut cam).unwrap_err();
            assert!(matches!(e, FaultyCameraError::Dropped { .. }), "{e}");
            assert_eq!(slp_hal::Error::kind(&e), ErrorKind::Timeout);
        }
        assert_eq!(cam.injected, [5, 0, 0]);
        // And `camera-drop:1` loses every frame from the first.
        let mut cam = FaultyCamera::new(Flat(0), &[FaultSpec::CameraDrop { every: 1 }], 1);
        assert!((0..4).all(|_| frame_of(&mut cam).is_err()));
    }

    #[test]
    fn a_cpu_hog_starts_and_stops() {
        let hog = CpuHog::start(2);
        assert_eq!(hog.threads(), 2);
        drop(hog);
    }
}
