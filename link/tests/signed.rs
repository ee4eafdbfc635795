//! The signing client against a peer that answers like a provisioned device (the protocol crate's
//! encoders, no firmware): forged replies are dropped, a sealed `Replayed` moves the counter on, and the key
//! and counter files behave as documented. The client against the real firmware is in hil-sim's tests.

use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::sync::mpsc;

use marionette_link::signer::{counter_path, read_key, write_new_key, HOST_LEASE};
use marionette_link::{Client, ClientConfig, KeyFileError, SerialTransport, Signer};
use marionette_protocol::auth::{Authenticator, Key};
use marionette_protocol::frame::{decode_body, encode_packet, frame_packet, FrameDecoder};
use marionette_protocol::message::{
    ActiveTable, Capacities, HelloReply, Request, Response, TableKind, TableStatus, WireError,
};
use marionette_protocol::signed::{encode_sealed_response, open_request};
use marionette_protocol::{Header, MAX_FRAME, MAX_PACKET, PROTOCOL_VERSION};

fn hello_reply() -> Response {
    Response::Hello(HelloReply {
        protocol_version: PROTOCOL_VERSION,
        firmware_version: (0, 1, 0),
        capacities: Capacities::DEFAULT_DEVICE,
    })
}

fn genuine_status() -> Response {
    Response::TableStatus(TableStatus {
        kind: TableKind::Motor,
        active: Some(ActiveTable {
            sequence: 7,
            len: 100,
            crc: 0xABCD,
            count: 3,
        }),
    })
}

/// A provisioned device's stand-in on `socket`. Before each genuine reply it sends forgeries: a plain
/// success, and a reply sealed with another key. It refuses counters up to `mark` with a sealed
/// `Replayed`. Reports each request's counter.
fn device(mut socket: UnixStream, key: Key, mut mark: u64) -> mpsc::Receiver<u64> {
    let (tx, rx) = mpsc::channel();
    let auth = Authenticator::new(&key);
    let stranger = Authenticator::new(&Key::from_bytes([0xEE; 32]));
    std::thread::spawn(move || {
        let mut decoder = FrameDecoder::default();
        let mut buf = [0u8; 256];
        let send = |socket: &mut UnixStream, packet: &[u8]| {
            let mut frame = [0u8; MAX_FRAME];
            let n = frame_packet(packet, &mut frame).unwrap();
            socket.write_all(&frame[..n]).unwrap();
        };
        while let Ok(n) = socket.read(&mut buf) {
            if n == 0 {
                return;
            }
            for &b in &buf[..n] {
                let Some(Ok(packet)) = decoder.push(b) else {
                    continue;
                };
                let incoming = open_request(packet).unwrap();
                let sig = incoming.signature.expect("the client signs every request");
                assert!(sig.verify(&auth));
                let _ = tx.send(sig.counter);
                let request: Request = decode_body(incoming.body).unwrap();
                let mut out = [0u8; MAX_PACKET];
                let reply = if sig.counter <= mark {
                    Response::Error(WireError::Replayed { mark })
                } else {
                    mark = sig.counter;
                    match request {
                        Request::Hello(_) => hello_reply(),
                        _ => genuine_status(),
                    }
                };
                let forged = Response::TableStatus(TableStatus {
                    kind: TableKind::Motor,
                    active: None,
                });
                let n = encode_packet(Header::response(incoming.tag), &forged, &mut out).unwrap();
                send(&mut socket, &out[..n]);
                let n =
                    encode_sealed_response(incoming.tag, &forged, &sig.tag, &stranger, &mut out)
                        .unwrap();
                send(&mut socket, &out[..n]);
                let n = encode_sealed_response(incoming.tag, &reply, &sig.tag, &auth, &mut out)
                    .unwrap();
                send(&mut socket, &out[..n]);
            }
        }
    });
    rx
}

fn client(
    key: &Key,
    mark: u64,
    signer: Signer,
) -> (Client<SerialTransport<UnixStream>>, mpsc::Receiver<u64>) {
    let (host, dev) = UnixStream::pair().unwrap();
    let counters = device(dev, key.clone(), mark);
    let t = SerialTransport::new(host, "socket").unwrap();
    let c = Client::connect_signed(t, ClientConfig::default(), signer).unwrap();
    (c, counters)
}

#[test]
fn forged_replies_are_dropped_and_the_genuine_one_taken() {
    let key = Key::from_bytes([7; 32]);
    let (mut c, _) = client(&key, 0, Signer::in_memory(&key));
    for _ in 0..3 {
        let s = c.table_status(TableKind::Motor).unwrap();
        assert_eq!(Response::TableStatus(s), genuine_status());
    }
}

#[test]
fn a_sealed_replayed_moves_the_counter_past_the_mark() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("device.key");
    let key = write_new_key(&path).unwrap();
    let mark = u64::MAX / 2;
    let (mut c, counters) = client(&key, mark, Signer::from_key_file(&path).unwrap());
    // The hello was refused once, then sent again above the mark.
    let first: Vec<u64> = counters.try_iter().collect();
    assert_eq!(first.len(), 2, "{first:?}");
    assert!(first[0] <= mark && first[1] == mark + 1, "{first:?}");
    c.table_status(TableKind::Motor).unwrap();
    assert_eq!(counters.recv().unwrap(), mark + 2);
    // The counter file already reserves past what was used.
    let stored: u64 = std::fs::read_to_string(counter_path(&path))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert_eq!(stored, mark + 1 + HOST_LEASE);
}

#[test]
fn key_files_are_private_never_overwritten_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("k");
    let key = write_new_key(&path).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    assert_eq!(read_key(&path).unwrap(), key);
    assert!(matches!(
        write_new_key(&path),
        Err(KeyFileError::Exists { .. })
    ));
    assert_eq!(read_key(&path).unwrap(), key, "the key is unchanged");
    let other = dir.path().join("other");
    assert_ne!(write_new_key(&other).unwrap(), key, "keys are random");

    std::fs::write(dir.path().join("bad"), "not a key\n").unwrap();
    let e = read_key(&dir.path().join("bad")).unwrap_err();
    assert!(matches!(e, KeyFileError::Parse { .. }), "{e}");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(!format!("{e}").contains(text.trim()));
}

#[test]
fn two_signers_on_one_key_file_get_disjoint_counters() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("k");
    write_new_key(&path).unwrap();
    let mut a = Signer::from_key_file(&path).unwrap();
    let mut b = Signer::from_key_file(&path).unwrap();
    let from_a: Vec<u64> = (0..3000).map(|_| a.next_counter().unwrap()).collect();
    let from_b: Vec<u64> = (0..3000).map(|_| b.next_counter().unwrap()).collect();
    assert!(from_a.windows(2).all(|w| w[0] < w[1]));
    let a_set: std::collections::HashSet<u64> = from_a.iter().copied().collect();
    assert!(
        from_b.iter().all(|c| !a_set.contains(c)),
        "a counter was handed out twice"
    );
    // A restarted host starts above everything reserved before.
    drop((a, b));
    let mut c = Signer::from_key_file(&path).unwrap();
    let next = c.next_counter().unwrap();
    assert!(next > *from_a.iter().chain(&from_b).max().unwrap());

    std::fs::write(counter_path(&path), "garbage").unwrap();
    assert!(matches!(
        Signer::from_key_file(&path),
        Err(KeyFileError::Counter { .. })
    ));
}
