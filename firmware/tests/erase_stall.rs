//! Uploads on a flash whose erase stalls the chip (`Flash::erase_stall_ms` > 0, as on the STM32F405):
//! `TableBegin` answers `Busy` and erases one sector per round, after its reply, only the sectors the
//! table needs, never trusting a sector that merely reads erased, and never while the servos move.

mod common;

use common::{table_of, Hmm, RecordingPwm, Rng, TestClock};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::storage::{
    Admission, StorageLayout, TableSlots, BUSY_PLAYING_MS, SLOT_HEADER,
};
use marionette_firmware::{Device, Flash, FlashError, PlayerConfig};
use marionette_protocol::{crc32, table::table_chunks, Request, Response, TableKind, WireError};

const SECTOR: usize = 4096;
const STALL_MS: u16 = 2000;
/// Model slots of four sectors, motor slots of one.
const LAYOUT: StorageLayout = StorageLayout::packed(4 * SECTOR, SECTOR);

/// A NOR flash that says its erase stalls, and counts the sectors it erases.
struct StallingNor<'a> {
    nor: FakeNor<'a>,
    erased: Vec<usize>,
    fail_erase: bool,
}

impl Flash for StallingNor<'_> {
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
        if self.fail_erase {
            return Err(FlashError::Device);
        }
        self.erased.extend((offset..offset + len).step_by(SECTOR));
        self.nor.erase(offset, len)
    }
    fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), FlashError> {
        self.nor.program(offset, data)
    }
    fn erase_stall_ms(&self) -> u16 {
        STALL_MS
    }
}

fn models(count: usize) -> Vec<u8> {
    let mut rng = Rng(7);
    table_of(
        &(0..count)
            .map(|_| Hmm::random(&mut rng, 4, 2, false))
            .collect::<Vec<_>>(),
    )
}

/// A table that needs exactly `sectors` sectors of slot (with its header).
fn sized(sectors: usize) -> Vec<u8> {
    (1..64)
        .map(models)
        .find(|t| (SLOT_HEADER + t.len()).div_ceil(SECTOR) == sectors)
        .expect("some model count fills that many sectors")
}

#[test]
fn begin_answers_busy_and_erases_one_needed_sector_per_round() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut flash = StallingNor {
        nor: FakeNor::new(&mut mem, SECTOR),
        erased: vec![],
        fail_erase: false,
    };
    let mut slots = TableSlots::mount(TableKind::Models, LAYOUT.models, &flash);
    let table = sized(2);
    let (len, crc) = (table.len() as u32, crc32(&table));
    for round in 0..2 {
        assert_eq!(
            slots.begin(&mut flash, len, crc, true),
            Err(WireError::Busy { retry_ms: STALL_MS })
        );
        assert!(slots.erase_due());
        slots.erase_step(&mut flash).unwrap();
        assert!(!slots.erase_due());
        // Sectors of slot A (at 0), in order, although they all read 0xFF from the start.
        assert_eq!(
            flash.erased,
            (0..=round).map(|s| s * SECTOR).collect::<Vec<_>>()
        );
    }
    slots.begin(&mut flash, len, crc, true).unwrap();
    assert!(!slots.erase_due());
    for (i, c) in table.chunks(512).enumerate() {
        slots.chunk(&mut flash, (i * 512) as u32, c).unwrap();
    }
    slots.activate(&mut flash, Admission::NO_KEY).unwrap();
    assert_eq!(slots.active(&flash), Some(&table[..]));
    // Only the two sectors the table covers were erased, not the slot's four.
    assert_eq!(flash.erased, vec![0, SECTOR]);

    // The next upload goes to slot B and erases again: nothing erased before counts twice.
    let table = sized(1);
    assert_eq!(
        slots.begin(&mut flash, table.len() as u32, crc32(&table), true),
        Err(WireError::Busy { retry_ms: STALL_MS })
    );
    slots.erase_step(&mut flash).unwrap();
    assert_eq!(flash.erased.last(), Some(&(4 * SECTOR)));
    slots
        .begin(&mut flash, table.len() as u32, crc32(&table), true)
        .unwrap();
}

#[test]
fn no_erase_is_made_due_while_the_servos_move() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut flash = StallingNor {
        nor: FakeNor::new(&mut mem, SECTOR),
        erased: vec![],
        fail_erase: false,
    };
    let mut slots = TableSlots::mount(TableKind::Models, LAYOUT.models, &flash);
    let table = sized(1);
    assert_eq!(
        slots.begin(&mut flash, table.len() as u32, crc32(&table), false),
        Err(WireError::Busy {
            retry_ms: BUSY_PLAYING_MS
        })
    );
    assert!(!slots.erase_due());
    assert_eq!(slots.erase_step(&mut flash), Ok(()));
    assert!(flash.erased.is_empty());
}

#[test]
fn a_failed_erase_is_reported_by_the_next_begin() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut flash = StallingNor {
        nor: FakeNor::new(&mut mem, SECTOR),
        erased: vec![],
        fail_erase: true,
    };
    let mut slots = TableSlots::mount(TableKind::Models, LAYOUT.models, &flash);
    let table = sized(1);
    let (len, crc) = (table.len() as u32, crc32(&table));
    assert!(matches!(
        slots.begin(&mut flash, len, crc, true),
        Err(WireError::Busy { .. })
    ));
    assert_eq!(slots.erase_step(&mut flash), Err(FlashError::Device));
    assert_eq!(
        slots.begin(&mut flash, len, crc, true),
        Err(WireError::Flash)
    );
    flash.fail_erase = false;
    assert!(matches!(
        slots.begin(&mut flash, len, crc, true),
        Err(WireError::Busy { .. })
    ));
    slots.erase_step(&mut flash).unwrap();
    slots.begin(&mut flash, len, crc, true).unwrap();
}

/// A host's loop over the device: on `Busy`, the board erases (`erase_step`), the host asks again.
#[test]
fn a_device_uploads_through_busy_rounds_and_scores_with_the_table() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let flash = StallingNor {
        nor: FakeNor::new(&mut mem, SECTOR),
        erased: vec![],
        fail_erase: false,
    };
    let clock = TestClock::default();
    let mut device = Device::new(
        flash,
        RecordingPwm::default(),
        clock.clone(),
        LAYOUT,
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    // Unprovisioned, in its provisioning state: it takes the upload unsigned.
    device.set_provisioning(true);
    let table = sized(3);
    let mut busy_rounds = 0;
    for req in table_chunks(TableKind::Models, &table) {
        loop {
            match device.handle(req.clone()) {
                Some(Response::Error(WireError::Busy { retry_ms })) => {
                    assert_eq!(retry_ms, STALL_MS);
                    assert!(device.erase_due());
                    device.erase_step();
                    clock.advance(retry_ms as u64 * 1000);
                    busy_rounds += 1;
                }
                Some(Response::Ok | Response::Received { .. }) => break,
                other => panic!("unexpected reply {other:?} to {req:?}"),
            }
        }
    }
    assert_eq!(busy_rounds, 3);
    assert!(!device.erase_due());
    assert_eq!(
        device.storage().models.active(device.storage().flash()),
        Some(&table[..])
    );
    assert!(matches!(
        device.handle(Request::TableStatus(TableKind::Models)),
        Some(Response::TableStatus(s)) if s.active.is_some_and(|a| a.len == table.len() as u32)
    ));
}
