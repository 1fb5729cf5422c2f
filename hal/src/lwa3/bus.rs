//! The transport: a small trait of ours over [`Frame`] (an [`embedded_can::Frame`]) with send and
//! receive-with-timeout, and the in-process bus: a pair of [`Endpoint`]s over crossbeam channels
//! whose frames carry their delivery time on an injected clock, so a test bus costs exactly the
//! wire time of the frames on it and repeats bit for bit.
//!
//! No driver code knows which transport it has.

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};

use super::codec::Frame;
use super::consts::BITRATE_BIT_S;
use crate::{Clock, MonotonicClock, SimClock, TimestampNs};

/// A transport failure. `Copy`, no `String`: it is raised on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum BusError {
    /// The controller is bus-off (too many transmit errors).
    #[error("CAN controller is bus-off")]
    BusOff,
    /// The controller reported an error frame (bus errors, lost arbitration, ...).
    #[error("CAN error frame (class bits {class:#x})")]
    ErrorFrame {
        /// The error class bits of the error frame.
        class: u32,
    },
    /// The transmit queue is full.
    #[error("CAN transmit queue full")]
    TxFull,
    /// The other end of an in-process bus is gone.
    #[error("in-process CAN peer disconnected")]
    Disconnected,
    /// An operating-system error.
    #[error("CAN socket error (errno {errno})")]
    Io {
        /// The errno.
        errno: i32,
    },
}

/// A CAN transport with timeouts.
///
/// # Real-time
/// Implementations must not allocate in `send` or `receive`; `receive` blocks at most
/// `timeout_ns` on the transport's clock.
pub trait Bus: Send {
    /// Queues `frame` for transmission.
    ///
    /// # Errors
    /// [`BusError`] when the controller or link fails.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;

    /// The next received frame, or `None` when none arrives within `timeout_ns`.
    ///
    /// # Errors
    /// [`BusError`] when the controller or link fails.
    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError>;

    /// The transport's clock, ns. Every timeout and stamp of a driver is on this clock.
    fn now_ns(&self) -> TimestampNs;
}

/// A clock a bus can wait on: the simulated one jumps, the wall clock spins.
pub trait BusClock: Clock + Clone + 'static {
    /// Returns once `now_ns() >= t_ns`.
    fn wait_until_ns(&self, t_ns: TimestampNs);
}

impl BusClock for SimClock {
    fn wait_until_ns(&self, t_ns: TimestampNs) {
        let now = self.now_ns();
        if t_ns > now {
            self.advance_ns(t_ns - now);
        }
    }
}

impl BusClock for MonotonicClock {
    fn wait_until_ns(&self, t_ns: TimestampNs) {
        // Bus waits are tens of microseconds: spin rather than sleep.
        while Self::read_ns() < t_ns {
            std::hint::spin_loop();
        }
    }
}

impl BusClock for crate::ScaledClock {
    fn wait_until_ns(&self, t_ns: TimestampNs) {
        while self.now_ns() < t_ns {
            std::hint::spin_loop();
        }
    }
}

/// A bus on a slowed lab's clock ([`crate::ScaledClock`]): frames pass unchanged, the bus clock
/// and every receive timeout are on the slowed time, so a driver or a module emulator on it
/// keeps its timing in that time.
#[derive(Debug)]
pub struct ScaledBus<B: Bus> {
    inner: B,
    clock: crate::ScaledClock,
}

impl<B: Bus> ScaledBus<B> {
    /// `inner` on `clock`.
    #[must_use]
    pub fn new(inner: B, clock: crate::ScaledClock) -> Self {
        Self { inner, clock }
    }

    /// The clock.
    #[must_use]
    pub fn clock(&self) -> crate::ScaledClock {
        self.clock
    }
}

impl<B: Bus> Bus for ScaledBus<B> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.inner.send(frame)
    }

    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        self.inner
            .receive(self.clock.to_wall_duration_ns(timeout_ns))
    }

    fn now_ns(&self) -> TimestampNs {
        self.clock.now_ns()
    }
}

/// Wire time of `frame` at the LWA3's bit rate, ns (bit stuffing included).
#[must_use]
pub fn wire_time_ns(frame: &Frame) -> u64 {
    u64::from(frame.wire_bits()) * 1_000_000_000 / u64::from(BITRATE_BIT_S)
}

/// A frame on an in-process bus with the time it has arrived at the receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedFrame {
    /// When the last bit has been received, on the bus clock.
    pub at_ns: TimestampNs,
    /// The frame.
    pub frame: Frame,
}

/// Statistics of an in-process bus, shared by both endpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Frames transmitted.
    pub frames: u64,
    /// Bits on the wire (stuffing included).
    pub bits: u64,
    /// Time the wire was busy, ns.
    pub busy_ns: u64,
}

/// The shared wire of an in-process bus: when it is next free, and statistics.
#[derive(Debug, Default)]
struct Wire {
    free_at_ns: std::sync::atomic::AtomicU64,
    frames: std::sync::atomic::AtomicU64,
    bits: std::sync::atomic::AtomicU64,
}

/// One end of an in-process bus. Frames are serialised on one shared wire at 1 Mbit/s: a frame
/// sent at `t` arrives at `max(t, wire free) + wire time`. `send` returns at once (like a socket);
/// `receive` waits on the clock until the next frame's arrival or the timeout.
pub struct Endpoint<C: BusClock> {
    tx: Sender<TimedFrame>,
    rx: Receiver<TimedFrame>,
    pending: Option<TimedFrame>,
    wire: std::sync::Arc<Wire>,
    clock: C,
}

/// Capacity of each direction of an in-process bus: a whole cycle of frames and more.
pub const ENDPOINT_CAPACITY: usize = 256;

/// Two connected endpoints on one wire and one clock.
#[must_use]
pub fn pair<C: BusClock>(clock: &C) -> (Endpoint<C>, Endpoint<C>) {
    let (atx, arx) = crossbeam_channel::bounded(ENDPOINT_CAPACITY);
    let (btx, brx) = crossbeam_channel::bounded(ENDPOINT_CAPACITY);
    let wire = std::sync::Arc::new(Wire::default());
    (
        Endpoint {
            tx: atx,
            rx: brx,
            pending: None,
            wire: wire.clone(),
            clock: clock.clone(),
        },
        Endpoint {
            tx: btx,
            rx: arx,
            pending: None,
            wire,
            clock: clock.clone(),
        },
    )
}

impl<C: BusClock> Endpoint<C> {
    /// Sends `frame` so that it leaves no earlier than `earliest_ns` (a reply latency); returns
    /// its arrival time.
    ///
    /// # Errors
    /// [`BusError::TxFull`] or [`BusError::Disconnected`].
    pub fn send_at(&mut self, frame: &Frame, earliest_ns: TimestampNs) -> Result<u64, BusError> {
        use std::sync::atomic::Ordering;
        let t = earliest_ns.max(self.clock.now_ns());
        let wt = wire_time_ns(frame);
        // Claim the wire: start when it is free.
        let mut free = self.wire.free_at_ns.load(Ordering::Acquire);
        let end = loop {
            let end = t.max(free) + wt;
            match self.wire.free_at_ns.compare_exchange(
                free,
                end,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => break end,
                Err(now_free) => free = now_free,
            }
        };
        self.wire.frames.fetch_add(1, Ordering::Relaxed);
        self.wire
            .bits
            .fetch_add(u64::from(frame.wire_bits()), Ordering::Relaxed);
        match self.tx.try_send(TimedFrame {
            at_ns: end,
            frame: *frame,
        }) {
            Ok(()) => Ok(end),
            Err(TrySendError::Full(_)) => Err(BusError::TxFull),
            Err(TrySendError::Disconnected(_)) => Err(BusError::Disconnected),
        }
    }

    /// The next frame that has arrived by `t_ns`, without waiting.
    ///
    /// # Errors
    /// [`BusError::Disconnected`] when the peer is gone and nothing is queued.
    pub fn try_receive_by(&mut self, t_ns: TimestampNs) -> Result<Option<TimedFrame>, BusError> {
        if self.pending.is_none() {
            match self.rx.try_recv() {
                Ok(f) => self.pending = Some(f),
                Err(TryRecvError::Empty) => return Ok(None),
                Err(TryRecvError::Disconnected) => return Err(BusError::Disconnected),
            }
        }
        match self.pending {
            Some(f) if f.at_ns <= t_ns => {
                self.pending = None;
                Ok(Some(f))
            }
            _ => Ok(None),
        }
    }

    /// Arrival time of the next queued frame, if any.
    ///
    /// # Errors
    /// [`BusError::Disconnected`] when the peer is gone and nothing is queued.
    pub fn next_arrival_ns(&mut self) -> Result<Option<TimestampNs>, BusError> {
        if self.pending.is_none() {
            match self.rx.try_recv() {
                Ok(f) => self.pending = Some(f),
                Err(TryRecvError::Empty) => return Ok(None),
                Err(TryRecvError::Disconnected) => return Err(BusError::Disconnected),
            }
        }
        Ok(self.pending.map(|f| f.at_ns))
    }

    /// When the shared wire is next idle, ns.
    #[must_use]
    pub fn wire_free_at_ns(&self) -> TimestampNs {
        self.wire
            .free_at_ns
            .load(std::sync::atomic::Ordering::Acquire)
    }

    /// Statistics of the shared wire.
    #[must_use]
    pub fn stats(&self) -> BusStats {
        use std::sync::atomic::Ordering;
        let bits = self.wire.bits.load(Ordering::Relaxed);
        BusStats {
            frames: self.wire.frames.load(Ordering::Relaxed),
            bits,
            busy_ns: bits * 1_000_000_000 / u64::from(BITRATE_BIT_S),
        }
    }

    /// The bus clock.
    #[must_use]
    pub fn clock(&self) -> &C {
        &self.clock
    }
}

impl<C: BusClock> Bus for Endpoint<C> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.send_at(frame, 0).map(|_| ())
    }

    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        let deadline = self.clock.now_ns().saturating_add(timeout_ns);
        loop {
            if let Some(at) = self.next_arrival_ns()?
                && at <= deadline
            {
                self.clock.wait_until_ns(at);
                return Ok(self.try_receive_by(at)?.map(|f| f.frame));
            }
            if self.clock.is_simulated() {
                // Nothing can arrive on a simulated clock unless someone sends: the peer runs
                // on this thread, so waiting would not help.
                self.clock.wait_until_ns(deadline);
                return Ok(None);
            }
            if self.clock.now_ns() >= deadline {
                return Ok(None);
            }
            // The peer is another thread: let it run (the in-process bus is for tests and the
            // emulated bench, not for a real-time loop).
            std::thread::yield_now();
        }
    }

    fn now_ns(&self) -> TimestampNs {
        self.clock.now_ns()
    }
}
