//! Self-test on the emulated Cortex-M4F: the whole device stack (dispatcher, A/B storage on a RAM NOR
//! flash, streaming scorer, player) driven by protocol packets, checked against the f64 results computed by
//! `fixtures/generate.py`. Exits non-zero on any mismatch.
#![no_std]
#![no_main]

use core::mem::size_of;
use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::SerialPort;
use marionette_firmware::{Device, PlayerConfig, StorageLayout};
use marionette_protocol::frame::{decode_packet, encode_packet};
use marionette_protocol::table::{write_motor_table, ProgramSpec, TableOptions};
use marionette_protocol::*;
use marionette_qemu_m4::{
    expected, fail, frames, pass, MemPwm, StackMeter, StepClock, MODELS, MODELS_LR, SELFTEST,
};

const SECTOR: usize = 4096;
const LAYOUT: StorageLayout = StorageLayout::packed(4 * SECTOR, SECTOR).with_keys(SECTOR);

type Dev<'a> = Device<FakeNor<'a>, MemPwm, StepClock>;

fn check(ok: bool, what: &str) {
    if !ok {
        hprintln!("selftest: FAILED: {}", what);
        fail();
    }
}

/// Sends one request as a packet; returns the reply, if any.
fn send(dev: &mut Dev<'_>, tag: u8, req: &Request) -> Option<Response> {
    let mut packet = [0u8; MAX_PACKET];
    let mut reply = [0u8; MAX_PACKET];
    let n = encode_packet(Header::request(tag), req, &mut packet).unwrap_or(0);
    let m = dev.handle_packet(&packet[..n], &mut reply)?;
    match decode_packet::<Response>(&reply[..m], Direction::Response) {
        Ok((h, r)) if h.tag == tag => Some(r),
        _ => {
            check(false, "reply does not decode or has the wrong tag");
            None
        }
    }
}

fn upload(dev: &mut Dev<'_>, kind: TableKind, table: &[u8]) {
    let begin = Request::TableBegin(TableBegin {
        kind,
        len: table.len() as u32,
        crc: crc32(table),
    });
    check(
        send(dev, 1, &begin) == Some(Response::Received { next_offset: 0 }),
        "table begin",
    );
    for (i, chunk) in table.chunks(MAX_CHUNK).enumerate() {
        let data = heapless::Vec::from_slice(chunk).unwrap_or_default();
        let offset = (i * MAX_CHUNK) as u32;
        let next = offset + chunk.len() as u32;
        let r = send(
            dev,
            2,
            &Request::TableChunk(TableChunk { kind, offset, data }),
        );
        check(
            r == Some(Response::Received { next_offset: next }),
            "table chunk",
        );
    }
    check(
        send(dev, 3, &Request::TableActivate(kind)) == Some(Response::Ok),
        "table activate",
    );
}

#[entry]
fn main() -> ! {
    // The flash lives in a static, so that the stack meter sees only what the firmware uses.
    let Some(mem) = cortex_m::singleton!(: [u8; 12 * SECTOR] = [0xFF; 12 * SECTOR]) else {
        fail()
    };
    let stack = StackMeter::paint();
    run(mem);
    hprintln!(
        "stack_bytes: {} (device calls, with this test's own frames)",
        stack.peak()
    );
    left_to_right();
    hprintln!(
        "device_ram_bytes: {} (Device) + {} (SerialPort buffers)",
        size_of::<Dev<'_>>(),
        size_of::<SerialPort>()
    );
    pass()
}

fn run(mem: &'static mut [u8]) {
    let flash = FakeNor::new(mem, SECTOR);
    let Ok(mut dev) = Device::new(
        flash,
        MemPwm::default(),
        StepClock(0),
        LAYOUT,
        PlayerConfig::DEFAULT,
    ) else {
        check(false, "layout");
        fail()
    };
    // In its provisioning state and never given a key: it takes the unsigned uploads below.
    dev.set_provisioning(true);

    let hello = send(
        &mut dev,
        0,
        &Request::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
        }),
    );
    check(
        matches!(hello, Some(Response::Hello(h)) if h.capacities.max_models == 64),
        "hello",
    );
    let stale = send(
        &mut dev,
        0,
        &Request::Hello(Hello {
            protocol_version: 99,
        }),
    );
    check(
        stale
            == Some(Response::Error(WireError::VersionMismatch {
                device: PROTOCOL_VERSION,
                host: 99,
            })),
        "stale hello",
    );

    upload(&mut dev, TableKind::Models, MODELS);
    let status = send(&mut dev, 4, &Request::TableStatus(TableKind::Models));
    check(
        matches!(status, Some(Response::TableStatus(s)) if s.active.is_some_and(|a| a.crc == expected::MODELS_CRC && a.count == 12)),
        "model table status",
    );

    let begin = send(
        &mut dev,
        5,
        &Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 20,
        }),
    );
    check(begin == Some(Response::Ok), "demo begin");
    let mut guesses = 0;
    for f in frames(SELFTEST) {
        let values = heapless::Vec::from_slice(&f).unwrap_or_default();
        match send(&mut dev, 6, &Request::Frame(FeatureFrame { values })) {
            None => {}
            Some(Response::Guess(_)) => guesses += 1,
            Some(_) => check(false, "frame reply"),
        }
    }
    check(guesses == SELFTEST.len() / 8 / 20, "best-guess reports");
    let Some(Response::Ranking(ranking)) = send(&mut dev, 7, &Request::DemoEnd) else {
        check(false, "ranking");
        fail()
    };
    check(
        ranking.scores.len() == expected::EXPECTED.len(),
        "ranking length",
    );
    let mut worst = 0.0f64;
    for (got, &(id, want)) in ranking.scores.iter().zip(expected::EXPECTED.iter()) {
        let err = (got.log_likelihood as f64 - want).abs();
        let tol = (1e-3 * want.abs()).max(1e-2);
        hprintln!(
            "model {:2}: firmware {:.4} reference {:.4}",
            got.model_id,
            got.log_likelihood,
            want
        );
        check(got.model_id == id, "ranking order");
        check(err <= tol, "log-likelihood within 1e-3 relative");
        worst = worst.max(err / want.abs());
    }
    check(ranking.best_name.as_str() == "circle", "best concept name");

    // The player: a program, its pulses within limits, and stop.
    let mut motor = [0u8; 256];
    let kf = [[1100u16; 8], [1900; 8]];
    let n = write_motor_table(
        &TableOptions::default(),
        &[ProgramSpec {
            concept_id: 5,
            timing: marionette_protocol::table::Timing::from_rate_hz(2),
            keyframes: &kf,
        }],
        &mut motor,
    )
    .unwrap_or(0);
    upload(&mut dev, TableKind::Motor, &motor[..n]);
    check(
        send(&mut dev, 8, &Request::Play(Play { concept_id: 5 })) == Some(Response::Ok),
        "play",
    );
    let mut last = dev.pwm().0;
    for _ in 0..30 {
        dev.clock_mut().0 += 20_000;
        dev.tick();
        let now = dev.pwm().0;
        let in_limits = now.iter().all(|p| (1000..=2000).contains(p));
        let slew = now
            .iter()
            .zip(&last)
            .all(|(a, b)| (*a as i32 - *b as i32).abs() <= 20);
        check(in_limits && slew, "player limits");
        last = now;
    }
    check(last[0] > 1500, "player moved");
    check(
        send(&mut dev, 9, &Request::Stop) == Some(Response::Ok),
        "stop",
    );

    hprintln!(
        "selftest: ok (12 models, {} frames, worst relative error {:e})",
        ranking.frames,
        worst
    );
}

/// The learner's left-to-right models (banded scaled step) on the self-test demo, read in place, against
/// the host's f64 scores.
fn left_to_right() {
    let Ok(table) = marionette_protocol::table::ModelTable::parse(MODELS_LR) else {
        check(false, "left-to-right table");
        fail()
    };
    let mut scorer = marionette_firmware::Scorer::new();
    scorer.begin(&table);
    for f in frames(SELFTEST) {
        scorer.push(&table, &f);
    }
    let ranking = scorer.ranking(&table);
    let mut worst = 0.0f64;
    for (got, &(id, want)) in ranking.scores.iter().zip(expected::EXPECTED_LR.iter()) {
        let err = (got.log_likelihood as f64 - want).abs();
        check(got.model_id == id, "left-to-right ranking order");
        check(
            err <= (1e-3 * want.abs()).max(1e-2),
            "left-to-right log-likelihood within 1e-3 relative",
        );
        worst = worst.max(err / want.abs());
    }
    check(
        ranking.scores.len() == expected::EXPECTED_LR.len(),
        "left-to-right ranking length",
    );
    hprintln!(
        "selftest: left-to-right ok (12 models, worst relative error {:e})",
        worst
    );
}
