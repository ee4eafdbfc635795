#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod camera;
pub mod can_adapter;
pub mod cli;
pub mod clock;
pub mod device;
pub mod emulator;
pub mod faults;
pub mod flash;
pub mod geometry;
pub mod in_process;
pub mod pace;
pub mod plant;
pub mod plant_loop;
pub mod plant_svg;
pub mod port;
pub mod pty;
pub mod pwm;
pub mod serial;

pub use clock::SimClock;
pub use device::{lock, BootError, Firmware, FlashBacking, SharedDevice, SimConfig, SimDevice};
pub use emulator::{Emulator, EmulatorConfig, Endpoints, StartError};
pub use faults::{FaultConfig, FaultDirection};
pub use flash::{Power, SimFlash};
pub use in_process::InProcessSim;
pub use plant::{Plant, PlantConfig};
pub use port::{duplex, BytePort, MemoryPort};
pub use pwm::{PwmEvent, PwmLog, RecordingPwm};
