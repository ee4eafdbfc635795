//! The STM32F405's memories and how this image divides them: the one place that says where code, the
//! reserved key sector, the table slots and the two RAMs are. `build.rs` writes the linker's `memory.x` from
//! these constants and checks the rules below at build time, so the linker and the flash driver cannot
//! disagree.
//!
//! Flash (1 MiB at 0x0800_0000) has sectors of unequal size: 0–3 are 16 KiB, 4 is 64 KiB, 5–11 are
//! 128 KiB. Erasing works on whole sectors only.
//!
//! | sectors | address | size | holds |
//! |---|---|---|---|
//! | 0 | 0x0800_0000 | 16 KiB | the vector table (the core boots from it) |
//! | 1–2 | 0x0800_4000 | 2 × 16 KiB | the device key store (the key and its counter lease): two erase units |
//! | 3 | 0x0800_C000 | 16 KiB | free |
//! | 4–5 | 0x0801_0000 | 192 KiB | the image's code, constants and `.data` initialisers |
//! | 6–7 | 0x0804_0000 | 256 KiB | model table slot A |
//! | 8–9 | 0x0808_0000 | 256 KiB | model table slot B |
//! | 10 | 0x080C_0000 | 128 KiB | motor table slot A |
//! | 11 | 0x080E_0000 | 128 KiB | motor table slot B |
//!
//! The code can never erase itself: the flash driver erases and programs only the sectors
//! [`writable_sector`] names (1–2, the key store, and 6–11, the table slots), checking every sector a
//! range touches before it starts, so no erase or program reaches sectors 0 and 3–5; the linker puts the
//! vector table alone in sector 0 and the code from sector 4 on (`_stext`), and refuses an image that
//! outgrows sectors 4–5 ("region FLASH overflowed") instead of letting code spill into the slots.
//!
//! RAM: 112 + 16 KiB of SRAM at 0x2000_0000 (one contiguous 128 KiB block; DMA reaches it) and 64 KiB of
//! core-coupled memory (CCM) at 0x1000_0000 (data only: no code, no DMA). QEMU's `netduinoplus2` maps 192
//! KiB of SRAM at 0x2000_0000 and no CCM, so an image linked for 192 KiB of SRAM would pass under QEMU and
//! fault on the chip; this one is linked for 128 KiB, and puts in CCM only what runs when a peripheral QEMU
//! does not model answers (the CAN port).

/// First byte of the flash.
pub const FLASH_BASE: u32 = 0x0800_0000;
/// The small sectors 0–3.
pub const SMALL_SECTOR: u32 = 16 * 1024;
/// Sector 0: the vector table alone.
pub const VECTORS_LEN: u32 = SMALL_SECTOR;
/// Sectors 1 and 2: the key store's two erase units.
pub const KEY_BASE: u32 = FLASH_BASE + SMALL_SECTOR;
/// Size of each key store region (one 16 KiB sector).
pub const KEY_REGION: u32 = SMALL_SECTOR;
/// The code: sector 4 (64 KiB) and sector 5 (128 KiB).
pub const CODE_BASE: u32 = FLASH_BASE + 4 * SMALL_SECTOR;
/// Size of the code region.
pub const CODE_LEN: u32 = 64 * 1024 + 128 * 1024;
/// The table slots: sectors 6–11.
pub const TABLES_BASE: u32 = CODE_BASE + CODE_LEN;
/// Size of the table region.
pub const TABLES_LEN: u32 = 768 * 1024;
/// Size of sectors 5–11, the erase unit of the table region.
pub const BIG_SECTOR: u32 = 128 * 1024;
/// Sector number of the first 128 KiB sector (sector 5, at 0x0802_0000).
pub const FIRST_BIG_SECTOR: u32 = 5;
/// Where the 128 KiB sectors start.
pub const BIG_SECTORS_BASE: u32 = FLASH_BASE + 128 * 1024;
/// End of the 1 MiB flash.
pub const FLASH_END: u32 = FLASH_BASE + 1024 * 1024;

/// Model slots on the chip's flash: two sectors each (the largest table, 64 models × 16 states × 4-D, is
/// about 198 KB, more than one sector holds).
pub const MODEL_SLOT: u32 = 2 * BIG_SECTOR;
/// Motor slots on the chip's flash: one sector each.
pub const MOTOR_SLOT: u32 = BIG_SECTOR;

/// SRAM1 + SRAM2.
pub const SRAM_BASE: u32 = 0x2000_0000;
/// Size of SRAM1 + SRAM2.
pub const SRAM_LEN: u32 = 128 * 1024;
/// Core-coupled memory.
pub const CCM_BASE: u32 = 0x1000_0000;
/// Size of the CCM.
pub const CCM_LEN: u32 = 64 * 1024;

/// The RAM-backed store used when the flash controller does not answer (QEMU): sector size.
pub const VOLATILE_SECTOR: u32 = 1024;
/// Its model slots.
pub const VOLATILE_MODEL_SLOT: u32 = 40 * 1024;
/// Its motor slots.
pub const VOLATILE_MOTOR_SLOT: u32 = 3 * 1024;
/// Its key store regions (16 records each).
pub const VOLATILE_KEY_REGION: u32 = 1024;
/// Its size: two of each.
pub const VOLATILE_LEN: u32 = 2 * (VOLATILE_MODEL_SLOT + VOLATILE_MOTOR_SLOT + VOLATILE_KEY_REGION);

/// Sector number of an address in the 128 KiB sectors (5–11).
pub const fn big_sector_of(addr: u32) -> u32 {
    FIRST_BIG_SECTOR + (addr - BIG_SECTORS_BASE) / BIG_SECTOR
}

/// The sector holding `addr`: its number, first address and size; `None` outside the flash.
pub const fn sector_of(addr: u32) -> Option<(u32, u32, u32)> {
    if addr < FLASH_BASE || addr >= FLASH_END {
        None
    } else if addr < FLASH_BASE + 4 * SMALL_SECTOR {
        let n = (addr - FLASH_BASE) / SMALL_SECTOR;
        Some((n, FLASH_BASE + n * SMALL_SECTOR, SMALL_SECTOR))
    } else if addr < BIG_SECTORS_BASE {
        Some((4, FLASH_BASE + 4 * SMALL_SECTOR, 64 * 1024))
    } else {
        let n = big_sector_of(addr);
        Some((
            n,
            BIG_SECTORS_BASE + (n - FIRST_BIG_SECTOR) * BIG_SECTOR,
            BIG_SECTOR,
        ))
    }
}

/// True for the sectors the flash driver may erase and program: the key store's (1–2) and the table
/// slots' (6–11). Never the vector table's (0), the free one (3) or the code's (4–5).
pub const fn writable_sector(n: u32) -> bool {
    matches!(n, 1 | 2 | 6..=11)
}

// The rules, checked when this file is compiled (by build.rs and by the image).
const _: () = {
    assert!(TABLES_BASE.is_multiple_of(BIG_SECTOR) && TABLES_LEN.is_multiple_of(BIG_SECTOR));
    assert!(TABLES_BASE + TABLES_LEN == FLASH_END);
    assert!(
        big_sector_of(TABLES_BASE) == 6,
        "the slots start at sector 6"
    );
    assert!(
        KEY_BASE == FLASH_BASE + VECTORS_LEN,
        "the key store follows sector 0"
    );
    assert!(
        KEY_BASE + 2 * KEY_REGION <= CODE_BASE,
        "the key store ends before the code"
    );
    assert!(
        CODE_BASE == FLASH_BASE + 64 * 1024,
        "the code starts at sector 4"
    );
    assert!(
        CODE_BASE + CODE_LEN == TABLES_BASE,
        "the code ends where the slots start"
    );
    assert!(2 * MODEL_SLOT + 2 * MOTOR_SLOT == TABLES_LEN);
    assert!(
        VOLATILE_MODEL_SLOT.is_multiple_of(VOLATILE_SECTOR)
            && VOLATILE_MOTOR_SLOT.is_multiple_of(VOLATILE_SECTOR)
            && VOLATILE_KEY_REGION.is_multiple_of(VOLATILE_SECTOR)
    );
    // The key store is sectors 1 and 2, exactly; the slots are sectors 6–11; the code's are not writable.
    assert!(matches!(
        sector_of(KEY_BASE),
        Some((1, KEY_BASE, KEY_REGION))
    ));
    assert!(matches!(
        sector_of(KEY_BASE + KEY_REGION),
        Some((2, _, KEY_REGION))
    ));
    assert!(matches!(
        sector_of(TABLES_BASE),
        Some((6, TABLES_BASE, BIG_SECTOR))
    ));
    assert!(matches!(
        sector_of(FLASH_END - 1),
        Some((11, _, BIG_SECTOR))
    ));
    assert!(
        !writable_sector(0) && !writable_sector(3) && !writable_sector(4) && !writable_sector(5)
    );
    assert!(matches!(sector_of(CODE_BASE), Some((4, CODE_BASE, _))));
};
