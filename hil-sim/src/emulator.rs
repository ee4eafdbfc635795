//! The whole emulator in one value: the device, its serial pty, its SLCAN pty and the link threads.
//! The `hil-sim` binary is this plus argument parsing and signals; tests may run it in-process too.

use std::io::{self, Write};
use std::path::PathBuf;

use marionette_link::Ready;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use marionette_protocol::can::CanIds;

use crate::can_adapter::SlcanAdapter;
use crate::device::{lock, BootError, FlashBacking, SharedDevice, SimConfig, SimDevice};
use crate::faults::FaultConfig;
use crate::flash::FlashFileError;
use crate::pty::{Pty, PtyError};
use crate::pwm::PwmLogWriter;
use crate::serial::SerialRunner;

/// How often the PWM log file is appended to.
pub const PWM_LOG_PERIOD: std::time::Duration = std::time::Duration::from_millis(50);

/// Where a running emulator can be reached: what its `ready` block says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoints {
    /// The serial port (COBS frames): the symbolic link if one was asked for, else `/dev/pts/N`.
    pub serial: PathBuf,
    /// The SLCAN adapter's port.
    pub can: PathBuf,
    /// The flash file.
    pub flash: PathBuf,
}

impl Endpoints {
    /// The `ready` block: `serial`, `can` and `flash`, in the order `marionette_link::hil_sim` reads them.
    pub fn ready(&self) -> Ready {
        Ready::new([
            ("serial", &self.serial),
            ("can", &self.can),
            ("flash", &self.flash),
        ])
    }
}

/// What to start.
#[derive(Debug, Clone, Default)]
pub struct EmulatorConfig {
    /// The device. `FlashBacking::Memory` here means a temporary flash file, deleted at shutdown.
    pub sim: SimConfig,
    /// Make this path a symbolic link to the serial pty.
    pub serial_link: Option<PathBuf>,
    /// Make this path a symbolic link to the SLCAN pty.
    pub can_link: Option<PathBuf>,
    /// CAN identifiers of the controller.
    pub can_ids: CanIds,
    /// Faults on the serial link.
    pub serial_faults: FaultConfig,
    /// Append every PWM change to this file (`t_us channel pulse_us` lines).
    pub pwm_log: Option<PathBuf>,
    /// Run this plant, driven by the PWM outputs (it runs when `camera` is set; default geometry then).
    pub plant: Option<crate::plant::PlantConfig>,
    /// Make this path a Unix socket streaming the camera's frames (`t_ms x y` lines).
    pub camera: Option<PathBuf>,
    /// With a paced clock: how long device time waits for a host gone quiet while a program plays, per
    /// silence ([`crate::pace`]; zero, the default here: never, as a real device).
    pub wait_for_host: std::time::Duration,
}

/// Why the emulator could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The device did not boot.
    #[error(transparent)]
    Boot(#[from] BootError),
    /// A pty could not be made.
    #[error(transparent)]
    Pty(#[from] PtyError),
    /// The temporary flash file could not be made.
    #[error("cannot make a temporary flash file")]
    TempFlash(#[source] io::Error),
    /// The PWM log file could not be created.
    #[error("cannot create the PWM log {path}")]
    PwmLog {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// The camera socket could not be made.
    #[error("cannot serve the camera socket {path}")]
    Camera {
        /// The socket path.
        path: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// A link thread could not be started.
    #[error("cannot start the {0} link thread")]
    Thread(&'static str, #[source] io::Error),
}

/// A running emulator. Dropping it stops the links and flushes the flash.
pub struct Emulator {
    device: SharedDevice,
    stop: Arc<AtomicBool>,
    threads: Vec<(&'static str, JoinHandle<io::Result<()>>)>,
    endpoints: Endpoints,
    plant: Option<crate::plant_loop::SharedPlant>,
    serial_faults: [Arc<crate::faults::FaultCounts>; 2],
    pace: Arc<crate::pace::PaceStats>,
    speed: Option<f64>,
    _temp_flash: Option<tempfile::TempPath>,
}

impl Emulator {
    /// Boots the device, opens both ptys (making the asked-for links) and starts serving them.
    pub fn start(config: EmulatorConfig) -> Result<Self, StartError> {
        let mut sim = config.sim.clone();
        let (flash_path, temp_flash) = match &sim.flash {
            FlashBacking::File(path) => (path.clone(), None),
            FlashBacking::Memory => {
                let temp = tempfile::Builder::new()
                    .prefix("hil-sim-flash-")
                    .suffix(".bin")
                    .tempfile()
                    .map_err(StartError::TempFlash)?
                    .into_temp_path();
                (temp.to_path_buf(), Some(temp))
            }
        };
        sim.flash = FlashBacking::File(flash_path.clone());
        let device = SimDevice::boot_shared(&sim)?;
        let serial = Pty::open(config.serial_link.as_deref())?;
        let can = Pty::open(config.can_link.as_deref())?;
        let endpoints = Endpoints {
            serial: serial.path().to_owned(),
            can: can.path().to_owned(),
            flash: flash_path,
        };
        let mut runner = SerialRunner::new(config.serial_faults);
        let mut emulator = Self {
            device,
            stop: Arc::default(),
            threads: Vec::new(),
            endpoints,
            plant: None,
            serial_faults: runner.fault_counts(),
            pace: Arc::default(),
            speed: None,
            _temp_flash: temp_flash,
        };
        emulator.spawn("serial", serial, move |dev, io, stop| {
            runner.serve(dev, io, stop)
        })?;
        let mut adapter = SlcanAdapter::new(config.can_ids);
        emulator.spawn("can", can, move |dev, io, stop| {
            adapter.serve(dev, io, stop)
        })?;
        if let Some(path) = &config.pwm_log {
            emulator.log_pwm(path)?;
        }
        // A paced clock moves only with the plant's thread.
        if config.plant.is_some() || config.camera.is_some() || config.sim.clock.pace().is_some() {
            let plant = config
                .plant
                .clone()
                .unwrap_or_else(crate::plant::PlantConfig::default_config);
            emulator.run_plant(
                plant,
                config.camera.as_deref(),
                config.sim.clock.clone(),
                config.wait_for_host,
            )?;
        }
        Ok(emulator)
    }

    fn run_plant(
        &mut self,
        config: crate::plant::PlantConfig,
        camera: Option<&std::path::Path>,
        clock: crate::clock::SimClock,
        wait_for_host: std::time::Duration,
    ) -> Result<(), StartError> {
        use crate::plant_loop::{self, CameraSocket};
        let socket = camera
            .map(|path| {
                CameraSocket::bind(path).map_err(|source| StartError::Camera {
                    path: path.to_owned(),
                    source,
                })
            })
            .transpose()?;
        let device = self.device.clone();
        let plant = Arc::new(std::sync::Mutex::new(crate::plant::Plant::new(config)));
        self.plant = Some(plant.clone());
        let stop = self.stop.clone();
        let stats = self.pace.clone();
        self.speed = clock.pace();
        let handle = std::thread::Builder::new()
            .name("hil-sim-plant".into())
            .spawn(move || {
                plant_loop::run(plant, device, socket, clock, stop, wait_for_host, stats);
                Ok(())
            })
            .map_err(|e| StartError::Thread("plant", e))?;
        self.threads.push(("plant", handle));
        Ok(())
    }

    /// The plant, when one runs.
    pub fn plant(&self) -> Option<&crate::plant_loop::SharedPlant> {
        self.plant.as_ref()
    }

    fn log_pwm(&mut self, path: &std::path::Path) -> Result<(), StartError> {
        let pwm = lock(&self.device).pwm().clone();
        let mut writer = PwmLogWriter::create(pwm, path).map_err(|source| StartError::PwmLog {
            path: path.to_owned(),
            source,
        })?;
        let stop = self.stop.clone();
        let handle = std::thread::Builder::new()
            .name("hil-sim-pwm-log".into())
            .spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    std::thread::sleep(PWM_LOG_PERIOD);
                    writer.drain()?;
                }
                writer.drain()
            })
            .map_err(|e| StartError::Thread("pwm-log", e))?;
        self.threads.push(("pwm-log", handle));
        Ok(())
    }

    fn spawn(
        &mut self,
        name: &'static str,
        mut pty: Pty,
        mut serve: impl FnMut(&SharedDevice, &mut Pty, &AtomicBool) -> io::Result<()> + Send + 'static,
    ) -> Result<(), StartError> {
        let (device, stop) = (self.device.clone(), self.stop.clone());
        let handle = std::thread::Builder::new()
            .name(format!("hil-sim-{name}"))
            .spawn(move || {
                let r = serve(&device, &mut pty, &stop);
                if let Err(e) = &r {
                    eprintln!("hil-sim: {name} link on {}: {e}", pty.path().display());
                }
                r
            })
            .map_err(|e| StartError::Thread(name, e))?;
        self.threads.push((name, handle));
        Ok(())
    }

    /// Where to reach it.
    pub fn endpoints(&self) -> &Endpoints {
        &self.endpoints
    }

    /// The device (lock it with [`crate::device::lock`]).
    pub fn device(&self) -> &SharedDevice {
        &self.device
    }

    /// True once the emulated flash has cut power.
    pub fn power_is_cut(&self) -> bool {
        lock(&self.device).power().is_cut()
    }

    /// Writes the `ready` block (see [`Endpoints::ready`]) and flushes.
    pub fn announce(&self, out: &mut impl Write) -> io::Result<()> {
        self.endpoints.ready().write(out)
    }

    /// What the serial link's faults did so far: `to-device bytes=.. dropped=.. flipped=.. delayed=..
    /// to-host ...`.
    pub fn fault_summary(&self) -> String {
        format!(
            "to-device {} to-host {}",
            self.serial_faults[0].summary(),
            self.serial_faults[1].summary()
        )
    }

    /// The flash's wear since the emulator started: `sectors_erased=N programs=M`.
    pub fn flash_summary(&self) -> String {
        lock(&self.device)
            .firmware()
            .storage()
            .flash()
            .wear()
            .to_string()
    }

    /// What the plant's thread measured of the paced clock (`speed=K device_s=.. wall_s=..
    /// run_speed=.. plant_cpu_s=.. ...`, see [`crate::pace::PaceStats::summary`]); `None` without one.
    pub fn clock_summary(&self) -> Option<String> {
        self.speed.map(|k| self.pace.summary(k))
    }

    /// Stops the links (removing the symbolic links) and flushes the flash file.
    pub fn shutdown(mut self) -> Result<(), FlashFileError> {
        self.stop_links();
        lock(&self.device).flush()
    }

    fn stop_links(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for (_, handle) in self.threads.drain(..) {
            let _ = handle.join();
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop_links();
        let _ = lock(&self.device).flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ready_block_reads_back_with_the_launchers_names() {
        let endpoints = Endpoints {
            serial: "/tmp/a b/serial".into(),
            can: "/dev/pts/7".into(),
            flash: "/tmp/flash.bin".into(),
        };
        let mut out = Vec::new();
        endpoints.ready().write(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out.clone()).unwrap(),
            "ready\nserial /tmp/a b/serial\ncan /dev/pts/7\nflash /tmp/flash.bin\n"
        );
        let read = Ready::read_from(&out[..], &marionette_link::hil_sim::ENDPOINTS).unwrap();
        assert_eq!(read, endpoints.ready());
    }
}
