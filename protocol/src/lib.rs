//! The messages and tables shared by the marionette host and firmware.
//!
//! Filled by the device-side issue: message types, table formats, COBS + CRC framing, ISO-TP and SLCAN.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
