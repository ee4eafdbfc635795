//! Programs played once from the device's RAM, never written to flash: babbling's batches and practice
//! plays, which a motor-table upload would cost a sector erase each.
//!
//! A program of up to [`MAX_ONCE_KEYFRAMES`] keyframes goes in pieces of at most [`MAX_ONCE_PIECE`]
//! ([`PlayOnce`], `Request::PlayOnce`): the first piece (`first == 0`) starts a new program in the
//! device's scratch buffer, each next one continues where the last ended, and the piece that completes
//! `total` keyframes has the whole program checked ([`check_program`], the rules of a motor-table record)
//! and played. The bounds:
//!
//! * a piece's keyframes are as many as keep [`crate::Request`] no larger than its largest variant
//!   before (`TableChunk`, 512 data bytes): 28 keyframes of 8 pulses and a duration are 504 bytes in RAM,
//!   and at most 28 × 19 + 10 bytes of postcard body, well inside a signed packet's 992 (`MAX_PACKET`
//!   less header, counter, tag and CRC) and so one ISO-TP message;
//! * a program's keyframes are what the scratch buffer holds, 256 × 18 bytes = 4.5 KiB of the board's
//!   RAM: babbling's batches (6 poses of 3-6 keyframes) and the host's planned programs (tens of keyframes)
//!   fit; a longer program goes to flash as a motor table.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::table::{MAX_SEGMENT_MS, PULSE_RANGE_US};
use crate::CHANNELS;

/// Keyframes in one [`PlayOnce`] piece, at most.
pub const MAX_ONCE_PIECE: usize = 28;
/// Keyframes of a program played once, at most (the device's scratch buffer).
pub const MAX_ONCE_KEYFRAMES: usize = 256;

/// One keyframe: 8 pulse widths and the time to the next keyframe (the last one's: how long the final
/// pose is held), as a motor-table record has them.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnceKeyframe {
    /// Pulse widths in µs, channel 0 first, each in 500..=2500.
    pub pulses_us: [u16; CHANNELS],
    /// Milliseconds to the next keyframe, 1..=60000 (the last keyframe: 0..=60000).
    pub ms: u16,
}

/// A piece of a program played once from RAM.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq, Eq)]
pub struct PlayOnce {
    /// Keyframes of the whole program, 1..=[`MAX_ONCE_KEYFRAMES`]; the same in every piece.
    pub total: u16,
    /// Index of this piece's first keyframe: 0 starts a program, otherwise the keyframes received so far.
    pub first: u16,
    /// The keyframes, 1..=[`MAX_ONCE_PIECE`] of them.
    pub keyframes: Vec<OnceKeyframe, MAX_ONCE_PIECE>,
}

/// What is wrong with a program played once, or with one of its pieces. Nothing is played.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgramError {
    /// The program has no keyframe, or more than the device's scratch buffer holds.
    Length {
        /// Keyframes announced.
        total: u16,
        /// Most the device holds.
        max: u16,
    },
    /// A piece without keyframes.
    EmptyPiece,
    /// A piece does not start where the previous one ended (0 starts a program).
    PieceOffset {
        /// Keyframes received so far.
        expected: u16,
        /// The piece's first keyframe.
        got: u16,
    },
    /// A piece goes past the program's keyframes, or announces another total than the first piece did.
    PieceOverrun {
        /// Keyframes of the program.
        total: u16,
        /// Where the piece would end, or the other total it announced.
        end: u16,
    },
    /// A pulse width outside 500..=2500 µs.
    Pulse {
        /// Keyframe index in the program.
        keyframe: u16,
        /// Servo channel.
        channel: u8,
        /// The pulse, µs.
        us: u16,
    },
    /// A duration outside 1..=60000 ms (the last keyframe's may be 0).
    Duration {
        /// Keyframe index in the program.
        keyframe: u16,
        /// The duration, ms.
        ms: u16,
    },
    /// The device has no RAM to spare for a program played once: upload it as a motor table.
    NoRoom,
}

impl core::fmt::Display for ProgramError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::Length { total, max } => {
                write!(
                    f,
                    "a program of {total} keyframes (1..={max} are played once)"
                )
            }
            Self::EmptyPiece => write!(f, "a piece of a program without keyframes"),
            Self::PieceOffset { expected, got } => {
                write!(
                    f,
                    "a piece starting at keyframe {got}, expected {expected} (0 starts a program)"
                )
            }
            Self::PieceOverrun { total, end } => {
                write!(
                    f,
                    "a piece ending at keyframe {end} of a program of {total}"
                )
            }
            Self::Pulse {
                keyframe,
                channel,
                us,
            } => write!(
                f,
                "keyframe {keyframe}, channel {channel}: pulse {us} µs outside {}..={} µs",
                PULSE_RANGE_US.0, PULSE_RANGE_US.1
            ),
            Self::Duration { keyframe, ms } => write!(
                f,
                "keyframe {keyframe}: {ms} ms to the next keyframe outside 1..={MAX_SEGMENT_MS} \
                 (0 only for the last one)"
            ),
            Self::NoRoom => write!(
                f,
                "this device has no RAM for programs played once; upload a motor table"
            ),
        }
    }
}

impl core::error::Error for ProgramError {}

/// Checks keyframes `first..` of a program of `total` as a motor-table record is checked: pulses in
/// 500..=2500 µs, durations 1..=60000 ms, only the last keyframe's may be 0.
pub fn check_keyframes(
    total: u16,
    first: u16,
    keyframes: &[OnceKeyframe],
) -> Result<(), ProgramError> {
    let (lo, hi) = PULSE_RANGE_US;
    for (i, k) in keyframes.iter().enumerate() {
        let keyframe = first.saturating_add(i as u16);
        if let Some((channel, &us)) = k
            .pulses_us
            .iter()
            .enumerate()
            .find(|(_, us)| !(lo..=hi).contains(*us))
        {
            return Err(ProgramError::Pulse {
                keyframe,
                channel: channel as u8,
                us,
            });
        }
        let last = keyframe.saturating_add(1) == total;
        if k.ms > MAX_SEGMENT_MS || (k.ms == 0 && !last) {
            return Err(ProgramError::Duration { keyframe, ms: k.ms });
        }
    }
    Ok(())
}

/// Checks a whole program of `keyframes`.
pub fn check_program(keyframes: &[OnceKeyframe]) -> Result<(), ProgramError> {
    let total = u16::try_from(keyframes.len()).unwrap_or(u16::MAX);
    if keyframes.is_empty() || keyframes.len() > MAX_ONCE_KEYFRAMES {
        return Err(ProgramError::Length {
            total,
            max: MAX_ONCE_KEYFRAMES as u16,
        });
    }
    check_keyframes(total, 0, keyframes)
}

impl PlayOnce {
    /// Checks the piece on its own: its total, that it is not empty and ends within the program, its
    /// keyframes. Whether it continues the program received so far is the receiver's to check.
    pub fn check(&self) -> Result<(), ProgramError> {
        if self.total == 0 || self.total as usize > MAX_ONCE_KEYFRAMES {
            return Err(ProgramError::Length {
                total: self.total,
                max: MAX_ONCE_KEYFRAMES as u16,
            });
        }
        if self.keyframes.is_empty() {
            return Err(ProgramError::EmptyPiece);
        }
        let end = self.first as usize + self.keyframes.len();
        if end > self.total as usize {
            return Err(ProgramError::PieceOverrun {
                total: self.total,
                end: end.min(u16::MAX as usize) as u16,
            });
        }
        check_keyframes(self.total, self.first, &self.keyframes)
    }

    /// The pieces of a whole program, in order; the program is checked first.
    pub fn pieces(
        keyframes: &[OnceKeyframe],
    ) -> Result<impl Iterator<Item = PlayOnce> + '_, ProgramError> {
        check_program(keyframes)?;
        let total = keyframes.len() as u16;
        Ok(keyframes
            .chunks(MAX_ONCE_PIECE)
            .enumerate()
            .map(move |(i, chunk)| PlayOnce {
                total,
                first: (i * MAX_ONCE_PIECE) as u16,
                keyframes: Vec::from_slice(chunk).unwrap_or_default(),
            }))
    }
}
