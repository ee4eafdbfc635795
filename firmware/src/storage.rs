//! A/B table storage: two slots per table kind, so that a power cut at any moment leaves the previous
//! table working.
//!
//! Slot layout (`SLOT_HEADER` = 32 bytes, then the table):
//!
//! | offset | size | field                                              |
//! |--------|------|----------------------------------------------------|
//! | 0      | 4    | magic `MSLT`                                       |
//! | 4      | 2    | slot format version (1)                            |
//! | 6      | 1    | kind (0 models, 1 motor)                           |
//! | 7      | 1    | 0                                                  |
//! | 8      | 4    | table length                                       |
//! | 12     | 4    | CRC-32 of the table                                |
//! | 16     | 4    | generation (larger is newer; the device counts it) |
//! | 20     | 4    | 0                                                  |
//! | 24     | 4    | CRC-32 of bytes 0..24                              |
//! | 28     | 4    | 0                                                  |
//!
//! An upload erases the inactive slot, programs the table after the header, checks length, CRC and
//! structure as read back from flash, and only then programs the header: the header is the commit mark.
//! At boot a slot counts when its header, CRC and structure are all valid; the newest such slot wins.
//!
//! The slot's generation only orders the two slots; the table's own sequence number (chosen by the host,
//! inside the tagged table) is what `TableStatus` reports and what activation compares: a table whose
//! sequence is below the active one's is refused unless the host asks for a rollback, and on a device with
//! a key a table whose trailer tag is not the device's is refused.
//!
//! On a flash whose erase stalls the device ([`Flash::erase_stall_ms`] > 0: a chip running its code from
//! the flash it erases), `begin` does not erase: it answers [`WireError::Busy`] and leaves the erase of
//! the next sector the table needs due ([`TableSlots::erase_due`]); the board runs it
//! ([`TableSlots::erase_step`]) once the reply has gone out, and the host asks again after `retry_ms`.
//! Only sectors erased since boot count as erased (a sector that merely reads 0xFF may be a cut erase),
//! and only the sectors the announced table covers are erased.

use marionette_protocol::auth::Authenticator;
use marionette_protocol::table::{sequence_of, verify_tag, ModelTable, MotorTable, TableError};
use marionette_protocol::{crc32, crc32_digest, ActiveTable, TableKind, WireError};

// A slot is a region of the flash (hal.rs), so the key store takes it without importing storage.
pub use crate::hal::Slot;
use crate::hal::{Flash, FlashError};
use crate::keystore::KeyStore;
pub use crate::layout::{StorageLayout, SLOT_HEADER};

const SLOT_MAGIC: [u8; 4] = *b"MSLT";
const SLOT_VERSION: u16 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Header {
    len: u32,
    crc: u32,
    sequence: u32,
}

/// The active slot: its index, header, record count and the table's own sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Active {
    slot: usize,
    header: Header,
    count: u16,
    sequence: u32,
}

/// What an activation may take besides a valid table.
#[derive(Debug, Clone, Copy)]
pub struct Admission<'a> {
    /// The device's key: the table's tag must be its tag.
    pub auth: Option<&'a Authenticator>,
    /// The host asked for a rollback: a lower sequence than the active table's is taken.
    pub rollback: bool,
}

impl Admission<'_> {
    /// A device without a key, no rollback.
    pub const NO_KEY: Self = Self {
        auth: None,
        rollback: false,
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Upload {
    slot: usize,
    len: u32,
    crc: u32,
    received: u32,
    /// The last `held_len` bytes received, not yet programmed: a chunk that ends off a 4-byte boundary
    /// leaves its tail here until the next chunk completes the word, so that every program starts at a
    /// 4-byte aligned offset (as [`Flash::program`] promises) whatever lengths the host's chunks have.
    held: [u8; 4],
    held_len: u8,
}

fn kind_byte(kind: TableKind) -> u8 {
    match kind {
        TableKind::Models => 0,
        TableKind::Motor => 1,
    }
}

fn header_bytes(kind: TableKind, h: Header) -> [u8; SLOT_HEADER] {
    let mut b = [0u8; SLOT_HEADER];
    b[..4].copy_from_slice(&SLOT_MAGIC);
    b[4..6].copy_from_slice(&SLOT_VERSION.to_le_bytes());
    b[6] = kind_byte(kind);
    b[8..12].copy_from_slice(&h.len.to_le_bytes());
    b[12..16].copy_from_slice(&h.crc.to_le_bytes());
    b[16..20].copy_from_slice(&h.sequence.to_le_bytes());
    let crc = crc32(&b[..24]);
    b[24..28].copy_from_slice(&crc.to_le_bytes());
    b
}

fn word(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Checks a table's structure and numbers; returns the record count.
pub fn validate_table(kind: TableKind, bytes: &[u8]) -> Result<u16, TableError> {
    match kind {
        TableKind::Models => ModelTable::parse(bytes).map(|t| t.len() as u16),
        TableKind::Motor => MotorTable::parse(bytes).map(|t| t.len() as u16),
    }
}

/// How long a host waits before asking again when an erase has to wait for the player.
pub const BUSY_PLAYING_MS: u16 = 200;

/// The two slots of one table kind.
#[derive(Debug, Clone, Copy)]
pub struct TableSlots {
    kind: TableKind,
    slots: [Slot; 2],
    active: Option<Active>,
    upload: Option<Upload>,
    /// Slot and how many bytes from its base were erased since boot and not programmed since.
    erased: Option<(usize, usize)>,
    /// Slot and bytes (from its base) that a `Busy` reply promised to erase.
    erase_due: Option<(usize, usize)>,
    /// The last promised erase failed: the next `begin` says so.
    erase_failed: bool,
}

impl TableSlots {
    /// Finds the newest valid slot in `flash` (the boot-time scan).
    pub fn mount(kind: TableKind, slots: [Slot; 2], flash: &impl Flash) -> Self {
        let mut active: Option<Active> = None;
        for (i, slot) in slots.iter().enumerate() {
            if let Some(found) = Self::check(kind, i, *slot, flash.read()) {
                // Newer by serial-number arithmetic, so the generation may wrap.
                if active.is_none_or(|a| {
                    (found.header.sequence.wrapping_sub(a.header.sequence) as i32) > 0
                }) {
                    active = Some(found);
                }
            }
        }
        Self {
            kind,
            slots,
            active,
            upload: None,
            erased: None,
            erase_due: None,
            erase_failed: false,
        }
    }

    /// A slot's header if the whole slot is valid.
    fn check(kind: TableKind, index: usize, slot: Slot, mem: &[u8]) -> Option<Active> {
        let b = mem.get(slot.base..slot.base + slot.size)?;
        let valid = b[..4] == SLOT_MAGIC
            && u16::from_le_bytes([b[4], b[5]]) == SLOT_VERSION
            && b[6] == kind_byte(kind)
            && word(b, 24) == crc32(&b[..24]);
        if !valid {
            return None;
        }
        let h = Header {
            len: word(b, 8),
            crc: word(b, 12),
            sequence: word(b, 16),
        };
        let table = b.get(SLOT_HEADER..SLOT_HEADER.checked_add(h.len as usize)?)?;
        if crc32(table) != h.crc {
            return None;
        }
        let count = validate_table(kind, table).ok()?;
        Some(Active {
            slot: index,
            header: h,
            count,
            sequence: sequence_of(table)?,
        })
    }

    /// Largest table a slot takes.
    pub fn capacity(&self) -> u32 {
        (self.slots[0].size.min(self.slots[1].size) - SLOT_HEADER) as u32
    }

    /// The active table's bytes, read in place.
    pub fn active<'f>(&self, flash: &'f impl Flash) -> Option<&'f [u8]> {
        let a = self.active?;
        let base = self.slots[a.slot].base + SLOT_HEADER;
        flash.read().get(base..base + a.header.len as usize)
    }

    /// Identity of the active table.
    pub fn status(&self) -> Option<ActiveTable> {
        self.active.map(|a| ActiveTable {
            sequence: a.sequence,
            len: a.header.len,
            crc: a.header.crc,
            count: a.count,
        })
    }

    /// Starts an upload: erases the inactive slot. The active table is not touched.
    ///
    /// On a flash whose erase stalls, the slot must have been erased first, one sector per call: until it
    /// is, this answers [`WireError::Busy`] and makes the next sector's erase due (unless `may_stall` is
    /// false, as while the player moves the servos: then nothing is made due and the host just waits).
    pub fn begin(
        &mut self,
        flash: &mut impl Flash,
        len: u32,
        crc: u32,
        may_stall: bool,
    ) -> Result<(), WireError> {
        self.upload = None;
        self.erase_due = None;
        if core::mem::take(&mut self.erase_failed) {
            return Err(WireError::Flash);
        }
        if len > self.capacity() {
            return Err(WireError::TableTooLarge {
                len,
                max: self.capacity(),
            });
        }
        let slot = match self.active {
            Some(Active { slot: 0, .. }) => 1,
            _ => 0,
        };
        let s = self.slots[slot];
        let stall = flash.erase_stall_ms();
        if stall == 0 {
            flash.erase(s.base, s.size).map_err(flash_error)?;
        } else {
            let sector = flash.erase_size_at(s.base).max(1);
            let needed = (SLOT_HEADER + len as usize).div_ceil(sector) * sector;
            let done = match self.erased {
                Some((i, n)) if i == slot => n,
                _ => 0,
            };
            if done < needed.min(s.size) {
                if !may_stall {
                    return Err(WireError::Busy {
                        retry_ms: BUSY_PLAYING_MS,
                    });
                }
                self.erase_due = Some((slot, done));
                return Err(WireError::Busy { retry_ms: stall });
            }
            // Programming starts: the erased sectors are spent.
            self.erased = None;
        }
        self.upload = Some(Upload {
            slot,
            len,
            crc,
            received: 0,
            held: [0; 4],
            held_len: 0,
        });
        Ok(())
    }

    /// True when a `Busy` reply promised an erase that has not run yet.
    pub fn erase_due(&self) -> bool {
        self.erase_due.is_some()
    }

    /// Runs the erase a `Busy` reply promised: one sector of the upload slot. The device cannot answer
    /// meanwhile (that is why it said `Busy`).
    pub fn erase_step(&mut self, flash: &mut impl Flash) -> Result<(), FlashError> {
        let Some((slot, done)) = self.erase_due.take() else {
            return Ok(());
        };
        let s = self.slots[slot];
        let sector = flash.erase_size_at(s.base).max(1);
        if let Err(e) = flash.erase(s.base + done, sector.min(s.size - done)) {
            self.erased = None;
            self.erase_failed = true;
            return Err(e);
        }
        self.erased = Some((slot, done + sector));
        Ok(())
    }

    /// Appends a chunk (of any length; see `Upload::held`); returns the bytes received so far.
    pub fn chunk(
        &mut self,
        flash: &mut impl Flash,
        offset: u32,
        data: &[u8],
    ) -> Result<u32, WireError> {
        let up = self.upload.as_mut().ok_or(WireError::Unexpected)?;
        if offset != up.received {
            return Err(WireError::ChunkOffset {
                expected: up.received,
                got: offset,
            });
        }
        let end = offset.saturating_add(data.len() as u32);
        if end > up.len {
            return Err(WireError::ChunkOverrun { len: up.len, end });
        }
        let base = self.slots[up.slot].base + SLOT_HEADER;
        let last = end == up.len;
        let mut written = (up.received - up.held_len as u32) as usize;
        let mut rest = data;
        let mut result = Ok(());
        if up.held_len > 0 {
            let h = up.held_len as usize;
            let k = (4 - h).min(rest.len());
            up.held[h..h + k].copy_from_slice(&rest[..k]);
            up.held_len += k as u8;
            rest = &rest[k..];
            if up.held_len == 4 || last {
                result = flash.program(base + written, &up.held[..up.held_len as usize]);
                written += up.held_len as usize;
                up.held_len = 0;
            }
        }
        if result.is_ok() && up.held_len == 0 {
            // Everything when the table ends here, else the whole words; the tail is held.
            let body = if last { rest.len() } else { rest.len() & !3 };
            if body > 0 {
                result = flash.program(base + written, &rest[..body]);
            }
            let tail = &rest[body..];
            up.held[..tail.len()].copy_from_slice(tail);
            up.held_len = tail.len() as u8;
        }
        if let Err(e) = result {
            self.upload = None;
            return Err(flash_error(e));
        }
        up.received = end;
        Ok(end)
    }

    /// The upload's bytes in flash, once complete and with the announced CRC.
    fn uploaded<'f>(&self, flash: &'f impl Flash) -> Result<&'f [u8], WireError> {
        let up = self.upload.ok_or(WireError::Unexpected)?;
        if up.received != up.len {
            return Err(WireError::Incomplete {
                received: up.received,
                len: up.len,
            });
        }
        let base = self.slots[up.slot].base + SLOT_HEADER;
        let table = flash
            .read()
            .get(base..base + up.len as usize)
            .ok_or(WireError::Flash)?;
        let mut digest = crc32_digest();
        digest.update(table);
        let actual = digest.finalize();
        if actual != up.crc {
            return Err(WireError::TableCrc {
                expected: up.crc,
                actual,
            });
        }
        Ok(table)
    }

    /// Checks the upload as it is in flash: complete, CRC as announced, structure valid.
    pub fn verify(&self, flash: &impl Flash) -> Result<u16, WireError> {
        let table = self.uploaded(flash)?;
        validate_table(self.kind, table).map_err(WireError::Table)
    }

    /// As [`TableSlots::verify`], then the tag (with the device's key) and the sequence (not below the
    /// active table's, unless a rollback is asked for).
    fn admit(&self, flash: &impl Flash, admission: Admission<'_>) -> Result<u16, WireError> {
        let table = self.uploaded(flash)?;
        let count = validate_table(self.kind, table).map_err(WireError::Table)?;
        if let Some(auth) = admission.auth {
            if !verify_tag(table, auth) {
                return Err(WireError::TableTag(self.kind));
            }
        }
        let offered = sequence_of(table).ok_or(WireError::Flash)?;
        if let Some(a) = self.active {
            if offered < a.sequence && !admission.rollback {
                return Err(WireError::RolledBack {
                    active: a.sequence,
                    offered,
                });
            }
        }
        Ok(count)
    }

    /// Verifies the upload (structure, then the tag and the sequence as `admission` says), then programs its
    /// header: from then on it is the active table. On any error the active table stays.
    pub fn activate(
        &mut self,
        flash: &mut impl Flash,
        admission: Admission<'_>,
    ) -> Result<ActiveTable, WireError> {
        self.admit(flash, admission)?;
        let up = self.upload.take().ok_or(WireError::Unexpected)?;
        let sequence = self.active.map_or(1, |a| a.header.sequence.wrapping_add(1));
        let header = header_bytes(
            self.kind,
            Header {
                len: up.len,
                crc: up.crc,
                sequence,
            },
        );
        flash
            .program(self.slots[up.slot].base, &header)
            .map_err(flash_error)?;
        // Read back what the next boot will see.
        let found = Self::check(self.kind, up.slot, self.slots[up.slot], flash.read())
            .ok_or(WireError::Flash)?;
        self.active = Some(found);
        Ok(self.status().unwrap_or(ActiveTable {
            sequence: found.sequence,
            len: found.header.len,
            crc: found.header.crc,
            count: found.count,
        }))
    }
}

fn flash_error(_: FlashError) -> WireError {
    WireError::Flash
}

/// Both table kinds and the key store over one flash.
pub struct Storage<F: Flash> {
    flash: F,
    /// The model table slots.
    pub models: TableSlots,
    /// The motor table slots.
    pub motor: TableSlots,
    /// The key and the counter lease.
    pub keys: KeyStore,
}

/// The layout does not fit the flash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayoutError {
    /// Bytes the layout needs.
    pub needed: usize,
    /// Flash capacity.
    pub capacity: usize,
    /// Flash erase size.
    pub erase_size: usize,
}

impl core::fmt::Display for LayoutError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "slot layout needing {} bytes does not fit a flash of {} bytes with {}-byte sectors",
            self.needed, self.capacity, self.erase_size
        )
    }
}

impl<F: Flash> Storage<F> {
    /// Mounts the slots of `layout` (the boot-time scan).
    pub fn mount(flash: F, layout: StorageLayout) -> Result<Self, LayoutError> {
        if !layout.fits(flash.capacity(), flash.erase_size()) {
            return Err(LayoutError {
                needed: layout.end(),
                capacity: flash.capacity(),
                erase_size: flash.erase_size(),
            });
        }
        let models = TableSlots::mount(TableKind::Models, layout.models, &flash);
        let motor = TableSlots::mount(TableKind::Motor, layout.motor, &flash);
        let keys = KeyStore::mount(layout.keys, &flash);
        Ok(Self {
            flash,
            models,
            motor,
            keys,
        })
    }

    /// The flash.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// The flash, for fault injection in tests and emulators.
    pub fn flash_mut(&mut self) -> &mut F {
        &mut self.flash
    }

    /// Gives the flash back (to remount it, as a reboot does).
    pub fn into_flash(self) -> F {
        self.flash
    }

    /// The slots of a kind with the flash, borrowed apart.
    pub fn slots_mut(&mut self, kind: TableKind) -> (&mut TableSlots, &mut F) {
        match kind {
            TableKind::Models => (&mut self.models, &mut self.flash),
            TableKind::Motor => (&mut self.motor, &mut self.flash),
        }
    }

    /// The key store with the flash, borrowed apart.
    pub fn keys_mut(&mut self) -> (&mut KeyStore, &mut F) {
        (&mut self.keys, &mut self.flash)
    }

    /// The active model table.
    pub fn model_table(&self) -> Option<ModelTable<'_>> {
        ModelTable::open(self.models.active(&self.flash)?).ok()
    }

    /// The active motor table.
    pub fn motor_table(&self) -> Option<MotorTable<'_>> {
        MotorTable::open(self.motor.active(&self.flash)?).ok()
    }
}
