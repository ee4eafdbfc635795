//! The dispatcher end to end: frames in, replies out, over the serial port and as bare packets.

mod common;

use common::{table_of, Hmm, RecordingPwm, Rng, TestClock, VecLink};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::{Device, PlayerConfig, PlayerState, SerialPort, StorageLayout};
use marionette_protocol::host::{encode_request, request_packet, ResponseReader};
use marionette_protocol::table::{motor_table, table_chunks, ModelTable, ProgramSpec};
use marionette_protocol::*;
use proptest::prelude::*;

type Dev<'a> = Device<FakeNor<'a>, RecordingPwm, TestClock>;

const SMALL: StorageLayout = StorageLayout::packed(64 * 1024, 8 * 1024).with_keys(4096);

/// A device booted in its provisioning state and never given a key, so that it takes unsigned changes
/// (authentication is `tests/auth.rs`'s).
fn device(mem: &mut [u8], layout: StorageLayout) -> Dev<'_> {
    let mut dev = Device::new(
        FakeNor::new(mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        layout,
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    dev.set_provisioning(true);
    dev
}

/// Sends requests over the serial port; returns every reply.
fn exchange(dev: &mut Dev<'_>, port: &mut SerialPort, reqs: &[Request]) -> Vec<Response> {
    let mut link = VecLink::default();
    for (i, r) in reqs.iter().enumerate() {
        link.incoming.extend(encode_request(i as u8, r).unwrap());
    }
    while !link.incoming.is_empty() {
        port.poll(dev, &mut link);
    }
    ResponseReader::new()
        .feed(&link.outgoing)
        .into_iter()
        .map(|r| r.unwrap().1)
        .collect()
}

fn hmms() -> Vec<Hmm> {
    let mut rng = Rng(21);
    (0..6)
        .map(|i| Hmm::random(&mut rng, 5, 2, i % 2 == 1))
        .collect()
}

#[test]
fn hello_reply_is_the_golden_vector() {
    let mut mem = vec![0xFF; StorageLayout::DEFAULT.end()];
    let mut dev = device(&mut mem, StorageLayout::DEFAULT);
    let mut link = VecLink {
        incoming: encode_request(
            0,
            &Request::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
            }),
        )
        .unwrap(),
        ..Default::default()
    };
    SerialPort::new().poll(&mut dev, &mut link);
    // REPLY_FRAME of the protocol's golden vectors.
    let vectors: serde_json::Value =
        serde_json::from_str(include_str!("../../protocol/tests/golden/vectors.json")).unwrap();
    let golden: Vec<u8> = vectors["vectors"]["REPLY_FRAME"]["hex"]
        .as_str()
        .unwrap()
        .split(' ')
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect();
    assert_eq!(link.outgoing, golden);
    assert_eq!(dev.capacities(), Capacities::DEFAULT_DEVICE);
}

#[test]
fn a_stale_host_gets_a_version_mismatch() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let r = dev.handle(Request::Hello(Hello {
        protocol_version: 4,
    }));
    assert_eq!(
        r,
        Some(Response::Error(WireError::VersionMismatch {
            device: 3,
            host: 4
        }))
    );
    // A packet whose header says version 0.
    let mut p = request_packet(5, &Request::Stop).unwrap();
    p[1] = 0;
    let n = p.len() - 4;
    let crc = crc32(&p[..n]).to_le_bytes();
    p[n..].copy_from_slice(&crc);
    let mut out = [0u8; MAX_PACKET];
    let len = dev.handle_packet(&p, &mut out).unwrap();
    let (h, r) = host::decode_response(&out[..len]).unwrap();
    assert_eq!(
        (h.tag, r),
        (
            5,
            Response::Error(WireError::VersionMismatch { device: 3, host: 0 })
        )
    );
}

#[test]
fn upload_score_and_play_over_the_serial_port() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let mut port = SerialPort::new();
    let hmms = hmms();
    let table = table_of(&hmms);
    let replies = exchange(
        &mut dev,
        &mut port,
        &table_chunks(TableKind::Models, &table),
    );
    assert_eq!(replies.last(), Some(&Response::Ok), "{replies:?}");
    let kf = [[1200u16; 8], [1800; 8]];
    let motor = motor_table(&[ProgramSpec {
        concept_id: 2,
        timing: marionette_protocol::table::Timing::from_rate_hz(2),
        keyframes: &kf,
    }])
    .unwrap();
    assert_eq!(
        exchange(&mut dev, &mut port, &table_chunks(TableKind::Motor, &motor)).last(),
        Some(&Response::Ok)
    );

    let mut rng = Rng(5);
    let x = hmms[3].sample(&mut rng, 30);
    let mut reqs = vec![Request::DemoBegin(DemoBegin {
        dim: 2,
        report_every: 10,
    })];
    reqs.extend(x.chunks_exact(2).map(|f| {
        Request::Frame(FeatureFrame {
            values: heapless::Vec::from_slice(f).unwrap(),
        })
    }));
    reqs.push(Request::DemoEnd);
    let replies = exchange(&mut dev, &mut port, &reqs);
    assert_eq!(
        replies.len(),
        1 + 3 + 1,
        "ok, three guesses, ranking: {replies:?}"
    );
    let Response::Ranking(ranking) = replies.last().unwrap() else {
        panic!("{replies:?}")
    };
    let t = ModelTable::parse(&table).unwrap();
    let want = marionette_firmware::score_sequence(
        &t.model(ranking.scores[0].model_id as usize).unwrap(),
        &x,
    );
    assert_eq!(ranking.scores[0].log_likelihood, want);
    assert_eq!(ranking.scores.len(), 6);
    // The guess follows the recall rule: the best LTM prototype, exemplars only when there is none.
    let recognised = ranking
        .scores
        .iter()
        .find(|s| s.kind == ModelKind::Prototype)
        .unwrap_or(&ranking.scores[0]);
    assert!(matches!(&replies[3], Response::Guess(g) if g.frames == 30 && g.score == *recognised));

    assert_eq!(
        exchange(
            &mut dev,
            &mut port,
            &[Request::Play(Play { concept_id: 2 })]
        ),
        vec![Response::Ok]
    );
    assert!(matches!(
        dev.player().state(),
        PlayerState::Playing { concept_id: 2, .. }
    ));
    assert_eq!(
        exchange(
            &mut dev,
            &mut port,
            &[Request::Play(Play { concept_id: 9 })]
        ),
        vec![Response::Error(WireError::UnknownConcept(9))]
    );
    assert_eq!(
        exchange(&mut dev, &mut port, &[Request::Stop]),
        vec![Response::Ok]
    );
    assert_eq!(dev.player().state(), PlayerState::Idle);
}

#[test]
fn requests_out_of_place_are_refused() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let frame = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[1.0, 2.0]).unwrap(),
    });
    assert_eq!(
        dev.handle(frame.clone()),
        Some(Response::Error(WireError::Unexpected))
    );
    assert_eq!(
        dev.handle(Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 0
        })),
        Some(Response::Error(WireError::NoTable(TableKind::Models)))
    );
    for r in table_chunks(TableKind::Models, &table_of(&hmms())) {
        dev.handle(r);
    }
    assert_eq!(
        dev.handle(Request::DemoBegin(DemoBegin {
            dim: 3,
            report_every: 0
        })),
        Some(Response::Error(WireError::DimMismatch {
            expected: 2,
            got: 3
        }))
    );
    assert_eq!(
        dev.handle(Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 0
        })),
        Some(Response::Ok)
    );
    assert_eq!(dev.handle(frame), None, "frames stream without replies");
    let nan = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[f32::NAN, 0.0]).unwrap(),
    });
    assert_eq!(dev.handle(nan), Some(Response::Error(WireError::NonFinite)));
    let short = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[0.0]).unwrap(),
    });
    assert_eq!(
        dev.handle(short),
        Some(Response::Error(WireError::DimMismatch {
            expected: 2,
            got: 1
        }))
    );
    assert!(matches!(dev.handle(Request::DemoEnd), Some(Response::Ranking(r)) if r.frames == 1));
    assert_eq!(
        dev.handle(Request::DemoEnd),
        Some(Response::Error(WireError::Unexpected))
    );
    assert_eq!(
        dev.handle(Request::TableActivate(TableKind::Motor)),
        Some(Response::Error(WireError::Unexpected))
    );
}

#[test]
fn a_malformed_table_upload_gets_an_error_reply_and_the_old_table_stays() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let good = table_of(&hmms());
    for r in table_chunks(TableKind::Models, &good) {
        dev.handle(r);
    }
    let before = dev.storage().models.status().unwrap();
    let mut bad = good.clone();
    // A NaN in the last log normaliser, just before the trailer.
    let end = good.len() - marionette_protocol::table::TRAILER_LEN;
    bad[end - 3] = 0xFF;
    bad[end - 2] = 0xFF;
    bad[end - 1] = 0xFF;
    let replies: Vec<_> = table_chunks(TableKind::Models, &bad)
        .into_iter()
        .map(|r| dev.handle(r))
        .collect();
    assert!(
        matches!(
            replies.last(),
            Some(Some(Response::Error(WireError::Table(_))))
        ),
        "{replies:?}"
    );
    let too_big = Request::TableBegin(TableBegin {
        kind: TableKind::Models,
        len: 1 << 20,
        crc: 0,
    });
    assert!(matches!(
        dev.handle(too_big),
        Some(Response::Error(WireError::TableTooLarge { .. }))
    ));
    assert_eq!(dev.storage().models.status(), Some(before));
}

#[test]
fn noise_on_the_line_is_answered_and_then_forgotten() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let mut link = VecLink::default();
    let mut bad = encode_request(1, &Request::Stop).unwrap();
    bad[2] ^= 0x10;
    link.incoming.extend([0x42, 0x43, 0x00]);
    link.incoming.extend(bad);
    link.incoming
        .extend(encode_request(2, &Request::Stop).unwrap());
    SerialPort::new().poll(&mut dev, &mut link);
    let got: Vec<_> = ResponseReader::new()
        .feed(&link.outgoing)
        .into_iter()
        .map(|r| r.unwrap())
        .collect();
    assert_eq!(got.len(), 2, "{got:?}");
    assert_eq!(got[0].1, Response::Error(WireError::BadFrame));
    assert_eq!((got[1].0.tag, &got[1].1), (2, &Response::Ok));
}

fn request() -> impl Strategy<Value = Request> {
    let kind = prop_oneof![Just(TableKind::Models), Just(TableKind::Motor)];
    let values = proptest::collection::vec(any::<f32>(), 0..=4)
        .prop_map(|v| heapless::Vec::from_slice(&v).unwrap());
    let data = proptest::collection::vec(any::<u8>(), 0..=64)
        .prop_map(|v| heapless::Vec::from_slice(&v).unwrap());
    prop_oneof![
        any::<u16>().prop_map(|v| Request::Hello(Hello {
            protocol_version: v
        })),
        kind.clone().prop_map(Request::TableStatus),
        (kind.clone(), 0u32..5000, any::<u32>())
            .prop_map(|(kind, len, crc)| Request::TableBegin(TableBegin { kind, len, crc })),
        (kind.clone(), 0u32..5000, data).prop_map(|(kind, offset, data)| Request::TableChunk(
            TableChunk { kind, offset, data }
        )),
        kind.clone().prop_map(Request::TableVerify),
        kind.prop_map(Request::TableActivate),
        (any::<u8>(), any::<u16>())
            .prop_map(|(dim, report_every)| Request::DemoBegin(DemoBegin { dim, report_every })),
        values.prop_map(|values| Request::Frame(FeatureFrame { values })),
        Just(Request::DemoEnd),
        any::<u16>().prop_map(|c| Request::Play(Play { concept_id: c })),
        Just(Request::Stop),
        (
            0u16..300,
            0u16..300,
            proptest::collection::vec((any::<[u16; 8]>(), any::<u16>()), 0..=4)
        )
            .prop_map(|(total, first, k)| Request::PlayOnce(once::PlayOnce {
                total,
                first,
                keyframes: k
                    .into_iter()
                    .map(|(pulses_us, ms)| once::OnceKeyframe { pulses_us, ms })
                    .collect(),
            })),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn the_dispatcher_never_panics(reqs in proptest::collection::vec(request(), 1..60), junk in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut mem = vec![0xFF; SMALL.end()];
        let mut dev = device(&mut mem, SMALL);
        // Start from loaded tables so that scoring and playing paths are reached too.
        for r in table_chunks(TableKind::Models, &table_of(&hmms())) {
            dev.handle(r);
        }
        let kf = [[1500u16; 8]];
        let motor = motor_table(&[ProgramSpec { concept_id: 1, timing: marionette_protocol::table::Timing::from_rate_hz(5), keyframes: &kf }]).unwrap();
        for r in table_chunks(TableKind::Motor, &motor) {
            dev.handle(r);
        }
        let mut port = SerialPort::new();
        let mut link = VecLink { incoming: junk, ..Default::default() };
        port.poll(&mut dev, &mut link);
        for r in reqs {
            dev.clock().advance(7_000);
            let _ = dev.handle(r.clone());
            let mut link = VecLink { incoming: encode_request(0, &r).unwrap(), ..Default::default() };
            port.poll(&mut dev, &mut link);
        }
        let st = dev.storage().models.status();
        prop_assert!(st.is_some(), "a valid model table is always active");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Bodies of any bytes behind a valid header and CRC: decoded or refused, never a panic.
    #[test]
    fn random_bodies_with_valid_crc_never_panic(
        body in proptest::collection::vec(any::<u8>(), 1..700),
        tag in any::<u8>(),
        signed in any::<bool>(),
    ) {
        let mut mem = vec![0xFF; SMALL.end()];
        let mut dev = device(&mut mem, SMALL);
        // Plain (direction 1) or signed (3: the last 24 body bytes are read as counter and tag).
        let mut packet = vec![0x4D, PROTOCOL_VERSION as u8, if signed { 3 } else { 1 }, tag];
        packet.extend_from_slice(&body);
        let crc = crc32(&packet).to_le_bytes();
        packet.extend_from_slice(&crc);
        let mut out = [0u8; MAX_PACKET];
        if let Some(n) = dev.handle_packet(&packet, &mut out) {
            prop_assert!(host::decode_response(&out[..n]).is_ok());
        }
    }
}

#[test]
fn the_watchdog_rests_the_strings_when_the_host_falls_silent() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let kf = [[2000u16; 8]; 50];
    let motor = motor_table(&[ProgramSpec {
        concept_id: 4,
        timing: marionette_protocol::table::Timing::from_rate_hz(1),
        keyframes: &kf,
    }])
    .unwrap();
    for r in table_chunks(TableKind::Motor, &motor) {
        dev.handle(r);
    }
    assert_eq!(
        dev.handle(Request::Play(Play { concept_id: 4 })),
        Some(Response::Ok)
    );
    // The host keeps talking for 2 s: the program plays towards 2000 µs.
    for k in 0..100 {
        dev.clock().advance(20_000);
        if k % 10 == 0 {
            dev.handle(Request::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
            }));
        }
        dev.tick();
    }
    assert!(matches!(dev.player().state(), PlayerState::Playing { .. }));
    assert_eq!(dev.player().pulses(), [2000; 8]);
    // Then silence: the watchdog walks back to rest (1500 µs) at 5 µs per frame.
    for _ in 0..200 {
        dev.clock().advance(20_000);
        dev.tick();
    }
    assert_eq!(dev.player().pulses(), [1500; 8]);
    assert_eq!(dev.player().state(), PlayerState::Idle);
}

/// A host that lost a reply sends the same packet again (same tag, same CRC): the device answers from its
/// reply cache and does not run the command twice.
#[test]
fn a_retried_request_is_answered_again_but_not_run_twice() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let mut out = [0u8; MAX_PACKET];
    let table = table_of(&hmms());
    let reqs = table_chunks(TableKind::Models, &table);
    let mut replies = Vec::new();
    for (i, r) in reqs.iter().enumerate() {
        let p = request_packet(10 + i as u8, r).unwrap();
        // Every request twice: the second is a retry.
        let a = dev.handle_packet(&p, &mut out).map(|n| out[..n].to_vec());
        let b = dev.handle_packet(&p, &mut out).map(|n| out[..n].to_vec());
        assert_eq!(a, b, "request {i}: a retry gets the same reply");
        replies.push(a);
    }
    for r in &replies {
        let (_, resp) = host::decode_response(r.as_ref().unwrap()).unwrap();
        assert!(
            matches!(resp, Response::Ok | Response::Received { .. }),
            "{resp:?}"
        );
    }
    // Frames are never deduplicated: a constant stroke sends identical frames, possibly under one tag.
    let begin = request_packet(
        1,
        &Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 0,
        }),
    )
    .unwrap();
    dev.handle_packet(&begin, &mut out).unwrap();
    for t in 0..5u8 {
        let f = request_packet(
            100 + t,
            &Request::Frame(FeatureFrame {
                values: heapless::Vec::from_slice(&[0.5, -0.25]).unwrap(),
            }),
        )
        .unwrap();
        assert!(dev.handle_packet(&f, &mut out).is_none());
        assert!(dev.handle_packet(&f, &mut out).is_none());
    }
    let same = request_packet(
        7,
        &Request::Frame(FeatureFrame {
            values: heapless::Vec::from_slice(&[1.0, 1.0]).unwrap(),
        }),
    )
    .unwrap();
    for _ in 0..3 {
        assert!(dev.handle_packet(&same, &mut out).is_none());
    }
    let end = request_packet(2, &Request::DemoEnd).unwrap();
    let n = dev.handle_packet(&end, &mut out).unwrap();
    match host::decode_response(&out[..n]).unwrap().1 {
        Response::Ranking(r) => assert_eq!(r.frames, 13),
        other => panic!("{other:?}"),
    }
    // The same command with a new tag runs again.
    let n = dev
        .handle_packet(&request_packet(3, &Request::DemoEnd).unwrap(), &mut out)
        .unwrap();
    assert!(matches!(
        host::decode_response(&out[..n]).unwrap().1,
        Response::Error(WireError::Unexpected)
    ));
}

#[test]
fn the_device_recognises_by_the_best_prototype_before_any_exemplar() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem, SMALL);
    let mut port = SerialPort::default();
    // table_of makes even ids prototypes and odd ids exemplars; the prototypes are moved away from the data
    // so that exemplars lead the ranking.
    let mut models = hmms();
    for m in models.iter_mut().step_by(2) {
        m.means.iter_mut().for_each(|v| *v += 8.0);
    }
    let table = table_of(&models);
    exchange(
        &mut dev,
        &mut port,
        &table_chunks(TableKind::Models, &table),
    );
    let t = ModelTable::parse(&table).unwrap();
    let mut rng = Rng(5);
    let mut exemplar_led = 0;
    for _ in 0..20 {
        let mut reqs = vec![Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 0,
        })];
        for _ in 0..25 {
            let f = [rng.normal() as f32 * 2.0, rng.normal() as f32 * 2.0];
            reqs.push(Request::Frame(FeatureFrame {
                values: heapless::Vec::from_slice(&f).unwrap(),
            }));
        }
        reqs.push(Request::DemoEnd);
        let replies = exchange(&mut dev, &mut port, &reqs);
        let Response::Ranking(r) = replies.last().unwrap() else {
            panic!("{replies:?}")
        };
        let best_proto = r
            .scores
            .iter()
            .find(|s| s.kind == ModelKind::Prototype)
            .unwrap();
        let name = t
            .models()
            .find(|m| m.id == best_proto.model_id)
            .unwrap()
            .name();
        assert_eq!(r.best_name.as_str(), name);
        exemplar_led += usize::from(r.scores[0].kind == ModelKind::Exemplar);
    }
    assert!(
        exemplar_led > 0,
        "some demo should be led by an exemplar, to test the rule"
    );
}

/// A board whose servo limits contradict themselves does not boot (it used to run with the defaults).
#[test]
fn a_device_with_invalid_servo_limits_does_not_boot() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut limits = PlayerConfig::DEFAULT;
    limits.channels[2].rest_us = limits.channels[2].max_us + 1;
    let r = Device::new(
        FakeNor::new(&mut mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        SMALL,
        limits,
    );
    let Err(e) = r else {
        panic!("booted with invalid limits")
    };
    assert_eq!(
        e,
        marionette_firmware::BootError::Player(marionette_firmware::InvalidPlayerConfig {
            channel: Some(2)
        })
    );
}
