//! Framing: round trips, streams fed in pieces, noise, cut frames, corrupted bytes.

use marionette_protocol::host::{encode_request, encode_response, ResponseReader};
use marionette_protocol::*;
use proptest::prelude::*;

fn every_request() -> Vec<Request> {
    let data = heapless::Vec::from_slice(&[0u8, 1, 2, 0, 255]).unwrap();
    vec![
        Request::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
        }),
        Request::TableStatus(TableKind::Models),
        Request::TableBegin(TableBegin {
            kind: TableKind::Motor,
            len: 1234,
            crc: 0xDEAD_BEEF,
        }),
        Request::TableChunk(TableChunk {
            kind: TableKind::Models,
            offset: 512,
            data,
        }),
        Request::TableVerify(TableKind::Models),
        Request::TableActivate(TableKind::Motor),
        Request::DemoBegin(DemoBegin {
            dim: 2,
            report_every: 10,
        }),
        Request::Frame(FeatureFrame {
            values: heapless::Vec::from_slice(&[0.0, -1.0, 3.5]).unwrap(),
        }),
        Request::DemoEnd,
        Request::Play(Play { concept_id: 3 }),
        Request::Stop,
    ]
}

fn decode_requests(bytes: &[u8]) -> Vec<Result<(Header, Request), FrameError>> {
    let mut d = FrameDecoder::new();
    bytes
        .iter()
        .filter_map(|&b| {
            d.push(b)
                .map(|r| r.and_then(|p| decode_packet(p, Direction::Request)))
        })
        .collect()
}

#[test]
fn every_request_round_trips() {
    for (tag, req) in every_request().into_iter().enumerate() {
        let frame = encode_request(tag as u8, &req).unwrap();
        assert_eq!(
            frame.iter().filter(|&&b| b == 0).count(),
            1,
            "only the delimiter is zero"
        );
        assert_eq!(
            decode_requests(&frame),
            vec![Ok((Header::request(tag as u8), req))]
        );
    }
}

#[test]
fn largest_ranking_fits_a_packet() {
    let score = Score {
        model_id: u16::MAX,
        kind: ModelKind::Exemplar,
        concept_id: u16::MAX,
        log_likelihood: -1e30,
    };
    let ranking = Ranking {
        frames: u32::MAX,
        best_name: heapless::String::try_from("sixteen bytes!!!").unwrap(),
        scores: core::iter::repeat_n(score, MAX_RANKING).collect(),
        recognized: Some(u16::MAX),
        margin: f32::MAX,
    };
    let frame = encode_response(255, &Response::Ranking(ranking.clone())).unwrap();
    assert!(frame.len() <= MAX_FRAME);
    let got = ResponseReader::new().feed(&frame);
    assert_eq!(
        got,
        vec![Ok((Header::response(255), Response::Ranking(ranking)))]
    );
}

#[test]
fn a_full_chunk_fits_a_packet() {
    let data = heapless::Vec::from_slice(&[0xAB; MAX_CHUNK]).unwrap();
    let req = Request::TableChunk(TableChunk {
        kind: TableKind::Models,
        offset: u32::MAX,
        data,
    });
    assert!(encode_request(0, &req).unwrap().len() <= MAX_FRAME);
}

#[test]
fn decoder_resynchronises_after_noise_cut_frames_and_bad_crc() {
    let reqs = every_request();
    let good = encode_request(1, &reqs[0]).unwrap();
    let mut stream = vec![0x13, 0x37, 0x00]; // noise, then a delimiter
    stream.extend_from_slice(&good[..good.len() / 2]); // a cut frame...
    stream.push(0); // ...ended by a delimiter (the line dropped the rest)
    let mut bad = encode_request(2, &reqs[1]).unwrap();
    bad[3] ^= 0x40; // corrupted in flight
    stream.extend_from_slice(&bad);
    stream.extend_from_slice(&good);
    stream.extend(core::iter::repeat_n(0x55, MAX_FRAME + 10)); // an endless frame
    stream.push(0);
    stream.extend_from_slice(&good);
    let got = decode_requests(&stream);
    let oks: Vec<_> = got.iter().filter_map(|r| r.as_ref().ok()).collect();
    assert_eq!(oks.len(), 2, "{got:?}");
    assert!(oks.iter().all(|(h, r)| h.tag == 1 && *r == reqs[0]));
    assert!(got.contains(&Err(FrameError::TooLong { max: MAX_FRAME })));
    assert!(got
        .iter()
        .any(|r| matches!(r, Err(FrameError::BadCrc { .. }))));
}

#[test]
fn wrong_direction_is_refused() {
    let frame = encode_response(0, &Response::Ok).unwrap();
    assert_eq!(
        decode_requests(&frame),
        vec![Err(FrameError::BadDirection(2))]
    );
}

#[test]
fn trailing_body_bytes_are_refused() {
    let mut p = host::request_packet(0, &Request::Stop).unwrap();
    p.truncate(p.len() - 4);
    p.push(0x00); // an extra body byte
    let crc = crc32(&p).to_le_bytes();
    p.extend_from_slice(&crc);
    assert_eq!(
        decode_packet::<Request>(&p, Direction::Request),
        Err(FrameError::Body)
    );
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let _ = decode_requests(&bytes);
        let _ = ResponseReader::new().feed(&bytes);
    }

    #[test]
    fn a_frame_fed_in_pieces_decodes(which in 0usize..11, cut in 0usize..64, tag in any::<u8>()) {
        let req = every_request()[which].clone();
        let frame = encode_request(tag, &req).unwrap();
        let cut = cut.min(frame.len());
        let mut d = FrameDecoder::new();
        let mut out = Vec::new();
        for piece in [&frame[..cut], &frame[cut..]] {
            for &b in piece {
                if let Some(r) = d.push(b) {
                    out.push(r.and_then(|p| decode_packet::<Request>(p, Direction::Request)));
                }
            }
        }
        prop_assert_eq!(out, vec![Ok((Header::request(tag), req))]);
    }

    #[test]
    fn corrupted_frames_are_never_accepted(
        which in 0usize..11,
        flips in proptest::collection::vec((any::<usize>(), 1u8..=255), 1..4),
    ) {
        let req = every_request()[which].clone();
        let mut frame = encode_request(9, &req).unwrap();
        let body = frame.len() - 1; // leave the delimiter alone
        for (at, mask) in flips {
            frame[at % body] ^= mask;
        }
        // A mutation may cancel itself out (same byte flipped back): then the original is fine.
        for (h, got) in decode_requests(&frame).into_iter().flatten() {
            prop_assert_eq!((h, got), (Header::request(9), req.clone()));
        }
    }
}
