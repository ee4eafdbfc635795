//! The device over CAN: ISO-TP requests and replies through the firmware's CanPort, against the protocol
//! crate's host-side sender and receiver.

mod common;

use common::{table_of, Hmm, RecordingPwm, Rng, TestClock};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::{CanPort, Clock, Device, PlayerConfig, StorageLayout};
use marionette_protocol::can::{CanFrame, CanIds};
use marionette_protocol::host::{decode_response, request_packet};
use marionette_protocol::isotp::{IsoTpConfig, IsoTpReceiver, IsoTpSender, RxEvent};
use marionette_protocol::table::table_chunks;
use marionette_protocol::*;

type Dev<'a> = Device<FakeNor<'a>, RecordingPwm, TestClock>;

/// Sends one request over ISO-TP and collects the reply; the host asks for `block_size` and `st_min`.
fn exchange(
    dev: &mut Dev<'_>,
    port: &mut CanPort,
    req: &Request,
    block_size: u8,
    st_min: u8,
) -> Option<Response> {
    let ids = port.ids();
    let packet = request_packet(9, req).unwrap();
    let mut tx = IsoTpSender::new(IsoTpConfig::new(ids.host_to_device, false), &packet).unwrap();
    let host_cfg = IsoTpConfig {
        block_size,
        st_min,
        ..IsoTpConfig::new(ids.host_to_device, false)
    };
    let mut rx = IsoTpReceiver::<4095>::new(host_cfg);
    let mut to_device: Vec<CanFrame> = vec![];
    let mut from_device: Vec<CanFrame> = vec![];
    let clock = dev.clock().clone();
    for _ in 0..10_000 {
        if let Some(f) = tx.next_frame() {
            to_device.push(f);
        }
        for f in std::mem::take(&mut to_device) {
            port.on_frame(dev, &f, &mut |out| from_device.push(out));
        }
        clock.advance(1_000);
        port.poll(clock.now_us(), &mut |out| from_device.push(out));
        for f in std::mem::take(&mut from_device) {
            assert_eq!(f.id, ids.device_to_host);
            if f.data[0] >> 4 == 3 {
                tx.on_flow_control(f.payload()).unwrap();
                continue;
            }
            match rx.on_frame(f.payload()) {
                RxEvent::Complete(p) => {
                    let (h, r) = decode_response(p).unwrap();
                    assert_eq!(h.tag, 9);
                    return Some(r);
                }
                RxEvent::FlowControl(fc) => to_device.push(fc),
                RxEvent::Pending => {}
                RxEvent::Failed(e, _) => panic!("{e}"),
            }
        }
        if tx.is_done()
            && !port.is_sending()
            && to_device.is_empty()
            && matches!(req, Request::Frame(_))
        {
            return None;
        }
    }
    panic!("no reply")
}

#[test]
fn hello_table_upload_and_a_ranking_over_can() {
    let mut mem = vec![0xFF; StorageLayout::DEFAULT.end()];
    let mut dev = Device::new(
        FakeNor::new(&mut mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        StorageLayout::DEFAULT,
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    // Unprovisioned, in its provisioning state: it takes the upload unsigned.
    dev.set_provisioning(true);
    let mut port = CanPort::new(CanIds::default(), Some(0xCC));
    let hello = exchange(
        &mut dev,
        &mut port,
        &Request::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
        }),
        0,
        0,
    );
    assert_eq!(hello, Some(Response::Hello(dev.hello_reply())));

    let mut rng = Rng(2);
    let hmms: Vec<Hmm> = (0..40)
        .map(|_| Hmm::random(&mut rng, 4, 2, false))
        .collect();
    for r in table_chunks(TableKind::Models, &table_of(&hmms)) {
        let reply = exchange(&mut dev, &mut port, &r, 0, 0);
        assert!(
            matches!(reply, Some(Response::Received { .. } | Response::Ok)),
            "{reply:?}"
        );
    }
    exchange(
        &mut dev,
        &mut port,
        &Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 0,
        }),
        0,
        0,
    );
    for f in hmms[7].sample(&mut rng, 12).chunks_exact(2) {
        let frame = Request::Frame(FeatureFrame {
            values: heapless::Vec::from_slice(f).unwrap(),
        });
        assert_eq!(exchange(&mut dev, &mut port, &frame, 0, 0), None);
    }
    // A ranking of 40 models is a long reply: the host asks for blocks of 3 frames, 2 ms apart.
    let Some(Response::Ranking(r)) = exchange(&mut dev, &mut port, &Request::DemoEnd, 3, 2) else {
        panic!()
    };
    assert_eq!((r.frames, r.scores.len()), (12, 40));
}

#[test]
fn frames_on_other_ids_and_garbage_are_ignored() {
    let mut mem = vec![0xFF; StorageLayout::packed(4096, 4096).with_keys(4096).end()];
    let mut dev = Device::new(
        FakeNor::new(&mut mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        StorageLayout::packed(4096, 4096).with_keys(4096),
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    let mut port = CanPort::new(CanIds::default(), None);
    let mut sent = vec![];
    let other = CanFrame::new(0x123, false, &[0x02, 0x00, 0x00]).unwrap();
    port.on_frame(&mut dev, &other, &mut |f| sent.push(f));
    let mut x = 99u32;
    for _ in 0..5000 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let len = (x >> 29) as usize;
        let bytes: Vec<u8> = (0..len).map(|i| (x >> (3 * i)) as u8).collect();
        let f = CanFrame::new(0x6A0, false, &bytes).unwrap();
        port.on_frame(&mut dev, &f, &mut |f| sent.push(f));
    }
    assert!(sent.iter().all(|f| f.id == 0x6A8));
}
