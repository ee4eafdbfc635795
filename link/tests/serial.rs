//! The client and the serial transport over a Unix socket pair, against a peer that answers like a device
//! (the protocol crate's encoders, no firmware): retries keep their tag, silence and version mismatches are
//! reported by name. The client against the real firmware is in hil-sim's tests.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::mpsc;
use std::time::Duration;

use marionette_link::{Client, ClientConfig, LinkError, SerialTransport};
use marionette_protocol::frame::FrameDecoder;
use marionette_protocol::host::{decode_request, encode_response};
use marionette_protocol::message::{
    Capacities, HelloReply, Request, Response, TableKind, TableStatus, WireError,
};
use marionette_protocol::PROTOCOL_VERSION;

fn hello_reply(version: u16) -> Response {
    Response::Hello(HelloReply {
        protocol_version: version,
        firmware_version: (0, 1, 0),
        capacities: Capacities::DEFAULT_DEVICE,
    })
}

/// A peer on `socket` that ignores the first `ignore` requests and answers the rest with `reply`; it
/// reports the tag of every request it reads.
fn peer(socket: UnixStream, ignore: usize, reply: Response) -> mpsc::Receiver<u8> {
    damaging_peer(socket, ignore, reply, false)
}

/// [`peer`], flipping a byte of every reply when `damage` is set (a noisy line: the device answers, the
/// host never gets a good reply).
fn damaging_peer(
    mut socket: UnixStream,
    ignore: usize,
    reply: Response,
    damage: bool,
) -> mpsc::Receiver<u8> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut decoder = FrameDecoder::default();
        let mut buf = [0u8; 256];
        let mut seen = 0;
        while let Ok(n) = socket.read(&mut buf) {
            if n == 0 {
                return;
            }
            for &b in &buf[..n] {
                let Some(Ok(packet)) = decoder.push(b) else {
                    continue;
                };
                let (header, _) = decode_request(packet).expect("the client sends valid requests");
                let _ = tx.send(header.tag);
                seen += 1;
                if seen > ignore {
                    let mut frame = encode_response(header.tag, &reply).unwrap();
                    if damage {
                        // Another non-zero byte: the frame keeps its end but fails its CRC (or COBS).
                        frame[3] = if frame[3] == 0x55 { 0x56 } else { 0x55 };
                    }
                    if socket.write_all(&frame).is_err() {
                        return;
                    }
                }
            }
        }
    });
    rx
}

fn quick() -> ClientConfig {
    ClientConfig {
        timeout: Duration::from_millis(100),
        tries: 3,
    }
}

#[test]
fn a_lost_hello_is_sent_again_with_the_same_tag() {
    let (host, device) = UnixStream::pair().unwrap();
    let tags = peer(device, 1, hello_reply(PROTOCOL_VERSION));
    let client = Client::connect(SerialTransport::new(host, "socket").unwrap(), quick()).unwrap();
    assert_eq!(client.hello().capacities.max_models, 64);
    let (first, second) = (tags.recv().unwrap(), tags.recv().unwrap());
    assert_eq!(first, second, "the retry repeats the tag");
    assert_ne!(first, 0, "tag 0 is the device's for unreadable headers");
    assert_eq!(client.describe(), "serial socket");
}

/// A device that answers but whose replies arrive damaged is not "disconnected or unpowered".
#[test]
fn replies_lost_on_the_way_are_not_reported_as_a_silent_device() {
    let (host, device) = UnixStream::pair().unwrap();
    let _tags = damaging_peer(device, 0, hello_reply(PROTOCOL_VERSION), true);
    let e = Client::connect(SerialTransport::new(host, "socket").unwrap(), quick())
        .err()
        .expect("no good reply, no client");
    assert!(
        matches!(
            e,
            LinkError::Silent {
                tries: 3,
                heard: 1..,
                ..
            }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("damaged or unrelated packets came back") && !msg.contains("powered"),
        "{msg}"
    );
}

#[test]
fn a_silent_device_is_named_with_the_command_and_the_tries() {
    let (host, device) = UnixStream::pair().unwrap();
    let tags = peer(device, usize::MAX, hello_reply(PROTOCOL_VERSION));
    let e = Client::connect(SerialTransport::new(host, "socket").unwrap(), quick())
        .err()
        .expect("no reply, no client");
    assert!(matches!(e, LinkError::Silent { tries: 3, .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("serial socket")
            && msg.contains("no reply to Hello after 3 tries")
            && msg.contains("is the device connected and powered?"),
        "{msg}"
    );
    assert_eq!(tags.try_iter().count(), 3);
}

#[test]
fn a_device_of_another_version_is_refused_by_version() {
    let (host, device) = UnixStream::pair().unwrap();
    let _tags = peer(device, 0, hello_reply(PROTOCOL_VERSION + 1));
    let e = Client::connect(SerialTransport::new(host, "socket").unwrap(), quick())
        .err()
        .expect("another version, no client");
    assert!(
        matches!(e, LinkError::Version { device, host, .. } if device == PROTOCOL_VERSION + 1 && host == PROTOCOL_VERSION),
        "{e:?}"
    );
}

#[test]
fn a_port_that_fails_is_an_io_error_whose_source_is_the_os_error() {
    let (host, device) = UnixStream::pair().unwrap();
    drop(device);
    let e = SerialTransport::new(host, "socket")
        .err()
        .expect("writing to a closed socket fails");
    assert!(matches!(&e, LinkError::Io { op: "writing", .. }), "{e:?}");
    let source = std::error::Error::source(&e).expect("the OS error is the source");
    assert!(
        !e.to_string().contains(&source.to_string()),
        "said once: {e}"
    );
}

/// A peer that answers the requests it reads with `replies`, in order, and reports each request's tag.
fn scripted_peer(mut socket: UnixStream, replies: Vec<Response>) -> mpsc::Receiver<(u8, Request)> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut decoder = FrameDecoder::default();
        let mut buf = [0u8; 256];
        let mut replies = replies.into_iter();
        while let Ok(n) = socket.read(&mut buf) {
            if n == 0 {
                return;
            }
            for &b in &buf[..n] {
                let Some(Ok(packet)) = decoder.push(b) else {
                    continue;
                };
                let (header, req) =
                    decode_request(packet).expect("the client sends valid requests");
                let _ = tx.send((header.tag, req));
                let Some(reply) = replies.next() else { return };
                if socket
                    .write_all(&encode_response(header.tag, &reply).unwrap())
                    .is_err()
                {
                    return;
                }
            }
        }
    });
    rx
}

#[test]
fn a_busy_device_is_asked_again_after_its_wait_with_a_new_tag() {
    let (host, device) = UnixStream::pair().unwrap();
    let status = Response::TableStatus(TableStatus {
        kind: TableKind::Models,
        active: None,
    });
    let busy = Response::Error(WireError::Busy { retry_ms: 150 });
    let seen = scripted_peer(
        device,
        vec![hello_reply(PROTOCOL_VERSION), busy.clone(), busy, status],
    );
    let mut client =
        Client::connect(SerialTransport::new(host, "socket").unwrap(), quick()).unwrap();
    let started = std::time::Instant::now();
    let got = client.table_status(TableKind::Models).unwrap();
    assert_eq!(got.active, None);
    assert!(
        started.elapsed() >= Duration::from_millis(300),
        "two waits of retry_ms"
    );
    let requests: Vec<(u8, Request)> = seen.try_iter().collect();
    assert_eq!(requests.len(), 4);
    assert!(requests[1..]
        .iter()
        .all(|(_, r)| *r == Request::TableStatus(TableKind::Models)));
    let tags: Vec<u8> = requests[1..].iter().map(|(t, _)| *t).collect();
    assert!(
        tags[0] != tags[1] && tags[1] != tags[2],
        "each ask after Busy has its own tag: {tags:?}"
    );
}
