//! The motor table: per concept, keyframes of 8 servo pulse widths at a frame rate.

use super::{open_header, record, u16_at, TableError, MAX_KEYFRAMES, MAX_PROGRAMS, PULSE_RANGE_US};
use crate::CHANNELS;

/// First bytes of a motor table.
pub const MOTOR_MAGIC: [u8; 4] = *b"MMOT";
/// Motor table format version.
pub const MOTOR_TABLE_VERSION: u16 = 1;
/// Bytes of a motor record before its keyframes.
pub const MOTOR_RECORD_HEADER: usize = 8;

/// A motor table over bytes.
#[derive(Debug, Clone, Copy)]
pub struct MotorTable<'a> {
    bytes: &'a [u8],
    count: u16,
}

/// One concept's motion: keyframes of [`CHANNELS`] pulse widths (µs), `frame_rate_hz` keyframes a second.
#[derive(Debug, Clone, Copy)]
pub struct MotorProgram<'a> {
    /// The concept.
    pub concept_id: u16,
    /// Keyframes per second.
    pub frame_rate_hz: u16,
    keyframes: &'a [u8],
}

pub(crate) const fn record_len(keyframes: usize) -> usize {
    MOTOR_RECORD_HEADER + keyframes * CHANNELS * 2
}

fn len_of(head: &[u8]) -> usize {
    record_len(u16::from_le_bytes([head[4], head[5]]) as usize)
}

impl<'a> MotorProgram<'a> {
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

    /// Duration of the program in milliseconds (from the first keyframe to the last).
    pub fn duration_ms(&self) -> u32 {
        (self.len().saturating_sub(1) as u32 * 1000) / self.frame_rate_hz.max(1) as u32
    }
}

impl<'a> MotorTable<'a> {
    /// Opens a table after checking its header and index only.
    pub fn open(bytes: &'a [u8]) -> Result<Self, TableError> {
        let count = open_header(bytes, &MOTOR_MAGIC, MOTOR_TABLE_VERSION, MAX_PROGRAMS)?;
        Ok(Self { bytes, count })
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
        let r = record(self.bytes, i, MOTOR_RECORD_HEADER, len_of)?;
        let frame_rate_hz = u16_at(r, 2)?;
        let n = u16_at(r, 4)? as usize;
        if !(1..=200).contains(&frame_rate_hz) || !(1..=MAX_KEYFRAMES).contains(&n) {
            return None;
        }
        Some(MotorProgram {
            concept_id: u16_at(r, 0)?,
            frame_rate_hz,
            keyframes: &r[MOTOR_RECORD_HEADER..],
        })
    }

    /// The program of `concept_id`, if any.
    pub fn find(&self, concept_id: u16) -> Option<MotorProgram<'a>> {
        (0..self.len())
            .filter_map(|i| self.program(i))
            .find(|p| p.concept_id == concept_id)
    }

    /// Checks every record: in bounds, frame rate 1..=200 Hz, 1..=4096 keyframes, pulses in 500..=2500 µs,
    /// one program per concept.
    pub fn validate(&self) -> Result<(), TableError> {
        for i in 0..self.len() {
            let index = i as u16;
            let Some(p) = self.program(i) else {
                let off = super::u32_at(self.bytes, 8 + 4 * i).unwrap_or(u32::MAX) as usize;
                return Err(
                    match self.bytes.get(off..off.saturating_add(MOTOR_RECORD_HEADER)) {
                        Some(h) if self.bytes.len() < off + len_of(h) => TableError::Truncated {
                            needed: (off + len_of(h)) as u32,
                            len: self.bytes.len() as u32,
                        },
                        Some(_) => TableError::BadField { index },
                        None => TableError::Truncated {
                            needed: off.saturating_add(MOTOR_RECORD_HEADER) as u32,
                            len: self.bytes.len() as u32,
                        },
                    },
                );
            };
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
