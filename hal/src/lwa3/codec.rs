//! The M5 codec: every frame of the spec as a typed value, [`encode`] and [`decode`], and the wire
//! length of a frame with bit stuffing ([`Frame::wire_bits`]).
//!
//! # Real-time
//! Encoding and decoding are allocation-free and constant-time.

use super::consts::{cmd, id, motion, param};

/// A classic CAN 2.0A data frame: standard 11-bit id, up to 8 bytes. Implements
/// [`embedded_can::Frame`] so any transport can carry it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Frame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl Frame {
    /// A data frame; `None` when `id` exceeds 11 bits or `data` exceeds 8 bytes.
    #[must_use]
    pub fn data_frame(id: u16, data: &[u8]) -> Option<Self> {
        if id > 0x7FF || data.len() > 8 {
            return None;
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The 11-bit identifier.
    #[must_use]
    pub const fn raw_id(&self) -> u16 {
        self.id
    }

    /// The payload.
    #[must_use]
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Bits this frame occupies on the wire: SOF to EOF with the stuff bits of the stuffed region
    /// (SOF .. CRC), plus the 3-bit interframe space. 111 bits for an unstuffed 8-byte frame.
    #[must_use]
    pub fn wire_bits(&self) -> u32 {
        // The stuffed region as a bit sequence: SOF(0), id(11), RTR(0), IDE(0), r0(0), DLC(4),
        // data, CRC(15).
        let mut bits = [false; 1 + 11 + 3 + 4 + 64 + 15];
        let mut n = 0usize;
        let push = |b: bool, bits: &mut [bool], n: &mut usize| {
            bits[*n] = b;
            *n += 1;
        };
        push(false, &mut bits, &mut n);
        for i in (0..11).rev() {
            push((self.id >> i) & 1 == 1, &mut bits, &mut n);
        }
        for _ in 0..3 {
            push(false, &mut bits, &mut n);
        }
        for i in (0..4).rev() {
            push((self.len >> i) & 1 == 1, &mut bits, &mut n);
        }
        for byte in self.payload() {
            for i in (0..8).rev() {
                push((byte >> i) & 1 == 1, &mut bits, &mut n);
            }
        }
        let mut crc: u16 = 0;
        for &b in &bits[..n] {
            let next = b ^ ((crc >> 14) & 1 == 1);
            crc = (crc << 1) & 0x7FFF;
            if next {
                crc ^= 0x4599;
            }
        }
        for i in (0..15).rev() {
            push((crc >> i) & 1 == 1, &mut bits, &mut n);
        }
        let mut stuff = 0u32;
        let mut run = 0u32;
        let mut last = None;
        for &b in &bits[..n] {
            if Some(b) == last {
                run += 1;
            } else {
                run = 1;
                last = Some(b);
            }
            if run == 5 {
                // The stuff bit has the opposite level and starts a new run.
                stuff += 1;
                last = Some(!b);
                run = 1;
            }
        }
        // CRC delimiter, ACK slot, ACK delimiter, EOF (7), interframe space (3).
        n as u32 + stuff + 1 + 1 + 1 + 7 + 3
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<embedded_can::Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            embedded_can::Id::Standard(s) => Self::data_frame(s.as_raw(), data),
            embedded_can::Id::Extended(_) => None,
        }
    }

    fn new_remote(_id: impl Into<embedded_can::Id>, _dlc: usize) -> Option<Self> {
        // M5 uses no remote frames.
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> embedded_can::Id {
        match embedded_can::StandardId::new(self.id) {
            Some(s) => embedded_can::Id::Standard(s),
            // Unreachable by construction (ids are checked to 11 bits).
            None => embedded_can::Id::Standard(embedded_can::StandardId::ZERO),
        }
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        self.payload()
    }
}

/// A module id, 1..=31.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ModuleId(u8);

impl ModuleId {
    /// `Some` for 1..=31.
    #[must_use]
    pub const fn new(id: u8) -> Option<Self> {
        if id >= 1 && id <= super::consts::MODULE_ID_MAX {
            Some(Self(id))
        } else {
            None
        }
    }

    /// The number.
    #[must_use]
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl core::fmt::Display for ModuleId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The value type of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// IEEE-754 binary32.
    F32,
    /// Little-endian u32.
    U32,
    /// Little-endian u16.
    U16,
    /// f32 position, short state byte, dio byte.
    PosStateDio,
}

/// A parameter id of the spec.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum ParamId {
    ActFPos,
    ActFVel,
    ActFCur,
    ActState,
    ActConfig,
    ActFPosStateDio,
    ActFMinPos,
    ActFMaxPos,
    ActFMaxVel,
    ActFMaxAcc,
    ActFMaxCur,
    FRampVel,
    FRampAcc,
    DefSerialNo,
    DefConfig,
    DefVersion,
    DefCanBaudrate,
    DefSetup,
    FTemp,
}

impl ParamId {
    /// Every parameter of the spec.
    pub const ALL: [Self; 19] = [
        Self::ActFPos,
        Self::ActFVel,
        Self::ActFCur,
        Self::ActState,
        Self::ActConfig,
        Self::ActFPosStateDio,
        Self::ActFMinPos,
        Self::ActFMaxPos,
        Self::ActFMaxVel,
        Self::ActFMaxAcc,
        Self::ActFMaxCur,
        Self::FRampVel,
        Self::FRampAcc,
        Self::DefSerialNo,
        Self::DefConfig,
        Self::DefVersion,
        Self::DefCanBaudrate,
        Self::DefSetup,
        Self::FTemp,
    ];

    /// The wire id.
    #[must_use]
    pub const fn raw(self) -> u8 {
        match self {
            Self::ActFPos => param::ACT_FPOS,
            Self::ActFVel => param::ACT_FVEL,
            Self::ActFCur => param::ACT_FCUR,
            Self::ActState => param::ACT_STATE,
            Self::ActConfig => param::ACT_CONFIG,
            Self::ActFPosStateDio => param::ACT_FPOSSTATEDIO,
            Self::ActFMinPos => param::ACT_FMINPOS,
            Self::ActFMaxPos => param::ACT_FMAXPOS,
            Self::ActFMaxVel => param::ACT_FMAXVEL,
            Self::ActFMaxAcc => param::ACT_FMAXACC,
            Self::ActFMaxCur => param::ACT_FMAXCUR,
            Self::FRampVel => param::FRAMPVEL,
            Self::FRampAcc => param::FRAMPACC,
            Self::DefSerialNo => param::DEF_SERIALNO,
            Self::DefConfig => param::DEF_CONFIG,
            Self::DefVersion => param::DEF_VERSION,
            Self::DefCanBaudrate => param::DEF_CANBAUDRATE,
            Self::DefSetup => param::DEF_SETUP,
            Self::FTemp => param::FTEMP,
        }
    }

    /// The parameter with wire id `raw`, if the spec names it.
    #[must_use]
    pub fn from_raw(raw: u8) -> Option<Self> {
        Self::ALL.iter().copied().find(|p| p.raw() == raw)
    }

    /// Its value type. The widths of DEF_SERIALNO, DEF_CANBAUDRATE, DEF_SETUP and the type of
    /// FTEMP are unverified (the spec lists the ids only).
    #[must_use]
    pub const fn value_type(self) -> ParamType {
        match self {
            Self::ActState | Self::ActConfig | Self::DefSerialNo | Self::DefConfig => {
                ParamType::U32
            }
            Self::DefSetup => ParamType::U32,
            Self::DefVersion | Self::DefCanBaudrate => ParamType::U16,
            Self::ActFPosStateDio => ParamType::PosStateDio,
            _ => ParamType::F32,
        }
    }
}

/// A parameter value as carried after `<cmd> <param>`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// A float.
    F32(f32),
    /// A u32.
    U32(u32),
    /// A u16.
    U16(u16),
    /// ACT_FPOSSTATEDIO.
    PosStateDio {
        /// Position, rad.
        pos_rad: f32,
        /// Short state byte.
        state: ShortState,
        /// Digital I/O byte.
        dio: u8,
    },
}

impl ParamValue {
    /// The value's type.
    #[must_use]
    pub const fn value_type(&self) -> ParamType {
        match self {
            Self::F32(_) => ParamType::F32,
            Self::U32(_) => ParamType::U32,
            Self::U16(_) => ParamType::U16,
            Self::PosStateDio { .. } => ParamType::PosStateDio,
        }
    }

    /// The float, if this is one.
    #[must_use]
    pub const fn as_f32(&self) -> Option<f32> {
        match self {
            Self::F32(v) => Some(*v),
            _ => None,
        }
    }

    /// The u32, if this is one.
    #[must_use]
    pub const fn as_u32(&self) -> Option<u32> {
        match self {
            Self::U32(v) => Some(*v),
            _ => None,
        }
    }
}

/// A short state byte (acks, ACT_FPOSSTATEDIO).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ShortState(pub u8);

impl ShortState {
    /// The ERROR bit.
    #[must_use]
    pub const fn error(self) -> bool {
        self.0 & super::consts::short::ERROR != 0
    }

    /// The MOTION bit.
    #[must_use]
    pub const fn motion(self) -> bool {
        self.0 & super::consts::short::MOTION != 0
    }
}

/// A state word (ACT_STATE). Displays as its flag names joined by `|`, without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StateWord(pub u32);

impl StateWord {
    /// True when every bit of `flags` is set.
    #[must_use]
    pub const fn has(self, flags: u32) -> bool {
        self.0 & flags == flags
    }

    /// The error-cause bits (everything that is a fault rather than a status).
    #[must_use]
    pub const fn fault_bits(self) -> u32 {
        use super::consts::state as s;
        self.0
            & (s::ERROR
                | s::POWERFAULT
                | s::TOW_ERROR
                | s::COMM_ERROR
                | s::POW_VOLT_ERR
                | s::FET_TEMP
                | s::WDG_TEMP
                | s::SHORTCUR
                | s::HALLERR
                | s::INTEGRALERR
                | s::CPU_OVERLOAD
                | s::BEYOND_HARD
                | s::BEYOND_SOFT
                | s::LOGIC_VOLT)
    }
}

impl core::fmt::Display for StateWord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut first = true;
        for (bit, name) in super::consts::state::NAMES {
            if self.0 & bit != 0 {
                if !first {
                    f.write_str("|")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        let unknown = self.0
            & !super::consts::state::NAMES
                .iter()
                .fold(0, |a, (b, _)| a | b);
        if unknown != 0 {
            if !first {
                f.write_str("|")?;
            }
            write!(f, "{unknown:#x}")?;
            first = false;
        }
        if first {
            f.write_str("(no flags)")?;
        }
        Ok(())
    }
}

/// A motion of SETMOVE: the mode with its value, and whether the module acknowledges it
/// (the "extended" ids, plain + 10). The integer modes carry encoder ticks as i32
/// (unverified: their payload width is not in the spec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Ramp to a position, rad.
    FRamp {
        /// Target, rad.
        pos_rad: f32,
    },
    /// Step to a position within a time.
    FStep {
        /// Target, rad.
        pos_rad: f32,
        /// Time to reach it, ms.
        time_ms: u16,
    },
    /// Velocity, rad/s.
    FVel {
        /// Velocity, rad/s.
        vel_rad_s: f32,
    },
    /// Current, A.
    FCur {
        /// Current, A.
        cur_a: f32,
    },
    /// Integer ramp.
    IRamp {
        /// Target, ticks.
        pos: i32,
    },
    /// Integer step.
    IStep {
        /// Target, ticks.
        pos: i32,
        /// Time, ms.
        time_ms: u16,
    },
    /// Integer velocity.
    IVel {
        /// Velocity, ticks/s.
        vel: i32,
    },
    /// Integer current.
    ICur {
        /// Current, module units.
        cur: i32,
    },
}

impl Motion {
    /// The plain motion id.
    #[must_use]
    pub const fn plain_id(&self) -> u8 {
        match self {
            Self::FRamp { .. } => motion::FRAMP,
            Self::FStep { .. } => motion::FSTEP,
            Self::FVel { .. } => motion::FVEL,
            Self::FCur { .. } => motion::FCUR,
            Self::IRamp { .. } => motion::IRAMP,
            Self::IStep { .. } => motion::ISTEP,
            Self::IVel { .. } => motion::IVEL,
            Self::ICur { .. } => motion::ICUR,
        }
    }
}

/// A host -> module command on `0x0E0 + id`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// RESET.
    Reset,
    /// HOME.
    Home,
    /// HALT.
    Halt,
    /// SAVEPOS.
    SavePos,
    /// SAVEPARAMS.
    SaveParams,
    /// SETPARAM.
    SetParam {
        /// Which.
        param: ParamId,
        /// The value (must have the parameter's type).
        value: ParamValue,
    },
    /// SETMOVE.
    Move {
        /// The motion.
        motion: Motion,
        /// Acknowledged (extended id).
        acked: bool,
    },
}

/// A broadcast command on `0x100`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BroadcastCommand {
    /// STARTMOVE: start the latched motions.
    StartMove,
    /// WATCHDOG refresh.
    Watchdog,
    /// RECALCPID / BAUDRATE.
    RecalcPid,
}

impl BroadcastCommand {
    /// The command byte.
    #[must_use]
    pub const fn raw(self) -> u8 {
        match self {
            Self::StartMove => cmd::STARTMOVE,
            Self::Watchdog => cmd::WATCHDOG,
            Self::RecalcPid => cmd::RECALCPID,
        }
    }
}

/// A module -> host reply on `0x0A0 + id`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// Echo of RESET / HOME / HALT / SAVEPOS / SAVEPARAMS (byte 0 only; unverified: whether a
    /// second byte follows, so the decoder ignores bytes after the first).
    Ack {
        /// The echoed command byte.
        command: u8,
    },
    /// Echo of SETPARAM: `08 <param>` (unverified: whether the value is echoed too).
    SetParamAck {
        /// The parameter.
        param: ParamId,
    },
    /// GETPARAM reply: `0A <param> <value>`.
    Param {
        /// The parameter.
        param: ParamId,
        /// Its value.
        value: ParamValue,
    },
    /// Extended motion ack: `0B <motion id> <f32 pos> <short state> <dio>`.
    Motion {
        /// The (extended) motion id.
        motion_id: u8,
        /// The actual position, rad (for a step: the one before the step).
        pos_rad: f32,
        /// Short state.
        state: ShortState,
        /// Digital I/O.
        dio: u8,
    },
}

/// Every M5 frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum M5Frame {
    /// Host -> module command.
    Command {
        /// To whom.
        module: ModuleId,
        /// What.
        command: Command,
    },
    /// Host -> module GETPARAM.
    Get {
        /// To whom.
        module: ModuleId,
        /// Which parameter.
        param: ParamId,
    },
    /// Module -> host reply.
    Reply {
        /// From whom.
        module: ModuleId,
        /// What.
        reply: Reply,
    },
    /// Host -> all.
    Broadcast {
        /// The command.
        command: BroadcastCommand,
        /// Its parameter byte.
        param: u8,
    },
    /// A module state message on `0x060 + id`. Its payload is not in the spec (unverified), so
    /// it is carried raw.
    State {
        /// From whom.
        module: ModuleId,
        /// Payload length.
        len: u8,
        /// Payload.
        data: [u8; 8],
    },
}

/// Why a frame is not a valid M5 frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The CAN id is none of the M5 ranges.
    #[error("CAN id {id:#05x} is not an M5 id")]
    UnknownId {
        /// The id.
        id: u16,
    },
    /// An extended (29-bit) or remote frame: M5 uses neither.
    #[error("extended or remote CAN frame (raw id {raw:#x}): M5 uses standard data frames")]
    NotStandardData {
        /// The raw id.
        raw: u32,
    },
    /// Module id 0 in an id range.
    #[error("CAN id {id:#05x} addresses module 0, which does not exist")]
    BadModuleId {
        /// The id.
        id: u16,
    },
    /// No payload where one is required.
    #[error("CAN id {id:#05x}: empty payload")]
    Empty {
        /// The id.
        id: u16,
    },
    /// The command byte is unknown in this direction.
    #[error("CAN id {id:#05x}: unknown command byte {command:#04x}")]
    UnknownCommand {
        /// The id.
        id: u16,
        /// Byte 0.
        command: u8,
    },
    /// The motion id is unknown, or plain where an ack must be extended.
    #[error("CAN id {id:#05x}: unknown motion id {motion:#04x}")]
    UnknownMotion {
        /// The id.
        id: u16,
        /// Byte 1.
        motion: u8,
    },
    /// The parameter id is not in the spec.
    #[error("CAN id {id:#05x}: unknown parameter id {param:#04x}")]
    UnknownParam {
        /// The id.
        id: u16,
        /// Byte 1.
        param: u8,
    },
    /// The payload length does not fit the command.
    #[error("CAN id {id:#05x} command {command:#04x}: DLC {actual}, expected {expected}")]
    WrongLength {
        /// The id.
        id: u16,
        /// Byte 0.
        command: u8,
        /// What the command needs.
        expected: u8,
        /// What came.
        actual: u8,
    },
}

/// Why a value cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// A SETPARAM value does not have the parameter's type.
    #[error("parameter {param:#04x} takes {expected:?}, got {actual:?}")]
    ParamType {
        /// The parameter.
        param: u8,
        /// Its type.
        expected: ParamType,
        /// The value's type.
        actual: ParamType,
    },
}

struct Buf {
    data: [u8; 8],
    len: usize,
}

impl Buf {
    const fn new() -> Self {
        Self {
            data: [0; 8],
            len: 0,
        }
    }
    fn put(&mut self, bytes: &[u8]) {
        self.data[self.len..self.len + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len();
    }
    fn put_value(&mut self, v: &ParamValue) {
        match v {
            ParamValue::F32(x) => self.put(&x.to_le_bytes()),
            ParamValue::U32(x) => self.put(&x.to_le_bytes()),
            ParamValue::U16(x) => self.put(&x.to_le_bytes()),
            ParamValue::PosStateDio {
                pos_rad,
                state,
                dio,
            } => {
                self.put(&pos_rad.to_le_bytes());
                self.put(&[state.0, *dio]);
            }
        }
    }
    fn frame(&self, id: u16) -> Frame {
        Frame {
            id,
            len: self.len as u8,
            data: self.data,
        }
    }
}

fn motion_wire_id(m: &Motion, acked: bool) -> u8 {
    m.plain_id() + if acked { motion::EXT_OFFSET } else { 0 }
}

/// Encodes an M5 frame.
///
/// # Errors
/// [`EncodeError::ParamType`] when a SETPARAM or GETPARAM-reply value has the wrong type.
pub fn encode(frame: &M5Frame) -> Result<Frame, EncodeError> {
    let mut b = Buf::new();
    let check = |p: ParamId, v: &ParamValue| {
        if p.value_type() == v.value_type() {
            Ok(())
        } else {
            Err(EncodeError::ParamType {
                param: p.raw(),
                expected: p.value_type(),
                actual: v.value_type(),
            })
        }
    };
    let can_id = match frame {
        M5Frame::Command { module, command } => {
            match command {
                Command::Reset => b.put(&[cmd::RESET]),
                Command::Home => b.put(&[cmd::HOME]),
                Command::Halt => b.put(&[cmd::HALT]),
                Command::SavePos => b.put(&[cmd::SAVEPOS]),
                Command::SaveParams => b.put(&[cmd::SAVEPARAMS]),
                Command::SetParam { param, value } => {
                    check(*param, value)?;
                    b.put(&[cmd::SETPARAM, param.raw()]);
                    b.put_value(value);
                }
                Command::Move { motion: m, acked } => {
                    b.put(&[cmd::SETMOVE, motion_wire_id(m, *acked)]);
                    match m {
                        Motion::FRamp { pos_rad } => b.put(&pos_rad.to_le_bytes()),
                        Motion::FStep { pos_rad, time_ms } => {
                            b.put(&pos_rad.to_le_bytes());
                            b.put(&time_ms.to_le_bytes());
                        }
                        Motion::FVel { vel_rad_s } => b.put(&vel_rad_s.to_le_bytes()),
                        Motion::FCur { cur_a } => b.put(&cur_a.to_le_bytes()),
                        Motion::IRamp { pos } => b.put(&pos.to_le_bytes()),
                        Motion::IStep { pos, time_ms } => {
                            b.put(&pos.to_le_bytes());
                            b.put(&time_ms.to_le_bytes());
                        }
                        Motion::IVel { vel } => b.put(&vel.to_le_bytes()),
                        Motion::ICur { cur } => b.put(&cur.to_le_bytes()),
                    }
                }
            }
            id::CMD + u16::from(module.get())
        }
        M5Frame::Get { module, param } => {
            b.put(&[cmd::GETPARAM, param.raw()]);
            id::GET + u16::from(module.get())
        }
        M5Frame::Reply { module, reply } => {
            match reply {
                Reply::Ack { command } => b.put(&[*command]),
                Reply::SetParamAck { param } => b.put(&[cmd::SETPARAM, param.raw()]),
                Reply::Param { param, value } => {
                    check(*param, value)?;
                    b.put(&[cmd::GETPARAM, param.raw()]);
                    b.put_value(value);
                }
                Reply::Motion {
                    motion_id,
                    pos_rad,
                    state,
                    dio,
                } => {
                    b.put(&[cmd::SETMOVE, *motion_id]);
                    b.put(&pos_rad.to_le_bytes());
                    b.put(&[state.0, *dio]);
                }
            }
            id::REPLY + u16::from(module.get())
        }
        M5Frame::Broadcast { command, param } => {
            b.put(&[command.raw(), *param]);
            id::BROADCAST
        }
        M5Frame::State { module, len, data } => {
            b.put(&data[..usize::from((*len).min(8))]);
            id::STATE + u16::from(module.get())
        }
    };
    Ok(b.frame(can_id))
}

fn f32_at(p: &[u8], at: usize) -> f32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&p[at..at + 4]);
    f32::from_le_bytes(a)
}

fn u32_at(p: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&p[at..at + 4]);
    u32::from_le_bytes(a)
}

fn i32_at(p: &[u8], at: usize) -> i32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&p[at..at + 4]);
    i32::from_le_bytes(a)
}

fn u16_at(p: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([p[at], p[at + 1]])
}

fn value_len(t: ParamType) -> u8 {
    match t {
        ParamType::F32 | ParamType::U32 => 4,
        ParamType::U16 => 2,
        ParamType::PosStateDio => 6,
    }
}

/// Decodes `p` (after `<cmd> <param>`) as a value of type `t`; `p` must have the right length.
fn decode_value(t: ParamType, p: &[u8]) -> ParamValue {
    match t {
        ParamType::F32 => ParamValue::F32(f32_at(p, 0)),
        ParamType::U32 => ParamValue::U32(u32_at(p, 0)),
        ParamType::U16 => ParamValue::U16(u16_at(p, 0)),
        ParamType::PosStateDio => ParamValue::PosStateDio {
            pos_rad: f32_at(p, 0),
            state: ShortState(p[4]),
            dio: p[5],
        },
    }
}

/// A received payload with its CAN id: the checks every decoder below shares.
struct Rx<'a> {
    can_id: u16,
    p: &'a [u8],
    len: u8,
}

impl Rx<'_> {
    fn want(&self, expected: u8, command: u8) -> Result<(), DecodeError> {
        if self.len == expected {
            Ok(())
        } else {
            Err(DecodeError::WrongLength {
                id: self.can_id,
                command,
                expected,
                actual: self.len,
            })
        }
    }

    /// A payload too short to hold even its parameter or motion id: `expected` is the length the
    /// full frame would have.
    fn at_least(&self, min: u8, expected: u8, command: u8) -> Result<(), DecodeError> {
        if self.len >= min {
            Ok(())
        } else {
            Err(DecodeError::WrongLength {
                id: self.can_id,
                command,
                expected,
                actual: self.len,
            })
        }
    }

    /// The module addressed in the id range starting at `base` (the id is in that range).
    fn module_of(&self, base: u16) -> Result<ModuleId, DecodeError> {
        u8::try_from(self.can_id - base)
            .ok()
            .and_then(ModuleId::new)
            .ok_or(DecodeError::BadModuleId { id: self.can_id })
    }

    fn param_of(&self, raw: u8) -> Result<ParamId, DecodeError> {
        ParamId::from_raw(raw).ok_or(DecodeError::UnknownParam {
            id: self.can_id,
            param: raw,
        })
    }

    /// Byte 0, the command.
    fn command_byte(&self) -> Result<u8, DecodeError> {
        self.p
            .first()
            .copied()
            .ok_or(DecodeError::Empty { id: self.can_id })
    }

    fn unknown_command(&self, command: u8) -> DecodeError {
        DecodeError::UnknownCommand {
            id: self.can_id,
            command,
        }
    }

    /// `<cmd> <param> <value>`: the parameter id, then the length its type needs, then the value.
    fn param_value(&self, c: u8) -> Result<(ParamId, ParamValue), DecodeError> {
        self.at_least(2, 2, c)?;
        let param = self.param_of(self.p[1])?;
        self.want(2 + value_len(param.value_type()), c)?;
        Ok((param, decode_value(param.value_type(), &self.p[2..])))
    }
}

/// Decodes a CAN frame as M5.
///
/// # Errors
/// A [`DecodeError`] naming the id, command and what was wrong, for every frame that is not
/// exactly a frame of the spec.
pub fn decode(frame: &Frame) -> Result<M5Frame, DecodeError> {
    let can_id = frame.raw_id();
    let p = frame.payload();
    let rx = Rx {
        can_id,
        p,
        len: p.len() as u8,
    };
    let in_range =
        |base: u16| can_id >= base && can_id <= base + u16::from(super::consts::MODULE_ID_MAX);

    if can_id == id::BROADCAST {
        return decode_broadcast(&rx);
    }
    if in_range(id::STATE) {
        let module = rx.module_of(id::STATE)?;
        let mut data = [0u8; 8];
        data[..p.len()].copy_from_slice(p);
        return Ok(M5Frame::State {
            module,
            len: rx.len,
            data,
        });
    }
    if in_range(id::GET) {
        let module = rx.module_of(id::GET)?;
        let c = rx.command_byte()?;
        if c != cmd::GETPARAM {
            return Err(rx.unknown_command(c));
        }
        rx.want(2, c)?;
        return Ok(M5Frame::Get {
            module,
            param: rx.param_of(p[1])?,
        });
    }
    if in_range(id::CMD) {
        let module = rx.module_of(id::CMD)?;
        let command = decode_command(&rx)?;
        return Ok(M5Frame::Command { module, command });
    }
    if in_range(id::REPLY) {
        let module = rx.module_of(id::REPLY)?;
        let reply = decode_reply(&rx)?;
        return Ok(M5Frame::Reply { module, reply });
    }
    Err(DecodeError::UnknownId { id: can_id })
}

/// A frame on the broadcast id: `<cmd> <param>`.
fn decode_broadcast(rx: &Rx<'_>) -> Result<M5Frame, DecodeError> {
    let c = rx.command_byte()?;
    let command = match c {
        cmd::STARTMOVE => BroadcastCommand::StartMove,
        cmd::WATCHDOG => BroadcastCommand::Watchdog,
        cmd::RECALCPID => BroadcastCommand::RecalcPid,
        _ => return Err(rx.unknown_command(c)),
    };
    rx.want(2, c)?;
    Ok(M5Frame::Broadcast {
        command,
        param: rx.p[1],
    })
}

/// A command to a module (the CMD id range).
fn decode_command(rx: &Rx<'_>) -> Result<Command, DecodeError> {
    let c = rx.command_byte()?;
    match c {
        cmd::RESET | cmd::HOME | cmd::HALT | cmd::SAVEPOS | cmd::SAVEPARAMS => {
            rx.want(1, c)?;
            Ok(match c {
                cmd::RESET => Command::Reset,
                cmd::HOME => Command::Home,
                cmd::HALT => Command::Halt,
                cmd::SAVEPOS => Command::SavePos,
                _ => Command::SaveParams,
            })
        }
        cmd::SETPARAM => {
            let (param, value) = rx.param_value(c)?;
            Ok(Command::SetParam { param, value })
        }
        cmd::SETMOVE => decode_set_move(rx, c),
        _ => Err(rx.unknown_command(c)),
    }
}

/// `SETMOVE <motion> <value> [<time>]`: a plain motion id, or an extended one asking for an ack.
fn decode_set_move(rx: &Rx<'_>, c: u8) -> Result<Command, DecodeError> {
    rx.at_least(2, 2, c)?;
    let raw = rx.p[1];
    const PLAIN: [u8; 8] = [
        motion::FRAMP,
        motion::FSTEP,
        motion::FVEL,
        motion::FCUR,
        motion::IRAMP,
        motion::ISTEP,
        motion::IVEL,
        motion::ICUR,
    ];
    // Plain ids are 0x04..=0x0D and extended ones plain + 10: the sets are disjoint.
    let (plain, acked) = if PLAIN.contains(&raw) {
        (raw, false)
    } else if raw >= motion::EXT_OFFSET && PLAIN.contains(&(raw - motion::EXT_OFFSET)) {
        (raw - motion::EXT_OFFSET, true)
    } else {
        return Err(DecodeError::UnknownMotion {
            id: rx.can_id,
            motion: raw,
        });
    };
    let has_time = matches!(plain, motion::FSTEP | motion::ISTEP);
    rx.want(if has_time { 8 } else { 6 }, c)?;
    let v = &rx.p[2..];
    let motion = match plain {
        motion::FRAMP => Motion::FRamp {
            pos_rad: f32_at(v, 0),
        },
        motion::FSTEP => Motion::FStep {
            pos_rad: f32_at(v, 0),
            time_ms: u16_at(v, 4),
        },
        motion::FVEL => Motion::FVel {
            vel_rad_s: f32_at(v, 0),
        },
        motion::FCUR => Motion::FCur {
            cur_a: f32_at(v, 0),
        },
        motion::IRAMP => Motion::IRamp { pos: i32_at(v, 0) },
        motion::ISTEP => Motion::IStep {
            pos: i32_at(v, 0),
            time_ms: u16_at(v, 4),
        },
        motion::IVEL => Motion::IVel { vel: i32_at(v, 0) },
        _ => Motion::ICur { cur: i32_at(v, 0) },
    };
    Ok(Command::Move { motion, acked })
}

/// A module's reply (the REPLY id range).
fn decode_reply(rx: &Rx<'_>) -> Result<Reply, DecodeError> {
    let c = rx.command_byte()?;
    match c {
        cmd::RESET | cmd::HOME | cmd::HALT | cmd::SAVEPOS | cmd::SAVEPARAMS => {
            Ok(Reply::Ack { command: c })
        }
        cmd::SETPARAM => {
            rx.want(2, c)?;
            Ok(Reply::SetParamAck {
                param: rx.param_of(rx.p[1])?,
            })
        }
        cmd::GETPARAM => {
            let (param, value) = rx.param_value(c)?;
            Ok(Reply::Param { param, value })
        }
        cmd::SETMOVE => decode_motion_reply(rx, c),
        _ => Err(rx.unknown_command(c)),
    }
}

/// The reply to an acked motion: `SETMOVE <extended motion> <pos f32> <state> <dio>`.
fn decode_motion_reply(rx: &Rx<'_>, c: u8) -> Result<Reply, DecodeError> {
    rx.at_least(2, 8, c)?;
    let m = rx.p[1];
    let ext = [
        motion::FRAMP_EXT,
        motion::FSTEP_EXT,
        motion::FVEL_EXT,
        motion::FCUR_EXT,
        motion::IRAMP_EXT,
        motion::ISTEP_EXT,
        motion::IVEL_EXT,
        motion::ICUR_EXT,
    ];
    if !ext.contains(&m) {
        return Err(DecodeError::UnknownMotion {
            id: rx.can_id,
            motion: m,
        });
    }
    rx.want(8, c)?;
    let p = rx.p;
    Ok(Reply::Motion {
        motion_id: m,
        pos_rad: f32_at(p, 2),
        state: ShortState(p[6]),
        dio: p[7],
    })
}

/// Decodes any [`embedded_can::Frame`] (e.g. a SocketCAN frame) as M5.
///
/// # Errors
/// [`DecodeError::NotStandardData`] for extended or remote frames, else as [`decode`].
pub fn decode_any<F: embedded_can::Frame>(frame: &F) -> Result<M5Frame, DecodeError> {
    to_frame(frame).and_then(|f| decode(&f))
}

/// Converts any standard data [`embedded_can::Frame`] to ours.
///
/// # Errors
/// [`DecodeError::NotStandardData`] for extended or remote frames.
pub fn to_frame<F: embedded_can::Frame>(frame: &F) -> Result<Frame, DecodeError> {
    match frame.id() {
        embedded_can::Id::Standard(s) if !frame.is_remote_frame() => {
            Frame::data_frame(s.as_raw(), frame.data()).ok_or(DecodeError::NotStandardData {
                raw: u32::from(s.as_raw()),
            })
        }
        embedded_can::Id::Standard(s) => Err(DecodeError::NotStandardData {
            raw: u32::from(s.as_raw()),
        }),
        embedded_can::Id::Extended(e) => Err(DecodeError::NotStandardData { raw: e.as_raw() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unstuffed_eight_byte_frame_is_111_bits_and_stuffing_adds_bits() {
        // Alternating bits never stuff in the data; the id/CRC may add a few.
        let f = Frame::data_frame(0x0E1, &[0x55; 8]).unwrap();
        let b = f.wire_bits();
        assert!((111..=135).contains(&b), "{b}");
        // All zeros stuffs every 5 bits.
        let z = Frame::data_frame(0x000, &[0; 8]).unwrap();
        assert!(z.wire_bits() > 111 + 12, "{}", z.wire_bits());
        assert!(z.wire_bits() <= 135);
    }

    #[test]
    fn module_ids() {
        assert!(ModuleId::new(0).is_none());
        assert!(ModuleId::new(32).is_none());
        assert_eq!(ModuleId::new(7).map(ModuleId::get), Some(7));
    }

    #[test]
    fn state_word_displays_flags() {
        use crate::lwa3::consts::state as s;
        let w = StateWord(s::ERROR | s::TOW_ERROR);
        assert_eq!(w.to_string(), "ERROR|TOW_ERROR");
        assert_eq!(StateWord(0).to_string(), "(no flags)");
    }
}
