//! `slp can ...`: the LWA3's CAN tools.
//!
//! - `slp can emulate --can IF`: serve the emulated LWA3 (seven M5 modules) on a CAN interface;
//! - `slp can probe --can IF|emulated`: list the modules and their state;
//! - `slp can bench [--emulated | --can IF] [--currents 0,1,7] [--motors FILE]`: stream cycles
//!   as fast as the bus allows, once per number of motor-current reads per cycle, and report for
//!   each the achieved cycle rate next to the bus-time limit computed from the frames actually
//!   sent and received (bit stuffing included), the wire time and the bus-clock time per cycle,
//!   the driver's own CPU time per cycle (the cycle's wall time minus the time spent inside bus
//!   calls, which on the emulated bus also holds the emulator's work), the ack latency
//!   distribution and the bus load, as one JSON object per line.
//!
//! Exit status: 0 success, 2 bad input, 3 hardware or runtime fault.

use std::process::ExitCode;

use serde::Serialize;

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAULT};
use crate::runtime::rig::{emulated_arm, lwa3_model, socketcan_arm};
use slp_control::RobotModel;
use slp_hal::lwa3::bus::{Bus, BusError};
use slp_hal::lwa3::codec::Frame;
use slp_hal::lwa3::consts::BITRATE_BIT_S;
use slp_hal::lwa3::{
    EmulatedBus, EmulatedPacing, Emulator, EmulatorConfig, Lwa3, Lwa3Config, Lwa3Error, MotorTable,
};
use slp_hal::{Arm, ArmCommand, JointVec, MonotonicClock, N_JOINTS, TimestampNs};

/// The `slp can` subcommands.
#[derive(clap::Subcommand, Debug, Clone, PartialEq)]
pub enum CanCommand {
    /// Serve the emulated LWA3 (modules 1..7, at the zero configuration) on a CAN interface.
    Emulate {
        /// The interface, e.g. vcan0.
        #[arg(long)]
        can: String,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        seconds: Option<f64>,
        /// The modules' watchdog timeout, ms (unverified on hardware).
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
        watchdog_ms: u64,
    },
    /// List the modules on a CAN interface (or `emulated`) and their state.
    Probe {
        /// The interface, or `emulated` for the in-process emulator.
        #[arg(long)]
        can: String,
        /// Print one JSON array on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Stream cycles as fast as the bus allows and report rates, CPU time, latency and bus load.
    Bench {
        /// Use the in-process emulator on the wall clock (the default when no --can is given).
        #[arg(long)]
        emulated: bool,
        /// A CAN interface with an LWA3 (or `slp can emulate`) on it.
        #[arg(long, conflicts_with = "emulated")]
        can: Option<String>,
        /// Cycles to run.
        #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(10..=10_000_000))]
        cycles: u64,
        /// How long to wait for each ack, us (the modules' latency is unverified; a loaded or
        /// emulated host needs more).
        #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(100..=10_000_000))]
        ack_timeout_us: u64,
        /// Send all seven commands before collecting the acks (unverified on hardware).
        #[arg(long)]
        pipelined: bool,
        /// With the emulator: its modules' watchdog timeout, ms. A host stalled longer than this
        /// trips it, as it would on hardware; the default is generous because this benchmark
        /// measures the driver's cycle, and a VM's host can steal the vCPU for tens of ms (seen
        /// here: 50 ms gaps in a pure spin loop).
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
        watchdog_ms: u64,
        /// Motor-current reads per cycle to bench, one run each (comma-separated, each 0..=7).
        #[arg(long, value_delimiter = ',', default_value = "0,1,7", value_parser = clap::value_parser!(u8).range(0..=7))]
        currents: Vec<u8>,
        /// The modules' motor constants (default: the bundled, unverified
        /// `config/lwa3-motors.toml`).
        #[arg(long, value_name = "FILE", value_parser = parse_motors)]
        motors: Option<Box<MotorTable>>,
    },
}

/// `--motors FILE`: the LWA3 modules' motor constants, in the form of `config/lwa3-motors.toml`,
/// for module ids 1..=7 (a file that does not read or parse is bad input, with its line).
///
/// # Errors
/// The reason the file cannot be used.
pub(crate) fn parse_motors(path: &str) -> Result<Box<MotorTable>, String> {
    MotorTable::load(
        std::path::Path::new(path),
        &slp_hal::lwa3::consts::LWA3_MODULE_IDS,
    )
    .map(Box::new)
    .map_err(|e| e.to_string())
}

/// Why `--motors FILE` is refused beside the simulator's arm.
pub(crate) const MOTORS_NEED_LWA3: &str = "--motors FILE is for --backend lwa3 (the modules' motor constants); the simulator's arm has none";

/// Runs one `slp can` subcommand.
pub fn run(cmd: CanCommand) -> ExitCode {
    match cmd {
        CanCommand::Emulate {
            can,
            seconds,
            watchdog_ms,
        } => emulate(&can, seconds, watchdog_ms),
        CanCommand::Probe { can, json } => probe(&can, json),
        CanCommand::Bench {
            emulated: _,
            can,
            cycles,
            ack_timeout_us,
            pipelined,
            watchdog_ms,
            currents,
            motors,
        } => {
            let plan = BenchPlan {
                cycles,
                ack_timeout_ns: ack_timeout_us * 1000,
                pipelined,
                currents,
                motors: motors.as_deref().copied(),
            };
            bench(can.as_deref(), &plan, watchdog_ms * 1_000_000)
        }
    }
}

fn emulate(ifname: &str, seconds: Option<f64>, watchdog_ms: u64) -> ExitCode {
    #[cfg(target_os = "linux")]
    {
        let model = match lwa3_model() {
            Ok(m) => m,
            Err(e) => {
                eprintln!("slp can emulate: {e}");
                return ExitCode::from(EXIT_FAULT);
            }
        };
        let mut bus = match slp_hal::lwa3::socketcan::SocketCanBus::open(ifname) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("slp can emulate: CAN interface {ifname}: {e}");
                return ExitCode::from(EXIT_BAD_INPUT);
            }
        };
        let mut cfg = EmulatorConfig::lwa3(&model.limits, &JointVec::zeros());
        cfg.watchdog_timeout_ns = watchdog_ms * 1_000_000;
        let mut emu = Emulator::new(cfg, MonotonicClock::read_ns());
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        if let Some(s) = seconds {
            let stop = stop.clone();
            let d = std::time::Duration::from_secs_f64(s.max(0.0));
            std::thread::spawn(move || {
                std::thread::sleep(d);
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            });
        }
        eprintln!("slp can emulate: serving LWA3 modules 1..7 on {ifname}");
        match emu.serve(&mut bus, &stop) {
            Ok(()) => {
                eprintln!("slp can emulate: handled {} frames", emu.frames_handled());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("slp can emulate: {e}");
                ExitCode::from(EXIT_FAULT)
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (ifname, seconds, watchdog_ms);
        eprintln!("slp can emulate: SocketCAN needs Linux");
        ExitCode::from(EXIT_BAD_INPUT)
    }
}

/// One module as `slp can probe` reports it.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeRow {
    /// Module id.
    pub id: u8,
    /// DEF_VERSION.
    pub version: u16,
    /// DEF_SERIALNO.
    pub serial: u32,
    /// ACT_FMINPOS, rad.
    pub min_pos_rad: f32,
    /// ACT_FMAXPOS, rad.
    pub max_pos_rad: f32,
    /// ACT_FMAXVEL, rad/s.
    pub max_vel_rad_s: f32,
    /// ACT_FMAXACC, rad/s^2.
    pub max_acc_rad_s2: f32,
    /// ACT_STATE, as flag names.
    pub state: String,
    /// ACT_CONFIG.
    pub config: u32,
}

fn probe_rows<B: Bus>(arm: &mut Lwa3<B>) -> Result<Vec<ProbeRow>, Lwa3Error> {
    arm.configure()?;
    Ok(arm
        .probes()
        .iter()
        .map(|p| ProbeRow {
            id: p.id,
            version: p.version,
            serial: p.serial,
            min_pos_rad: p.min_pos_rad,
            max_pos_rad: p.max_pos_rad,
            max_vel_rad_s: p.max_vel_rad_s,
            max_acc_rad_s2: p.max_acc_rad_s2,
            state: p.state.to_string(),
            config: p.config,
        })
        .collect())
}

// A closed stdout (`| head`) is not an error worth a panic: writes are best effort.
fn print_probe(rows: &[ProbeRow], json: bool) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if json {
        let _ = writeln!(out, "{}", serde_json::to_string(rows).unwrap_or_default());
        return;
    }
    for r in rows {
        let _ = writeln!(
            out,
            "module {}: version {:#06x} serial {} limits [{:.4}, {:.4}] rad, {:.3} rad/s, {:.3} rad/s^2, config {:#010x}, state {}",
            r.id,
            r.version,
            r.serial,
            r.min_pos_rad,
            r.max_pos_rad,
            r.max_vel_rad_s,
            r.max_acc_rad_s2,
            r.config,
            r.state
        );
    }
}

fn probe(ifname: &str, json: bool) -> ExitCode {
    let model = match lwa3_model() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("slp can probe: {e}");
            return ExitCode::from(EXIT_FAULT);
        }
    };
    let rows = if ifname == "emulated" {
        let (mut arm, _clock) = match emulated_arm(&model, &JointVec::zeros(), 250.0, None) {
            Ok(a) => a,
            Err(e) => {
                eprintln!("slp can probe: {e}");
                return ExitCode::from(EXIT_FAULT);
            }
        };
        probe_rows(&mut arm)
    } else {
        #[cfg(target_os = "linux")]
        {
            let mut arm = match socketcan_arm(&model, ifname, 250.0, None) {
                Ok(a) => a,
                Err(e) => {
                    eprintln!("slp can probe: {e}");
                    return ExitCode::from(EXIT_BAD_INPUT);
                }
            };
            probe_rows(&mut arm)
        }
        #[cfg(not(target_os = "linux"))]
        {
            eprintln!("slp can probe: SocketCAN needs Linux");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    match rows {
        Ok(r) => {
            print_probe(&r, json);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp can probe: {e}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

/// A bus wrapper that counts the bits of every frame sent and received and the wall time spent
/// inside bus calls.
pub struct MeteredBus<B: Bus> {
    inner: B,
    bits: u64,
    frames: u64,
    in_bus_ns: u64,
}

impl<B: Bus> MeteredBus<B> {
    /// Wraps `inner`.
    pub fn new(inner: B) -> Self {
        Self {
            inner,
            bits: 0,
            frames: 0,
            in_bus_ns: 0,
        }
    }
}

impl<B: Bus> Bus for MeteredBus<B> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let t0 = MonotonicClock::read_ns();
        let r = self.inner.send(frame);
        if r.is_ok() {
            self.bits += u64::from(frame.wire_bits());
            self.frames += 1;
        }
        self.in_bus_ns += MonotonicClock::read_ns() - t0;
        r
    }

    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        let t0 = MonotonicClock::read_ns();
        let r = self.inner.receive(timeout_ns);
        if let Ok(Some(f)) = &r {
            self.bits += u64::from(f.wire_bits());
            self.frames += 1;
        }
        self.in_bus_ns += MonotonicClock::read_ns() - t0;
        r
    }

    fn now_ns(&self) -> TimestampNs {
        self.inner.now_ns()
    }
}

/// The result of `slp can bench`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// `emulated` or the interface.
    pub bus: String,
    /// Whether the cycles were pipelined.
    pub pipelined: bool,
    /// Motor-current reads per cycle.
    pub current_reads_per_cycle: u8,
    /// Streaming cycles run.
    pub cycles: u64,
    /// Cycles per second of wall time.
    pub cycle_rate_hz: f64,
    /// The rate the bus alone would allow: 1 / (mean bits per cycle / bit rate).
    pub bus_limit_hz: f64,
    /// Mean frames per cycle (commands, acks, broadcasts).
    pub frames_per_cycle: f64,
    /// Mean bits per cycle on the wire, stuffing included.
    pub bits_per_cycle: f64,
    /// Their wire time per cycle, us.
    pub wire_us_per_cycle: f64,
    /// Mean time per cycle on the bus's clock, us (on a simulated clock: the emulated bus's
    /// exact timing, wire times and reply latencies included).
    pub bus_clock_us_per_cycle: f64,
    /// Median per-cycle time of the driver outside bus calls, us.
    pub driver_cpu_us_p50: f64,
    /// 99th percentile of the same, us.
    pub driver_cpu_us_p99: f64,
    /// Median command-to-ack time, us.
    pub ack_latency_us_p50: f64,
    /// 99th percentile command-to-ack time, us.
    pub ack_latency_us_p99: f64,
    /// Wire time of the frames / elapsed wall time.
    pub bus_load: f64,
}

/// Nanoseconds as microseconds.
fn to_us(ns: &[u64]) -> Vec<f64> {
    ns.iter().map(|&n| n as f64 / 1e3).collect()
}

/// Peak joint velocity of the bench's motion, rad/s.
const BENCH_PEAK_RAD_S: f64 = 0.2;
/// Period of the bench's motion, s.
const BENCH_PERIOD_S: f64 = 2.0;

/// The velocity every joint is commanded `t_s` seconds into the bench: a sine of the wall time,
/// so that the modules move and each joint stays within `BENCH_PEAK_RAD_S * BENCH_PERIOD_S / pi`
/// (0.13 rad) of where it started whatever the cycle rate (on a slow bus, a sine of the cycle
/// count would carry the joints past their soft limits).
fn bench_velocity_rad_s(t_s: f64) -> f64 {
    BENCH_PEAK_RAD_S * (std::f64::consts::TAU * t_s / BENCH_PERIOD_S).sin()
}

/// Streams `cycles` cycles on an active arm over a metered bus, as fast as it goes.
///
/// # Errors
/// The driver's first error (the arm is halted then).
pub fn bench_arm<B: Bus>(
    arm: &mut Lwa3<MeteredBus<B>>,
    cycles: u64,
    bus_name: &str,
) -> Result<BenchReport, Lwa3Error> {
    let mut st = slp_hal::ArmState::default();
    let mut cpu_ns = Vec::with_capacity(cycles as usize);
    let mut ack_ns = Vec::with_capacity(cycles as usize * N_JOINTS);
    let bits0 = arm.bus().bits;
    let frames0 = arm.bus().frames;
    let bus_t0 = arm.bus().now_ns();
    let t_start = MonotonicClock::read_ns();
    for _ in 0..cycles {
        let t_s = (MonotonicClock::read_ns() - t_start) as f64 * 1e-9;
        let qd = JointVec::repeat(bench_velocity_rad_s(t_s));
        let in_bus0 = arm.bus().in_bus_ns;
        let t0 = MonotonicClock::read_ns();
        arm.read(&mut st)?;
        arm.write(&ArmCommand::velocity(qd))?;
        let wall = MonotonicClock::read_ns() - t0;
        let in_bus = arm.bus().in_bus_ns - in_bus0;
        cpu_ns.push(wall.saturating_sub(in_bus));
        ack_ns.extend_from_slice(arm.ack_latencies_ns());
    }
    let elapsed_s = (MonotonicClock::read_ns() - t_start) as f64 * 1e-9;
    let bus_elapsed_ns = arm.bus().now_ns().saturating_sub(bus_t0) as f64;
    let bits = (arm.bus().bits - bits0) as f64;
    let frames = (arm.bus().frames - frames0) as f64;
    // The benches' one percentile (nearest rank), over microseconds.
    let cpu = crate::cli::bench::hist::Summary::of(&to_us(&cpu_ns));
    let ack = crate::cli::bench::hist::Summary::of(&to_us(&ack_ns));
    let bits_per_cycle = bits / cycles as f64;
    let bus_s_per_cycle = bits_per_cycle / f64::from(BITRATE_BIT_S);
    Ok(BenchReport {
        bus: bus_name.to_string(),
        pipelined: arm.config().pipelined,
        current_reads_per_cycle: arm.config().current_reads_per_cycle,
        cycles,
        cycle_rate_hz: cycles as f64 / elapsed_s,
        bus_limit_hz: 1.0 / bus_s_per_cycle,
        frames_per_cycle: frames / cycles as f64,
        bits_per_cycle,
        wire_us_per_cycle: bus_s_per_cycle * 1e6,
        bus_clock_us_per_cycle: bus_elapsed_ns / cycles as f64 / 1e3,
        driver_cpu_us_p50: cpu.p50_us,
        driver_cpu_us_p99: cpu.p99_us,
        ack_latency_us_p50: ack.p50_us,
        ack_latency_us_p99: ack.p99_us,
        bus_load: bits / f64::from(BITRATE_BIT_S) / elapsed_s,
    })
}

/// What `slp can bench` runs: one run of `cycles` per entry of `currents`.
#[derive(Debug, Clone)]
struct BenchPlan {
    cycles: u64,
    ack_timeout_ns: u64,
    pipelined: bool,
    currents: Vec<u8>,
    motors: Option<MotorTable>,
}

/// One bench run with `reads` current reads per cycle on `bus`.
fn bench_once<B: Bus>(
    bus: B,
    model: &RobotModel,
    plan: &BenchPlan,
    reads: u8,
    name: &str,
) -> Result<BenchReport, Lwa3Error> {
    let mut cfg = Lwa3Config::new(model.joint_names(), model.limits);
    // As fast as the bus goes: the nominal rate only seeds the first step time.
    cfg.control_rate_hz = 500.0;
    cfg.ack_timeout_ns = plan.ack_timeout_ns;
    cfg.pipelined = plan.pipelined;
    cfg.current_reads_per_cycle = reads;
    cfg.motors = plan.motors;
    let mut arm = Lwa3::new(MeteredBus::new(bus), cfg)?;
    let r = arm
        .configure()
        .and_then(|()| arm.activate())
        .and_then(|()| bench_arm(&mut arm, plan.cycles, name));
    let _ = arm.deactivate();
    r
}

fn print_bench(rep: &BenchReport) {
    {
        use std::io::Write;
        let _ = writeln!(
            std::io::stdout().lock(),
            "{}",
            serde_json::to_string(rep).unwrap_or_default()
        );
    }
    eprintln!(
        "slp can bench ({}, {} current reads/cycle): {:.0} Hz achieved, bus limit {:.0} Hz ({:.1} frames, {:.0} bits, {:.0} us wire, {:.0} us bus clock per cycle), driver CPU p50 {:.1} us, ack latency p99 {:.1} us, bus load {:.0} %",
        rep.bus,
        rep.current_reads_per_cycle,
        rep.cycle_rate_hz,
        rep.bus_limit_hz,
        rep.frames_per_cycle,
        rep.bits_per_cycle,
        rep.wire_us_per_cycle,
        rep.bus_clock_us_per_cycle,
        rep.driver_cpu_us_p50,
        rep.ack_latency_us_p99,
        rep.bus_load * 100.0
    );
}

/// Runs the plan, a new bus from `open` for each run; stops at the first failure.
fn bench_runs<B: Bus>(
    mut open: impl FnMut() -> Result<B, String>,
    model: &RobotModel,
    plan: &BenchPlan,
    name: &str,
) -> ExitCode {
    for &reads in &plan.currents {
        let bus = match open() {
            Ok(b) => b,
            Err(e) => {
                eprintln!("slp can bench: {e}");
                return ExitCode::from(EXIT_BAD_INPUT);
            }
        };
        match bench_once(bus, model, plan, reads, name) {
            Ok(rep) => print_bench(&rep),
            Err(e) => {
                eprintln!("slp can bench ({reads} current reads/cycle): {e}");
                return ExitCode::from(EXIT_FAULT);
            }
        }
    }
    ExitCode::SUCCESS
}

fn bench(ifname: Option<&str>, plan: &BenchPlan, watchdog_ns: u64) -> ExitCode {
    let model = match lwa3_model() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("slp can bench: {e}");
            return ExitCode::from(EXIT_FAULT);
        }
    };
    match ifname {
        None | Some("emulated") => {
            // The emulator on the wall clock: wire times and the 100 us reply latency are
            // waited for in real time.
            let open = || {
                let mut emu = EmulatorConfig::lwa3(&model.limits, &JointVec::zeros());
                emu.watchdog_timeout_ns = watchdog_ns;
                Ok(EmulatedBus::new(
                    emu,
                    MonotonicClock,
                    EmulatedPacing::FreeRunning,
                ))
            };
            bench_runs(open, &model, plan, "emulated")
        }
        Some(name) => {
            #[cfg(target_os = "linux")]
            {
                let open = || {
                    slp_hal::lwa3::socketcan::SocketCanBus::open(name)
                        .map_err(|e| format!("CAN interface {name}: {e}"))
                };
                bench_runs(open, &model, plan, name)
            }
            #[cfg(not(target_os = "linux"))]
            {
                let _ = plan;
                eprintln!("slp can bench: SocketCAN needs Linux ({name})");
                ExitCode::from(EXIT_BAD_INPUT)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The joints' excursion under the bench's motion, integrated at each cycle period from a
    /// fast bus to a VM's slow one: within the bound of `bench_velocity_rad_s` plus one cycle's
    /// step, however many cycles run.
    #[test]
    fn the_bench_keeps_the_joints_near_their_start_on_a_slow_bus() {
        let bound = BENCH_PEAK_RAD_S * BENCH_PERIOD_S / std::f64::consts::PI;
        for period_s in [0.001, 0.004, 0.06, 0.3] {
            let (mut q, mut worst) = (0.0_f64, 0.0_f64);
            for k in 0..2000 {
                q += bench_velocity_rad_s(f64::from(k) * period_s) * period_s;
                worst = worst.max(q.abs());
            }
            assert!(
                worst <= bound + BENCH_PEAK_RAD_S * period_s,
                "{worst} rad at a {period_s} s cycle"
            );
        }
    }
}
