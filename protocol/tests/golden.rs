//! Golden vectors: the exact bytes of the hello exchange, kept in `tests/golden/vectors.json` (which the
//! other checkers read too). If one of these changes, the wire format changed: bump `PROTOCOL_VERSION` and
//! update `README.md`.

use marionette_protocol::host::{decode_request, decode_response, encode_request, encode_response};
use marionette_protocol::*;

/// The bytes of vector `name` in the file.
fn hex(name: &str) -> Vec<u8> {
    let file: serde_json::Value = serde_json::from_str(include_str!("golden/vectors.json"))
        .expect("golden/vectors.json is JSON");
    let text = file["vectors"][name]["hex"]
        .as_str()
        .unwrap_or_else(|| panic!("no vector {name} in golden/vectors.json"));
    text.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex bytes"))
        .collect()
}

/// The hello reply of the default firmware build (its capacities: `Capacities::DEFAULT_DEVICE`).
pub fn device_reply() -> Response {
    Response::Hello(HelloReply {
        protocol_version: 3,
        firmware_version: (0, 1, 0),
        capacities: Capacities::DEFAULT_DEVICE,
    })
}

#[test]
fn hello_request_bytes() {
    let hello = Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    });
    assert_eq!(encode_request(0, &hello).unwrap(), hex("HELLO_FRAME"));
    assert_eq!(
        host::request_packet(0, &hello).unwrap(),
        hex("HELLO_PACKET")
    );
    assert_eq!(
        decode_request(&hex("HELLO_PACKET")).unwrap(),
        (Header::request(0), hello)
    );
}

#[test]
fn hello_reply_bytes() {
    assert_eq!(
        encode_response(0, &device_reply()).unwrap(),
        hex("REPLY_FRAME")
    );
    assert_eq!(
        decode_response(&hex("REPLY_PACKET")).unwrap(),
        (Header::response(0), device_reply())
    );
}

#[test]
fn version_mismatch_reply_bytes() {
    let e = Response::Error(WireError::VersionMismatch { device: 3, host: 4 });
    assert_eq!(encode_response(7, &e).unwrap(), hex("MISMATCH_FRAME"));
}

#[test]
fn feature_frame_bytes() {
    let f = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[1.5, -0.25]).unwrap(),
    });
    assert_eq!(encode_request(3, &f).unwrap(), hex("FEATURE_FRAME"));
}

#[test]
fn every_vector_of_the_file_is_checked_here() {
    let file: serde_json::Value =
        serde_json::from_str(include_str!("golden/vectors.json")).unwrap();
    let mut names: Vec<&str> = file["vectors"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "BUSY_FRAME",
            "DEVICE_INFO_FRAME",
            "DEVICE_INFO_REPLY_FRAME",
            "FEATURE_FRAME",
            "GUESS_REJECTED_PACKET",
            "HELLO_FRAME",
            "HELLO_PACKET",
            "MISMATCH_FRAME",
            "MODEL_TABLE",
            "MOTOR_TABLE",
            "RANKING_PACKET",
            "REPLY_FRAME",
            "REPLY_PACKET",
            "ROLLBACK_FRAME",
            "ROLLED_BACK_PACKET",
            "SEALED_OK_PACKET",
            "SEALED_REPLAYED_PACKET",
            "SET_KEY_FRAME",
            "SIGNED_PLAY_PACKET",
            "TABLE_TAG_OF_MMOT",
            "TEST_KEY",
            "UNAUTHENTICATED_PACKET"
        ]
    );
}

#[test]
fn crc_is_zlib_crc32() {
    // zlib.crc32(b"123456789") == 0xCBF43926, the CRC-32/ISO-HDLC check value.
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
}

#[test]
fn stale_peer_gets_a_version_error_not_garbage() {
    // The same hello packet from a peer speaking version 1, with a correct CRC.
    let mut p = hex("HELLO_PACKET");
    p[1] = 1;
    let n = p.len() - 4;
    let crc = crc32(&p[..n]).to_le_bytes();
    p[n..].copy_from_slice(&crc);
    assert_eq!(
        decode_request(&p),
        Err(FrameError::Version {
            got: 1,
            expected: 3
        })
    );
    let msg = FrameError::Version {
        got: 1,
        expected: 3,
    }
    .to_string();
    assert!(msg.contains("version 1") && msg.contains("update"), "{msg}");
}

/// README section 10: the test key is the bytes 00 01 02 .. 1f.
fn test_auth() -> auth::Authenticator {
    auth::Authenticator::new(&auth::Key::from_bytes(
        hex("TEST_KEY").try_into().expect("32 bytes"),
    ))
}

#[test]
fn signed_request_bytes() {
    let auth = test_auth();
    let play = Request::Play(Play { concept_id: 3 });
    let mut out = [0u8; MAX_PACKET];
    let (n, mac) =
        signed::encode_signed_request(5, &play, 0x0102_0304_0506_0708, &auth, &mut out).unwrap();
    assert_eq!(out[..n], hex("SIGNED_PLAY_PACKET")[..]);
    let incoming = signed::open_request(&out[..n]).unwrap();
    let sig = incoming.signature.unwrap();
    assert_eq!(
        (incoming.tag, sig.counter, sig.tag),
        (5, 0x0102_0304_0506_0708, mac)
    );
    assert!(sig.verify(&auth));
    assert_eq!(frame::decode_body::<Request>(incoming.body).unwrap(), play);
}

#[test]
fn sealed_reply_bytes() {
    let auth = test_auth();
    let request_tag: [u8; auth::MAC_LEN] = hex("SIGNED_PLAY_PACKET")[14..30].try_into().unwrap();
    let mut out = [0u8; MAX_PACKET];
    let n =
        signed::encode_sealed_response(5, &Response::Ok, &request_tag, &auth, &mut out).unwrap();
    assert_eq!(out[..n], hex("SEALED_OK_PACKET")[..]);
    let replayed = Response::Error(WireError::Replayed { mark: 1000 });
    let n = signed::encode_sealed_response(5, &replayed, &request_tag, &auth, &mut out).unwrap();
    assert_eq!(out[..n], hex("SEALED_REPLAYED_PACKET")[..]);
    let reply = signed::open_response(&out[..n]).unwrap();
    assert!(reply.seal.unwrap().verify(&auth, &request_tag));
    // The same reply does not seal another request.
    let mut other = request_tag;
    other[0] ^= 1;
    assert!(!reply.seal.unwrap().verify(&auth, &other));
    let refusal = Response::Error(WireError::Unauthenticated(AuthError::BadTag));
    let n = frame::encode_packet(Header::response(5), &refusal, &mut out).unwrap();
    assert_eq!(out[..n], hex("UNAUTHENTICATED_PACKET")[..]);
}

#[test]
fn set_key_bytes() {
    let set = Request::SetKey(SetKey {
        key: hex("TEST_KEY").try_into().unwrap(),
    });
    assert_eq!(encode_request(4, &set).unwrap(), hex("SET_KEY_FRAME"));
}

#[test]
fn table_tag_bytes() {
    assert_eq!(
        test_auth().table_tag(b"MMOT").to_vec(),
        hex("TABLE_TAG_OF_MMOT")
    );
}

/// The STM32F405 image under QEMU: internal oscillator, volatile store, no CAN, provisioning input low.
fn emulated_board_info() -> Response {
    Response::DeviceInfo(DeviceInfo {
        board: heapless::String::try_from("pyboard v1.1 (STM32F405RG)").unwrap(),
        core_hz: 16_000_000,
        clock: ClockSource::Internal,
        storage: StorageKind::Volatile,
        can: false,
        provisioning: true,
    })
}

#[test]
fn device_info_bytes() {
    assert_eq!(
        encode_request(9, &Request::DeviceInfo).unwrap(),
        hex("DEVICE_INFO_FRAME")
    );
    assert_eq!(
        encode_response(9, &emulated_board_info()).unwrap(),
        hex("DEVICE_INFO_REPLY_FRAME")
    );
}

#[test]
fn busy_reply_bytes() {
    let busy = Response::Error(WireError::Busy { retry_ms: 2000 });
    assert_eq!(encode_response(10, &busy).unwrap(), hex("BUSY_FRAME"));
}

#[test]
fn decision_replies_bytes() {
    let ranking = Response::Ranking(Ranking {
        frames: 12,
        best_name: heapless::String::try_from("circle").unwrap(),
        scores: heapless::Vec::from_slice(&[Score {
            model_id: 1,
            kind: ModelKind::Prototype,
            concept_id: 3,
            log_likelihood: -20.5,
        }])
        .unwrap(),
        recognized: Some(3),
        margin: 1.5,
    });
    let mut out = [0u8; MAX_PACKET];
    let n = frame::encode_packet(Header::response(6), &ranking, &mut out).unwrap();
    assert_eq!(out[..n], hex("RANKING_PACKET")[..]);
    let guess = Response::Guess(BestGuess {
        frames: 8,
        score: Score {
            model_id: 2,
            kind: ModelKind::Exemplar,
            concept_id: 4,
            log_likelihood: -9.0,
        },
        name: heapless::String::new(),
        recognized: None,
        margin: 0.25,
    });
    let n = frame::encode_packet(Header::response(6), &guess, &mut out).unwrap();
    assert_eq!(out[..n], hex("GUESS_REJECTED_PACKET")[..]);
}

#[test]
fn rollback_bytes() {
    let rollback = Request::TableActivateRollback(TableKind::Motor);
    assert_eq!(
        encode_request(11, &rollback).unwrap(),
        hex("ROLLBACK_FRAME")
    );
    let refused = Response::Error(WireError::RolledBack {
        active: 7,
        offered: 5,
    });
    let mut out = [0u8; MAX_PACKET];
    let n = frame::encode_packet(Header::response(11), &refused, &mut out).unwrap();
    assert_eq!(out[..n], hex("ROLLED_BACK_PACKET")[..]);
}

#[test]
fn table_bytes() {
    use marionette_protocol::recall::{Calibration, RecallConfig, RecallRule, ScoreNorm};
    use marionette_protocol::table::*;
    let auth = test_auth();
    let options = |sequence| TableOptions {
        sequence,
        recall: RecallConfig {
            rule: RecallRule::AllModels,
            reject: true,
        },
        key: Some(&auth),
    };
    let kf = [
        [1500; 8],
        [1600; 8],
        [1400, 1500, 1600, 1700, 1800, 1900, 2000, 1000],
    ];
    let motor = motor_table_with(
        &TableOptions {
            recall: RecallConfig::default(),
            ..options(5)
        },
        &[ProgramSpec {
            concept_id: 2,
            timing: Timing::PerKeyframe(&[100, 250, 0]),
            keyframes: &kf,
        }],
    )
    .unwrap();
    assert_eq!(motor, hex("MOTOR_TABLE"));
    assert!(MotorTable::parse(&motor).is_ok() && verify_tag(&motor, &auth));
    let model = model_table_with(
        &options(3),
        &[ModelSpec {
            id: 1,
            kind: ModelKind::Exemplar,
            concept_id: 4,
            name: "dot",
            log_init: &[0.0],
            log_trans: &[0.0],
            means: &[0.5],
            chol: &[2.0],
            log_norm: &[f32::from_bits(0xbe67_35d7)],
            calibration: Calibration {
                norm: ScoreNorm::PerFrame,
                offset: -1.5,
                scale: 2.0,
                reject_below: -4.0,
            },
        }],
    )
    .unwrap();
    assert_eq!(model, hex("MODEL_TABLE"));
    let t = ModelTable::parse(&model).unwrap();
    assert_eq!(
        (t.sequence(), t.recall(), t.model(0).unwrap().band),
        (3, options(3).recall, 0)
    );
}
