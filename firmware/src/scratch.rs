//! The RAM scratch program: a program played once ([`marionette_protocol::once`]), received in pieces
//! into a fixed buffer laid out as a motor-table record (durations, then keyframes, little-endian), so the
//! player reads it through the same [`MotorProgram`] view as a program in flash. Nothing here touches
//! flash.

use marionette_protocol::once::{PlayOnce, ProgramError, MAX_ONCE_KEYFRAMES};
use marionette_protocol::table::MotorProgram;
use marionette_protocol::CHANNELS;

/// The concept id the player plays the scratch program under (the device knows it plays from RAM by its
/// own flag, not by this id).
pub const ONCE_CONCEPT: u16 = u16::MAX;

/// Where a device keeps its scratch program: in itself ([`Scratch`], the default), or in memory the board
/// gives it (`Option<&'static mut Scratch>`: `None` where it has none to spare, and then `PlayOnce` is
/// refused [`ProgramError::NoRoom`] and the host uploads a motor table instead).
pub trait ScratchSpace {
    /// The buffer, if any.
    fn space(&self) -> Option<&Scratch>;
    /// The buffer, if any.
    fn space_mut(&mut self) -> Option<&mut Scratch>;
}

impl ScratchSpace for Scratch {
    fn space(&self) -> Option<&Scratch> {
        Some(self)
    }
    fn space_mut(&mut self) -> Option<&mut Scratch> {
        Some(self)
    }
}

impl ScratchSpace for Option<&mut Scratch> {
    fn space(&self) -> Option<&Scratch> {
        self.as_deref()
    }
    fn space_mut(&mut self) -> Option<&mut Scratch> {
        self.as_deref_mut()
    }
}

/// A program received piece by piece. All zeros is a valid empty buffer (a board may zero it in place).
pub struct Scratch {
    durations: [u8; 2 * MAX_ONCE_KEYFRAMES],
    keyframes: [u8; 2 * CHANNELS * MAX_ONCE_KEYFRAMES],
    /// Keyframes of the program being received (0: none).
    total: u16,
    /// Keyframes received so far.
    received: u16,
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

impl Scratch {
    /// An empty buffer.
    pub const fn new() -> Self {
        Self {
            durations: [0; 2 * MAX_ONCE_KEYFRAMES],
            keyframes: [0; 2 * CHANNELS * MAX_ONCE_KEYFRAMES],
            total: 0,
            received: 0,
        }
    }

    /// Takes a piece and returns the keyframes received so far. A piece with `first == 0` starts a new
    /// program; any other continues the one being received. A malformed piece, or one that does not
    /// continue it, is refused and changes nothing.
    pub fn take(&mut self, piece: &PlayOnce) -> Result<u16, ProgramError> {
        piece.check()?;
        if piece.first != 0 {
            if piece.first != self.received || self.received >= self.total {
                let expected = if self.received < self.total {
                    self.received
                } else {
                    0
                };
                return Err(ProgramError::PieceOffset {
                    expected,
                    got: piece.first,
                });
            }
            if piece.total != self.total {
                return Err(ProgramError::PieceOverrun {
                    total: self.total,
                    end: piece.total,
                });
            }
        } else {
            self.total = piece.total;
        }
        for (i, k) in piece.keyframes.iter().enumerate() {
            let at = piece.first as usize + i;
            self.durations[2 * at..2 * at + 2].copy_from_slice(&k.ms.to_le_bytes());
            for (c, us) in k.pulses_us.iter().enumerate() {
                let b = 2 * (CHANNELS * at + c);
                self.keyframes[b..b + 2].copy_from_slice(&us.to_le_bytes());
            }
        }
        self.received = piece.first + piece.keyframes.len() as u16;
        Ok(self.received)
    }

    /// True when the program being received is whole.
    pub fn complete(&self) -> bool {
        self.total > 0 && self.received == self.total
    }

    /// The whole program, under [`ONCE_CONCEPT`]; `None` while it is incomplete.
    pub fn program(&self) -> Option<MotorProgram<'_>> {
        if !self.complete() {
            return None;
        }
        let n = self.total as usize;
        MotorProgram::from_parts(
            ONCE_CONCEPT,
            &self.durations[..2 * n],
            &self.keyframes[..2 * CHANNELS * n],
        )
    }
}
