//! The `hil-sim` binary over its serial pty, through the host's client (marionette-link): the golden hello
//! (raw bytes on the pty), a table upload verified by status, scoring and the flash file's bytes, restarts
//! on the same flash, power cuts, and damaged bytes.

use std::ffi::OsStr;
use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use marionette_link::hil_sim::POWER_CUT;
use marionette_link::{Client, ClientConfig, HilSim, LinkError, SerialTransport};
use marionette_protocol::table::{example_model_table, table_chunks};
use marionette_protocol::*;
use marionette_tests::{golden, open_serial, start_hil_sim};
use serialport::TTYPort;

type SerialClient = Client<SerialTransport<TTYPort>>;

/// The client on hil-sim's serial pty, connected (it said hello, trying `tries` times).
fn connect_trying(sim: &HilSim, tries: u32) -> SerialClient {
    let port = SerialTransport::open(&sim.serial().display().to_string()).unwrap();
    let config = ClientConfig {
        tries,
        ..ClientConfig::default()
    };
    Client::connect(port, config).unwrap()
}

fn connect(sim: &HilSim) -> SerialClient {
    connect_trying(sim, ClientConfig::default().tries)
}

/// hil-sim on `flash`, in its provisioning state and never given a key, so that the unsigned client's
/// uploads are taken (authentication is `auth.rs`'s).
fn start_with_flash(flash: &Path, extra: &[&str]) -> (HilSim, SerialClient) {
    let mut args = vec![
        OsStr::new("--provisioning"),
        OsStr::new("--flash"),
        flash.as_os_str(),
    ];
    args.extend(extra.iter().map(OsStr::new));
    let sim = start_hil_sim(&args);
    let client = connect(&sim);
    (sim, client)
}

fn active(client: &mut SerialClient) -> Option<ActiveTable> {
    client.table_status(TableKind::Models).unwrap().active
}

/// The model table slots of the default layout: A at 0, B at 256 KiB; tables start after a 32-byte header.
fn slot_bytes(flash: &Path, sequence: u32, len: u32) -> Vec<u8> {
    let image = std::fs::read(flash).unwrap();
    // Sequence 1 went to slot A, 2 to B, 3 to A...
    let base = if sequence % 2 == 1 { 0 } else { 256 * 1024 } + 32;
    image[base..base + len as usize].to_vec()
}

#[test]
fn hello_over_the_pty_is_the_golden_vector() {
    let sim = start_hil_sim::<&str>(&[]);
    let mut port = open_serial(sim.serial());
    let request = host::encode_request(
        0,
        &Request::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
        }),
    )
    .unwrap();
    assert_eq!(request, golden("HELLO_FRAME"));
    port.write_all(&request).unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut buf = [0u8; 64];
    while !got.ends_with(&[0]) && Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            got.extend_from_slice(&buf[..n]);
        }
    }
    assert_eq!(got, golden("REPLY_FRAME"), "the device's hello reply");
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
}

#[test]
fn an_uploaded_table_is_verified_active_in_flash_and_survives_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let flash = dir.path().join("flash.bin");
    let table = example_model_table(4, 6, 0.0);

    let (sim, mut client) = start_with_flash(&flash, &[]);
    assert_eq!(active(&mut client), None, "a fresh flash has no table");
    let requests = table_chunks(TableKind::Models, &table);
    let (activate, upload) = requests.split_last().unwrap();
    for r in upload {
        assert!(matches!(
            client.request(r).unwrap(),
            Response::Received { .. }
        ));
    }
    assert_eq!(
        client
            .request(&Request::TableVerify(TableKind::Models))
            .unwrap(),
        Response::Ok
    );
    assert_eq!(client.request(activate).unwrap(), Response::Ok);
    let first = active(&mut client).expect("active after the upload");
    assert_eq!(
        (first.len, first.crc, first.count, first.sequence),
        (table.len() as u32, crc32(&table), 4, 1)
    );
    drop(client);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
    assert_eq!(
        slot_bytes(&flash, 1, first.len),
        table,
        "the flash file holds the table"
    );

    // A restart boots the same table; a second upload goes to the other slot and wins.
    let (sim, mut client) = start_with_flash(&flash, &[]);
    assert_eq!(active(&mut client), Some(first));
    // The client seals it with the next sequence (and this keyless device's zero tag).
    let mut second = example_model_table(2, 3, 5.0);
    let uploaded = client.upload(TableKind::Models, &second).unwrap();
    marionette_protocol::table::seal(&mut second, 2, None).unwrap();
    assert_eq!((uploaded.sequence, uploaded.crc), (2, crc32(&second)));
    drop(client);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));

    let (sim, mut client) = start_with_flash(&flash, &[]);
    let now = active(&mut client).unwrap();
    assert_eq!((now.crc, now.sequence), (crc32(&second), 2));
    assert_eq!(slot_bytes(&flash, 2, now.len), second);
    drop(client);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
}

#[test]
fn a_power_cut_after_n_writes_then_a_restart_leaves_the_old_or_the_new_table() {
    let dir = tempfile::tempdir().unwrap();
    let flash = dir.path().join("flash.bin");
    let old = example_model_table(3, 5, 0.0);
    let new = example_model_table(3, 8, 3.0);
    let (sim, mut client) = start_with_flash(&flash, &[]);
    client.upload(TableKind::Models, &old).unwrap();
    drop(client);
    sim.terminate().unwrap();
    let image_with_old = std::fs::read(&flash).unwrap();

    // One flash write per request of the upload: Begin erases the slot, each chunk is programmed, Activate
    // programs the slot header. The last cut point is after every write.
    let writes = table_chunks(TableKind::Models, &new).len();
    let mut seen_old = 0;
    for n in 0..=writes {
        std::fs::write(&flash, &image_with_old).unwrap();
        let cut = n.to_string();
        let (sim, mut client) = start_with_flash(&flash, &["--power-cut-after", &cut]);
        // Request i is write i + 1, so request n loses power.
        for (i, request) in table_chunks(TableKind::Models, &new).iter().enumerate() {
            if i == n {
                client.set_config(ClientConfig {
                    timeout: Duration::from_millis(500),
                    tries: 1,
                });
                let cut = client.request(request);
                assert!(
                    matches!(cut, Err(LinkError::Silent { .. })),
                    "a reply after the cut: {cut:?}"
                );
                assert!(
                    sim.wait_for_line(POWER_CUT, Duration::from_secs(5)),
                    "no power-cut event after {n} writes"
                );
                let again = client.request(request);
                assert!(
                    matches!(again, Err(LinkError::Silent { .. })),
                    "still silent: {again:?}"
                );
                break;
            }
            let reply = client.request(request).unwrap();
            assert!(
                matches!(reply, Response::Ok | Response::Received { .. }),
                "{reply:?}"
            );
        }
        drop(client);
        assert_eq!(sim.terminate().unwrap().code(), Some(0));

        let (sim, mut client) = start_with_flash(&flash, &[]);
        let now = active(&mut client).expect("never no table");
        assert!(
            now.crc == crc32(&old) || now.crc == crc32(&new),
            "cut after {n} writes: CRC {:#x} is neither table's",
            now.crc
        );
        if now.crc == crc32(&old) {
            seen_old += 1;
        }
        if n == writes {
            assert_eq!(now.crc, crc32(&new), "an uncut upload is active");
        }
        drop(client);
        sim.terminate().unwrap();
    }
    assert_eq!(
        seen_old, writes,
        "every cut before the header write keeps the old table"
    );
}

#[test]
fn through_dropped_and_flipped_bytes_every_reply_that_arrives_is_right() {
    let sim = start_hil_sim(&[
        "--drop-prob",
        "0.02",
        "--flip-prob",
        "0.02",
        "--fault-seed",
        "11",
    ]);
    // The hello of `connect` is retried through the faults (about one in five exchanges comes through
    // whole); then every hello is sent once.
    let mut client = connect_trying(&sim, 30);
    let want = Response::Hello(client.hello().clone());
    client.set_config(ClientConfig {
        timeout: Duration::from_millis(100),
        tries: 1,
    });
    let hello = Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    });
    let mut good = 0;
    for _ in 0..40 {
        match client.request(&hello) {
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
        (5..40).contains(&good),
        "{good} of 40 hellos answered intact"
    );
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
}

#[test]
fn playback_shows_up_in_the_pwm_log_within_the_servo_limits() {
    use marionette_protocol::table::{motor_table, ProgramSpec};
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("pwm.txt");
    let sim = start_hil_sim(&[
        OsStr::new("--provisioning"),
        OsStr::new("--pwm-log"),
        log.as_os_str(),
    ]);
    let mut client = connect(&sim);
    let keyframes = [[1500u16; 8], [2400; 8], [600; 8]];
    let table = motor_table(&[ProgramSpec {
        concept_id: 2,
        timing: marionette_protocol::table::Timing::from_rate_hz(10),
        keyframes: &keyframes,
    }])
    .unwrap();
    client.upload(TableKind::Motor, &table).unwrap();
    client.play(2).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    drop(client);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));

    let text = std::fs::read_to_string(&log).unwrap();
    let events: Vec<[u64; 3]> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<u64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert!(
        events.len() > 8 * 5,
        "{} changes logged:\n{text}",
        events.len()
    );
    assert!(
        events.windows(2).all(|w| w[0][0] <= w[1][0]),
        "time-ordered"
    );
    assert!(
        events
            .iter()
            .all(|e| e[1] < 8 && (1000..=2000).contains(&e[2])),
        "{text}"
    );
    let ch3: Vec<u64> = events.iter().filter(|e| e[1] == 3).map(|e| e[2]).collect();
    assert!(
        ch3.windows(2).all(|w| w[0].abs_diff(w[1]) <= 20),
        "slew-limited: {ch3:?}"
    );
    assert!(
        ch3.iter().any(|&p| p > 1500),
        "channel 3 moved towards the keyframe"
    );
}
