//! Every number of the M5 protocol in one place: CAN identifiers, command, motion and parameter
//! ids, state word and short state bits, config bits, and the bus timing. Source:
//! `../shared/docs/lwa3-hardware.md` (from public drivers, not a Schunk datasheet).

/// Bus bit rate of the LWA3, bit/s (Care-O-bot 3: `can_baudrate: 1000`).
pub const BITRATE_BIT_S: u32 = 1_000_000;
/// Module ids are 1..=31 (5 bits added to the id bases below).
pub const MODULE_ID_MAX: u8 = 31;
/// The LWA3's module ids, base to tip.
pub const LWA3_MODULE_IDS: [u8; 7] = [1, 2, 3, 4, 5, 6, 7];

/// CAN identifier bases (standard 11-bit ids).
pub mod id {
    /// Host -> module, command / set: `CMD + module`.
    pub const CMD: u16 = 0x0E0;
    /// Host -> module, get: `GET + module`.
    pub const GET: u16 = 0x0C0;
    /// Module -> host, reply / ack: `REPLY + module`.
    pub const REPLY: u16 = 0x0A0;
    /// Module state message: `STATE + module` (unverified: when a module sends it, and its
    /// payload; the driver ignores these frames).
    pub const STATE: u16 = 0x060;
    /// Host -> all modules.
    pub const BROADCAST: u16 = 0x100;
}

/// Command ids (payload byte 0).
pub mod cmd {
    /// Clears errors and a halt.
    pub const RESET: u8 = 0x00;
    /// Starts homing.
    pub const HOME: u8 = 0x01;
    /// Stops now; the module refuses motion until RESET.
    pub const HALT: u8 = 0x02;
    /// Refreshes the module watchdogs (broadcast).
    pub const WATCHDOG: u8 = 0x07;
    /// Sets a parameter.
    pub const SETPARAM: u8 = 0x08;
    /// RECALCPID / BAUDRATE (broadcast).
    pub const RECALCPID: u8 = 0x09;
    /// Gets a parameter.
    pub const GETPARAM: u8 = 0x0A;
    /// A motion command; byte 1 is the motion id.
    pub const SETMOVE: u8 = 0x0B;
    /// SET_I_STEP (KTH driver only; its payload is not in the spec, so the codec refuses it).
    pub const SET_I_STEP: u8 = 0x0D;
    /// Saves the position.
    pub const SAVEPOS: u8 = 0x0E;
    /// Starts the latched motions of modules in SYNC_MOTION (broadcast).
    pub const STARTMOVE: u8 = 0x0F;
    /// Saves the parameters.
    pub const SAVEPARAMS: u8 = 0x10;
}

/// Motion ids (payload byte 1 after SETMOVE).
pub mod motion {
    /// Ramp to a position (uses FRAMPVEL / FRAMPACC).
    pub const FRAMP: u8 = 0x04;
    /// Step to a position within a time.
    pub const FSTEP: u8 = 0x06;
    /// Velocity.
    pub const FVEL: u8 = 0x07;
    /// Current.
    pub const FCUR: u8 = 0x08;
    /// Integer ramp (encoder ticks).
    pub const IRAMP: u8 = 0x09;
    /// Integer step.
    pub const ISTEP: u8 = 0x0B;
    /// Integer velocity.
    pub const IVEL: u8 = 0x0C;
    /// Integer current.
    pub const ICUR: u8 = 0x0D;
    /// Acknowledged ("extended") motion ids are the plain ones plus this.
    pub const EXT_OFFSET: u8 = 10;
    /// FRAMP, acknowledged.
    pub const FRAMP_EXT: u8 = FRAMP + EXT_OFFSET;
    /// FSTEP, acknowledged (MoveStepExt).
    pub const FSTEP_EXT: u8 = FSTEP + EXT_OFFSET;
    /// FVEL, acknowledged (MoveVelExt).
    pub const FVEL_EXT: u8 = FVEL + EXT_OFFSET;
    /// FCUR, acknowledged (MoveCurExt).
    pub const FCUR_EXT: u8 = FCUR + EXT_OFFSET;
    /// IRAMP, acknowledged.
    pub const IRAMP_EXT: u8 = IRAMP + EXT_OFFSET;
    /// ISTEP, acknowledged.
    pub const ISTEP_EXT: u8 = ISTEP + EXT_OFFSET;
    /// IVEL, acknowledged.
    pub const IVEL_EXT: u8 = IVEL + EXT_OFFSET;
    /// ICUR, acknowledged.
    pub const ICUR_EXT: u8 = ICUR + EXT_OFFSET;
}

/// Parameter ids (payload byte 1 after GETPARAM / SETPARAM).
pub mod param {
    /// Actual position, f32 rad.
    pub const ACT_FPOS: u8 = 0x3C;
    /// Actual velocity, f32 rad/s.
    pub const ACT_FVEL: u8 = 0x41;
    /// Actual current, f32 A.
    pub const ACT_FCUR: u8 = 0x4D;
    /// State word, u32.
    pub const ACT_STATE: u8 = 0x27;
    /// Config word, u32.
    pub const ACT_CONFIG: u8 = 0x39;
    /// Position f32 + short state byte + dio byte.
    pub const ACT_FPOSSTATEDIO: u8 = 0x62;
    /// Lower soft limit, f32 rad.
    pub const ACT_FMINPOS: u8 = 0x45;
    /// Upper soft limit, f32 rad.
    pub const ACT_FMAXPOS: u8 = 0x46;
    /// Velocity limit, f32 rad/s.
    pub const ACT_FMAXVEL: u8 = 0x48;
    /// Acceleration limit, f32 rad/s^2.
    pub const ACT_FMAXACC: u8 = 0x4A;
    /// Current limit, f32 A.
    pub const ACT_FMAXCUR: u8 = 0x4C;
    /// Ramp velocity, f32 rad/s.
    pub const FRAMPVEL: u8 = 0x4F;
    /// Ramp acceleration, f32 rad/s^2.
    pub const FRAMPACC: u8 = 0x50;
    /// Serial number (unverified width: u32).
    pub const DEF_SERIALNO: u8 = 0x1A;
    /// Default config word, u32.
    pub const DEF_CONFIG: u8 = 0x1B;
    /// Firmware version, u16.
    pub const DEF_VERSION: u8 = 0x1D;
    /// CAN baud rate (unverified width: u16).
    pub const DEF_CANBAUDRATE: u8 = 0x22;
    /// Setup word (unverified width: u32).
    pub const DEF_SETUP: u8 = 0x58;
    /// Temperature (unverified type: f32).
    pub const FTEMP: u8 = 0x72;
}

/// State word bits (ACT_STATE).
pub mod state {
    /// Any error.
    pub const ERROR: u32 = 0x1;
    /// Homing done.
    pub const HOME_OK: u32 = 0x2;
    /// Halted: refuses motion until RESET.
    pub const HALTED: u32 = 0x4;
    /// Power fault.
    pub const POWERFAULT: u32 = 0x8;
    /// Following (tow) error.
    pub const TOW_ERROR: u32 = 0x10;
    /// Watchdog expired.
    pub const COMM_ERROR: u32 = 0x20;
    /// Reference switch.
    pub const SWR: u32 = 0x40;
    /// Limit switch 1.
    pub const SW1: u32 = 0x80;
    /// Limit switch 2.
    pub const SW2: u32 = 0x100;
    /// Brake engaged.
    pub const BRAKEACTIVE: u32 = 0x200;
    /// Current limited.
    pub const CURLIMIT: u32 = 0x400;
    /// Moving.
    pub const MOTION: u32 = 0x800;
    /// Ramp accelerating.
    pub const RAMP_ACC: u32 = 0x1000;
    /// Ramp steady.
    pub const RAMP_STEADY: u32 = 0x2000;
    /// Ramp decelerating.
    pub const RAMP_DEC: u32 = 0x4000;
    /// Ramp finished.
    pub const RAMP_END: u32 = 0x8000;
    /// A command is being executed (e.g. homing).
    pub const INPROGRESS: u32 = 0x10000;
    /// Motion buffer full.
    pub const FULLBUFFER: u32 = 0x20000;
    /// Supply voltage error.
    pub const POW_VOLT_ERR: u32 = 0x40000;
    /// Power stage over temperature.
    pub const FET_TEMP: u32 = 0x80000;
    /// Motor winding over temperature.
    pub const WDG_TEMP: u32 = 0x100000;
    /// Short circuit.
    pub const SHORTCUR: u32 = 0x200000;
    /// Hall sensor error.
    pub const HALLERR: u32 = 0x400000;
    /// Integral error.
    pub const INTEGRALERR: u32 = 0x800000;
    /// CPU overload.
    pub const CPU_OVERLOAD: u32 = 0x1000000;
    /// Beyond the hard limit.
    pub const BEYOND_HARD: u32 = 0x2000000;
    /// Beyond the soft limit.
    pub const BEYOND_SOFT: u32 = 0x4000000;
    /// Logic voltage error.
    pub const LOGIC_VOLT: u32 = 0x8000000;

    /// Every named bit with its name, in bit order (for display).
    pub const NAMES: [(u32, &str); 28] = [
        (ERROR, "ERROR"),
        (HOME_OK, "HOME_OK"),
        (HALTED, "HALTED"),
        (POWERFAULT, "POWERFAULT"),
        (TOW_ERROR, "TOW_ERROR"),
        (COMM_ERROR, "COMM_ERROR"),
        (SWR, "SWR"),
        (SW1, "SW1"),
        (SW2, "SW2"),
        (BRAKEACTIVE, "BRAKEACTIVE"),
        (CURLIMIT, "CURLIMIT"),
        (MOTION, "MOTION"),
        (RAMP_ACC, "RAMP_ACC"),
        (RAMP_STEADY, "RAMP_STEADY"),
        (RAMP_DEC, "RAMP_DEC"),
        (RAMP_END, "RAMP_END"),
        (INPROGRESS, "INPROGRESS"),
        (FULLBUFFER, "FULLBUFFER"),
        (POW_VOLT_ERR, "POW_VOLT_ERR"),
        (FET_TEMP, "FET_TEMP"),
        (WDG_TEMP, "WDG_TEMP"),
        (SHORTCUR, "SHORTCUR"),
        (HALLERR, "HALLERR"),
        (INTEGRALERR, "INTEGRALERR"),
        (CPU_OVERLOAD, "CPU_OVERLOAD"),
        (BEYOND_HARD, "BEYOND_HARD"),
        (BEYOND_SOFT, "BEYOND_SOFT"),
        (LOGIC_VOLT, "LOGIC_VOLT"),
    ];
}

/// Short state byte bits (in extended motion acks and ACT_FPOSSTATEDIO).
pub mod short {
    /// Error (unverified: one source also sets it when HALTED or when HOME_OK is clear).
    pub const ERROR: u8 = 0x01;
    /// Reference switch.
    pub const SWR: u8 = 0x02;
    /// Limit switch 1.
    pub const SW1: u8 = 0x04;
    /// Limit switch 2.
    pub const SW2: u8 = 0x08;
    /// Moving.
    pub const MOTION: u8 = 0x10;
    /// Ramp finished.
    pub const RAMP_END: u8 = 0x20;
    /// A command is being executed.
    pub const INPROGRESS: u8 = 0x40;
    /// Motion buffer full.
    pub const FULLBUFFER: u8 = 0x80;
}

/// Config word bits (ACT_CONFIG).
pub mod config {
    /// A brake is fitted.
    pub const BRAKE_PRESENT: u32 = 0x08;
    /// Full current allowed.
    pub const ALLOW_FULL_CUR: u32 = 0x0008_0000;
    /// Motor disabled on halt.
    pub const DISABLE_ON_HALT: u32 = 0x0080_0000;
    /// Watchdog enabled.
    pub const WATCHDOG_ENABLE: u32 = 0x0100_0000;
    /// Motion commands are not acknowledged.
    pub const DISABLE_ACK: u32 = 0x0400_0000;
    /// The module latches motion commands until the STARTMOVE broadcast.
    pub const SYNC_MOTION: u32 = 0x0800_0000;
}

/// Step time cap of the streaming drivers, ms.
pub const STEP_TIME_CAP_MS: u16 = 50;
