//! Programs played once from RAM: their pieces round-trip, fit a signed packet, and malformed programs
//! and pieces are refused by name.

use marionette_protocol::auth::{Authenticator, Key};
use marionette_protocol::host::{decode_request, request_packet};
use marionette_protocol::once::{
    check_program, OnceKeyframe, PlayOnce, ProgramError, MAX_ONCE_KEYFRAMES, MAX_ONCE_PIECE,
};
use marionette_protocol::signed::{encode_signed_request, open_request};
use marionette_protocol::{frame, Request, TableChunk, MAX_PACKET};
use proptest::prelude::*;

fn keyframe(us: u16, ms: u16) -> OnceKeyframe {
    OnceKeyframe {
        pulses_us: [us; 8],
        ms,
    }
}

fn program(n: usize) -> Vec<OnceKeyframe> {
    let mut p: Vec<_> = (0..n).map(|i| keyframe(1000 + i as u16, 125)).collect();
    p.last_mut().unwrap().ms = 0;
    p
}

/// The bytes protocol/README.md lays out for `Request::PlayOnce`.
#[test]
fn a_piece_has_the_documented_bytes() {
    let piece = PlayOnce {
        total: 2,
        first: 0,
        keyframes: heapless::Vec::from_slice(&[
            keyframe(1500, 100),
            OnceKeyframe {
                pulses_us: [1000, 1100, 1200, 1300, 1400, 1500, 1600, 2500],
                ms: 0,
            },
        ])
        .unwrap(),
    };
    let body = postcard::to_allocvec(&Request::PlayOnce(piece)).unwrap();
    let hex: Vec<String> = body.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        hex.join(" "),
        "0e 02 00 02 dc 0b dc 0b dc 0b dc 0b dc 0b dc 0b dc 0b dc 0b 64 \
         e8 07 cc 08 b0 09 94 0a f8 0a dc 0b c0 0c c4 13 00"
    );
}

/// The bound of a piece: the largest (every field at its widest varint) fits a signed packet, and the
/// request enum is no larger than it was with `TableChunk` its largest variant.
#[test]
fn the_largest_piece_fits_a_signed_packet_and_request_does_not_grow() {
    let widest = OnceKeyframe {
        pulses_us: [2500; 8],
        ms: 60_000,
    };
    let piece = PlayOnce {
        total: MAX_ONCE_KEYFRAMES as u16,
        first: (MAX_ONCE_KEYFRAMES - MAX_ONCE_PIECE) as u16,
        keyframes: heapless::Vec::from_slice(&[widest; MAX_ONCE_PIECE]).unwrap(),
    };
    let req = Request::PlayOnce(piece);
    let auth = Authenticator::new(&Key::from_bytes([7; 32]));
    let mut out = [0u8; MAX_PACKET];
    let (n, _) = encode_signed_request(9, &req, 1 << 40, &auth, &mut out).unwrap();
    assert!(n <= MAX_PACKET, "{n}");
    let incoming = open_request(&out[..n]).unwrap();
    assert_eq!(frame::decode_body::<Request>(incoming.body).unwrap(), req);
    assert!(core::mem::size_of::<PlayOnce>() <= core::mem::size_of::<TableChunk>());
}

#[test]
fn malformed_programs_are_refused_by_what_is_wrong() {
    assert_eq!(
        check_program(&[]),
        Err(ProgramError::Length {
            total: 0,
            max: MAX_ONCE_KEYFRAMES as u16
        })
    );
    let long = program(MAX_ONCE_KEYFRAMES + 1);
    assert!(matches!(
        check_program(&long),
        Err(ProgramError::Length { total: 257, .. })
    ));
    assert!(PlayOnce::pieces(&long).is_err());
    let mut p = program(5);
    p[3].pulses_us[6] = 2600;
    let e = check_program(&p).unwrap_err();
    assert_eq!(
        e,
        ProgramError::Pulse {
            keyframe: 3,
            channel: 6,
            us: 2600
        }
    );
    assert_eq!(
        e.to_string(),
        "keyframe 3, channel 6: pulse 2600 µs outside 500..=2500 µs"
    );
    let mut p = program(5);
    p[2].ms = 0;
    assert_eq!(
        check_program(&p),
        Err(ProgramError::Duration { keyframe: 2, ms: 0 })
    );
    p[2].ms = 60_001;
    assert_eq!(
        check_program(&p),
        Err(ProgramError::Duration {
            keyframe: 2,
            ms: 60_001
        })
    );
    // The last keyframe's hold may be 0.
    assert_eq!(check_program(&program(1)), Ok(()));

    let ok = PlayOnce {
        total: 40,
        first: 28,
        keyframes: heapless::Vec::from_slice(&program(40)[28..]).unwrap(),
    };
    assert_eq!(ok.check(), Ok(()));
    let over = PlayOnce {
        first: 29,
        ..ok.clone()
    };
    assert_eq!(
        over.check(),
        Err(ProgramError::PieceOverrun { total: 40, end: 41 })
    );
    let empty = PlayOnce {
        keyframes: heapless::Vec::new(),
        ..ok.clone()
    };
    assert_eq!(empty.check(), Err(ProgramError::EmptyPiece));
    // Not the last keyframe of the program: its 0 ms is refused in the piece too.
    let cut = PlayOnce { total: 41, ..ok };
    assert_eq!(
        cut.check(),
        Err(ProgramError::Duration {
            keyframe: 39,
            ms: 0
        })
    );
}

fn any_keyframe() -> impl Strategy<Value = OnceKeyframe> {
    (prop::array::uniform8(500u16..=2500), 1u16..=60_000)
        .prop_map(|(pulses_us, ms)| OnceKeyframe { pulses_us, ms })
}

proptest! {
    /// Any valid program goes out in pieces that decode to it again, each piece checked on its own.
    #[test]
    fn programs_round_trip_in_pieces(
        mut keyframes in prop::collection::vec(any_keyframe(), 1..=MAX_ONCE_KEYFRAMES),
        hold in 0u16..=60_000,
    ) {
        *keyframes.last_mut().unwrap() = OnceKeyframe { ms: hold, ..*keyframes.last().unwrap() };
        let mut back = Vec::new();
        for (tag, piece) in PlayOnce::pieces(&keyframes).unwrap().enumerate() {
            prop_assert_eq!(piece.check(), Ok(()));
            prop_assert_eq!(piece.first as usize, back.len());
            let packet = request_packet(tag as u8, &Request::PlayOnce(piece)).unwrap();
            match decode_request(&packet).unwrap().1 {
                Request::PlayOnce(p) => back.extend_from_slice(&p.keyframes),
                other => prop_assert!(false, "{other:?}"),
            }
        }
        prop_assert_eq!(back, keyframes);
    }

    /// A pulse out of range anywhere is found, by keyframe and channel.
    #[test]
    fn a_bad_pulse_is_named(
        keyframes in prop::collection::vec(any_keyframe(), 1..64),
        at in any::<prop::sample::Index>(),
        channel in 0usize..8,
        us in prop_oneof![0u16..500, 2501u16..=u16::MAX],
    ) {
        let mut keyframes = keyframes;
        let k = at.index(keyframes.len());
        keyframes[k].pulses_us[channel] = us;
        prop_assert_eq!(
            check_program(&keyframes),
            Err(ProgramError::Pulse { keyframe: k as u16, channel: channel as u8, us })
        );
    }
}
