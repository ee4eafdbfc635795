//! Where the table slots and the key store's regions live on the flash, and what a layout must satisfy.

use crate::hal::Slot;

/// Bytes before the table in a slot.
pub const SLOT_HEADER: usize = 32;

/// Where the four table slots and the two key store regions live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StorageLayout {
    /// The two model table slots.
    pub models: [Slot; 2],
    /// The two motor table slots.
    pub motor: [Slot; 2],
    /// The two regions of the key store (the key and the counter lease, [`crate::keystore`]); `None` on a
    /// board that has none yet: such a device cannot be provisioned (`SetKey` answers `Flash`).
    pub keys: Option<[Slot; 2]>,
}

impl StorageLayout {
    /// The table slots packed from offset 0: models A, models B, motor A, motor B; no key store.
    pub const fn packed(model_slot: usize, motor_slot: usize) -> Self {
        Self {
            models: [
                Slot {
                    base: 0,
                    size: model_slot,
                },
                Slot {
                    base: model_slot,
                    size: model_slot,
                },
            ],
            motor: [
                Slot {
                    base: 2 * model_slot,
                    size: motor_slot,
                },
                Slot {
                    base: 2 * model_slot + motor_slot,
                    size: motor_slot,
                },
            ],
            keys: None,
        }
    }

    /// The same layout with the key store's two regions of `key_region` bytes after the motor slots.
    pub const fn with_keys(mut self, key_region: usize) -> Self {
        let base = self.motor[1].base + self.motor[1].size;
        self.keys = Some([
            Slot {
                base,
                size: key_region,
            },
            Slot {
                base: base + key_region,
                size: key_region,
            },
        ]);
        self
    }

    /// The default device layout: 2 × 256 KiB for models (64 models of 16 states in 4-D need 194 KiB),
    /// 2 × 64 KiB for motor programs, 2 × 4 KiB for the key store; 648 KiB in all.
    pub const DEFAULT: Self = Self::packed(256 * 1024, 64 * 1024).with_keys(4 * 1024);

    /// Every slot and region, with the least size each needs.
    fn all(&self) -> impl Iterator<Item = (Slot, usize)> + '_ {
        let tables = self
            .models
            .iter()
            .chain(&self.motor)
            .map(|&s| (s, SLOT_HEADER + 1));
        let keys = self
            .keys
            .iter()
            .flatten()
            .map(|&s| (s, crate::keystore::RECORD_LEN));
        tables.chain(keys)
    }

    /// Bytes the layout needs.
    pub fn end(&self) -> usize {
        self.all().map(|(s, _)| s.base + s.size).max().unwrap_or(0)
    }

    /// True when every slot and region is sector-aligned, inside `capacity`, larger than a slot header
    /// (a key region: than a key record), and disjoint from the others.
    pub fn fits(&self, capacity: usize, erase_size: usize) -> bool {
        let aligned = self.all().all(|(s, least)| {
            erase_size > 0
                && s.base % erase_size == 0
                && s.size % erase_size == 0
                && s.size >= least
        });
        let inside = self
            .all()
            .all(|(s, _)| s.base.checked_add(s.size).is_some_and(|e| e <= capacity));
        let disjoint = self.all().enumerate().all(|(i, (a, _))| {
            self.all()
                .skip(i + 1)
                .all(|(b, _)| a.base + a.size <= b.base || b.base + b.size <= a.base)
        });
        aligned && inside && disjoint
    }
}
