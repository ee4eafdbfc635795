//! The marionette controller firmware library (no_std, no alloc).
//!
//! Filled by the device-side issue: dispatcher, streaming scorer, player, storage and HAL traits.
#![no_std]
#![deny(missing_docs)]
