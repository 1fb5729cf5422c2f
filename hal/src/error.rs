//! The shared error vocabulary, after embedded-hal: drivers keep rich errors, generic code matches
//! on a small `Copy` kind.

/// What went wrong, in words generic code (the control loop, the safety wrappers) can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The call is not allowed in the device's current lifecycle state (e.g. `write` before
    /// `activate`).
    InvalidState,
    /// A command or reading was outside the joint position, velocity or effort limits.
    LimitViolation,
    /// A command contained NaN or an infinite value.
    NotANumber,
    /// The device did not answer in time.
    Timeout,
    /// The link to the device failed (bus error, lost frames, corrupted data).
    Communication,
    /// The device reported a fault of its own (motor, power, following error, ...).
    DeviceFault,
    /// The device is halted and refuses motion until it is reset.
    Halted,
    /// Bad configuration (a description or parameter that cannot be used).
    Configuration,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// A short, static description of the kind.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::InvalidState => "invalid lifecycle state",
            Self::LimitViolation => "limit violation",
            Self::NotANumber => "not a number",
            Self::Timeout => "timeout",
            Self::Communication => "communication failure",
            Self::DeviceFault => "device fault",
            Self::Halted => "halted",
            Self::Configuration => "configuration error",
            Self::Other => "other error",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Implemented by every hal error type.
pub trait Error: core::fmt::Debug + core::fmt::Display {
    /// The generic kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}
