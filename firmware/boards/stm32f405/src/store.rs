//! Where the table slots and the key store live: the chip's own flash (sectors 6–11 for the slots, 1–2
//! for the key store, see `layout.rs`) when its flash controller answers at boot, else a RAM-backed store
//! with the same NOR rules (the firmware's `FakeNor`), which `info` reports as volatile: tables and the key
//! are then lost at reset. QEMU's `netduinoplus2` has no flash controller (its flash is a ROM), so the same
//! image runs there on the volatile store.
//!
//! Detection: out of reset the flash controller's `CR` register reads with `LOCK` set (0x8000_0000),
//! the key sequence clears it, and setting it again locks it. A controller that does not behave so
//! (QEMU's reads 0) is not used.
//!
//! Erasing a 128 KiB sector stalls every flash read for 1–2 s (up to 2 s at 32-bit parallelism, the
//! datasheet's maximum; a 16 KiB key sector up to 0.5 s), and the code runs from flash. The erase therefore
//! runs in a loop that lives in RAM ([`erase_sector_in_ram`]) with interrupts masked, feeding the watchdog
//! and moving received bytes into the serial ring meanwhile; and the device erases a table sector only when
//! told to by its own `Busy` reply, so the host waits instead of timing out (see the README's "Uploads and
//! the erase stall").

use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, Ordering};

use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::{Flash, FlashError, Slot, StorageLayout};
use marionette_protocol::StorageKind;
use stm32f4::stm32f405::FLASH;

use crate::layout::{
    sector_of, writable_sector, FLASH_BASE, FLASH_END, KEY_BASE, KEY_REGION, MODEL_SLOT,
    MOTOR_SLOT, SMALL_SECTOR, TABLES_BASE, VOLATILE_KEY_REGION, VOLATILE_LEN, VOLATILE_MODEL_SLOT,
    VOLATILE_MOTOR_SLOT, VOLATILE_SECTOR,
};

/// Worst-case stall of one 128 KiB sector erase at 32-bit parallelism (STM32F405 datasheet, t_ERASE128KB).
pub const SECTOR_ERASE_MAX_MS: u16 = 2000;

const KEY1: u32 = 0x4567_0123;
const KEY2: u32 = 0xCDEF_89AB;
const FLASH_SR: *mut u32 = 0x4002_3C0C as *mut u32;
const FLASH_CR: *mut u32 = 0x4002_3C10 as *mut u32;
const IWDG_KR: *mut u32 = 0x4000_3000 as *mut u32;
const SR_BSY: u32 = 1 << 16;
/// EOP, OPERR, WRPERR, PGAERR, PGPERR, PGSERR (write 1 to clear).
const SR_FLAGS: u32 = 0xF3;
const SR_ERRORS: u32 = 0xF2;
const CR_PG: u32 = 1 << 0;
const CR_SER: u32 = 1 << 1;
const CR_PSIZE_X32: u32 = 0b10 << 8;
const CR_STRT: u32 = 1 << 16;
const CR_LOCK: u32 = 1 << 31;

/// The table slots' and the key store's storage.
pub enum Store {
    /// The chip's flash: the slots in sectors 6–11, the key store in sectors 1–2.
    Chip(ChipFlash),
    /// RAM with NOR rules, because the flash controller did not answer.
    Volatile(FakeNor<'static>),
}

impl Store {
    /// The chip's flash if its controller answers, else the volatile store.
    pub fn detect(flash: FLASH) -> Self {
        match ChipFlash::detect(flash) {
            Some(chip) => Store::Chip(chip),
            None => Store::Volatile(volatile_store()),
        }
    }

    /// The slot and key store layout this store holds.
    pub fn layout(&self) -> StorageLayout {
        match self {
            Store::Chip(_) => {
                // Offsets from the flash's first byte, as `ChipFlash::read` maps it.
                let at = |addr: u32, size: u32| Slot {
                    base: (addr - FLASH_BASE) as usize,
                    size: size as usize,
                };
                let motor = TABLES_BASE + 2 * MODEL_SLOT;
                StorageLayout {
                    models: [
                        at(TABLES_BASE, MODEL_SLOT),
                        at(TABLES_BASE + MODEL_SLOT, MODEL_SLOT),
                    ],
                    motor: [at(motor, MOTOR_SLOT), at(motor + MOTOR_SLOT, MOTOR_SLOT)],
                    keys: Some([
                        at(KEY_BASE, KEY_REGION),
                        at(KEY_BASE + KEY_REGION, KEY_REGION),
                    ]),
                }
            }
            Store::Volatile(_) => {
                StorageLayout::packed(VOLATILE_MODEL_SLOT as usize, VOLATILE_MOTOR_SLOT as usize)
                    .with_keys(VOLATILE_KEY_REGION as usize)
            }
        }
    }

    /// What `info` calls it.
    pub fn kind(&self) -> StorageKind {
        match self {
            Store::Chip(_) => StorageKind::Flash,
            Store::Volatile(_) => StorageKind::Volatile,
        }
    }
}

impl Flash for Store {
    fn capacity(&self) -> usize {
        match self {
            Store::Chip(f) => f.capacity(),
            Store::Volatile(f) => f.capacity(),
        }
    }
    fn erase_size(&self) -> usize {
        match self {
            Store::Chip(f) => f.erase_size(),
            Store::Volatile(f) => f.erase_size(),
        }
    }
    fn erase_size_at(&self, offset: usize) -> usize {
        match self {
            Store::Chip(f) => f.erase_size_at(offset),
            Store::Volatile(f) => f.erase_size_at(offset),
        }
    }
    fn read(&self) -> &[u8] {
        match self {
            Store::Chip(f) => f.read(),
            Store::Volatile(f) => f.read(),
        }
    }
    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError> {
        match self {
            Store::Chip(f) => f.erase(offset, len),
            Store::Volatile(f) => f.erase(offset, len),
        }
    }
    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        match self {
            Store::Chip(f) => f.program(offset, data),
            Store::Volatile(f) => f.program(offset, data),
        }
    }
    fn erase_stall_ms(&self) -> u16 {
        match self {
            Store::Chip(f) => f.erase_stall_ms(),
            Store::Volatile(f) => f.erase_stall_ms(),
        }
    }
}

/// The RAM of the volatile store: not zeroed at boot (filled with 0xFF, erased, when chosen).
#[link_section = ".uninit.volatile_store"]
static mut VOLATILE: MaybeUninit<[u8; VOLATILE_LEN as usize]> = MaybeUninit::uninit();
static VOLATILE_TAKEN: AtomicBool = AtomicBool::new(false);

fn volatile_store() -> FakeNor<'static> {
    // Detection runs once at boot; a second call would alias the buffer.
    assert!(
        !VOLATILE_TAKEN.swap(true, Ordering::SeqCst),
        "the volatile store is taken once"
    );
    // Safety: taken once (above), so this is the only reference; filling it makes every byte initialised.
    let mem: &'static mut [u8] = unsafe {
        let p = core::ptr::addr_of_mut!(VOLATILE) as *mut u8;
        core::ptr::write_bytes(p, 0xFF, VOLATILE_LEN as usize);
        core::slice::from_raw_parts_mut(p, VOLATILE_LEN as usize)
    };
    FakeNor::new(mem, VOLATILE_SECTOR as usize)
}

/// The chip's flash, memory-mapped from [`FLASH_BASE`] (offset 0 is sector 0): all of it reads, only the
/// key store's and the slots' sectors ([`writable_sector`]) erase and program.
pub struct ChipFlash {
    flash: FLASH,
}

impl ChipFlash {
    /// The flash controller, if it behaves as the chip's does out of reset (locked, unlockable, lockable).
    pub fn detect(flash: FLASH) -> Option<Self> {
        let locked = |f: &FLASH| f.cr().read().bits() & CR_LOCK != 0;
        if !locked(&flash) {
            return None;
        }
        let chip = Self { flash };
        chip.unlock();
        let unlocked = !locked(&chip.flash);
        chip.lock();
        (unlocked && locked(&chip.flash)).then_some(chip)
    }

    fn unlock(&self) {
        // Safety: the key sequence; any value is a valid write to KEYR.
        self.flash.keyr().write(|w| unsafe { w.bits(KEY1) });
        self.flash.keyr().write(|w| unsafe { w.bits(KEY2) });
    }

    fn lock(&self) {
        self.flash
            .cr()
            .modify(|r, w| unsafe { w.bits(r.bits() | CR_LOCK) });
    }

    fn wait_idle(&self) -> u32 {
        loop {
            let sr = self.flash.sr().read().bits();
            if sr & SR_BSY == 0 {
                return sr;
            }
        }
    }

    /// The data cache may hold the bytes from before an erase or a program.
    fn flush_data_cache(&self) {
        self.flash.acr().modify(|_, w| w.dcen().clear_bit());
        self.flash.acr().modify(|_, w| w.dcrst().set_bit());
        self.flash.acr().modify(|_, w| w.dcrst().clear_bit());
        self.flash.acr().modify(|_, w| w.dcen().set_bit());
    }

    /// Checks that `offset..offset + len` lies in writable sectors only; returns its first address.
    fn check(offset: usize, len: usize) -> Result<u32, FlashError> {
        let out = FlashError::OutOfBounds { offset, len };
        let end = offset
            .checked_add(len)
            .filter(|&e| e <= (FLASH_END - FLASH_BASE) as usize)
            .ok_or(out)?;
        let (start, end) = (FLASH_BASE + offset as u32, FLASH_BASE + end as u32);
        let mut at = start;
        while at < end {
            match sector_of(at) {
                Some((n, first, size)) if writable_sector(n) => at = first + size,
                _ => return Err(out),
            }
        }
        Ok(start)
    }
}

/// Erases sector `snb` and waits for it from RAM, with interrupts masked by the caller: the loop feeds the
/// watchdog and moves received serial bytes into the ring. It reads no flash and calls nothing outside
/// itself (`uart::drain_receiver` and `Ring::push` are always inlined). Returns the final status register.
#[inline(never)]
#[link_section = ".data.marionette.erase_sector_in_ram"]
fn erase_sector_in_ram(snb: u32) -> u32 {
    // Safety: the flash controller is unlocked and idle (the caller checked); these are its registers.
    unsafe {
        core::ptr::write_volatile(FLASH_SR, SR_FLAGS);
        core::ptr::write_volatile(FLASH_CR, CR_PSIZE_X32 | CR_SER | (snb << 3));
        core::ptr::write_volatile(FLASH_CR, CR_PSIZE_X32 | CR_SER | (snb << 3) | CR_STRT);
        loop {
            let sr = core::ptr::read_volatile(FLASH_SR);
            if sr & SR_BSY == 0 {
                core::ptr::write_volatile(FLASH_CR, 0);
                return sr;
            }
            core::ptr::write_volatile(IWDG_KR, 0xAAAA);
            crate::uart::drain_receiver();
        }
    }
}

impl Flash for ChipFlash {
    fn capacity(&self) -> usize {
        (FLASH_END - FLASH_BASE) as usize
    }

    /// The small sectors' 16 KiB: every slot and key region is aligned to it (and `layout.rs` puts each
    /// on whole sectors).
    fn erase_size(&self) -> usize {
        SMALL_SECTOR as usize
    }

    fn erase_size_at(&self, offset: usize) -> usize {
        sector_of(FLASH_BASE.saturating_add(offset as u32))
            .map_or(SMALL_SECTOR, |(_, _, size)| size) as usize
    }

    fn read(&self) -> &[u8] {
        // Safety: the whole flash is always mapped and read-only to the CPU; the writable sectors change
        // only through `erase` and `program`, which take `&mut self`, so no slice handed out here is live
        // meanwhile.
        unsafe {
            core::slice::from_raw_parts(FLASH_BASE as *const u8, (FLASH_END - FLASH_BASE) as usize)
        }
    }

    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError> {
        let start = Self::check(offset, len)?;
        let end = start + len as u32;
        // Whole sectors only: the range starts and ends on sector boundaries.
        let mut at = start;
        while at < end {
            match sector_of(at) {
                Some((_, first, size)) if first == at && at + size <= end => at += size,
                _ => return Err(FlashError::Unaligned { offset }),
            }
        }
        let mut result = Ok(());
        let mut at = start;
        while at < end {
            let Some((snb, _, size)) = sector_of(at) else {
                break;
            };
            // A writable sector (checked above): 1, 2 or 6..=11.
            self.wait_idle();
            self.unlock();
            let sr = cortex_m::interrupt::free(|_| erase_sector_in_ram(snb));
            self.lock();
            if sr & SR_ERRORS != 0 {
                result = Err(FlashError::Device);
                break;
            }
            at += size;
        }
        self.flush_data_cache();
        result
    }

    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        let start = Self::check(offset, data.len())?;
        if !offset.is_multiple_of(4) {
            return Err(FlashError::Unaligned { offset });
        }
        let mem = self.read();
        if let Some(i) = mem[offset..offset + data.len()]
            .iter()
            .position(|&b| b != 0xFF)
        {
            return Err(FlashError::NotErased { offset: offset + i });
        }
        self.wait_idle();
        self.unlock();
        // Safety: SR flags are write-1-to-clear; CR takes PG with a 32-bit parallelism.
        self.flash.sr().write(|w| unsafe { w.bits(SR_FLAGS) });
        self.flash
            .cr()
            .write(|w| unsafe { w.bits(CR_PSIZE_X32 | CR_PG) });
        let mut result = Ok(());
        for (i, chunk) in data.chunks(4).enumerate() {
            // A last, short word is padded with erased bytes (programming 0xFF changes nothing).
            let mut word = [0xFF; 4];
            word[..chunk.len()].copy_from_slice(chunk);
            let addr = (start as usize + 4 * i) as *mut u32;
            // Safety: `addr` is a word-aligned address inside a writable sector (checked above), erased,
            // and the controller is in programming mode.
            unsafe { core::ptr::write_volatile(addr, u32::from_le_bytes(word)) };
            if self.wait_idle() & SR_ERRORS != 0 {
                result = Err(FlashError::Device);
                break;
            }
        }
        self.flash.cr().write(|w| unsafe { w.bits(0) });
        self.lock();
        self.flush_data_cache();
        result
    }

    fn erase_stall_ms(&self) -> u16 {
        SECTOR_ERASE_MAX_MS
    }
}
