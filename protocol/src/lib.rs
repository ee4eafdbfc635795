//! The messages and tables shared by the marionette host and firmware.
//!
//! ```text
//!  host                                                          device
//!  Request ──postcard──▶ packet = header ++ body ++ CRC-32 ──┬─ COBS ++ 0x00 ─ serial ─┐
//!                                                            └─ ISO-TP ─ CAN (SLCAN) ──┴─▶ dispatcher
//!  Response ◀──────────────────── same framing back ◀────────────────────────────────────
//! ```
//!
//! * [`message`]: every [`Request`] and [`Response`], versioned by [`PROTOCOL_VERSION`].
//! * [`frame`]: packets, COBS framing and the resynchronising [`FrameDecoder`].
//! * [`auth`], [`signed`]: the device key, HMAC-SHA256 tags, signed requests and sealed replies.
//! * [`table`]: the model table (HMMs read in place by the scorer) and the motor table, uploaded in chunks.
//! * [`once`]: programs played once from the device's RAM (babbling), never written to flash.
//! * [`recall`]: the recall decision (rule, calibrated scores, rejection, margin) both sides compute.
//! * [`can`], [`isotp`], [`slcan`]: CAN frames, ISO 15765-2 segmentation, the Lawicel ASCII codec.
//! * `host` (feature `std`): `Vec`-returning conveniences for the host.
//!
//! `README.md` (below) documents the wire format byte by byte; `tests/golden/vectors.json` pins its bytes.
//!
#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]

pub mod auth;
pub mod can;
pub mod frame;
#[cfg(feature = "std")]
pub mod host;
pub mod isotp;
pub mod message;
pub mod once;
pub mod recall;
pub mod signed;
pub mod slcan;
pub mod table;

pub use frame::{
    decode_packet, encode_frame, encode_packet, Direction, FrameDecoder, FrameError, Header,
};
pub use message::*;

/// Protocol version; a peer with another one gets [`WireError::VersionMismatch`] or [`FrameError::Version`].
pub const PROTOCOL_VERSION: u16 = 3;
/// Largest packet (header + body + CRC) in bytes.
pub const MAX_PACKET: usize = 1024;
/// Largest frame on a byte stream: COBS of the largest packet plus the 0x00 delimiter.
pub const MAX_FRAME: usize = cobs::max_encoding_length(MAX_PACKET) + 1;
/// Largest feature dimension on the wire.
pub const MAX_DIM: usize = 4;
/// Largest number of scores in a [`Ranking`].
pub const MAX_RANKING: usize = 64;
/// Longest concept name in bytes (UTF-8).
pub const MAX_NAME: usize = 16;
/// Longest board name in a [`DeviceInfo`], in bytes (UTF-8).
pub const MAX_BOARD_NAME: usize = 32;
/// Largest data in one [`TableChunk`].
pub const MAX_CHUNK: usize = 512;
/// Servo channels of a marionette.
pub const CHANNELS: usize = 8;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32/ISO-HDLC, the one zlib's `crc32` and Python's `zlib.crc32` compute.
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC32.checksum(bytes)
}

/// An incremental [`crc32`], for tables read in pieces.
pub fn crc32_digest() -> crc::Digest<'static, u32> {
    CRC32.digest()
}
