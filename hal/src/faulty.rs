//! `Faulty<A>`: injects HAL faults into any [`Arm`] at a chosen time on the arm's own clock, so
//! the control thread's reactions (halt on a device fault, the watchdog on a HAL that stops
//! answering or answers too slowly) are tested against every backend the same way.
//!
//! The time of a fault is the wrapped arm's joint-state stamp: in lockstep simulation that is
//! simulated time, so an injected fault lands on the same tick of every run with one seed.

use std::time::Duration;

use crate::{Arm, ArmCommand, ArmInfo, ArmState, Error, ErrorKind, Lifecycle, TimestampNs};

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmFault {
    /// From then on every `read` fails with this kind (a module error bit, a bus-off, a power
    /// fault): the control loop must halt the arm.
    Error(ErrorKind),
    /// From then on `read` keeps returning the last good state (its stamp does not advance):
    /// the device stopped answering but the link layer did not notice. Commands still reach the
    /// wrapped arm, the worst case: it keeps moving on commands computed from a frozen state.
    Stall,
    /// From then on every `read` takes this much longer (a starved bus, a device that answers
    /// late): with real-time pacing the loop's HAL budget is exceeded.
    Slow(Duration),
}

/// A fault and when it starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScheduledFault {
    /// The fault.
    pub fault: ArmFault,
    /// It starts with the first read whose stamp is at or after this, ns on the arm's clock.
    pub at_ns: TimestampNs,
}

/// The error of [`Faulty`]: the wrapped arm's, or an injected one.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FaultyError<E: Error> {
    /// The wrapped arm failed on its own.
    #[error("{0}")]
    Inner(E),
    /// An injected fault.
    #[error("injected fault: {kind} (from t = {at_ns} ns)")]
    Injected {
        /// The kind injected.
        kind: ErrorKind,
        /// When the fault started, ns.
        at_ns: TimestampNs,
    },
}

impl<E: Error> Error for FaultyError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Inner(e) => e.kind(),
            Self::Injected { kind, .. } => *kind,
        }
    }
}

/// Wraps an arm and injects at most one scheduled fault (none: a transparent wrapper).
///
/// # Real-time
/// `read` and `write` allocate nothing; [`ArmFault::Slow`] sleeps on purpose.
pub struct Faulty<A: Arm> {
    inner: A,
    fault: Option<ScheduledFault>,
    active: bool,
    last_good: ArmState,
}

impl<A: Arm> Faulty<A> {
    /// Wraps `inner`; `fault` is injected when its time comes.
    pub fn new(inner: A, fault: Option<ScheduledFault>) -> Self {
        Self {
            inner,
            fault,
            active: false,
            last_good: ArmState::default(),
        }
    }

    /// True once the fault has started.
    #[must_use]
    pub fn fault_active(&self) -> bool {
        self.active
    }

    /// The wrapped arm.
    pub fn inner(&self) -> &A {
        &self.inner
    }

    /// The wrapped arm, mutably.
    pub fn inner_mut(&mut self) -> &mut A {
        &mut self.inner
    }

    /// Unwraps.
    pub fn into_inner(self) -> A {
        self.inner
    }
}

impl<A: Arm> Arm for Faulty<A> {
    type Error = FaultyError<A::Error>;

    fn info(&self) -> &ArmInfo {
        self.inner.info()
    }

    fn lifecycle(&self) -> Lifecycle {
        self.inner.lifecycle()
    }

    fn configure(&mut self) -> Result<(), Self::Error> {
        self.inner.configure().map_err(FaultyError::Inner)
    }

    fn activate(&mut self) -> Result<(), Self::Error> {
        self.inner.activate().map_err(FaultyError::Inner)
    }

    fn deactivate(&mut self) -> Result<(), Self::Error> {
        self.inner.deactivate().map_err(FaultyError::Inner)
    }

    fn halt(&mut self) -> Result<(), Self::Error> {
        // A halt always reaches the device: that is what the reaction to every fault relies on.
        self.inner.halt().map_err(FaultyError::Inner)
    }

    fn read(&mut self, state: &mut ArmState) -> Result<(), Self::Error> {
        let mut fresh = ArmState::default();
        self.inner.read(&mut fresh).map_err(FaultyError::Inner)?;
        if let Some(f) = self.fault
            && !self.active
            && fresh.stamp_ns >= f.at_ns
        {
            self.active = true;
        }
        match self.fault {
            Some(f) if self.active => match f.fault {
                ArmFault::Error(kind) => Err(FaultyError::Injected {
                    kind,
                    at_ns: f.at_ns,
                }),
                ArmFault::Stall => {
                    *state = self.last_good;
                    Ok(())
                }
                ArmFault::Slow(d) => {
                    std::thread::sleep(d);
                    self.last_good = fresh;
                    *state = fresh;
                    Ok(())
                }
            },
            _ => {
                self.last_good = fresh;
                *state = fresh;
                Ok(())
            }
        }
    }

    fn write(&mut self, command: &ArmCommand) -> Result<(), Self::Error> {
        self.inner.write(command).map_err(FaultyError::Inner)
    }
}
