//! The emulated NOR flash: the firmware's NOR core ([`marionette_firmware::fake_flash::Nor`], which says
//! what a power cut interrupts) over RAM, mirrored write-through into a file so that tables survive a
//! restart.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use marionette_firmware::fake_flash::Nor;
use marionette_firmware::{Flash, FlashError};

/// Sector size of the emulated flash (a typical NOR sector).
pub const ERASE_SIZE: usize = 4096;

/// Whether the emulated device still has power. Shared by the flash (which cuts it) and the links (which
/// then fall silent, as a device without power does).
#[derive(Debug, Clone, Default)]
pub struct Power(Arc<AtomicBool>);

impl Power {
    /// True once power has been cut.
    pub fn is_cut(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    fn cut(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// Why the flash file could not be opened or written.
#[derive(Debug, thiserror::Error)]
pub enum FlashFileError {
    /// Opening, reading or creating the file failed.
    #[error("flash file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file exists with another size than the emulated flash.
    #[error("flash file {path} is {len} bytes, expected {expected} (a flash of another layout?)")]
    Size {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: u64,
        /// The flash capacity.
        expected: usize,
    },
}

/// The flash's bytes, kept in u32 words: the table slots start 4-byte aligned, so the scorer can read f32
/// arrays in place.
pub struct Words(Vec<u32>);

impl AsRef<[u8]> for Words {
    fn as_ref(&self) -> &[u8] {
        bytemuck::cast_slice(&self.0)
    }
}

impl AsMut<[u8]> for Words {
    fn as_mut(&mut self) -> &mut [u8] {
        bytemuck::cast_slice_mut(&mut self.0)
    }
}

/// NOR flash: erase sets whole sectors to 0xFF, programming may only write erased bytes.
///
/// Power cuts are the NOR core's: every erase and every program is one *write*; with
/// [`SimFlash::cut_power_after`]`(n)`, write `n + 1` is torn (its first half of the bytes lands, in RAM and
/// in the file) and power is gone: that and every later operation fails with [`FlashError::PowerCut`] and
/// changes nothing, and [`SimFlash::power`] reports the cut.
pub struct SimFlash {
    nor: Nor<Words>,
    file: Option<(File, PathBuf)>,
    power: Power,
    io_error: Option<String>,
    wear: Wear,
}

/// What the flash has done since this [`SimFlash`] was made: the wear a real chip would take.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wear {
    /// Sectors erased (an erase of several sectors counts each).
    pub sectors_erased: usize,
    /// Program operations.
    pub programs: usize,
}

impl std::fmt::Display for Wear {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "sectors_erased={} programs={}",
            self.sectors_erased, self.programs
        )
    }
}

impl SimFlash {
    /// An erased flash of `capacity` bytes in RAM only.
    pub fn in_memory(capacity: usize) -> Self {
        Self {
            nor: Nor::new(Words(vec![u32::MAX; capacity.div_ceil(4)]), ERASE_SIZE),
            file: None,
            power: Power::default(),
            io_error: None,
            wear: Wear::default(),
        }
    }

    /// A flash in RAM holding a copy of `image` (a snapshot of another flash, to replay from it).
    pub fn from_image(image: &[u8]) -> Self {
        let mut words = Words(vec![u32::MAX; image.len().div_ceil(4)]);
        words.as_mut()[..image.len()].copy_from_slice(image);
        Self {
            nor: Nor::new(words, ERASE_SIZE),
            ..Self::in_memory(0)
        }
    }

    /// A flash of `capacity` bytes backed by `path`: read when it exists, created erased otherwise.
    pub fn open(path: &Path, capacity: usize) -> Result<Self, FlashFileError> {
        let io = |source| FlashFileError::Io {
            path: path.to_owned(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut words = Words(vec![u32::MAX; capacity.div_ceil(4)]);
        if len == 0 {
            file.write_all(words.as_ref()).map_err(io)?;
            file.sync_all().map_err(io)?;
        } else if len != capacity as u64 {
            return Err(FlashFileError::Size {
                path: path.to_owned(),
                len,
                expected: capacity,
            });
        } else {
            file.read_exact(words.as_mut()).map_err(io)?;
        }
        Ok(Self {
            nor: Nor::new(words, ERASE_SIZE),
            file: Some((file, path.to_owned())),
            ..Self::in_memory(0)
        })
    }

    /// Lets `n` more writes (erases and programs) succeed, then cuts power during the next one.
    pub fn cut_power_after(&mut self, n: usize) {
        self.nor.cut_power_after(n);
    }

    /// Power is back (a reboot): operations succeed again, with a fresh [`Power`] flag.
    pub fn restore_power(&mut self) {
        self.nor.restore_power();
        self.power = Power::default();
    }

    /// Writes (erases and programs) done so far, the torn one included.
    pub fn writes(&self) -> usize {
        self.nor.writes()
    }

    /// Sectors erased and programs done since this flash was made (successful ones).
    pub fn wear(&self) -> Wear {
        self.wear
    }

    /// The power flag this flash cuts.
    pub fn power(&self) -> Power {
        self.power.clone()
    }

    /// The file backing the flash, if any.
    pub fn path(&self) -> Option<&Path> {
        self.file.as_ref().map(|(_, p)| p.as_path())
    }

    /// The last failure to mirror a write into the file, naming the file.
    pub fn io_error(&self) -> Option<&str> {
        self.io_error.as_deref()
    }

    /// Flushes the file to disk (writes are mirrored as they happen; this makes them durable).
    pub fn flush(&mut self) -> Result<(), FlashFileError> {
        match &self.file {
            Some((file, path)) => file.sync_all().map_err(|source| FlashFileError::Io {
                path: path.clone(),
                source,
            }),
            None => Ok(()),
        }
    }

    /// After an operation on `offset..offset + len`: mirrors what it changed into the file (a torn write
    /// changed part of it; a refused one nothing), and on a cut, flushes and drops the power flag.
    fn after(
        &mut self,
        offset: usize,
        len: usize,
        result: Result<(), FlashError>,
    ) -> Result<(), FlashError> {
        match result {
            Ok(()) => self.mirror(offset..offset + len),
            Err(FlashError::PowerCut) => {
                if !self.power.is_cut() {
                    let _ = self.mirror(offset..offset + len);
                    let _ = self.flush();
                    self.power.cut();
                }
                Err(FlashError::PowerCut)
            }
            Err(e) => Err(e),
        }
    }

    /// Mirrors `range` into the file; a failure is kept and reported as a device error.
    fn mirror(&mut self, range: std::ops::Range<usize>) -> Result<(), FlashError> {
        let Some((file, path)) = &self.file else {
            return Ok(());
        };
        let bytes = &self.nor.bytes()[range.clone()];
        match file.write_all_at(bytes, range.start as u64) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.io_error = Some(format!("flash file {}: {e}", path.display()));
                Err(FlashError::Device)
            }
        }
    }
}

impl Flash for SimFlash {
    fn capacity(&self) -> usize {
        self.nor.capacity()
    }

    fn erase_size(&self) -> usize {
        ERASE_SIZE
    }

    fn read(&self) -> &[u8] {
        self.nor.read()
    }

    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError> {
        let result = self.nor.erase(offset, len);
        if result.is_ok() {
            self.wear.sectors_erased += len.div_ceil(ERASE_SIZE);
        }
        self.after(offset, len, result)
    }

    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        let result = self.nor.program(offset, data);
        if result.is_ok() {
            self.wear.programs += 1;
        }
        self.after(offset, data.len(), result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nor_rules_programming_needs_erased_bytes_and_erase_needs_sectors() {
        let mut f = SimFlash::in_memory(4 * ERASE_SIZE);
        f.program(10, &[1, 2, 3]).unwrap();
        assert_eq!(
            f.program(11, &[9]),
            Err(FlashError::NotErased { offset: 11 })
        );
        assert_eq!(
            f.erase(100, ERASE_SIZE),
            Err(FlashError::Unaligned { offset: 100 })
        );
        assert!(matches!(
            f.program(4 * ERASE_SIZE - 1, &[0, 0]),
            Err(FlashError::OutOfBounds { .. })
        ));
        f.erase(0, ERASE_SIZE).unwrap();
        f.program(11, &[9]).unwrap();
        assert_eq!(&f.read()[10..12], &[0xFF, 9]);
        assert_eq!(
            f.writes(),
            3,
            "an erase and two programs; refused operations are not writes"
        );
    }

    #[test]
    fn a_power_cut_during_an_erase_erases_half_and_lands_in_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flash.bin");
        let mut f = SimFlash::open(&path, 4 * ERASE_SIZE).unwrap();
        f.program(0, &[1; 16]).unwrap();
        f.program(3 * ERASE_SIZE, &[2; 16]).unwrap();
        f.cut_power_after(0);
        assert_eq!(f.erase(0, 4 * ERASE_SIZE), Err(FlashError::PowerCut));
        assert!(f.power().is_cut());
        assert_eq!(f.writes(), 3);
        let file = std::fs::read(&path).unwrap();
        for image in [f.read(), &file[..]] {
            assert_eq!(image[0], 0xFF, "the first half is erased");
            assert_eq!(image[3 * ERASE_SIZE], 2, "the second half is not");
        }
    }

    #[test]
    fn a_power_cut_tears_the_write_and_then_nothing_changes() {
        let mut f = SimFlash::in_memory(ERASE_SIZE);
        f.cut_power_after(1);
        f.program(0, &[1; 8]).unwrap();
        assert_eq!(f.program(8, &[2; 8]), Err(FlashError::PowerCut));
        assert!(f.power().is_cut());
        assert_eq!(
            &f.read()[8..16],
            &[2, 2, 2, 2, 0xFF, 0xFF, 0xFF, 0xFF],
            "half landed"
        );
        assert_eq!(f.erase(0, ERASE_SIZE), Err(FlashError::PowerCut));
        assert_eq!(f.program(100, &[3]), Err(FlashError::PowerCut));
        assert_eq!(f.read()[0], 1, "no erase after the cut");
        f.restore_power();
        assert!(!f.power().is_cut());
        f.program(100, &[3]).unwrap();
    }

    #[test]
    fn the_file_mirrors_every_write_and_is_checked_on_open() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flash.bin");
        let mut f = SimFlash::open(&path, 2 * ERASE_SIZE).unwrap();
        f.program(ERASE_SIZE + 3, b"abc").unwrap();
        // Without a flush or a drop, the file already has it (a kill -9 keeps it).
        assert_eq!(
            &std::fs::read(&path).unwrap()[ERASE_SIZE + 3..ERASE_SIZE + 6],
            b"abc"
        );
        drop(f);
        let f = SimFlash::open(&path, 2 * ERASE_SIZE).unwrap();
        assert_eq!(&f.read()[ERASE_SIZE + 3..ERASE_SIZE + 6], b"abc");
        let e = SimFlash::open(&path, ERASE_SIZE)
            .err()
            .expect("another size is refused");
        let msg = e.to_string();
        assert!(msg.contains("flash.bin") && msg.contains("8192"), "{msg}");
        let dir_as_file = SimFlash::open(dir.path(), ERASE_SIZE).err().unwrap();
        assert!(dir_as_file
            .to_string()
            .contains(&dir.path().display().to_string()));
    }
}
