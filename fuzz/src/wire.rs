//! The byte-level edges of the link: COBS/CRC frames, ISO-TP reassembly, the SLCAN line codec.

use marionette_protocol::can::CanFrame;
use marionette_protocol::frame::{
    check_packet, decode_packet, encode_packet, frame_packet, Direction, FrameDecoder, Header,
    CRC_LEN, HEADER_LEN, MAGIC,
};
use marionette_protocol::isotp::{IsoTpConfig, IsoTpReceiver, IsoTpSender, RxEvent, MAX_MESSAGE};
use marionette_protocol::slcan::{self, Command, LineReader};
use marionette_protocol::{crc32, Request, Response, MAX_FRAME, PROTOCOL_VERSION};

/// First byte even: the rest is a byte stream for the frame decoder. Odd: the rest is a message body,
/// wrapped in a packet with a good header and CRC (bit 1 picks the direction), so that the fuzzer reaches
/// the message decoder behind the CRC.
pub fn frame(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode & 1 == 0 {
        let mut decoder = FrameDecoder::new();
        for &b in rest {
            if let Some(Ok(packet)) = decoder.push(b) {
                check_decoded(packet);
            }
        }
        return;
    }
    let direction = if mode & 2 == 0 {
        Direction::Request
    } else {
        Direction::Response
    };
    let mut packet = vec![MAGIC, PROTOCOL_VERSION as u8, direction as u8, mode >> 2];
    packet.extend_from_slice(rest);
    let crc = crc32(&packet);
    packet.extend_from_slice(&crc.to_le_bytes());
    let mut framed = vec![0u8; packet.len() * 2 + 8];
    let n = frame_packet(&packet, &mut framed).expect("the buffer fits any COBS encoding");
    let mut decoder = FrameDecoder::new();
    let mut out = None;
    for &b in &framed[..n] {
        if let Some(r) = decoder.push(b) {
            out = Some(r.map(<[u8]>::to_vec));
        }
    }
    match out {
        Some(Ok(p)) => {
            assert_eq!(p, packet, "the decoder changed a packet");
            check_decoded(&p);
        }
        Some(Err(e)) => assert!(
            n > MAX_FRAME - 1 || packet.len() < HEADER_LEN + 1 + CRC_LEN,
            "a well-framed packet of {} bytes was refused: {e}",
            packet.len()
        ),
        None => panic!("a frame ending in 0x00 gave no result"),
    }
}

/// A packet the decoder passed: its CRC holds, and whatever message it carries re-encodes to bytes that
/// decode to the same message.
fn check_decoded(packet: &[u8]) {
    assert!(
        packet.len() <= MAX_FRAME,
        "packet of {} bytes",
        packet.len()
    );
    let (content, crc) = packet.split_at(packet.len() - CRC_LEN);
    assert_eq!(
        crc32(content).to_le_bytes(),
        crc,
        "a packet with a bad CRC passed"
    );
    if let Ok((h, req)) = decode_packet::<Request>(packet, Direction::Request) {
        let mut buf = [0u8; 2048];
        if let Ok(n) = encode_packet(Header::request(h.tag), &req, &mut buf) {
            let (_, again) = decode_packet::<Request>(&buf[..n], Direction::Request)
                .expect("a re-encoded request decodes");
            assert_same_encoding(Header::request(h.tag), &again, &buf[..n]);
        }
    }
    if let Ok((h, resp)) = decode_packet::<Response>(packet, Direction::Response) {
        let mut buf = [0u8; 2048];
        if let Ok(n) = encode_packet(Header::response(h.tag), &resp, &mut buf) {
            let (_, again) = decode_packet::<Response>(&buf[..n], Direction::Response)
                .expect("a re-encoded response decodes");
            assert_same_encoding(Header::response(h.tag), &again, &buf[..n]);
        }
    }
    let _ = check_packet(packet, Direction::Request);
}

/// A decoded message encodes again to the same bytes. Compared as bytes, not with `==`: a feature value or
/// score may be a NaN, which round-trips bit for bit but is never equal to itself.
fn assert_same_encoding<M: serde::Serialize>(header: Header, message: &M, encoded: &[u8]) {
    let mut buf = [0u8; 2048];
    let n = encode_packet(header, message, &mut buf)
        .expect("a message that encoded once encodes again");
    assert_eq!(
        &buf[..n],
        encoded,
        "a message changed through decoding and encoding"
    );
}

fn isotp_config(b: u8) -> IsoTpConfig {
    let mut c = IsoTpConfig::new(0x123, b & 1 != 0);
    c.padding = (b & 2 != 0).then_some(0xAA);
    c.block_size = (b >> 2) & 0x7;
    c.st_min = 0;
    c
}

/// First byte: config. Then CAN frames as `len` (low nibble, at most 8) and `len` bytes, fed to two
/// receivers (a small and a full-size buffer). Last, the whole input is sent through a sender and must
/// arrive unchanged.
pub fn isotp(data: &[u8]) {
    let Some((&cfg, mut rest)) = data.split_first() else {
        return;
    };
    let config = isotp_config(cfg);
    let mut small = IsoTpReceiver::<16>::new(config);
    let mut full = IsoTpReceiver::<MAX_MESSAGE>::new(config);
    while let Some((&l, tail)) = rest.split_first() {
        let n = ((l & 0x0F) as usize).min(8).min(tail.len());
        let (frame, tail) = tail.split_at(n);
        rest = tail;
        if let RxEvent::Complete(m) = small.on_frame(frame) {
            assert!(
                !m.is_empty() && m.len() <= 16,
                "{} bytes in a 16-byte buffer",
                m.len()
            );
        }
        if let RxEvent::Complete(m) = full.on_frame(frame) {
            assert!(!m.is_empty() && m.len() <= MAX_MESSAGE);
        }
    }
    let message = &data[..data.len().min(MAX_MESSAGE)];
    round_trip(config, message);
}

fn round_trip(config: IsoTpConfig, message: &[u8]) {
    let mut sender = IsoTpSender::new(config, message).expect("1..=4095 bytes");
    let mut receiver = IsoTpReceiver::<MAX_MESSAGE>::new(config);
    let mut got = None;
    for _ in 0..2 * MAX_MESSAGE {
        let Some(frame) = sender.next_frame() else {
            assert!(sender.is_done(), "the sender stalled without flow control");
            break;
        };
        match receiver.on_frame(frame.payload()) {
            RxEvent::Complete(m) => got = Some(m.to_vec()),
            RxEvent::FlowControl(fc) => sender
                .on_flow_control(fc.payload())
                .expect("clear to send is accepted"),
            RxEvent::Pending => {}
            RxEvent::Failed(e, _) => panic!("a valid transfer failed: {e}"),
        }
    }
    assert_eq!(got.as_deref(), Some(message), "ISO-TP changed the message");
}

/// First byte: a CAN frame's shape for an encode → parse round trip; the rest is a stream of SLCAN lines.
pub fn slcan(data: &[u8]) {
    let Some((&shape, rest)) = data.split_first() else {
        return;
    };
    let mut reader = LineReader::<32>::new();
    for &b in rest {
        if let Some(Ok(line)) = reader.push(b) {
            assert!(line.len() <= 32);
            if let Ok(Command::Transmit(f)) = slcan::parse(line) {
                frame_round_trip(&f);
            }
        }
    }
    let id = u32::from_le_bytes([
        rest.first().copied().unwrap_or(0),
        rest.get(1).copied().unwrap_or(0),
        rest.get(2).copied().unwrap_or(0),
        rest.get(3).copied().unwrap_or(0),
    ]);
    let extended = shape & 1 != 0;
    let id = if extended {
        id & 0x1FFF_FFFF
    } else {
        id & 0x7FF
    };
    let len = ((shape >> 2) as usize % 9).min(rest.len());
    let mut f = CanFrame::new(id, extended, &rest[..len]).expect("id and length fit");
    f.rtr = shape & 2 != 0;
    if f.rtr {
        f.data = [0; 8];
    }
    frame_round_trip(&f);
}

fn frame_round_trip(f: &CanFrame) {
    let mut line = [0u8; 32];
    let n = slcan::encode_frame(f, &mut line).expect("32 bytes fit any frame");
    assert_eq!(line[n - 1], b'\r');
    let back = slcan::parse_frame(&line[..n - 1]).expect("an encoded frame parses");
    assert_eq!(&back, f, "SLCAN changed a frame");
}
