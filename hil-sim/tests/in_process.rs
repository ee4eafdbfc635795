//! The emulated device in this process, through the public API: the host's real client (marionette-link)
//! over the in-memory serial and SLCAN links, and direct dispatch for the power-cut sweep.

mod common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use common::{golden, is_consecutive, is_flow_control, Tap, Way};
use marionette_firmware::Flash;
use marionette_hil_sim::{
    lock, FaultConfig, FaultDirection, FlashBacking, InProcessSim, MemoryPort, SimConfig,
    SimDevice, SimFlash,
};
use marionette_link::{
    Client, ClientConfig, LinkError, SerialTransport, SlcanTransport, Transport,
};
use marionette_protocol::can::CanIds;
use marionette_protocol::table::{example_model_table, table_chunks};
use marionette_protocol::*;

/// The real client over the in-memory serial link, connected (it said hello, trying `tries` times).
fn serial_client_trying(port: MemoryPort, tries: u32) -> Client<SerialTransport<MemoryPort>> {
    let transport = SerialTransport::new(port, "memory").unwrap();
    let config = ClientConfig {
        tries,
        ..ClientConfig::default()
    };
    Client::connect(transport, config).unwrap()
}

fn serial_client(port: MemoryPort) -> Client<SerialTransport<MemoryPort>> {
    serial_client_trying(port, ClientConfig::default().tries)
}

/// Waits less, once, for a device that is expected to be silent.
fn expecting_silence<T: Transport>(client: &mut Client<T>) {
    client.set_config(ClientConfig {
        timeout: Duration::from_millis(300),
        tries: 1,
    });
}

/// The emulated device booted in its provisioning state and never given a key, so that it takes the
/// client's unsigned uploads (authentication has its own tests in `tests/tests/auth.rs`).
fn open_device() -> SimConfig {
    SimConfig {
        provisioning: true,
        ..SimConfig::default()
    }
}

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
    let (_sim, mut port) = InProcessSim::serial(&open_device(), FaultConfig::default()).unwrap();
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
    let (_sim, port) = InProcessSim::serial(&open_device(), FaultConfig::default()).unwrap();
    let mut client = serial_client(port);
    let table = example_model_table(3, 4, 0.0);
    client.upload(TableKind::Models, &table).unwrap();
    let active = client
        .table_status(TableKind::Models)
        .unwrap()
        .active
        .expect("a table is active after the upload");
    assert_eq!(
        (active.len, active.crc, active.count),
        (table.len() as u32, crc32(&table), 3)
    );

    // Model 1's means: state k at (1 + k, 1.5 + k), three frames each.
    let frames: Vec<Vec<f32>> = (0..4)
        .flat_map(|k| std::iter::repeat_n(vec![1.0 + k as f32, 1.5 + k as f32], 3))
        .collect();
    let r = client.score(&frames).unwrap();
    assert_eq!((r.frames, r.best_name.as_str()), (12, "concept1"));
    assert_eq!(r.scores[0].model_id, 1);
}

#[test]
fn a_streamed_demo_gets_a_guess_every_n_frames_and_the_same_ranking_as_a_whole_one() {
    let (_sim, port) = InProcessSim::serial(&open_device(), FaultConfig::default()).unwrap();
    let mut client = serial_client(port);
    client
        .upload(TableKind::Models, &example_model_table(3, 4, 0.0))
        .unwrap();
    let frames: Vec<Vec<f32>> = (0..4)
        .flat_map(|k| std::iter::repeat_n(vec![1.0 + k as f32, 1.5 + k as f32], 3))
        .collect();
    let whole = client.score(&frames).unwrap();
    client.demo_begin(2, 5).unwrap();
    let mut guesses = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if let Some(g) = client.demo_frame(f, (i + 1) % 5 == 0).unwrap() {
            guesses.push(g);
        }
    }
    assert_eq!(
        guesses.iter().map(|g| g.frames).collect::<Vec<_>>(),
        vec![5, 10]
    );
    assert_eq!(guesses[1].score.model_id, 1, "{guesses:?}");
    assert_eq!(client.demo_end().unwrap(), whole);
}

#[test]
fn a_reboot_on_the_same_flash_keeps_the_table() {
    let config = open_device();
    let (sim, port) = InProcessSim::serial(&config, FaultConfig::default()).unwrap();
    let mut client = serial_client(port);
    let table = example_model_table(2, 3, 0.0);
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
        ..open_device()
    };
    let table = example_model_table(2, 3, 0.0);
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
    let old = example_model_table(3, 5, 0.0);
    let new = example_model_table(5, 6, 10.0);
    let clean = open_device();
    let mut base = SimDevice::boot(&clean).unwrap();
    assert!(upload_until_power_cut(&mut base, &old));
    let flash_with_old = base.into_flash();

    let mut outcomes = [0usize; 2];
    for n in 0.. {
        let flash = SimFlash::from_image(flash_with_old.read());
        let config = SimConfig {
            power_cut_after: Some(n),
            ..open_device()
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
    // An upload writes once per request: Begin erases the slot, each chunk is programmed, Activate programs
    // the slot header last. Every cut before the header's write is complete keeps the old table; the uncut
    // run activates the new one.
    let writes = table_chunks(TableKind::Models, &new).len();
    assert_eq!(outcomes, [writes, 1]);
}

#[test]
fn a_device_without_power_falls_silent() {
    let config = SimConfig {
        power_cut_after: Some(2),
        ..open_device()
    };
    let (sim, port) = InProcessSim::serial(&config, FaultConfig::default()).unwrap();
    let mut client = serial_client(port);
    let table = example_model_table(3, 5, 0.0);
    let requests = table_chunks(TableKind::Models, &table);
    // Begin's erase is write 1, chunk 1 is write 2, chunk 2 loses power.
    assert!(matches!(
        client.request(&requests[0]).unwrap(),
        Response::Received { next_offset: 0 }
    ));
    assert!(matches!(
        client.request(&requests[1]).unwrap(),
        Response::Received { .. }
    ));
    // Silence is all that is expected from here on: a short wait tells it.
    expecting_silence(&mut client);
    let cut = client.request(&requests[2]);
    assert!(
        matches!(cut, Err(LinkError::Silent { .. })),
        "no reply once power is cut: {cut:?}"
    );
    let hello = client.request(&hello());
    assert!(
        matches!(hello, Err(LinkError::Silent { .. })),
        "still silent: {hello:?}"
    );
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
    let (sim, port) = InProcessSim::serial(&open_device(), faults).unwrap();
    let want = Response::Hello(lock(sim.device()).firmware().hello_reply());
    // The hello of `connect` is retried through the faults; then every hello is sent once.
    let mut client = serial_client_trying(port, 20);
    client.set_config(ClientConfig {
        timeout: Duration::from_millis(100),
        tries: 1,
    });
    let mut good = 0;
    for _ in 0..60 {
        match client.request(&hello()) {
            Ok(r) => {
                assert_eq!(r, want, "a damaged exchange gave a wrong reply");
                good += 1;
            }
            Err(LinkError::Silent { .. }) => {}
            Err(LinkError::Refused {
                error: WireError::BadFrame,
                ..
            }) => {}
            Err(e) => panic!("a damaged exchange gave {e:?}"),
        }
    }
    assert!(
        (20..60).contains(&good),
        "{good} of 60 hellos answered intact (seed 7 gives 29)"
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
    let (_sim, port) = InProcessSim::serial(&open_device(), faults).unwrap();
    let mut client = serial_client(port);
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

/// Sends one SLCAN command line and returns the adapter's answer: `\r` for OK, BEL for an error.
fn command(port: &mut MemoryPort, line: &[u8]) -> u8 {
    port.write_all(line).unwrap();
    port.write_all(b"\r").unwrap();
    let mut b = [0u8; 1];
    port.read_exact(&mut b).unwrap();
    b[0]
}

/// The real client over the in-memory SLCAN link, through a tap that logs the lines.
fn slcan_client(
    port: MemoryPort,
    block_size: u8,
) -> (Client<SlcanTransport<Tap<MemoryPort>>>, common::Log) {
    let (tap, log) = Tap::new(port, Duration::from_millis(5));
    let transport = SlcanTransport::new(tap, "memory", CanIds::default())
        .unwrap()
        .with_block_size(block_size);
    (
        Client::connect(transport, ClientConfig::default()).unwrap(),
        log,
    )
}

#[test]
fn hello_over_slcan_is_the_golden_packet() {
    let ids = CanIds::default();
    let (_sim, mut port) = InProcessSim::slcan(&open_device(), ids).unwrap();
    port.set_timeout(Duration::from_secs(2));
    // A frame before the channel is open is refused; the commands that open it are OKed.
    assert_eq!(command(&mut port, b"t6A0020100"), 0x07);
    assert_eq!(command(&mut port, b"S6"), b'\r');
    assert_eq!(command(&mut port, b"O"), b'\r');
    let (tap, log) = Tap::new(port, Duration::ZERO);
    let mut transport = SlcanTransport::new(tap, "memory", ids).unwrap();
    transport.send(&golden("HELLO_PACKET")).unwrap();
    let reply = transport.recv(Duration::from_secs(2)).unwrap();
    assert_eq!(reply, Some(golden("REPLY_PACKET")));
    let log = log.lock().unwrap();
    assert!(
        log.iter().any(|(way, l)| *way == Way::ToHost && l == b"z"),
        "frames are acked: {log:?}"
    );
}

#[test]
fn slcan_uploads_a_table_in_several_iso_tp_messages() {
    let ids = CanIds::default();
    let (_sim, port) = InProcessSim::slcan(&open_device(), ids).unwrap();
    let (mut client, _) = slcan_client(port, 0);
    let table = example_model_table(2, 3, 0.0);
    client.upload(TableKind::Models, &table).unwrap();
    let active = client.table_status(TableKind::Models).unwrap().active;
    assert_eq!(active.unwrap().crc, crc32(&table));
}

#[test]
fn playback_is_recorded_on_the_pwm_outputs_with_device_timestamps() {
    use marionette_protocol::table::{motor_table, ProgramSpec};
    let config = SimConfig {
        clock: marionette_hil_sim::SimClock::manual(),
        ..open_device()
    };
    let mut device = SimDevice::boot(&config).unwrap();
    let rest = device.pwm().log().events.len();
    assert_eq!(rest, 8, "boot puts every channel at rest");
    let keyframes = [[1500u16; 8], [1900; 8], [1100; 8]];
    let table = motor_table(&[ProgramSpec {
        concept_id: 4,
        timing: marionette_protocol::table::Timing::from_rate_hz(5),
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
    let (_sim, port) = InProcessSim::slcan(&open_device(), ids).unwrap();
    // The client asks for flow control every 2 frames; the tap gives a device that would not wait 5 ms to
    // show it before each flow control goes out.
    let (mut client, log) = slcan_client(port, 2);
    let table = example_model_table(30, 2, 0.0);
    client.upload(TableKind::Models, &table).unwrap();
    log.lock().unwrap().clear();
    let r = client.score(&vec![vec![7.0, 7.5]; 5]).unwrap();
    assert_eq!((r.frames, r.scores.len()), (5, 30));
    assert_eq!(r.best_name.as_str(), "concept6");

    // The ranking came in blocks, and never more than 2 frames ran ahead of the client's flow control.
    let log = log.lock().unwrap();
    let mut blocks = vec![0usize];
    for (way, line) in log.iter() {
        match way {
            Way::ToDevice if is_flow_control(line) => blocks.push(0),
            Way::ToHost if is_consecutive(line) => *blocks.last_mut().unwrap() += 1,
            _ => {}
        }
    }
    assert!(blocks.len() > 10, "a multi-block reply: {blocks:?}");
    assert!(
        blocks.iter().all(|&n| n <= 2),
        "the controller waits for flow control every 2 frames: {blocks:?}"
    );
}
