//! Programs played once from RAM: played as the same program in a motor table is (interpolation, slew
//! limit, watchdog), with no flash write, and malformed or out-of-order pieces refused by name.

mod common;

use common::{RecordingPwm, TestClock};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::{Device, PlayerConfig, PlayerState, StorageLayout};
use marionette_protocol::once::{OnceKeyframe, PlayOnce, ProgramError};
use marionette_protocol::table::{motor_table, table_chunks, ProgramSpec, Timing};
use marionette_protocol::*;

type Dev<'a> = Device<FakeNor<'a>, RecordingPwm, TestClock>;

const SMALL: StorageLayout = StorageLayout::packed(64 * 1024, 8 * 1024).with_keys(4096);

fn device(mem: &mut [u8]) -> Dev<'_> {
    let mut dev = Device::new(
        FakeNor::new(mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        SMALL,
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    dev.set_provisioning(true);
    dev
}

/// 60 keyframes sweeping each channel differently, 40-160 ms apart, held 200 ms at the end.
fn sweep() -> (Vec<[u16; 8]>, Vec<u16>) {
    let poses: Vec<[u16; 8]> = (0..60u16)
        .map(|k| core::array::from_fn(|c| 1100 + ((k * 37 + c as u16 * 91) % 800)))
        .collect();
    let mut ms: Vec<u16> = (0..60u16).map(|k| 40 + (k * 13) % 120).collect();
    *ms.last_mut().unwrap() = 200;
    (poses, ms)
}

fn once(poses: &[[u16; 8]], ms: &[u16]) -> Vec<OnceKeyframe> {
    poses
        .iter()
        .zip(ms)
        .map(|(&pulses_us, &ms)| OnceKeyframe { pulses_us, ms })
        .collect()
}

/// Every servo frame's pulses until the player is idle again (feeding the watchdog every 100 ms).
fn run(dev: &mut Dev<'_>) -> Vec<[u16; 8]> {
    let mut out = Vec::new();
    for k in 0..2000 {
        dev.clock().advance(20_000);
        if k % 5 == 0 {
            dev.handle(Request::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
            }));
        }
        dev.tick();
        out.push(dev.player().pulses());
        if dev.player().state() == PlayerState::Idle {
            return out;
        }
    }
    panic!("the program never ended");
}

#[test]
fn a_program_played_once_moves_as_from_a_table_and_writes_no_flash() {
    let (poses, ms) = sweep();
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    let writes = dev.storage().flash().writes();
    let pieces: Vec<_> = PlayOnce::pieces(&once(&poses, &ms)).unwrap().collect();
    assert_eq!(pieces.len(), 3, "60 keyframes are pieces of 28, 28 and 4");
    let replies: Vec<_> = pieces
        .into_iter()
        .map(|p| dev.handle(Request::PlayOnce(p)))
        .collect();
    assert_eq!(
        replies,
        [
            Some(Response::Received { next_offset: 28 }),
            Some(Response::Received { next_offset: 56 }),
            Some(Response::Ok)
        ]
    );
    assert!(matches!(dev.player().state(), PlayerState::Playing { .. }));
    let from_ram = run(&mut dev);
    assert_eq!(
        dev.storage().flash().writes(),
        writes,
        "playing once wrote to flash"
    );
    // The slew limit held (20 µs a frame by default) and the last pose was reached.
    for w in from_ram.windows(2) {
        assert!(w[0].iter().zip(&w[1]).all(|(a, b)| a.abs_diff(*b) <= 20));
    }
    assert_eq!(*from_ram.last().unwrap(), *poses.last().unwrap());

    // The same program from a motor table, from the same start: the same servo frames.
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    let table = motor_table(&[ProgramSpec {
        concept_id: 9,
        timing: Timing::PerKeyframe(&ms),
        keyframes: &poses,
    }])
    .unwrap();
    for r in table_chunks(TableKind::Motor, &table) {
        dev.handle(r);
    }
    let writes = dev.storage().flash().writes();
    assert_eq!(
        dev.handle(Request::Play(Play { concept_id: 9 })),
        Some(Response::Ok)
    );
    assert_eq!(run(&mut dev), from_ram);
    assert_eq!(dev.storage().flash().writes(), writes);
}

#[test]
fn the_watchdog_rests_a_program_played_once() {
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    let program = [
        OnceKeyframe {
            pulses_us: [2000; 8],
            ms: 30_000,
        },
        OnceKeyframe {
            pulses_us: [2000; 8],
            ms: 0,
        },
    ];
    let piece = PlayOnce::pieces(&program).unwrap().next().unwrap();
    assert_eq!(dev.handle(Request::PlayOnce(piece)), Some(Response::Ok));
    for _ in 0..10 {
        dev.clock().advance(20_000);
        dev.tick();
    }
    assert!(dev.player().pulses()[0] > 1500);
    // Silence: past 500 ms the strings walk back to rest.
    for _ in 0..400 {
        dev.clock().advance(20_000);
        dev.tick();
    }
    assert_eq!(dev.player().pulses(), [1500; 8]);
    assert_eq!(dev.player().state(), PlayerState::Idle);
}

#[test]
fn bad_pieces_are_refused_by_name_and_change_nothing() {
    let (poses, ms) = sweep();
    let program = once(&poses, &ms);
    let pieces: Vec<_> = PlayOnce::pieces(&program).unwrap().collect();
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    let refused = |e| Some(Response::Error(WireError::Program(e)));
    // A continuation with nothing begun.
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[1].clone())),
        refused(ProgramError::PieceOffset {
            expected: 0,
            got: 28
        })
    );
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[0].clone())),
        Some(Response::Received { next_offset: 28 })
    );
    // Skipping a piece, a bad pulse, another total: refused, and what was received stays.
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[2].clone())),
        refused(ProgramError::PieceOffset {
            expected: 28,
            got: 56
        })
    );
    let mut bad = pieces[1].clone();
    bad.keyframes[5].pulses_us[2] = 3000;
    assert_eq!(
        dev.handle(Request::PlayOnce(bad)),
        refused(ProgramError::Pulse {
            keyframe: 33,
            channel: 2,
            us: 3000
        })
    );
    let other = PlayOnce {
        total: 61,
        ..pieces[1].clone()
    };
    assert_eq!(
        dev.handle(Request::PlayOnce(other)),
        refused(ProgramError::PieceOverrun { total: 60, end: 61 })
    );
    assert_eq!(dev.player().state(), PlayerState::Idle);
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[1].clone())),
        Some(Response::Received { next_offset: 56 })
    );
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[2].clone())),
        Some(Response::Ok)
    );
    // Outside the provisioning state a device without a key refuses it, as it refuses `Play`.
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    dev.set_provisioning(false);
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[0].clone())),
        Some(Response::Error(WireError::Unauthenticated(
            AuthError::NoKey
        )))
    );
}

/// A new program's first piece stops the one playing from the buffer it overwrites.
#[test]
fn a_new_program_stops_the_one_playing() {
    let (poses, ms) = sweep();
    let program = once(&poses, &ms);
    let pieces: Vec<_> = PlayOnce::pieces(&program[..20]).unwrap().collect();
    let mut mem = vec![0xFF; SMALL.end()];
    let mut dev = device(&mut mem);
    assert_eq!(
        dev.handle(Request::PlayOnce(pieces[0].clone())),
        Some(Response::Ok)
    );
    dev.clock().advance(20_000);
    dev.tick();
    let longer: Vec<_> = PlayOnce::pieces(&program).unwrap().collect();
    assert_eq!(
        dev.handle(Request::PlayOnce(longer[0].clone())),
        Some(Response::Received { next_offset: 28 })
    );
    assert_eq!(dev.player().state(), PlayerState::Idle);
}
