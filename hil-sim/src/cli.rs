//! The `hil-sim` command line: options, then the emulator until SIGINT or SIGTERM.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use marionette_protocol::can::CanIds;
use nix::sys::signal::{SigSet, Signal};

use crate::device::{FlashBacking, SimConfig};
use crate::emulator::{Emulator, EmulatorConfig};
use crate::faults::{FaultConfig, FaultDirection};
use marionette_link::hil_sim::POWER_CUT;

/// The emulated marionette controller: the real firmware on emulated flash, PWM and clock, reachable over
/// a serial pty (COBS frames) and an emulated SLCAN CAN adapter on a second pty (ISO-TP).
///
/// When ready it prints on stdout the line `ready`, then `serial PATH`, `can PATH` and `flash PATH`, one
/// per line; later stdout lines are events (`power-cut`). It runs until SIGINT or SIGTERM, then flushes
/// the flash file and exits 0 (1 when it cannot start, 2 on bad options).
#[derive(Debug, Parser)]
#[command(name = "hil-sim", version)]
pub struct Args {
    /// Make PATH a symbolic link to the serial pty (a stale link there, whose target is gone, is replaced;
    /// a live one is refused and left alone).
    #[arg(long, value_name = "PATH")]
    pub serial: Option<PathBuf>,
    /// Make PATH a symbolic link to the SLCAN adapter's pty.
    #[arg(long, value_name = "PATH")]
    pub can: Option<PathBuf>,
    /// Flash file (created erased when missing; tables survive restarts). Default: a temporary file,
    /// deleted at exit.
    #[arg(long, value_name = "FILE")]
    pub flash: Option<PathBuf>,
    /// Append every change of a servo pulse width to FILE, one `t_us channel pulse_us` line each (the
    /// device's clock, from boot).
    #[arg(long, value_name = "FILE")]
    pub pwm_log: Option<PathBuf>,
    /// CAN identifier of frames host -> device.
    #[arg(long, value_name = "ID", value_parser = parse_id, default_value = "0x6A0")]
    pub can_rx_id: u32,
    /// CAN identifier of frames device -> host.
    #[arg(long, value_name = "ID", value_parser = parse_id, default_value = "0x6A8")]
    pub can_tx_id: u32,
    /// Use 29-bit CAN identifiers.
    #[arg(long)]
    pub can_extended: bool,
    /// Fault injection: probability that a serial byte is dropped.
    #[arg(long, value_name = "P", value_parser = parse_probability, default_value_t = 0.0)]
    pub drop_prob: f64,
    /// Fault injection: probability that a serial byte gets one bit flipped.
    #[arg(long, value_name = "P", value_parser = parse_probability, default_value_t = 0.0)]
    pub flip_prob: f64,
    /// Fault injection: probability that a serial byte (and those behind it) is delayed.
    #[arg(long, value_name = "P", value_parser = parse_probability, default_value_t = 0.0)]
    pub delay_prob: f64,
    /// Fault injection: how long a delayed byte is held, in milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 20)]
    pub delay_ms: u64,
    /// Fault injection: seed of the serial faults (same seed and traffic, same faults).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub fault_seed: u64,
    /// Fault injection: which direction of the serial link the faults hit.
    #[arg(long, value_enum, default_value_t = FaultDirection::Both)]
    pub fault_dir: FaultDirection,
    /// Fault injection: cut power during flash write N+1, erases and programs counted alike (that write
    /// lands half done: half the bytes programmed, or half the range erased); the device then falls silent, as one without power, until SIGTERM. Restart with the same --flash to
    /// boot what survived.
    #[arg(long, value_name = "N")]
    pub power_cut_after: Option<usize>,
    /// Append one line to FILE at shutdown saying what the serial faults did: `to-device bytes=N
    /// dropped=D flipped=F delayed=L to-host ...`.
    #[arg(long, value_name = "FILE")]
    pub fault_report: Option<PathBuf>,
    /// Append one line to FILE at shutdown saying how much the flash was worn since start:
    /// `sectors_erased=N programs=M` (a motor-table upload erases a sector; a program played once none).
    #[arg(long, value_name = "FILE")]
    pub flash_report: Option<PathBuf>,
    /// Append one line to FILE at shutdown saying how the paced clock ran (with the plant): `speed=K
    /// device_s=.. wall_s=.. run_speed=.. plant_cpu_s=.. behind_s=.. held_s=.. holds=N holds_spent=N
    /// longest_host_silence_device_ms=.. longest_host_silence_wall_ms=.. watchdog_trips=N`.
    #[arg(long, value_name = "FILE")]
    pub clock_report: Option<PathBuf>,
    /// With the plant: while a program plays, device time runs at most 250 ms past the host's last bytes
    /// and then waits for the host, at most MS of wall time per silence (0: never waits, as a board).
    /// A host on a busy machine is then never late by the machine's fault; one gone quiet for longer, or
    /// bytes held back by --delay-ms, still trip the watchdog.
    #[arg(long, value_name = "MS", default_value_t = crate::pace::DEFAULT_WAIT_FOR_HOST.as_millis() as u64)]
    pub wait_for_host_ms: u64,
    /// Boot in the provisioning state, as a board whose provisioning input is held at boot: the device
    /// takes a key (`marionette provision`), which ends the state, and carries out unsigned changes until
    /// then. Without it, a device that has no key refuses every change (`Unauthenticated(NoKey)`).
    #[arg(long)]
    pub provisioning: bool,
    /// The plant's geometry and physics (JSON; default: the built-in `hil-sim/plant.json`).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Run the plant and make PATH a Unix socket streaming the camera: one `t_ms x y` line per frame.
    #[arg(long, value_name = "PATH")]
    pub camera: Option<PathBuf>,
    /// Run the device's clock (and with it the player, the watchdog, the plant and the camera's time
    /// stamps) this many times faster than real time, at most 64; the host's motor commands take the
    /// same `--speed`. With the plant (`--camera`, `--plant`) the plant's thread is the device's time
    /// (and waits for a late host, see --wait-for-host-ms).
    #[arg(long, value_name = "K", value_parser = parse_speed, default_value_t = 1.0)]
    pub speed: f64,
    /// Write an SVG of the frame, strings and hand settled at `--pose` to FILE (`-`: standard output),
    /// then exit.
    #[arg(long, value_name = "FILE")]
    pub plant_svg: Option<PathBuf>,
    /// The 8 pulse widths (µs, comma-separated) of the `--plant-svg` picture.
    #[arg(
        long,
        value_name = "US,...",
        value_delimiter = ',',
        default_value = "1500,1500,1500,1500,1500,1500,1500,1500"
    )]
    pub pose: Vec<u16>,
}

fn parse_id(s: &str) -> Result<u32, String> {
    let parsed = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u32::from_str_radix(hex, 16),
        None => s.parse(),
    };
    parsed.ok().filter(|&id| id <= 0x1FFF_FFFF).ok_or_else(|| {
        format!("{s:?} is not a CAN identifier (decimal or 0x-hex, up to 0x1FFFFFFF)")
    })
}

/// The fastest `--speed`. Device time waits for a late host (`--wait-for-host-ms`), so the watchdog's
/// 500 ms (7.8 ms of wall time at 64) does not bound it; at 64 the host's own work is already most of a
/// babbling run's wall time, and a camera frame's delay costs the alignment 64 times that in device time.
pub const MAX_SPEED: f64 = 64.0;

fn parse_speed(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|k| (1.0..=MAX_SPEED).contains(k))
        .ok_or_else(|| format!("{s:?} is not a speed from 1 to {MAX_SPEED}"))
}

fn parse_probability(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|p| (0.0..=1.0).contains(p))
        .ok_or_else(|| format!("{s:?} is not a probability in [0, 1]"))
}

impl Args {
    /// The emulator configuration these options ask for.
    pub fn config(&self) -> anyhow::Result<EmulatorConfig> {
        let max_id = if self.can_extended {
            0x1FFF_FFFF
        } else {
            0x7FF
        };
        for id in [self.can_rx_id, self.can_tx_id] {
            anyhow::ensure!(
                id <= max_id,
                "CAN identifier {id:#x} does not fit 11 bits; pass --can-extended for 29-bit ones"
            );
        }
        Ok(EmulatorConfig {
            sim: SimConfig {
                flash: self
                    .flash
                    .clone()
                    .map_or(FlashBacking::Memory, FlashBacking::File),
                power_cut_after: self.power_cut_after,
                // With a plant, the plant's thread moves the device's clock (see `plant_loop::run`).
                clock: if self.camera.is_some() || self.plant.is_some() {
                    crate::clock::SimClock::paced(self.speed)
                } else {
                    crate::clock::SimClock::scaled(self.speed)
                },
                provisioning: self.provisioning,
                ..SimConfig::default()
            },
            plant: self
                .plant
                .as_deref()
                .map(crate::plant::PlantConfig::load)
                .transpose()?,
            camera: self.camera.clone(),
            wait_for_host: Duration::from_millis(self.wait_for_host_ms),
            serial_link: self.serial.clone(),
            pwm_log: self.pwm_log.clone(),
            can_link: self.can.clone(),
            can_ids: CanIds {
                host_to_device: self.can_rx_id,
                device_to_host: self.can_tx_id,
                extended: self.can_extended,
            },
            serial_faults: FaultConfig {
                seed: self.fault_seed,
                drop: self.drop_prob,
                flip: self.flip_prob,
                delay: self.delay_prob,
                delay_by: Duration::from_millis(self.delay_ms),
                direction: self.fault_dir,
            },
        })
    }
}

/// The binary's `main`.
pub fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hil-sim: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Starts the emulator, prints `ready`, waits for SIGINT or SIGTERM, shuts down.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = args.config()?;
    if let Some(path) = &args.plant_svg {
        return write_plant_svg(&args, config.plant, path);
    }
    // Blocked before any thread starts, so every thread inherits the mask and sigwait gets them.
    let mut signals = SigSet::empty();
    signals.add(Signal::SIGINT);
    signals.add(Signal::SIGTERM);
    signals
        .thread_block()
        .context("blocking SIGINT and SIGTERM")?;

    let emulator = Emulator::start(config)?;
    emulator
        .announce(&mut std::io::stdout().lock())
        .context("writing the ready block to stdout")?;
    watch_power(&emulator);

    let signal = signals.wait().context("waiting for SIGINT or SIGTERM")?;
    eprintln!("hil-sim: {signal}, shutting down");
    if let Some(path) = &args.fault_report {
        append_line(path, &emulator.fault_summary())
            .with_context(|| format!("appending to the fault report {}", path.display()))?;
    }
    if let Some(path) = &args.flash_report {
        append_line(path, &emulator.flash_summary())
            .with_context(|| format!("appending to the flash report {}", path.display()))?;
    }
    if let Some(path) = &args.clock_report {
        let line = emulator
            .clock_summary()
            .unwrap_or_else(|| "no paced clock (no plant)".into());
        append_line(path, &line)
            .with_context(|| format!("appending to the clock report {}", path.display()))?;
    }
    let flash = emulator.endpoints().flash.clone();
    emulator
        .shutdown()
        .with_context(|| format!("flushing flash file {}", flash.display()))?;
    Ok(())
}

fn append_line(path: &std::path::Path, line: &str) -> std::io::Result<()> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .and_then(|mut f| writeln!(f, "{line}"))
}

fn write_plant_svg(
    args: &Args,
    plant: Option<crate::plant::PlantConfig>,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let pose: [u16; marionette_firmware::CHANNELS] = args
        .pose
        .as_slice()
        .try_into()
        .map_err(|_| anyhow::anyhow!("--pose takes 8 pulse widths, got {}", args.pose.len()))?;
    let config = plant.unwrap_or_else(crate::plant::PlantConfig::default_config);
    let plant = crate::plant::Plant::settled(config, &pose);
    let svg = crate::plant_svg::plant_svg(&plant);
    if path.as_os_str() == "-" {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        return out
            .write_all(svg.as_bytes())
            .and_then(|()| out.flush())
            .context("writing the plant picture to standard output");
    }
    std::fs::write(path, svg)
        .with_context(|| format!("writing the plant picture {}", path.display()))
}

/// Reports a power cut on stdout (an event line) and stderr.
fn watch_power(emulator: &Emulator) {
    let device = emulator.device().clone();
    std::thread::spawn(move || loop {
        std::thread::sleep(Duration::from_millis(10));
        let writes = {
            let dev = crate::device::lock(&device);
            if !dev.power().is_cut() {
                continue;
            }
            dev.firmware().storage().flash().writes()
        };
        eprintln!("hil-sim: power cut during flash write {writes}; the device is silent now");
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{POWER_CUT}");
        let _ = out.flush();
        return;
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use marionette_protocol::can::{DEFAULT_DEVICE_TO_HOST_ID, DEFAULT_HOST_TO_DEVICE_ID};

    #[test]
    fn the_default_can_ids_are_the_protocol_crates() {
        let config = Args::parse_from(["hil-sim"]).config().unwrap();
        assert_eq!(config.can_ids, CanIds::default());
        assert_eq!(
            (config.can_ids.host_to_device, config.can_ids.device_to_host),
            (DEFAULT_HOST_TO_DEVICE_ID, DEFAULT_DEVICE_TO_HOST_ID)
        );
        assert!(config.serial_faults.is_clean());
    }

    #[test]
    fn a_29_bit_id_needs_can_extended() {
        let args = Args::parse_from(["hil-sim", "--can-rx-id", "0x18DA00F1"]);
        let e = args.config().unwrap_err().to_string();
        assert!(
            e.contains("0x18da00f1") && e.contains("--can-extended"),
            "{e}"
        );
        let args = Args::parse_from(["hil-sim", "--can-rx-id", "0x18DA00F1", "--can-extended"]);
        assert!(args.config().unwrap().can_ids.extended);
    }
}
