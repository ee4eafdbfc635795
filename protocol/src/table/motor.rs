//! The motor table: per concept, keyframes of 8 servo pulse widths, each with the time to the next.

use super::{open_header, record, records_of, u16_at, u32_at, TableError, TABLE_HEADER};
use super::{MAX_KEYFRAMES, MAX_PROGRAMS, PULSE_RANGE_US};
use crate::CHANNELS;

/// First bytes of a motor table.
pub const MOTOR_MAGIC: [u8; 4] = *b"MMOT";
/// Motor table format version.
pub const MOTOR_TABLE_VERSION: u16 = 2;
/// Longest time between two keyframes, in milliseconds.
pub const MAX_SEGMENT_MS: u16 = 60_000;
/// Bytes of a motor record before its keyframes.
pub const MOTOR_RECORD_HEADER: usize = 8;

/// A motor table over bytes.
#[derive(Debug, Clone, Copy)]
pub struct MotorTable<'a> {
    bytes: &'a [u8],
    count: u16,
    sequence: u32,
}

/// One concept's motion: keyframes of [`CHANNELS`] pulse widths (µs), and per keyframe the time to the next
/// one (the last one's: how long the final pose is held before the program ends).
#[derive(Debug, Clone, Copy)]
pub struct MotorProgram<'a> {
    /// The concept.
    pub concept_id: u16,
    durations: &'a [u8],
    keyframes: &'a [u8],
}

/// Bytes of the durations of `keyframes` keyframes, zero-padded to 4.
const fn durations_len(keyframes: usize) -> usize {
    (2 * keyframes).div_ceil(4) * 4
}

pub(crate) const fn record_len(keyframes: usize) -> usize {
    MOTOR_RECORD_HEADER + durations_len(keyframes) + keyframes * CHANNELS * 2
}

fn len_of(head: &[u8]) -> usize {
    record_len(u16::from_le_bytes([head[2], head[3]]) as usize)
}

impl<'a> MotorProgram<'a> {
    /// A program over `durations` (2 bytes per keyframe, little-endian) and `keyframes` (16 bytes per
    /// keyframe), laid out as in a record (a RAM copy, for programs played once); `None` when the lengths
    /// do not agree or there is no keyframe.
    pub fn from_parts(concept_id: u16, durations: &'a [u8], keyframes: &'a [u8]) -> Option<Self> {
        let n = keyframes.len() / (2 * CHANNELS);
        if n == 0 || !keyframes.len().is_multiple_of(2 * CHANNELS) || durations.len() < 2 * n {
            return None;
        }
        Some(Self {
            concept_id,
            durations,
            keyframes,
        })
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.keyframes.len() / (2 * CHANNELS)
    }

    /// True when there is no keyframe.
    pub fn is_empty(&self) -> bool {
        self.keyframes.is_empty()
    }

    /// Keyframe `k` (clamped to the last one); all zeros for an empty program.
    pub fn keyframe(&self, k: usize) -> [u16; CHANNELS] {
        let mut out = [0; CHANNELS];
        let last = self.len().saturating_sub(1);
        let base = 2 * CHANNELS * k.min(last);
        for (c, o) in out.iter_mut().enumerate() {
            *o = u16_at(self.keyframes, base + 2 * c).unwrap_or(0);
        }
        out
    }

    /// Milliseconds from keyframe `k` to keyframe `k + 1` (for the last one: how long its pose is held);
    /// 0 past the end.
    pub fn segment_ms(&self, k: usize) -> u16 {
        if k < self.len() {
            u16_at(self.durations, 2 * k).unwrap_or(0)
        } else {
            0
        }
    }

    /// The durations in keyframe order.
    pub fn durations(&self) -> impl Iterator<Item = u16> + 'a {
        let (d, n) = (self.durations, self.len());
        (0..n).map(move |k| u16_at(d, 2 * k).unwrap_or(0))
    }

    /// Duration of the program in milliseconds: every segment, and the final hold.
    pub fn duration_ms(&self) -> u32 {
        self.durations().map(u32::from).sum()
    }

    /// Where the program is `elapsed_ms` after it started: the keyframe `k` it left last and the
    /// milliseconds since (less than `segment_ms(k)`); `None` once the program is over.
    pub fn position(&self, elapsed_ms: u32) -> Option<(usize, u32)> {
        let mut start = 0u32;
        for (k, d) in self.durations().enumerate() {
            let end = start + d as u32;
            if elapsed_ms < end {
                return Some((k, elapsed_ms - start));
            }
            start = end;
        }
        None
    }
}

impl<'a> MotorTable<'a> {
    /// Opens a table after checking its header and index only.
    pub fn open(bytes: &'a [u8]) -> Result<Self, TableError> {
        let head = open_header(bytes, &MOTOR_MAGIC, MOTOR_TABLE_VERSION, MAX_PROGRAMS, 0, 0)?;
        Ok(Self {
            bytes,
            count: head.count,
            sequence: head.sequence,
        })
    }

    /// The table's sequence number, chosen by the host (larger is newer).
    pub fn sequence(&self) -> u32 {
        self.sequence
    }

    /// Opens and fully validates a table.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, TableError> {
        let table = Self::open(bytes)?;
        table.validate()?;
        Ok(table)
    }

    /// Number of programs.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// True when the table holds no program.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Program `i`, or `None` when out of bounds or out of range.
    pub fn program(&self, i: usize) -> Option<MotorProgram<'a>> {
        if i >= self.len() {
            return None;
        }
        let r = record(records_of(self.bytes), i, MOTOR_RECORD_HEADER, len_of)?;
        let n = u16_at(r, 2)? as usize;
        if !(1..=MAX_KEYFRAMES).contains(&n) {
            return None;
        }
        let (durations, keyframes) = r[MOTOR_RECORD_HEADER..].split_at_checked(durations_len(n))?;
        Some(MotorProgram {
            concept_id: u16_at(r, 0)?,
            durations,
            keyframes,
        })
    }

    /// The program of `concept_id`, if any.
    pub fn find(&self, concept_id: u16) -> Option<MotorProgram<'a>> {
        (0..self.len())
            .filter_map(|i| self.program(i))
            .find(|p| p.concept_id == concept_id)
    }

    /// Checks every record: in bounds, 1..=4096 keyframes, reserved bytes and padding zero, durations
    /// 1..=60000 ms (the last one may be 0), pulses in 500..=2500 µs, one program per concept.
    pub fn validate(&self) -> Result<(), TableError> {
        for i in 0..self.len() {
            let index = i as u16;
            let Some(p) = self.program(i) else {
                let records = records_of(self.bytes);
                let off = u32_at(self.bytes, TABLE_HEADER + 4 * i).unwrap_or(u32::MAX) as usize;
                let trailer = super::TRAILER_LEN;
                return Err(
                    match records.get(off..off.saturating_add(MOTOR_RECORD_HEADER)) {
                        Some(h) if records.len() < off + len_of(h) => TableError::Truncated {
                            needed: (off + len_of(h) + trailer) as u32,
                            len: self.bytes.len() as u32,
                        },
                        Some(_) => TableError::BadField { index },
                        None => TableError::Truncated {
                            needed: (off.saturating_add(MOTOR_RECORD_HEADER) + trailer) as u32,
                            len: self.bytes.len() as u32,
                        },
                    },
                );
            };
            let off = u32_at(self.bytes, TABLE_HEADER + 4 * i).unwrap_or(0) as usize;
            let reserved = u32_at(self.bytes, off + 4) != Some(0);
            let padding = p.durations[2 * p.len()..].iter().any(|&b| b != 0);
            let last = p.len() - 1;
            let durations = p
                .durations()
                .enumerate()
                .any(|(k, d)| d > MAX_SEGMENT_MS || (d == 0 && k != last));
            if reserved || padding || durations {
                return Err(TableError::BadField { index });
            }
            if (0..i).any(|k| self.program(k).map(|o| o.concept_id) == Some(p.concept_id)) {
                return Err(TableError::Duplicate { index });
            }
            let (lo, hi) = PULSE_RANGE_US;
            if (0..p.len()).any(|k| p.keyframe(k).iter().any(|us| !(lo..=hi).contains(us))) {
                return Err(TableError::BadField { index });
            }
        }
        Ok(())
    }
}
