//! The marionette controller firmware library (no_std, no alloc).
//!
//! ```text
//!  Link bytes ─▶ SerialPort (COBS frames) ─┐
//!  CAN frames ─▶ CanPort (ISO-TP) ─────────┴▶ Device::handle_packet ─▶ dispatch
//!                                                 ├─ Scorer   (forward state per model, tables read in place)
//!                                                 ├─ Player   (8 servos, 50 Hz, limits, watchdog) ─▶ Pwm
//!                                                 └─ Storage  (A/B slots per table kind) ─▶ Flash
//! ```
//!
//! Everything is generic over the HAL traits in [`hal`]: a board implements them over its peripherals,
//! `hil-sim` over emulated ones. [`fake_flash::Nor`] is the NOR flash with power-cut injection that tests
//! ([`fake_flash::FakeNor`]) and `hil-sim` both run on.
//! `README.md` (below) states the RAM and flash footprint.
//!
#![doc = include_str!("../README.md")]
#![no_std]
#![deny(missing_docs)]

mod arrays;
mod banded;
pub mod can;
mod chain;
pub mod device;
pub mod fake_flash;
pub mod forward;
pub mod gate;
pub mod hal;
mod kernels;
pub mod keystore;
mod layout;
pub mod log_add;
pub mod math;
pub mod player;
mod reply_cache;
pub mod scorer;
pub mod scratch;
pub mod serial;
pub mod storage;

pub use can::CanPort;
pub use device::{BootError, Device};
pub use hal::{Clock, Flash, FlashError, Link, Pwm};
pub use marionette_protocol as protocol;
pub use marionette_protocol::table::{MAX_MODELS, MAX_PROGRAMS, MAX_STATES};
pub use marionette_protocol::{BestGuess, CHANNELS, MAX_DIM};
pub use player::{ChannelLimits, InvalidPlayerConfig, Player, PlayerConfig, PlayerState};
pub use scorer::{forward_step, score_sequence, Forward, Scorer};
pub use serial::SerialPort;
pub use storage::{Slot, Storage, StorageLayout, TableSlots};

/// Firmware version, reported in the hello reply.
pub const FIRMWARE_VERSION: (u8, u8, u8) = (0, 1, 0);

// The capacities the issue asks for; checked at compile time.
const _: () = assert!(MAX_MODELS >= 64 && MAX_STATES >= 16 && MAX_DIM >= 4 && CHANNELS == 8);
