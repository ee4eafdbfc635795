//! The device's key and its counter lease, in two flash regions beside the table slots, power-cut safe
//! like them: after a cut at any moment the store holds the old state or the new one, never a broken one.
//!
//! Each region is a run of 64-byte records written one after the other; every record holds the whole
//! state, so the valid record with the largest generation is the state. Record layout:
//!
//! | offset | size | field                                              |
//! |--------|------|----------------------------------------------------|
//! | 0      | 4    | magic `MKEY`                                       |
//! | 4      | 4    | generation (one more than the previous record's)   |
//! | 8      | 8    | counter lease end (u64): no counter up to it may be accepted after a reboot |
//! | 16     | 1    | 1 when a key follows, 0 when none                  |
//! | 17     | 7    | 0                                                  |
//! | 24     | 32   | the key (zero when none)                           |
//! | 56     | 4    | 0                                                  |
//! | 60     | 4    | CRC-32 of bytes 0..60                              |
//!
//! A write programs the next erased record place of the region holding the newest record; when that
//! region is full it erases the other one and starts it (the full region keeps the previous state until
//! the new record is whole). Only places after the newest record, in a region whose erase completed
//! before its first record was written, are programmed.
//!
//! Endurance: the device writes a record when it provisions a key and when a signed request's counter
//! passes the lease end, which it then moves [`COUNTER_LEASE`] past that counter: one record per 4096
//! signed requests, one erase per `region size / 64` records (64 records in a 4 KiB region, 256 in a
//! 16 KiB sector), alternating between the two regions.

use marionette_protocol::auth::{Key, KEY_LEN};
use marionette_protocol::crc32;

use crate::hal::{Flash, FlashError, Slot};

/// Bytes of one record.
pub const RECORD_LEN: usize = 64;
/// How far past an accepted counter the lease end moves when the counter passes it.
pub const COUNTER_LEASE: u64 = 4096;
const MAGIC: [u8; 4] = *b"MKEY";

/// The newest state in flash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyState {
    /// The device key, if provisioned.
    pub key: Option<Key>,
    /// No counter up to this may be accepted after a reboot.
    pub lease_end: u64,
}

/// The key store over its two regions.
#[derive(Debug, Clone)]
pub struct KeyStore {
    /// `None`: the layout has no key store (nothing can be written).
    regions: Option<[Slot; 2]>,
    state: KeyState,
    generation: u32,
    /// Region of the newest record and the offset of the next erased place in it; `None` when there is
    /// no valid record yet or that region is full (the next write starts the other region).
    next: Option<(usize, usize)>,
    /// Region of the newest record.
    current: Option<usize>,
}

fn encode(generation: u32, state: &KeyState) -> [u8; RECORD_LEN] {
    let mut r = [0u8; RECORD_LEN];
    r[..4].copy_from_slice(&MAGIC);
    r[4..8].copy_from_slice(&generation.to_le_bytes());
    r[8..16].copy_from_slice(&state.lease_end.to_le_bytes());
    if let Some(key) = &state.key {
        r[16] = 1;
        r[24..24 + KEY_LEN].copy_from_slice(key.as_bytes());
    }
    let crc = crc32(&r[..60]);
    r[60..].copy_from_slice(&crc.to_le_bytes());
    r
}

fn decode(r: &[u8]) -> Option<(u32, KeyState)> {
    let r = r.get(..RECORD_LEN)?;
    if r[..4] != MAGIC || crc32(&r[..60]) != u32::from_le_bytes([r[60], r[61], r[62], r[63]]) {
        return None;
    }
    let generation = u32::from_le_bytes([r[4], r[5], r[6], r[7]]);
    let mut lease = [0u8; 8];
    lease.copy_from_slice(&r[8..16]);
    let key = match r[16] {
        0 => None,
        1 => {
            let mut k = [0u8; KEY_LEN];
            k.copy_from_slice(&r[24..24 + KEY_LEN]);
            Some(Key::from_bytes(k))
        }
        _ => return None,
    };
    Some((
        generation,
        KeyState {
            key,
            lease_end: u64::from_le_bytes(lease),
        },
    ))
}

impl KeyStore {
    /// Finds the newest valid record in the two regions (the boot-time scan); with no regions, a store
    /// that holds no key and refuses writes.
    pub fn mount(regions: Option<[Slot; 2]>, flash: &impl Flash) -> Self {
        let mem = flash.read();
        let mut best: Option<(u32, KeyState, usize, usize)> = None;
        for (i, region) in regions.iter().flatten().enumerate() {
            for off in (0..region.size / RECORD_LEN).map(|k| k * RECORD_LEN) {
                let Some((generation, state)) = mem.get(region.base + off..).and_then(decode)
                else {
                    continue;
                };
                if best.as_ref().is_none_or(|b| generation > b.0) {
                    best = Some((generation, state, i, off));
                }
            }
        }
        let (Some((generation, state, region, off)), Some(all)) = (best, regions) else {
            return Self {
                regions,
                state: KeyState {
                    key: None,
                    lease_end: 0,
                },
                generation: 0,
                next: None,
                current: None,
            };
        };
        let r = all[region];
        // The first erased place after the newest record (a cut write may have left a broken one).
        let next = (off / RECORD_LEN + 1..r.size / RECORD_LEN)
            .map(|k| k * RECORD_LEN)
            .find(|&o| {
                mem.get(r.base + o..r.base + o + RECORD_LEN)
                    .is_some_and(|b| b.iter().all(|&x| x == 0xFF))
            })
            .map(|o| (region, o));
        Self {
            regions,
            state,
            generation,
            next,
            current: Some(region),
        }
    }

    /// The newest state.
    pub fn state(&self) -> &KeyState {
        &self.state
    }

    /// Records `state` as the newest: programs one record, erasing a region first when the current one is
    /// full. On an error the previous state stays the newest, in flash and here.
    pub fn write(&mut self, flash: &mut impl Flash, state: KeyState) -> Result<(), FlashError> {
        let Some(regions) = self.regions else {
            return Err(FlashError::OutOfBounds {
                offset: 0,
                len: RECORD_LEN,
            });
        };
        let generation = self.generation.wrapping_add(1);
        let record = encode(generation, &state);
        let (region, off) = match self.next.take() {
            Some(place) => place,
            None => {
                let region = match self.current {
                    Some(0) => 1,
                    _ => 0,
                };
                let r = regions[region];
                flash.erase(r.base, r.size)?;
                (region, 0)
            }
        };
        let base = regions[region].base;
        flash.program(base + off, &record)?;
        // Read back what the next boot will see.
        let ok = flash
            .read()
            .get(base + off..)
            .and_then(decode)
            .is_some_and(|(g, s)| g == generation && s == state);
        if !ok {
            return Err(FlashError::Device);
        }
        self.generation = generation;
        self.state = state;
        self.current = Some(region);
        let following = off + RECORD_LEN;
        self.next = (following + RECORD_LEN <= regions[region].size).then_some((region, following));
        Ok(())
    }
}
