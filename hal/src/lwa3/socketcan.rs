//! The SocketCAN transport (Linux, cargo feature `socketcan`, on by default).
//!
//! Bus-off arrives as an error frame (the socket's error filter is set to `CAN_ERR_BUSOFF` by
//! default) and is returned as [`BusError::BusOff`]; other classes can be enabled with
//! [`SocketCanBus::open_with_error_mask`] and come back as [`BusError::ErrorFrame`].

use std::time::Duration;

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};

use super::bus::{Bus, BusError};
use super::codec::{Frame, to_frame};
use crate::{MonotonicClock, TimestampNs};

/// `CAN_ERR_BUSOFF` of `linux/can/error.h`.
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;

/// A raw CAN socket bound to one interface.
///
/// # Real-time
/// `send` and `receive` allocate nothing per frame (read from the socketcan 4.0 source; no test
/// here: it needs a CAN interface): the frame is built on the stack and written with one
/// `write(2)`, a receive is one `poll(2)` on a stack array and one `read(2)` into a stack
/// `can_frame`, and their errors are errno or `ErrorKind` values, never boxed messages.
pub struct SocketCanBus {
    socket: CanSocket,
}

fn io(e: &std::io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => BusError::TxFull,
        Some(libc::ENETDOWN) => BusError::BusOff,
        Some(errno) => BusError::Io { errno },
        None => BusError::Io { errno: 0 },
    }
}

impl SocketCanBus {
    /// Opens `ifname` (e.g. `can0`, `vcan0`) with bus-off reported.
    ///
    /// # Errors
    /// When the interface does not exist or the socket cannot be set up.
    pub fn open(ifname: &str) -> std::io::Result<Self> {
        Self::open_with_error_mask(ifname, CAN_ERR_BUSOFF)
    }

    /// Opens `ifname` reporting the error classes of `mask` (`CAN_ERR_*`).
    ///
    /// # Errors
    /// When the interface does not exist or the socket cannot be set up.
    pub fn open_with_error_mask(ifname: &str, mask: u32) -> std::io::Result<Self> {
        let socket = CanSocket::open(ifname)?;
        socket.set_error_filter(mask)?;
        Ok(Self { socket })
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let id = StandardId::new(frame.raw_id()).ok_or(BusError::Io {
            errno: libc::EINVAL,
        })?;
        let f = CanFrame::new(id, frame.payload()).ok_or(BusError::Io {
            errno: libc::EINVAL,
        })?;
        loop {
            match self.socket.write_frame(&f) {
                Ok(()) => return Ok(()),
                // Interrupted by a signal before anything was queued: send again.
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io(&e)),
            }
        }
    }

    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        let deadline = self.now_ns().saturating_add(timeout_ns);
        loop {
            let now = self.now_ns();
            // poll(2) takes milliseconds: round up so a short timeout still waits.
            let left_ms = deadline.saturating_sub(now).div_ceil(1_000_000);
            let got = self
                .socket
                .read_frame_timeout(Duration::from_millis(left_ms));
            match got {
                Ok(CanFrame::Data(d)) => {
                    // Extended ids are not M5: skip them.
                    if let Ok(f) = to_frame(&d) {
                        return Ok(Some(f));
                    }
                }
                Ok(CanFrame::Remote(_)) => {}
                Ok(CanFrame::Error(e)) => {
                    let class = e.error_bits();
                    return Err(if class & CAN_ERR_BUSOFF != 0 {
                        BusError::BusOff
                    } else {
                        BusError::ErrorFrame { class }
                    });
                }
                // A signal (SIGINT, SIGTERM) interrupting the wait is no bus error: wait on.
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(io(&e)),
            }
            if self.now_ns() >= deadline {
                return Ok(None);
            }
        }
    }

    fn now_ns(&self) -> TimestampNs {
        MonotonicClock::read_ns()
    }
}
