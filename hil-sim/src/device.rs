//! The emulated controller: the real firmware [`Device`] over the emulated flash, PWM and clock.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};

use marionette_firmware::protocol::{ClockSource, DeviceInfo, StorageKind};
use marionette_firmware::{Device, PlayerConfig, StorageLayout};

use crate::clock::SimClock;
use crate::flash::{FlashFileError, Power, SimFlash};
use crate::pace::Heard;
use crate::pwm::RecordingPwm;
use marionette_firmware::Clock;

/// The firmware as `hil-sim` runs it.
pub type Firmware = Device<SimFlash, RecordingPwm, SimClock>;

/// Where the flash keeps its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FlashBacking {
    /// RAM only: gone when the device is dropped.
    Memory,
    /// A file, created erased when missing, so that tables survive a restart.
    File(PathBuf),
}

/// How to build an emulated device.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Flash backing.
    pub flash: FlashBacking,
    /// Cut power during flash write `n + 1`, erases and programs alike (fault injection; see
    /// [`marionette_firmware::fake_flash`]).
    pub power_cut_after: Option<usize>,
    /// The device's clock.
    pub clock: SimClock,
    /// Table slots; the default is the real device's, so the hello reply matches the golden vector.
    pub layout: StorageLayout,
    /// Servo limits.
    pub player: PlayerConfig,
    /// Boot in the provisioning state, as a board whose provisioning input is held at boot.
    pub provisioning: bool,
}

impl Default for SimConfig {
    /// In-memory flash, real-time clock, the device's default layout and player, no faults.
    fn default() -> Self {
        Self {
            flash: FlashBacking::Memory,
            power_cut_after: None,
            clock: SimClock::real(),
            layout: StorageLayout::DEFAULT,
            player: PlayerConfig::DEFAULT,
            provisioning: false,
        }
    }
}

/// Why the emulated device could not boot.
#[derive(Debug, thiserror::Error)]
pub enum BootError {
    /// The flash file is unusable.
    #[error(transparent)]
    Flash(#[from] FlashFileError),
    /// The slot layout does not fit the flash, or the servo limits contradict themselves.
    #[error("{0}")]
    Firmware(marionette_firmware::BootError),
}

/// What the emulated controller reports as `DeviceInfo`: itself, on the host's clock; it serves CAN
/// through its SLCAN adapter.
fn info(storage: StorageKind, provisioning: bool) -> DeviceInfo {
    DeviceInfo {
        board: "hil-sim".try_into().unwrap_or_default(),
        core_hz: 0,
        clock: ClockSource::Host,
        storage,
        can: true,
        provisioning,
    }
}

/// A booted emulated controller.
pub struct SimDevice {
    firmware: Firmware,
    power: Power,
    pwm: RecordingPwm,
    clock: SimClock,
    heard: Heard,
}

/// A device shared by the link threads.
pub type SharedDevice = Arc<Mutex<SimDevice>>;

impl SimDevice {
    /// Powers up: opens the flash, mounts the newest valid table slots, puts the servos at rest.
    pub fn boot(config: &SimConfig) -> Result<Self, BootError> {
        let capacity = config.layout.end();
        let flash = match &config.flash {
            FlashBacking::Memory => SimFlash::in_memory(capacity),
            FlashBacking::File(path) => SimFlash::open(path, capacity)?,
        };
        let mut device = Self::boot_on(flash, config)?;
        let storage = match &config.flash {
            FlashBacking::Memory => StorageKind::Volatile,
            FlashBacking::File(_) => StorageKind::File,
        };
        device.firmware.set_info(info(storage, config.provisioning));
        Ok(device)
    }

    /// Powers up on a given flash (`config.flash` is ignored).
    pub fn boot_on(mut flash: SimFlash, config: &SimConfig) -> Result<Self, BootError> {
        if let Some(n) = config.power_cut_after {
            flash.cut_power_after(n);
        }
        let power = flash.power();
        let clock = config.clock.clone();
        let pwm = RecordingPwm::new(clock.clone());
        let mut firmware = Device::new(
            flash,
            pwm.clone(),
            clock.clone(),
            config.layout,
            config.player,
        )
        .map_err(BootError::Firmware)?;
        firmware.set_info(info(StorageKind::File, config.provisioning));
        firmware.set_provisioning(config.provisioning);
        let heard = Heard {
            device_us: clock.now_us(),
            wall: std::time::Instant::now(),
        };
        Ok(Self {
            firmware,
            power,
            pwm,
            clock,
            heard,
        })
    }

    /// Boots and wraps the device for sharing between links.
    pub fn boot_shared(config: &SimConfig) -> Result<SharedDevice, BootError> {
        Ok(Arc::new(Mutex::new(Self::boot(config)?)))
    }

    /// The firmware.
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }

    /// The firmware, to hand it packets.
    pub fn firmware_mut(&mut self) -> &mut Firmware {
        &mut self.firmware
    }

    /// The power flag: once cut, the links fall silent.
    pub fn power(&self) -> &Power {
        &self.power
    }

    /// The recorded servo outputs (clones share the log).
    pub fn pwm(&self) -> &RecordingPwm {
        &self.pwm
    }

    /// The device's clock (clones share the time).
    pub fn clock(&self) -> &SimClock {
        &self.clock
    }

    /// The host's bytes reached a link now (before the injected faults): see [`crate::pace`].
    pub fn heard_host(&mut self) {
        self.heard = Heard {
            device_us: self.clock.now_us(),
            wall: std::time::Instant::now(),
        };
    }

    /// When the host was last heard on a link (boot, before it ever was).
    pub fn heard(&self) -> Heard {
        self.heard
    }

    /// Makes the flash file durable; call before exiting.
    pub fn flush(&mut self) -> Result<(), FlashFileError> {
        self.firmware.storage_mut().flash_mut().flush()
    }

    /// Power off and on again with the same flash (power restored, `config.flash` ignored): boot mounts the
    /// newest valid slots and the key store as a real reboot would.
    pub fn reboot(self, config: &SimConfig) -> Result<Self, BootError> {
        let mut flash = self.into_flash();
        flash.restore_power();
        Self::boot_on(flash, config)
    }

    /// Shuts down and gives the flash back (boot a new device on it to emulate a reboot).
    pub fn into_flash(self) -> SimFlash {
        self.firmware.into_parts().0
    }
}

/// Locks a shared device; a panicked link thread does not take the device down with it.
pub fn lock(device: &SharedDevice) -> MutexGuard<'_, SimDevice> {
    device.lock().unwrap_or_else(|e| e.into_inner())
}
