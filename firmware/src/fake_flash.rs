//! A NOR flash in RAM that enforces the rules of NOR flash and can lose power after N writes.

use crate::hal::{Flash, FlashError};

/// NOR flash over a borrowed buffer (`vec![0xFF; n]` in tests, a file mirror in `hil-sim`).
///
/// Every erase and every program counts as one *write*. After [`FakeNor::cut_power_after`]`(n)`, write
/// `n + 1` is done only halfway (half the bytes programmed, half the sector erased) and fails with
/// [`FlashError::PowerCut`], and so does every write after it until [`FakeNor::restore_power`].
pub struct FakeNor<'a> {
    mem: &'a mut [u8],
    erase_size: usize,
    writes: usize,
    cut_after: Option<usize>,
}

impl<'a> FakeNor<'a> {
    /// A flash over `mem` with sectors of `erase_size` bytes (`mem.len()` must be a multiple of it).
    pub fn new(mem: &'a mut [u8], erase_size: usize) -> Self {
        Self {
            mem,
            erase_size: erase_size.max(1),
            writes: 0,
            cut_after: None,
        }
    }

    /// Lets `n` more writes succeed, then cuts power.
    pub fn cut_power_after(&mut self, n: usize) {
        self.cut_after = Some(self.writes + n);
    }

    /// Power is back (a reboot): writes succeed again.
    pub fn restore_power(&mut self) {
        self.cut_after = None;
    }

    /// Writes (erases plus programs) attempted so far.
    pub fn writes(&self) -> usize {
        self.writes
    }

    /// True once power has been cut.
    pub fn power_is_cut(&self) -> bool {
        self.cut_after.is_some_and(|c| self.writes > c)
    }

    /// The raw bytes.
    pub fn bytes(&self) -> &[u8] {
        self.mem
    }

    /// Counts a write; `false` when power is cut for it.
    fn count_write(&mut self) -> bool {
        self.writes += 1;
        !self.power_is_cut()
    }

    fn range(&self, offset: usize, len: usize) -> Result<core::ops::Range<usize>, FlashError> {
        match offset.checked_add(len) {
            Some(end) if end <= self.mem.len() => Ok(offset..end),
            _ => Err(FlashError::OutOfBounds { offset, len }),
        }
    }
}

impl Flash for FakeNor<'_> {
    fn capacity(&self) -> usize {
        self.mem.len()
    }

    fn erase_size(&self) -> usize {
        self.erase_size
    }

    fn read(&self) -> &[u8] {
        self.mem
    }

    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError> {
        let r = self.range(offset, len)?;
        if !offset.is_multiple_of(self.erase_size) || !len.is_multiple_of(self.erase_size) {
            return Err(FlashError::Unaligned { offset });
        }
        if !self.count_write() {
            let half = r.start + len / 2;
            self.mem[r.start..half].fill(0xFF);
            return Err(FlashError::PowerCut);
        }
        self.mem[r].fill(0xFF);
        Ok(())
    }

    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        let r = self.range(offset, data.len())?;
        if let Some(i) = self.mem[r.clone()].iter().position(|&b| b != 0xFF) {
            return Err(FlashError::NotErased { offset: offset + i });
        }
        if !self.count_write() {
            let half = data.len() / 2;
            self.mem[r.start..r.start + half].copy_from_slice(&data[..half]);
            return Err(FlashError::PowerCut);
        }
        self.mem[r].copy_from_slice(data);
        Ok(())
    }
}
