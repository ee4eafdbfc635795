//! The hardware the firmware needs, as four small traits. A board implements them over its peripherals;
//! `hil-sim` implements them over files, pseudo-terminals and a recorded timeline.

/// Servo outputs: one pulse width per channel, repeated by the timer every servo frame.
pub trait Pwm {
    /// Sets the pulse width of `channel` (0..8) in microseconds, from the next servo frame on.
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16);
}

/// A monotonic clock.
pub trait Clock {
    /// Microseconds since an arbitrary start; never goes backwards.
    fn now_us(&self) -> u64;
}

/// A byte link to the host (a UART, a USB CDC port, a pseudo-terminal).
pub trait Link {
    /// Reads the bytes available now into `buf` without blocking; returns how many.
    fn read(&mut self, buf: &mut [u8]) -> usize;
    /// Queues `bytes` for sending (a board may drop them when its buffer is full; the host retries).
    fn write(&mut self, bytes: &[u8]);
}

/// NOR flash holding the table slots, memory-mapped so that tables are read in place.
///
/// Rules of NOR flash, which [`crate::fake_flash::FakeNor`] enforces: erasing sets whole sectors to 0xFF;
/// programming may only write bytes that are erased (0xFF).
pub trait Flash {
    /// Size in bytes.
    fn capacity(&self) -> usize;
    /// Sector size: erase granularity in bytes. On a flash whose sectors differ in size, the smallest one:
    /// every slot and key store region starts and ends on a multiple of it.
    fn erase_size(&self) -> usize;
    /// Size of the sector that starts at `offset`: [`Flash::erase_size`] on a flash of equal sectors. A chip
    /// whose sectors differ (the STM32F4's 16, 64 and 128 KiB) says here what one erase of a slot's sector
    /// covers, so that uploads erase a slot one whole sector at a time.
    fn erase_size_at(&self, offset: usize) -> usize {
        let _ = offset;
        self.erase_size()
    }
    /// The whole flash, memory-mapped.
    fn read(&self) -> &[u8];
    /// Erases the sectors covering `offset..offset + len` (both multiples of [`Flash::erase_size`]).
    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError>;
    /// Programs `data` at `offset`; every byte there must be erased. Storage programs chunks of up to 512
    /// bytes at 4-byte aligned offsets (only a table's last chunk may end unaligned); a flash with a coarser
    /// write unit pads or buffers in its implementation.
    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError>;
    /// Worst-case time, in ms, that erasing one sector keeps the device from running (a chip whose code
    /// runs from the flash it erases stalls until the erase ends). 0, the default, when erasing does not
    /// stall: uploads then erase a slot at once. Otherwise an upload erases one sector per request and
    /// answers [`marionette_protocol::WireError::Busy`] first, so that the host waits instead of timing out.
    fn erase_stall_ms(&self) -> u16 {
        0
    }
}

/// Why a flash operation failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FlashError {
    /// The range is outside the flash.
    OutOfBounds {
        /// Start of the range.
        offset: usize,
        /// Length of the range.
        len: usize,
    },
    /// An erase range is not sector-aligned.
    Unaligned {
        /// Start of the range.
        offset: usize,
    },
    /// Programming a byte that is not erased (NOR can only clear bits).
    NotErased {
        /// The first such byte.
        offset: usize,
    },
    /// Power was cut during the operation (fault injection); the operation may be partly done.
    PowerCut,
    /// The flash controller reported an error.
    Device,
}

impl core::fmt::Display for FlashError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::OutOfBounds { offset, len } => {
                write!(f, "flash range {offset:#x}+{len} out of bounds")
            }
            Self::Unaligned { offset } => {
                write!(f, "flash erase at {offset:#x} is not sector-aligned")
            }
            Self::NotErased { offset } => write!(f, "flash offset {offset:#x} is not erased"),
            Self::PowerCut => write!(f, "power cut during a flash operation"),
            Self::Device => write!(f, "flash controller error"),
        }
    }
}

/// Where one slot lives in the flash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    /// First byte (a multiple of the erase size).
    pub base: usize,
    /// Size in bytes (a multiple of the erase size).
    pub size: usize,
}
