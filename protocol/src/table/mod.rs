//! Table formats: the model table and the motor table, little-endian, read in place.
//!
//! Both tables start with the same 24-byte header (`magic, version, count, sequence, recall rule, flags`,
//! reserved bytes), then `count × offset (u32)`; each offset points (from the table's first byte) at one
//! fixed-layout record. Both end in the trailer `MTAG ++ tag` ([`seal`]). The device reads records straight
//! from flash, so the layout has no padding rules beyond "every field is little-endian". Layouts are in
//! `README.md`.

mod build;
#[cfg(feature = "std")]
mod example;
mod model;
mod motor;

pub use build::{
    model_record_len, motor_record_len, seal, write_model_table, write_motor_table, ModelSpec,
    ProgramSpec, TableOptions, Timing, LOG_ZERO,
};
#[cfg(feature = "std")]
pub use build::{
    model_table, model_table_with, motor_table, motor_table_with, precision_factor, table_chunks,
};
#[cfg(feature = "std")]
pub use example::example_model_table;
pub use model::{transition_band, ModelTable, ModelView, DENSE_BAND, FLAG_REJECT};
pub use model::{MODEL_MAGIC, MODEL_RECORD_HEADER, MODEL_TABLE_VERSION};
pub use motor::MOTOR_TABLE_VERSION;
pub use motor::{MotorProgram, MotorTable, MAX_SEGMENT_MS, MOTOR_MAGIC, MOTOR_RECORD_HEADER};

use serde::{Deserialize, Serialize};

use crate::auth::{Authenticator, TABLE_TAG_LEN};

/// Bytes of the common header before the record offsets.
pub const TABLE_HEADER: usize = 24;
/// First bytes of the trailer.
pub const TRAILER_MAGIC: [u8; 4] = *b"MTAG";
/// Bytes of the trailer: its magic and the table's tag.
pub const TRAILER_LEN: usize = 4 + TABLE_TAG_LEN;

/// Largest number of models in a model table.
pub const MAX_MODELS: usize = 64;
/// Largest number of states per model.
pub const MAX_STATES: usize = 16;
/// Largest number of motor programs in a motor table.
pub const MAX_PROGRAMS: usize = 64;
/// Largest number of keyframes per motor program.
pub const MAX_KEYFRAMES: usize = 4096;
/// Pulse widths allowed in a motor table, in microseconds (the player clamps further per channel).
pub const PULSE_RANGE_US: (u16, u16) = (500, 2500);

/// What is wrong with a table. Serialisable, so the device can say it in an error reply.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableError {
    /// The first four bytes are not the table's magic.
    BadMagic,
    /// A format version this side does not know.
    UnknownVersion(u16),
    /// The table ends before `needed` bytes.
    Truncated {
        /// Bytes needed.
        needed: u32,
        /// Bytes present.
        len: u32,
    },
    /// More records than allowed.
    TooMany {
        /// Records in the table.
        count: u16,
        /// Limit.
        max: u16,
    },
    /// Record `index` has a field out of range (states, dimension, kind, name length, frame rate...).
    BadField {
        /// Record index.
        index: u16,
    },
    /// Record `index` has a NaN or infinite value, or a probability outside [0, 1].
    BadNumber {
        /// Record index.
        index: u16,
    },
    /// Record `index`'s transition rows or initial probabilities do not sum to 1, or its linear
    /// transitions disagree with its log transitions.
    BadProbabilities {
        /// Record index.
        index: u16,
    },
    /// Record `index`'s Cholesky diagonal is not positive, or its log normaliser disagrees with it.
    BadFactor {
        /// Record index.
        index: u16,
    },
    /// Record `index` repeats an id (model id, or concept id in a motor table).
    Duplicate {
        /// Record index.
        index: u16,
    },
    /// Models of different dimensions in one table.
    MixedDims,
    /// The table header's byte at `offset` is out of range: sequence 0, an unknown recall rule or flag, a
    /// reserved byte that is not zero.
    BadHeader {
        /// Offset of the byte (the first of its field) in the table.
        offset: u8,
    },
    /// The table does not end in the trailer `MTAG ++ tag`.
    NoTrailer,
    /// Record `index`'s band is not the one its transitions have.
    BadBand {
        /// Record index.
        index: u16,
        /// Band in the record.
        band: u8,
        /// Band of its transitions.
        expected: u8,
    },
}

impl core::fmt::Display for TableError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadMagic => write!(f, "bad magic"),
            Self::UnknownVersion(v) => write!(f, "unknown table format version {v}"),
            Self::Truncated { needed, len } => write!(f, "needs {needed} bytes, has {len}"),
            Self::TooMany { count, max } => write!(f, "{count} records, at most {max}"),
            Self::BadField { index } => write!(f, "record {index}: a field is out of range"),
            Self::BadNumber { index } => write!(
                f,
                "record {index}: NaN, infinity or probability outside [0, 1]"
            ),
            Self::BadProbabilities { index } => {
                write!(f, "record {index}: probabilities inconsistent")
            }
            Self::BadFactor { index } => {
                write!(f, "record {index}: Cholesky factor or normaliser invalid")
            }
            Self::Duplicate { index } => write!(f, "record {index}: duplicate id"),
            Self::MixedDims => write!(f, "models of different dimensions"),
            Self::BadHeader { offset } => {
                write!(f, "table header byte {offset} is out of range")
            }
            Self::NoTrailer => write!(f, "the table does not end in its MTAG trailer"),
            Self::BadBand {
                index,
                band,
                expected,
            } => write!(
                f,
                "record {index}: band {band}, but its transitions have band {expected}"
            ),
        }
    }
}

/// So that the host's errors can carry a table error as their cause (`core::error::Error` is no_std).
impl core::error::Error for TableError {}

/// A little-endian array of f32 inside table bytes.
#[derive(Debug, Clone, Copy)]
pub struct F32s<'a>(&'a [u8]);

impl<'a> F32s<'a> {
    /// Number of values.
    pub fn len(&self) -> usize {
        self.0.len() / 4
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Value `i`, or NaN past the end (never panics; validated tables are never read past the end).
    #[inline(always)]
    pub fn get(&self, i: usize) -> f32 {
        match self.0.get(4 * i..4 * i + 4) {
            Some(b) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            None => f32::NAN,
        }
    }

    /// The values in order.
    #[inline(always)]
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        self.0
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// The values as a plain slice, when the bytes are 4-byte aligned on a little-endian target (always the
    /// case for tables in a device's flash slot); `None` otherwise.
    #[inline(always)]
    pub fn as_slice(&self) -> Option<&'a [f32]> {
        if cfg!(target_endian = "little") {
            bytemuck::try_cast_slice(self.0).ok()
        } else {
            None
        }
    }

    /// Values `from..from + n`, clipped to the array.
    #[inline(always)]
    pub fn slice(&self, from: usize, n: usize) -> F32s<'a> {
        let start = (4 * from).min(self.0.len());
        let end = (4 * (from + n)).min(self.0.len());
        F32s(&self.0[start..end])
    }
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes([
        *b.get(at)?,
        *b.get(at + 1)?,
        *b.get(at + 2)?,
        *b.get(at + 3)?,
    ]))
}

/// The common header of a table, as [`open_header`] read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Head {
    pub count: u16,
    pub sequence: u32,
    pub rule: u8,
    pub flags: u8,
}

/// Reads and checks the common table header and the trailer's presence; `rules` and `flags` are the
/// largest rule byte and the flag bits this kind of table allows.
fn open_header(
    bytes: &[u8],
    magic: &[u8; 4],
    version: u16,
    max: usize,
    rules: u8,
    flags: u8,
) -> Result<Head, TableError> {
    let truncated = |needed: usize| TableError::Truncated {
        needed: needed as u32,
        len: bytes.len() as u32,
    };
    if bytes.len() < 8 {
        return Err(truncated(8));
    }
    if &bytes[..4] != magic {
        return Err(TableError::BadMagic);
    }
    let v = u16_at(bytes, 4).unwrap_or(0);
    if v != version {
        return Err(TableError::UnknownVersion(v));
    }
    if bytes.len() < TABLE_HEADER {
        return Err(truncated(TABLE_HEADER));
    }
    let count = u16_at(bytes, 6).unwrap_or(0);
    if count as usize > max {
        return Err(TableError::TooMany {
            count,
            max: max as u16,
        });
    }
    let head = Head {
        count,
        sequence: u32_at(bytes, 8).unwrap_or(0),
        rule: bytes[12],
        flags: bytes[13],
    };
    let bad = |offset| Err(TableError::BadHeader { offset });
    if head.sequence == 0 {
        return bad(8);
    }
    if head.rule > rules {
        return bad(12);
    }
    if head.flags & !flags != 0 {
        return bad(13);
    }
    if let Some(at) = bytes[14..TABLE_HEADER].iter().position(|&b| b != 0) {
        return bad(14 + at as u8);
    }
    let index_end = TABLE_HEADER + 4 * count as usize;
    if bytes.len() < index_end + TRAILER_LEN {
        return Err(truncated(index_end + TRAILER_LEN));
    }
    let trailer = bytes.len() - TRAILER_LEN;
    if bytes[trailer..trailer + 4] != TRAILER_MAGIC {
        return Err(TableError::NoTrailer);
    }
    Ok(head)
}

/// The table's bytes without the trailer, where the records live (a table [`open_header`] accepted).
fn records_of(bytes: &[u8]) -> &[u8] {
    &bytes[..bytes.len().saturating_sub(TRAILER_LEN)]
}

/// The sequence number of a table (bytes 8..12), as the host chose it; `None` when too short.
pub fn sequence_of(bytes: &[u8]) -> Option<u32> {
    u32_at(bytes, 8)
}

/// The tag in a table's trailer; `None` when the table is shorter than a header and trailer.
pub fn tag_of(bytes: &[u8]) -> Option<&[u8; TABLE_TAG_LEN]> {
    let at = bytes.len().checked_sub(TABLE_TAG_LEN)?;
    if bytes.len() < TABLE_HEADER + TRAILER_LEN {
        return None;
    }
    bytes[at..].try_into().ok()
}

/// True when the table's trailer holds the tag of the key behind `auth`: HMAC-SHA256 over the table's
/// domain and every byte before the tag (constant time).
pub fn verify_tag(bytes: &[u8], auth: &Authenticator) -> bool {
    match tag_of(bytes) {
        Some(tag) => auth.verify_table(&bytes[..bytes.len() - TABLE_TAG_LEN], tag),
        None => false,
    }
}

/// The record `i` of a table whose index has been checked by [`open_header`], `len` bytes long.
fn record(
    bytes: &[u8],
    i: usize,
    header_len: usize,
    len_of: impl Fn(&[u8]) -> usize,
) -> Option<&[u8]> {
    let off = u32_at(bytes, TABLE_HEADER + 4 * i)? as usize;
    let head = bytes.get(off..off.checked_add(header_len)?)?;
    let len = len_of(head);
    bytes.get(off..off.checked_add(len)?)
}
