//! ISO-TP segmentation and the SLCAN line codec.

use marionette_protocol::can::{CanFrame, CanIds};
use marionette_protocol::isotp::*;
use marionette_protocol::slcan::{self, Command, LineReader, SlcanError};

fn transfer(msg: &[u8], block_size: u8, padding: Option<u8>) -> Vec<u8> {
    let ids = CanIds::default();
    let mut tx = IsoTpSender::new(
        IsoTpConfig {
            padding,
            ..IsoTpConfig::new(ids.host_to_device, false)
        },
        msg,
    )
    .unwrap();
    let rx_cfg = IsoTpConfig {
        block_size,
        st_min: 0xF3,
        padding,
        ..IsoTpConfig::new(ids.device_to_host, false)
    };
    let mut rx = IsoTpReceiver::<4095>::new(rx_cfg);
    for _ in 0..10_000 {
        let Some(frame) = tx.next_frame() else {
            panic!("sender stalled")
        };
        assert_eq!(frame.id, ids.host_to_device);
        assert!(frame.len <= 8 && (padding.is_none() || frame.len == 8));
        match rx.on_frame(frame.payload()) {
            RxEvent::Complete(got) => return got.to_vec(),
            RxEvent::FlowControl(fc) => {
                assert_eq!(fc.id, ids.device_to_host);
                tx.on_flow_control(fc.payload()).unwrap();
                assert_eq!(tx.st_min_us(), 300);
            }
            RxEvent::Pending => {}
            RxEvent::Failed(e, _) => panic!("{e}"),
        }
    }
    panic!("no completion")
}

#[test]
fn isotp_round_trips_every_length_class() {
    for len in [1, 6, 7, 8, 13, 14, 15, 100, 1030, 4095] {
        let msg: Vec<u8> = (0..len).map(|i| (i * 7 + 3) as u8).collect();
        for (bs, pad) in [(0, None), (1, Some(0xCC)), (3, None), (8, Some(0x00))] {
            assert_eq!(transfer(&msg, bs, pad), msg, "len {len} bs {bs}");
        }
    }
}

#[test]
fn isotp_refuses_oversized_and_reports_overflow() {
    assert_eq!(
        IsoTpSender::new(IsoTpConfig::new(1, false), &[0; 4096]).err(),
        Some(IsoTpError::Length(4096))
    );
    let msg = [1u8; 100];
    let mut tx = IsoTpSender::new(IsoTpConfig::new(1, false), &msg).unwrap();
    let mut rx = IsoTpReceiver::<64>::new(IsoTpConfig::new(2, false));
    let ff = tx.next_frame().unwrap();
    let RxEvent::Failed(IsoTpError::Length(100), Some(fc)) = rx.on_frame(ff.payload()) else {
        panic!()
    };
    assert_eq!(tx.on_flow_control(fc.payload()), Err(IsoTpError::Overflow));
    assert!(tx.is_done() && tx.next_frame().is_none());
}

#[test]
fn isotp_drops_out_of_order_frames() {
    let msg = [9u8; 30];
    let mut tx = IsoTpSender::new(IsoTpConfig::new(1, false), &msg).unwrap();
    let mut rx = IsoTpReceiver::<64>::new(IsoTpConfig::new(2, false));
    let RxEvent::FlowControl(fc) = rx.on_frame(tx.next_frame().unwrap().payload()) else {
        panic!()
    };
    tx.on_flow_control(fc.payload()).unwrap();
    let _skipped = tx.next_frame().unwrap();
    let cf2 = tx.next_frame().unwrap();
    assert_eq!(
        rx.on_frame(cf2.payload()),
        RxEvent::Failed(
            IsoTpError::WrongSequence {
                expected: 1,
                got: 2
            },
            None
        )
    );
}

#[test]
fn isotp_receiver_never_panics_on_garbage() {
    let mut rx = IsoTpReceiver::<128>::new(IsoTpConfig::new(2, false));
    let mut x = 12345u32;
    for _ in 0..20_000 {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        let len = (x >> 28) as usize % 9;
        let bytes: Vec<u8> = (0..len).map(|i| (x >> (i * 3)) as u8).collect();
        let _ = rx.on_frame(&bytes);
    }
}

#[test]
fn slcan_parses_what_python_can_sends() {
    let mut r = LineReader::<32>::new();
    let mut lines = Vec::new();
    for &b in b"C\rS6\r\rO\rO\rt6A0201FF\rT1234567A0\rr1232\r" {
        if let Some(l) = r.push(b) {
            lines.push(slcan::parse(l.unwrap()));
        }
    }
    let frame = CanFrame::new(0x6A0, false, &[0x01, 0xFF]).unwrap();
    let ext = CanFrame::new(0x1234567A, true, &[]).unwrap();
    let remote = CanFrame {
        rtr: true,
        len: 2,
        ..CanFrame::new(0x123, false, &[]).unwrap()
    };
    assert_eq!(
        lines,
        vec![
            Ok(Command::Close),
            Ok(Command::Bitrate(6)),
            Ok(Command::Empty),
            Ok(Command::Open),
            Ok(Command::Open),
            Ok(Command::Transmit(frame)),
            Ok(Command::Transmit(ext)),
            Ok(Command::Transmit(remote)),
        ]
    );
    assert_eq!(
        slcan::parse(b"T1234567A01"),
        Err(SlcanError::Malformed),
        "length 0 with a data byte"
    );
}

#[test]
fn slcan_frames_round_trip() {
    let mut buf = [0u8; 32];
    for f in [
        CanFrame::new(0x7FF, false, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::new(0, false, &[]).unwrap(),
        CanFrame::new(0x1FFF_FFFF, true, &[0xAB]).unwrap(),
    ] {
        let n = slcan::encode_frame(&f, &mut buf).unwrap();
        assert_eq!(buf[n - 1], b'\r');
        assert_eq!(slcan::parse_frame(&buf[..n - 1]), Ok(f));
    }
    let n = slcan::encode_frame(
        &CanFrame::new(0x6A8, false, &[0xDE, 0xAD]).unwrap(),
        &mut buf,
    )
    .unwrap();
    assert_eq!(&buf[..n], b"t6A82DEAD\r");
}

#[test]
fn slcan_refuses_bad_lines() {
    assert_eq!(slcan::parse(b"t12"), Err(SlcanError::Malformed));
    assert_eq!(slcan::parse(b"t1239"), Err(SlcanError::Malformed));
    assert_eq!(slcan::parse(b"t1231G0"), Err(SlcanError::Malformed));
    assert_eq!(slcan::parse(b"t8001"), Err(SlcanError::Malformed));
    assert_eq!(slcan::parse(b"S9"), Err(SlcanError::Malformed));
    assert_eq!(slcan::parse(b"Q"), Err(SlcanError::UnknownCommand(b'Q')));
    let mut r = LineReader::<4>::new();
    let got: Vec<_> = b"123456\r"
        .iter()
        .filter_map(|&b| r.push(b).map(|x| x.map(<[u8]>::to_vec)))
        .collect();
    assert_eq!(got, vec![Err(SlcanError::TooLong)]);
}
