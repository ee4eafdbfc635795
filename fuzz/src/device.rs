//! The device dispatcher over a NOR flash that loses power on command, after sequential-storage's
//! `map-power-cuts` target: the input is a short script of 3-byte commands (upload a table with or without
//! a power cut, reboot, line noise, a request decoded from the input, a demo, a playback), and after every
//! step the invariants are checked:
//!
//! * a table upload cut anywhere leaves the old or the new table active, and one that ran to the end
//!   leaves the new one;
//! * what the device runs is what it would boot: a fresh mount of the same flash bytes finds the same
//!   active tables, and they pass the validator;
//! * every byte the device sends back decodes as a response, and every servo pulse stays in its limits.

use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::storage::validate_table;
use marionette_firmware::{
    Clock, Device, Link, PlayerConfig, SerialPort, Storage, StorageLayout, MAX_DIM,
};
use marionette_protocol::host::{encode_request, ResponseReader};
use marionette_protocol::{
    crc32, ActiveTable, DemoBegin, FeatureFrame, Play, Request, Response, TableKind,
};

use crate::tables::{sample_model_table, sample_motor_table, CheckedPwm};

const SECTOR: usize = 1024;
const LAYOUT: StorageLayout = StorageLayout::packed(16 * SECTOR, 4 * SECTOR);
/// Commands per script, so that one input runs in milliseconds.
const MAX_STEPS: usize = 48;

/// A clock the script advances.
struct ScriptClock(u64);

impl Clock for ScriptClock {
    fn now_us(&self) -> u64 {
        self.0
    }
}

/// The host's end: collects what the device writes.
#[derive(Default)]
struct Wire(Vec<u8>);

impl Link for Wire {
    fn read(&mut self, _: &mut [u8]) -> usize {
        0
    }
    fn write(&mut self, bytes: &[u8]) {
        self.0.extend_from_slice(bytes);
    }
}

type Dev<'m> = Device<FakeNor<'m>, CheckedPwm, ScriptClock>;

struct Rig<'m> {
    device: Option<Dev<'m>>,
    port: SerialPort,
    reader: ResponseReader,
    tag: u8,
}

impl<'m> Rig<'m> {
    fn boot(flash: FakeNor<'m>, clock: ScriptClock) -> Self {
        let config = PlayerConfig::DEFAULT;
        let mut device = Device::new(flash, CheckedPwm(config), clock, LAYOUT, config)
            .expect("the layout fits the flash");
        // Booted in its provisioning state (never given a key), so that it takes unsigned uploads.
        device.set_provisioning(true);
        Rig {
            device: Some(device),
            port: SerialPort::new(),
            reader: ResponseReader::new(),
            tag: 0,
        }
    }

    fn dev(&mut self) -> &mut Dev<'m> {
        self.device.as_mut().expect("booted")
    }

    /// Power off and on: the flash keeps its bytes, everything in RAM is gone.
    fn reboot(&mut self) {
        let (mut flash, _, clock) = self.device.take().expect("booted").into_parts();
        flash.restore_power();
        *self = Rig::boot(flash, clock);
    }

    /// Feeds raw bytes; returns the responses they caused (each must decode).
    fn feed(&mut self, bytes: &[u8]) -> Vec<Response> {
        let mut wire = Wire::default();
        let device = self.device.as_mut().expect("booted");
        self.port.feed(device, bytes, &mut wire);
        self.reader
            .feed(&wire.0)
            .into_iter()
            .map(|r| r.expect("the device sent a frame that does not decode").1)
            .collect()
    }

    /// Sends a request as the host's client does: a 0x00 first (flushing whatever noise the device's
    /// decoder holds), then the frame.
    fn send(&mut self, request: &Request) -> Vec<Response> {
        self.tag = self.tag.wrapping_add(1);
        let mut frame = vec![0];
        frame.extend(encode_request(self.tag, request).expect("requests fit a frame"));
        self.feed(&frame)
    }

    fn status(&mut self, kind: TableKind) -> Option<ActiveTable> {
        let s = self.dev().storage();
        match kind {
            TableKind::Models => s.models.status(),
            TableKind::Motor => s.motor.status(),
        }
    }

    /// What runs is what boots, and it validates.
    fn check(&mut self) {
        let storage = self.dev().storage();
        let mut copy = storage.flash().bytes().to_vec();
        let live = [storage.models.status(), storage.motor.status()];
        for (kind, slots) in [
            (TableKind::Models, &storage.models),
            (TableKind::Motor, &storage.motor),
        ] {
            if let Some(t) = slots.active(storage.flash()) {
                validate_table(kind, t).expect("the active table validates");
                assert_eq!(crc32(t), slots.status().expect("active").crc);
            }
        }
        let booted = Storage::mount(FakeNor::new(&mut copy, SECTOR), LAYOUT).expect("fits");
        assert_eq!(
            [booted.models.status(), booted.motor.status()],
            live,
            "a reboot would run other tables than the device runs now"
        );
    }
}

fn identity(t: &[u8]) -> (u32, u32) {
    (t.len() as u32, crc32(t))
}

/// The script: 3-byte commands `[op, a, b]`; some commands consume more input after them.
pub fn device(data: &[u8]) {
    let tables = [
        (TableKind::Models, sample_model_table(1)),
        (TableKind::Models, sample_model_table(2)),
        (TableKind::Motor, sample_motor_table(1)),
        (TableKind::Motor, sample_motor_table(2)),
    ];
    let mut mem = vec![0xFFu8; LAYOUT.end()];
    let mut rig = Rig::boot(FakeNor::new(&mut mem, SECTOR), ScriptClock(0));
    let mut rest = data;
    for _ in 0..MAX_STEPS {
        let [op, a, b] = match rest {
            [op, a, b, tail @ ..] => {
                rest = tail;
                [*op, *a, *b]
            }
            _ => break,
        };
        rig.dev().clock_mut().0 += 1000 * (b as u64 % 64);
        match op % 6 {
            0 => {
                let (kind, table) = &tables[a as usize % tables.len()];
                upload(&mut rig, *kind, table, b);
            }
            1 => {
                let before = [rig.status(TableKind::Models), rig.status(TableKind::Motor)];
                rig.reboot();
                let after = [rig.status(TableKind::Models), rig.status(TableKind::Motor)];
                assert_eq!(before, after, "a reboot changed the active tables");
            }
            2 => {
                let (noise, tail) = rest.split_at((a as usize % 128).min(rest.len()));
                rest = tail;
                rig.feed(noise);
            }
            3 => {
                let (bytes, tail) = rest.split_at((a as usize % 64).min(rest.len()));
                rest = tail;
                if let Ok((request, _)) = postcard::take_from_bytes::<Request>(bytes) {
                    rig.send(&request);
                }
            }
            4 => demo(&mut rig, a, b),
            _ => {
                rig.send(&Request::Play(Play {
                    concept_id: a as u16 % 4,
                }));
                for _ in 0..(b % 32) {
                    rig.dev().clock_mut().0 += 20_000;
                    rig.dev().tick();
                }
            }
        }
        rig.check();
    }
}

/// Uploads `table` in chunks of a size picked by `b`; `b`'s low bits may cut power after some flash
/// writes. Then the old or the new table is active, the new one when nothing was cut.
fn upload(rig: &mut Rig<'_>, kind: TableKind, table: &[u8], b: u8) {
    let old = rig.status(kind).map(|s| (s.len, s.crc));
    let cut = (b & 0x80 != 0).then_some((b & 0x3F) as usize);
    if let Some(n) = cut {
        rig.dev().storage_mut().flash_mut().cut_power_after(n);
    }
    let chunk = [512, 256, 101, 3][(b as usize >> 6) & 1 | (b as usize & 1) << 1];
    let mut replies = rig.send(&Request::TableBegin(marionette_protocol::TableBegin {
        kind,
        len: table.len() as u32,
        crc: crc32(table),
    }));
    for (i, c) in table.chunks(chunk).enumerate() {
        replies.extend(
            rig.send(&Request::TableChunk(marionette_protocol::TableChunk {
                kind,
                offset: (i * chunk) as u32,
                data: heapless::Vec::from_slice(c).expect("chunks fit"),
            })),
        );
    }
    replies.extend(rig.send(&Request::TableActivate(kind)));
    if cut.is_some() {
        rig.reboot();
    }
    let now = rig.status(kind).map(|s| (s.len, s.crc));
    let new = Some(identity(table));
    assert!(
        now == old || now == new,
        "after an upload cut at {cut:?} the active table is neither the old nor the new one"
    );
    let all_ok = replies
        .iter()
        .all(|r| matches!(r, Response::Ok | Response::Received { .. }));
    if cut.is_none() || all_ok {
        assert_eq!(now, new, "an upload that ran to the end did not activate");
    }
}

/// A demo of `b % 16` frames in dimension `a % 5` (0 and too large included: they must be refused).
fn demo(rig: &mut Rig<'_>, a: u8, b: u8) {
    let dim = a % (MAX_DIM as u8 + 1);
    rig.send(&Request::DemoBegin(DemoBegin {
        dim,
        report_every: (b % 4) as u16,
    }));
    for k in 0..(b % 16) {
        let values = (0..dim.max(1))
            .map(|i| (k as f32 - 4.0) * (i as f32 + 1.0))
            .collect::<Vec<f32>>();
        let values = heapless::Vec::from_slice(&values).expect("at most MAX_DIM");
        rig.send(&Request::Frame(FeatureFrame { values }));
    }
    for r in rig.send(&Request::DemoEnd) {
        if let Response::Ranking(r) = r {
            assert!(r.scores.len() <= marionette_protocol::MAX_RANKING);
        }
    }
}
