//! A/B storage on a NOR flash that obeys NOR rules and loses power on request.

mod common;

use common::{table_of, Hmm, Rng};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::storage::{Admission, Storage, StorageLayout, SLOT_HEADER};
use marionette_firmware::{Flash, FlashError};
use marionette_protocol::auth::{Authenticator, Key};
use marionette_protocol::table::{motor_table, seal, ProgramSpec, TABLE_HEADER};
use marionette_protocol::{crc32, ActiveTable, TableKind, WireError};

const SECTOR: usize = 4096;
/// Two 64 KiB model slots and two 8 KiB motor slots.
const LAYOUT: StorageLayout = StorageLayout::packed(16 * SECTOR, 2 * SECTOR).with_keys(SECTOR);

fn flash_mem() -> Vec<u8> {
    vec![0xFF; LAYOUT.end()]
}

fn models(seed: u64, count: usize) -> Vec<u8> {
    let mut rng = Rng(seed);
    table_of(
        &(0..count)
            .map(|_| Hmm::random(&mut rng, 6, 2, false))
            .collect::<Vec<_>>(),
    )
}

/// Uploads `table` in 512-byte chunks and activates it.
fn upload<F: Flash>(s: &mut Storage<F>, kind: TableKind, table: &[u8]) -> Result<(), WireError> {
    let (slots, flash) = s.slots_mut(kind);
    slots.begin(flash, table.len() as u32, crc32(table), true)?;
    for (i, c) in table.chunks(512).enumerate() {
        slots.chunk(flash, (i * 512) as u32, c)?;
    }
    slots.activate(flash, Admission::NO_KEY).map(|_| ())
}

fn active_models<F: Flash>(s: &Storage<F>) -> Option<Vec<u8>> {
    s.models.active(s.flash()).map(<[u8]>::to_vec)
}

#[test]
fn nor_flash_refuses_to_program_unerased_bytes() {
    let mut mem = vec![0xFF; 2 * SECTOR];
    let mut f = FakeNor::new(&mut mem, SECTOR);
    f.program(10, &[1, 2, 3]).unwrap();
    assert_eq!(
        f.program(12, &[0xFF, 0]),
        Err(FlashError::NotErased { offset: 12 })
    );
    assert_eq!(
        f.program(2 * SECTOR - 1, &[0, 0]),
        Err(FlashError::OutOfBounds {
            offset: 2 * SECTOR - 1,
            len: 2
        })
    );
    assert_eq!(f.erase(1, SECTOR), Err(FlashError::Unaligned { offset: 1 }));
    f.erase(0, SECTOR).unwrap();
    f.program(12, &[0]).unwrap();
    assert_eq!(&f.bytes()[10..13], &[0xFF, 0xFF, 0]);
    f.cut_power_after(1);
    f.program(100, &[0; 8]).unwrap();
    assert_eq!(f.program(200, &[0; 8]), Err(FlashError::PowerCut));
    assert_eq!(
        &f.bytes()[200..208],
        &[0, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF],
        "half done"
    );
    assert_eq!(f.erase(0, SECTOR), Err(FlashError::PowerCut));
    assert_eq!(f.program(300, &[0; 8]), Err(FlashError::PowerCut));
    assert_eq!(f.bytes()[12], 0, "nothing changes once power is gone");
    assert_eq!(f.bytes()[300], 0xFF, "nothing changes once power is gone");
    assert_eq!(
        f.writes(),
        5,
        "an erase and four programs, the torn one included"
    );
    f.restore_power();
    f.erase(0, SECTOR).unwrap();
}

#[test]
fn a_power_cut_during_an_erase_erases_the_first_half() {
    let mut mem = vec![0u8; 4 * SECTOR];
    let mut f = FakeNor::new(&mut mem, SECTOR);
    f.cut_power_after(0);
    assert_eq!(f.erase(0, 4 * SECTOR), Err(FlashError::PowerCut));
    assert!(f.power_is_cut());
    assert!(f.bytes()[..2 * SECTOR].iter().all(|&b| b == 0xFF));
    assert!(f.bytes()[2 * SECTOR..].iter().all(|&b| b == 0));
}

#[test]
fn upload_activate_and_reboot_keep_the_newest_table() {
    let mut mem = flash_mem();
    let (a, b) = (models(1, 3), models(2, 5));
    let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    assert!(s.model_table().is_none());
    upload(&mut s, TableKind::Models, &a).unwrap();
    assert_eq!(s.models.status().unwrap().sequence, 1);
    let b = sealed(b, 2, None);
    upload(&mut s, TableKind::Models, &b).unwrap();
    let st = s.models.status().unwrap();
    assert_eq!((st.sequence, st.count, st.crc), (2, 5, crc32(&b)));
    // Power off: the next mount is a reboot over the same bytes.
    let s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    assert_eq!(active_models(&s), Some(b));
    assert_eq!(s.model_table().unwrap().len(), 5);
}

/// `table` with `sequence` and the tag of `key`.
fn sealed(mut table: Vec<u8>, sequence: u32, key: Option<&Authenticator>) -> Vec<u8> {
    seal(&mut table, sequence, key).unwrap();
    table
}

/// Uploads `table` and activates it as `admission` says.
fn upload_as<F: Flash>(
    s: &mut Storage<F>,
    table: &[u8],
    admission: Admission<'_>,
) -> Result<ActiveTable, WireError> {
    let (slots, flash) = s.slots_mut(TableKind::Models);
    slots.begin(flash, table.len() as u32, crc32(table), true)?;
    slots.chunk(flash, 0, table)?;
    slots.activate(flash, admission)
}

#[test]
fn a_lower_sequence_is_refused_unless_rolled_back_and_survives_a_reboot_as_active() {
    let mut mem = flash_mem();
    let (old, new) = (sealed(models(1, 2), 4, None), sealed(models(2, 3), 7, None));
    let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    upload(&mut s, TableKind::Models, &new).unwrap();
    assert_eq!(
        upload_as(&mut s, &old, Admission::NO_KEY),
        Err(WireError::RolledBack {
            active: 7,
            offered: 4
        })
    );
    assert_eq!(
        active_models(&s),
        Some(new.clone()),
        "the active table stays"
    );
    // The same sequence again is no rollback.
    assert!(upload_as(&mut s, &new, Admission::NO_KEY).is_ok());
    let rollback = Admission {
        auth: None,
        rollback: true,
    };
    let st = upload_as(&mut s, &old, rollback).unwrap();
    assert_eq!((st.sequence, st.count), (4, 2));
    // The slot generations, not the sequences, order the slots at boot: the rolled-back table stays active.
    let s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    assert_eq!(active_models(&s), Some(old));
    assert_eq!(s.models.status().unwrap().sequence, 4);
}

#[test]
fn a_keyed_device_takes_only_tables_with_its_tag() {
    let mut mem = flash_mem();
    let mine = Authenticator::new(&Key::from_bytes([1; 32]));
    let other = Authenticator::new(&Key::from_bytes([2; 32]));
    let keyed = Admission {
        auth: Some(&mine),
        rollback: false,
    };
    let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    let first = sealed(models(1, 2), 1, Some(&mine));
    upload_as(&mut s, &first, keyed).unwrap();
    for (what, table) in [
        ("no tag", sealed(models(2, 2), 2, None)),
        ("another device's", sealed(models(2, 2), 2, Some(&other))),
        ("altered after sealing", {
            let mut t = sealed(models(2, 2), 2, Some(&mine));
            t[8] = 3;
            t
        }),
    ] {
        assert_eq!(
            upload_as(&mut s, &table, keyed),
            Err(WireError::TableTag(TableKind::Models)),
            "{what}"
        );
        assert_eq!(active_models(&s), Some(first.clone()), "{what}");
    }
    let second = sealed(models(2, 2), 2, Some(&mine));
    assert_eq!(upload_as(&mut s, &second, keyed).unwrap().sequence, 2);
    // A device without a key ignores the tag.
    assert!(upload_as(
        &mut s,
        &sealed(models(3, 2), 3, Some(&other)),
        Admission::NO_KEY
    )
    .is_ok());
}

#[test]
fn a_power_cut_at_any_write_leaves_the_old_or_the_new_table() {
    let (old, new) = (models(3, 2), models(4, 4));
    let mut base = flash_mem();
    {
        let mut s = Storage::mount(FakeNor::new(&mut base, SECTOR), LAYOUT).unwrap();
        upload(&mut s, TableKind::Models, &old).unwrap();
        // A second upload, so that both slots hold tables and the cut also hits a slot in use before.
        upload(&mut s, TableKind::Models, &models(5, 1)).unwrap();
        upload(&mut s, TableKind::Models, &old).unwrap();
    }
    // Count the writes of a clean upload, then cut after each possible number.
    let clean_writes = {
        let mut mem = base.clone();
        let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
        upload(&mut s, TableKind::Models, &new).unwrap();
        s.flash().writes()
    };
    assert!(clean_writes > 5, "{clean_writes}");
    let (mut saw_old, mut saw_new) = (0, 0);
    for cut in 0..=clean_writes {
        let mut mem = base.clone();
        let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
        s.flash_mut().cut_power_after(cut);
        let r = upload(&mut s, TableKind::Models, &new);
        assert_eq!(r.is_ok(), cut >= clean_writes, "cut after {cut}: {r:?}");
        // Power off: the next mount is a reboot over the same bytes.
        // Reboot.
        let s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
        match active_models(&s) {
            Some(t) if t == old => saw_old += 1,
            Some(t) if t == new => saw_new += 1,
            other => panic!(
                "cut after {cut}: active table is {:?}",
                other.map(|t| t.len())
            ),
        }
        // And the device can still take a table.
        let mut s = s;
        upload(&mut s, TableKind::Models, &new).unwrap();
    }
    assert_eq!((saw_old, saw_new), (clean_writes, 1));
}

#[test]
fn oversized_and_malformed_tables_are_refused_and_the_old_one_stays() {
    let mut mem = flash_mem();
    let old = models(6, 2);
    let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    upload(&mut s, TableKind::Models, &old).unwrap();
    let max = (16 * SECTOR - SLOT_HEADER) as u32;
    let (slots, flash) = s.slots_mut(TableKind::Models);
    assert_eq!(
        slots.begin(flash, max + 1, 0, true),
        Err(WireError::TableTooLarge { len: max + 1, max })
    );
    // Right CRC, broken structure: a model with 0 states.
    let mut bad = models(7, 2);
    bad[TABLE_HEADER + 8 + 3] = 0; // record 0 starts after the header and two offsets
    let r = upload(&mut s, TableKind::Models, &bad);
    assert!(matches!(r, Err(WireError::Table(_))), "{r:?}");
    // Wrong CRC.
    let good = models(8, 2);
    let (slots, flash) = s.slots_mut(TableKind::Models);
    slots
        .begin(flash, good.len() as u32, crc32(&good) ^ 1, true)
        .unwrap();
    slots.chunk(flash, 0, &good).unwrap();
    assert_eq!(
        slots.activate(flash, Admission::NO_KEY),
        Err(WireError::TableCrc {
            expected: crc32(&good) ^ 1,
            actual: crc32(&good)
        })
    );
    // Chunks out of order, past the end, and an activate before the end.
    slots.begin(flash, 100, 0, true).unwrap();
    assert_eq!(
        slots.chunk(flash, 10, &[1]),
        Err(WireError::ChunkOffset {
            expected: 0,
            got: 10
        })
    );
    assert_eq!(
        slots.chunk(flash, 0, &[0; 101]),
        Err(WireError::ChunkOverrun { len: 100, end: 101 })
    );
    slots.chunk(flash, 0, &[0; 50]).unwrap();
    assert_eq!(
        slots.activate(flash, Admission::NO_KEY),
        Err(WireError::Incomplete {
            received: 50,
            len: 100
        })
    );
    // A motor table in the model slots.
    let motor = motor_table(&[ProgramSpec {
        concept_id: 1,
        timing: marionette_protocol::table::Timing::from_rate_hz(10),
        keyframes: &[[1500; 8]],
    }])
    .unwrap();
    assert!(matches!(
        upload(&mut s, TableKind::Models, &motor),
        Err(WireError::Table(_))
    ));
    assert_eq!(active_models(&s), Some(old.clone()));
    // Power off: the next mount is a reboot over the same bytes.
    let s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    assert_eq!(active_models(&s), Some(old));
}

#[test]
fn a_corrupted_slot_is_skipped_at_boot() {
    let mut mem = flash_mem();
    let (a, b) = (models(9, 1), models(10, 2));
    {
        let mut s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
        upload(&mut s, TableKind::Models, &a).unwrap();
        upload(&mut s, TableKind::Models, &b).unwrap();
    }
    // b is in slot B (second); flip a bit in its table: boot falls back to a.
    mem[16 * SECTOR + SLOT_HEADER + 20] ^= 0x01;
    let s = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT).unwrap();
    assert_eq!(active_models(&s), Some(a));
}

#[test]
fn a_layout_that_does_not_fit_is_refused() {
    let mut mem = vec![0xFF; 8 * SECTOR];
    let err = Storage::mount(FakeNor::new(&mut mem, SECTOR), LAYOUT)
        .err()
        .unwrap();
    assert!(err.to_string().contains("does not fit"), "{err}");
    let mut mem = flash_mem();
    assert!(
        Storage::mount(FakeNor::new(&mut mem, 3000), LAYOUT).is_err(),
        "unaligned slots"
    );
}

/// A flash that records where it is programmed, to hold storage to `Flash::program`'s promise.
struct Recording<'a> {
    nor: FakeNor<'a>,
    programs: Vec<(usize, usize)>,
}

impl Flash for Recording<'_> {
    fn capacity(&self) -> usize {
        self.nor.capacity()
    }
    fn erase_size(&self) -> usize {
        self.nor.erase_size()
    }
    fn read(&self) -> &[u8] {
        self.nor.read()
    }
    fn erase(&mut self, offset: usize, len: usize) -> Result<(), FlashError> {
        self.nor.erase(offset, len)
    }
    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        self.programs.push((offset, data.len()));
        self.nor.program(offset, data)
    }
}

/// Chunks of odd lengths (3, 5, 7, 509, ...) still program only at 4-byte aligned offsets, and the
/// table arrives whole.
#[test]
fn chunks_of_any_length_are_programmed_at_aligned_offsets() {
    let table = models(9, 3);
    for sizes in [&[3usize][..], &[5, 1, 2], &[7, 509], &[1], &[4, 3, 512]] {
        let mut mem = flash_mem();
        let flash = Recording {
            nor: FakeNor::new(&mut mem, SECTOR),
            programs: Vec::new(),
        };
        let mut s = Storage::mount(flash, LAYOUT).unwrap();
        let (slots, flash) = s.slots_mut(TableKind::Models);
        slots
            .begin(flash, table.len() as u32, crc32(&table), true)
            .unwrap();
        let mut at = 0;
        let mut k = 0;
        while at < table.len() {
            let n = sizes[k % sizes.len()].min(table.len() - at);
            assert_eq!(
                slots.chunk(flash, at as u32, &table[at..at + n]),
                Ok((at + n) as u32)
            );
            at += n;
            k += 1;
        }
        slots.activate(flash, Admission::NO_KEY).unwrap();
        assert_eq!(
            active_models(&s),
            Some(table.clone()),
            "chunk sizes {sizes:?}"
        );
        let unaligned: Vec<_> = s
            .flash()
            .programs
            .iter()
            .filter(|(o, _)| o % 4 != 0)
            .collect();
        assert!(
            unaligned.is_empty(),
            "chunk sizes {sizes:?}: programmed at {:?}...",
            &unaligned[..unaligned.len().min(3)]
        );
    }
}
