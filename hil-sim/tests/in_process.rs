//! The emulated device in this process, through the public API: over the in-memory serial and SLCAN
//! links, and by direct dispatch for the power-cut sweep.

mod common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use common::{golden, SlcanHost};
use marionette_firmware::Flash;
use marionette_hil_sim::testing::{fixture_model_table, FrameClient};
use marionette_hil_sim::{
    lock, FaultConfig, FaultDirection, FlashBacking, InProcessSim, SimConfig, SimDevice, SimFlash,
};
use marionette_protocol::can::CanIds;
use marionette_protocol::table::table_chunks;
use marionette_protocol::*;

fn hello() -> Request {
    Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    })
}

fn status(reply: Response) -> Option<ActiveTable> {
    match reply {
        Response::TableStatus(s) => s.active,
        other => panic!("expected a table status, got {other:?}"),
    }
}

#[test]
fn hello_over_the_memory_link_is_the_golden_vector() {
    let (_sim, mut port) =
        InProcessSim::serial(&SimConfig::default(), FaultConfig::default()).unwrap();
    port.write_all(&golden("HELLO_FRAME")).unwrap();
    let want = golden("REPLY_FRAME");
    let mut got = Vec::new();
    let mut buf = [0u8; 64];
    let deadline = Instant::now() + Duration::from_secs(5);
    while got.len() < want.len() && Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            got.extend_from_slice(&buf[..n]);
        }
    }
    assert_eq!(got, want);
}

#[test]
fn an_uploaded_table_is_active_and_scores_its_own_means_best() {
    let (_sim, port) = InProcessSim::serial(&SimConfig::default(), FaultConfig::default()).unwrap();
    let mut client = FrameClient::new(port);
    let table = fixture_model_table(3, 4, 0.0);
    client.upload(TableKind::Models, &table).unwrap();
    let active = status(
        client
            .request(&Request::TableStatus(TableKind::Models))
            .unwrap(),
    )
    .expect("a table is active after the upload");
    assert_eq!(
        (active.len, active.crc, active.count),
        (table.len() as u32, crc32(&table), 3)
    );

    let begin = DemoBegin {
        dim: 2,
        report_every: 0,
    };
    assert_eq!(
        client.request(&Request::DemoBegin(begin)).unwrap(),
        Response::Ok
    );
    // Model 1's means: state k at (1 + k, 1.5 + k).
    for k in 0..4 {
        for _ in 0..3 {
            let values = heapless::Vec::from_slice(&[1.0 + k as f32, 1.5 + k as f32]).unwrap();
            client
                .send(&Request::Frame(FeatureFrame { values }))
                .unwrap();
        }
    }
    match client.request(&Request::DemoEnd).unwrap() {
        Response::Ranking(r) => {
            assert_eq!((r.frames, r.best_name.as_str()), (12, "concept1"));
            assert_eq!(r.scores[0].model_id, 1);
        }
        other => panic!("expected a ranking, got {other:?}"),
    }
}

#[test]
fn a_reboot_on_the_same_flash_keeps_the_table() {
    let config = SimConfig::default();
    let (sim, port) = InProcessSim::serial(&config, FaultConfig::default()).unwrap();
    let mut client = FrameClient::new(port);
    let table = fixture_model_table(2, 3, 0.0);
    client.upload(TableKind::Models, &table).unwrap();
    drop(client);
    let mut device = sim.into_device().unwrap().reboot(&config).unwrap();
    let reply = device
        .firmware_mut()
        .handle(Request::TableStatus(TableKind::Models));
    let active = status(reply.unwrap()).expect("the table survived the reboot");
    assert_eq!(active.crc, crc32(&table));
}

#[test]
fn a_flash_file_keeps_the_table_across_devices_and_has_the_layout_size() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flash.bin");
    let config = SimConfig {
        flash: FlashBacking::File(path.clone()),
        ..SimConfig::default()
    };
    let table = fixture_model_table(2, 3, 0.0);
    let mut device = SimDevice::boot(&config).unwrap();
    for request in table_chunks(TableKind::Models, &table) {
        let reply = device.firmware_mut().handle(request).unwrap();
        assert!(
            matches!(reply, Response::Ok | Response::Received { .. }),
            "{reply:?}"
        );
    }
    device.flush().unwrap();
    drop(device);
    assert_eq!(
        std::fs::metadata(&path).unwrap().len(),
        config.layout.end() as u64
    );
    let mut device = SimDevice::boot(&config).unwrap();
    let reply = device
        .firmware_mut()
        .handle(Request::TableStatus(TableKind::Models));
    assert_eq!(status(reply.unwrap()).unwrap().crc, crc32(&table));
}

/// Uploads by direct dispatch until the power goes; returns whether the upload completed.
fn upload_until_power_cut(device: &mut SimDevice, table: &[u8]) -> bool {
    for request in table_chunks(TableKind::Models, table) {
        let reply = device.firmware_mut().handle(request);
        if device.power().is_cut() {
            return false;
        }
        assert!(
            matches!(reply, Some(Response::Ok | Response::Received { .. })),
            "{reply:?}"
        );
    }
    true
}

#[test]
fn a_power_cut_after_every_number_of_writes_leaves_the_old_or_the_new_table() {
    let old = fixture_model_table(3, 5, 0.0);
    let new = fixture_model_table(5, 6, 10.0);
    let clean = SimConfig::default();
    let mut base = SimDevice::boot(&clean).unwrap();
    assert!(upload_until_power_cut(&mut base, &old));
    let flash_with_old = base.into_flash();

    let mut outcomes = [0usize; 2];
    for n in 0.. {
        let flash = SimFlash::from_image(flash_with_old.read());
        let config = SimConfig {
            power_cut_after: Some(n),
            ..SimConfig::default()
        };
        let mut device = SimDevice::boot_on(flash, &config).unwrap();
        let completed = upload_until_power_cut(&mut device, &new);
        let mut rebooted = device.reboot(&clean).unwrap();
        let reply = rebooted
            .firmware_mut()
            .handle(Request::TableStatus(TableKind::Models));
        let active = status(reply.unwrap()).expect("a power cut never leaves no table");
        let crc = active.crc;
        assert!(
            crc == crc32(&old) || crc == crc32(&new),
            "cut after {n} writes: active CRC {crc:#x} is neither table's"
        );
        assert!(rebooted.firmware().storage().model_table().is_some());
        outcomes[usize::from(crc == crc32(&new))] += 1;
        if completed {
            assert_eq!(crc, crc32(&new), "a completed upload is active");
            break;
        }
    }
    // Cuts before the header write keep the old table; the last, uncut run activates the new one.
    assert!(outcomes[0] >= 2 && outcomes[1] >= 1, "{outcomes:?}");
}

#[test]
fn a_device_without_power_falls_silent() {
    let config = SimConfig {
        power_cut_after: Some(1),
        ..SimConfig::default()
    };
    let (sim, port) = InProcessSim::serial(&config, FaultConfig::default()).unwrap();
    let mut client = FrameClient::new(port);
    let table = fixture_model_table(3, 5, 0.0);
    let requests = table_chunks(TableKind::Models, &table);
    // Begin erases (not a program), chunk 1 is program 1, chunk 2 loses power.
    assert!(matches!(
        client.request(&requests[0]).unwrap(),
        Response::Received { next_offset: 0 }
    ));
    assert!(matches!(
        client.request(&requests[1]).unwrap(),
        Response::Received { .. }
    ));
    // Silence is all that is expected from here on: a short wait tells it.
    client.timeout = Duration::from_millis(300);
    assert!(
        client.request(&requests[2]).is_err(),
        "no reply once power is cut"
    );
    assert!(client.request(&hello()).is_err(), "still silent");
    assert!(lock(sim.device()).power().is_cut());
}

#[test]
fn damaged_bytes_never_give_a_wrong_reply() {
    let faults = FaultConfig {
        seed: 7,
        drop: 0.01,
        flip: 0.01,
        ..FaultConfig::default()
    };
    let (sim, port) = InProcessSim::serial(&SimConfig::default(), faults).unwrap();
    let mut client = FrameClient::new(port);
    let want = lock(sim.device()).firmware().hello_reply();
    for _ in 0..60 {
        client.send(&hello()).unwrap();
    }
    let replies = client.collect(Duration::from_millis(500)).unwrap();
    let good = replies
        .iter()
        .filter(|(_, r)| *r == Response::Hello(want.clone()))
        .count();
    for (_, r) in &replies {
        assert!(
            *r == Response::Hello(want.clone()) || *r == Response::Error(WireError::BadFrame),
            "a damaged exchange gave {r:?}"
        );
    }
    assert!(
        (20..60).contains(&good),
        "{good} of 60 hellos answered intact (seed 7 gives 30)"
    );
}

#[test]
fn delayed_bytes_arrive_late_and_intact() {
    let faults = FaultConfig {
        delay: 1.0,
        delay_by: Duration::from_millis(150),
        direction: FaultDirection::ToHost,
        ..FaultConfig::default()
    };
    let (_sim, port) = InProcessSim::serial(&SimConfig::default(), faults).unwrap();
    let mut client = FrameClient::new(port);
    let start = Instant::now();
    assert!(matches!(
        client.request(&hello()).unwrap(),
        Response::Hello(_)
    ));
    assert!(
        start.elapsed() >= Duration::from_millis(150),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn hello_over_slcan_is_the_golden_packet() {
    let ids = CanIds::default();
    let (_sim, mut port) = InProcessSim::slcan(&SimConfig::default(), ids).unwrap();
    // Short reads: the host polls for lines with its own deadlines.
    port.set_timeout(Duration::from_millis(1));
    let mut host = SlcanHost::new(port, ids);
    let t = Duration::from_secs(2);
    // A frame before the channel is open is refused.
    host.send_line(b"t6A0020100");
    assert_eq!(host.next_line(t).unwrap(), vec![0x07]);
    host.send_line(b"S6");
    assert_eq!(host.next_line(t).unwrap(), b"");
    host.send_line(b"O");
    assert_eq!(host.next_line(t).unwrap(), b"");
    let reply = host.exchange(&golden("HELLO_PACKET"), t).expect("a reply");
    assert_eq!(reply, golden("REPLY_PACKET"));
    assert!(host.seen.iter().any(|l| l == b"z"), "frames are acked");
}

#[test]
fn slcan_uploads_a_table_in_several_iso_tp_messages() {
    let ids = CanIds::default();
    let (_sim, mut port) = InProcessSim::slcan(&SimConfig::default(), ids).unwrap();
    // Short reads: the host polls for lines with its own deadlines.
    port.set_timeout(Duration::from_millis(1));
    let mut host = SlcanHost::new(port, ids);
    host.send_line(b"O");
    host.next_line(Duration::from_secs(1));
    let table = fixture_model_table(2, 3, 0.0);
    for (tag, request) in table_chunks(TableKind::Models, &table).iter().enumerate() {
        let packet = host::request_packet(tag as u8, request).unwrap();
        let reply = host
            .exchange(&packet, Duration::from_secs(2))
            .expect("a reply");
        let (h, r) = host::decode_response(&reply).unwrap();
        assert_eq!(h.tag, tag as u8);
        assert!(
            matches!(r, Response::Ok | Response::Received { .. }),
            "{r:?}"
        );
    }
    let packet = host::request_packet(99, &Request::TableStatus(TableKind::Models)).unwrap();
    let reply = host.exchange(&packet, Duration::from_secs(2)).unwrap();
    let active = status(host::decode_response(&reply).unwrap().1).unwrap();
    assert_eq!(active.crc, crc32(&table));
}

#[test]
fn playback_is_recorded_on_the_pwm_outputs_with_device_timestamps() {
    use marionette_protocol::table::{motor_table, ProgramSpec};
    let config = SimConfig {
        clock: marionette_hil_sim::SimClock::manual(),
        ..SimConfig::default()
    };
    let mut device = SimDevice::boot(&config).unwrap();
    let rest = device.pwm().log().events.len();
    assert_eq!(rest, 8, "boot puts every channel at rest");
    let keyframes = [[1500u16; 8], [1900; 8], [1100; 8]];
    let table = motor_table(&[ProgramSpec {
        concept_id: 4,
        frame_rate_hz: 5,
        keyframes: &keyframes,
    }])
    .unwrap();
    for request in table_chunks(TableKind::Motor, &table) {
        let reply = device.firmware_mut().handle(request).unwrap();
        assert!(
            matches!(reply, Response::Ok | Response::Received { .. }),
            "{reply:?}"
        );
    }
    let reply = device
        .firmware_mut()
        .handle(Request::Play(Play { concept_id: 4 }));
    assert_eq!(reply, Some(Response::Ok));
    let clock = device.clock().clone();
    for _ in 0..20 {
        clock.advance(20_000);
        device.firmware_mut().tick();
    }
    let log = device.pwm().log();
    let moves: Vec<_> = log.events.iter().skip(rest).collect();
    assert!(
        moves.len() >= 8 * 10,
        "{} changes in 400 ms of playback",
        moves.len()
    );
    assert!(
        moves.windows(2).all(|w| w[0].t_us <= w[1].t_us),
        "time-ordered"
    );
    assert!(moves
        .iter()
        .all(|e| e.t_us % 20_000 == 0 && e.t_us <= 400_000));
    assert!(moves.iter().all(|e| (1000..=2000).contains(&e.pulse_us)));
    let ch0: Vec<u16> = moves
        .iter()
        .filter(|e| e.channel == 0)
        .map(|e| e.pulse_us)
        .collect();
    assert!(
        ch0.windows(2).all(|w| w[0].abs_diff(w[1]) <= 20),
        "slew limit: {ch0:?}"
    );
    assert_eq!(log.current[0], *ch0.last().unwrap());
}

#[test]
fn a_long_reply_over_slcan_waits_for_flow_control_between_blocks() {
    let ids = CanIds::default();
    let (_sim, mut port) = InProcessSim::slcan(&SimConfig::default(), ids).unwrap();
    // Short reads: the host polls for lines with its own deadlines.
    port.set_timeout(Duration::from_millis(1));
    let mut host = SlcanHost::new(port, ids);
    host.send_line(b"O");
    host.next_line(Duration::from_secs(1));
    let t = Duration::from_secs(3);
    let table = fixture_model_table(30, 2, 0.0);
    let mut requests = table_chunks(TableKind::Models, &table);
    requests.push(Request::DemoBegin(DemoBegin {
        dim: 2,
        report_every: 0,
    }));
    for (tag, request) in requests.iter().enumerate() {
        let packet = host::request_packet(tag as u8, request).unwrap();
        let reply = host.exchange(&packet, t).expect("a reply");
        let r = host::decode_response(&reply).unwrap().1;
        assert!(
            matches!(r, Response::Ok | Response::Received { .. }),
            "{r:?}"
        );
    }
    for _ in 0..5 {
        let values = heapless::Vec::from_slice(&[7.0, 7.5]).unwrap();
        let frame = Request::Frame(FeatureFrame { values });
        let packet = host::request_packet(50, &frame).unwrap();
        host.send_message(&packet, Instant::now() + t).unwrap();
    }
    let packet = host::request_packet(51, &Request::DemoEnd).unwrap();
    let reply = host
        .exchange_in_blocks(&packet, 2, t)
        .expect("the whole ranking");
    assert!(
        reply.len() > 200,
        "a multi-block reply: {} bytes",
        reply.len()
    );
    match host::decode_response(&reply).unwrap() {
        (h, Response::Ranking(r)) => {
            assert_eq!((h.tag, r.frames, r.scores.len()), (51, 5, 30));
            assert_eq!(r.best_name.as_str(), "concept6");
        }
        other => panic!("expected a ranking, got {other:?}"),
    }
    assert!(
        !host.ran_ahead,
        "the controller waits for flow control every 2 frames"
    );
}
