//! The player: limits, slew, interpolation, stop and the watchdog.

mod common;

use common::RecordingPwm;
use marionette_firmware::player::SERVO_FRAME_US;
use marionette_firmware::{ChannelLimits, InvalidPlayerConfig, Player, PlayerConfig, PlayerState};
use marionette_protocol::table::{motor_table, MotorTable, ProgramSpec};
use proptest::prelude::*;

fn wide() -> PlayerConfig {
    PlayerConfig {
        channels: [ChannelLimits {
            min_us: 500,
            max_us: 2500,
            rest_us: 1500,
            max_step_us: 2000,
        }; 8],
        watchdog_us: 100_000,
        rest_step_us: 10,
    }
}

fn program_table(keyframes: &[[u16; 8]], rate: u16) -> Vec<u8> {
    motor_table(&[ProgramSpec {
        concept_id: 1,
        timing: marionette_protocol::table::Timing::from_rate_hz(rate),
        keyframes,
    }])
    .unwrap()
}

/// Limits that contradict themselves are the board's mistake: refused by name, never swapped for defaults
/// (the defaults could drive a servo with a narrower range past its end stop).
#[test]
fn an_invalid_config_is_refused_not_replaced() {
    let mut c = wide();
    c.channels[3].min_us = 1600;
    assert_eq!(
        Player::new(c).err(),
        Some(InvalidPlayerConfig { channel: Some(3) })
    );
    let mut c = wide();
    c.channels[7].max_step_us = 0;
    let e = Player::new(c).err().unwrap();
    assert_eq!(e.channel, Some(7));
    assert!(e.to_string().starts_with("servo channel 7: "), "{e}");
    let mut c = wide();
    c.rest_step_us = 0;
    assert_eq!(
        Player::new(c).err(),
        Some(InvalidPlayerConfig { channel: None })
    );
    assert_eq!(Player::new(wide()).unwrap().config(), &wide());
}

#[test]
fn keyframes_are_interpolated() {
    let bytes = program_table(&[[1000; 8], [2000; 8], [1200; 8]], 10);
    let t = MotorTable::parse(&bytes).unwrap();
    let mut pwm = RecordingPwm::default();
    let mut p = Player::new(wide()).unwrap();
    p.play(1, 0);
    for k in 0..12u64 {
        let now = k * SERVO_FRAME_US;
        assert!(p.tick(t.find(1), now, now, &mut pwm));
    }
    let frames = pwm.0.borrow();
    // Boot frame is skipped by the player itself: frames[k] is at k * 20 ms.
    let ch0: Vec<u16> = frames.iter().map(|f| f[0]).collect();
    assert_eq!(
        &ch0[..11],
        &[1000, 1200, 1400, 1600, 1800, 2000, 1840, 1680, 1520, 1360, 1200]
    );
    assert_eq!(
        p.state(),
        PlayerState::Idle,
        "over and at the last keyframe"
    );
}

#[test]
fn stop_holds_at_once() {
    let bytes = program_table(&[[1000; 8], [2000; 8]], 1);
    let t = MotorTable::parse(&bytes).unwrap();
    let mut pwm = RecordingPwm::default();
    let mut p = Player::new(wide()).unwrap();
    p.play(1, 0);
    for k in 0..5u64 {
        p.tick(t.find(1), k * SERVO_FRAME_US, k * SERVO_FRAME_US, &mut pwm);
    }
    p.stop();
    let held = p.pulses();
    for k in 5..20u64 {
        p.tick(t.find(1), k * SERVO_FRAME_US, k * SERVO_FRAME_US, &mut pwm);
        assert_eq!(p.pulses(), held);
    }
}

#[test]
fn a_silent_link_brings_the_strings_to_rest_slowly() {
    let bytes = program_table(&[[2400; 8], [2400; 8]], 1);
    let t = MotorTable::parse(&bytes).unwrap();
    let mut pwm = RecordingPwm::default();
    let mut p = Player::new(wide()).unwrap();
    p.play(1, 0);
    let mut last_rx = 0;
    for k in 0..200u64 {
        let now = k * SERVO_FRAME_US;
        if k < 10 {
            last_rx = now; // the host talks for the first 200 ms, then falls silent
        }
        p.tick(t.find(1), now, last_rx, &mut pwm);
    }
    let frames = pwm.0.borrow();
    let ch0: Vec<i32> = frames.iter().map(|f| f[0] as i32).collect();
    assert_eq!(ch0[1], 2400, "playing");
    // Silent from 180 ms; the watchdog (100 ms) fires at the first frame after 280 ms.
    let fired = ch0.iter().position(|&v| v < 2400).unwrap();
    assert_eq!(fired, 15);
    assert!(
        ch0.windows(2)
            .skip(fired)
            .all(|w| (w[1] - w[0]).abs() <= 10),
        "rest rate"
    );
    assert_eq!(*ch0.last().unwrap(), 1500);
    assert_eq!(p.state(), PlayerState::Idle);
}

#[derive(Debug, Clone)]
enum Op {
    Play,
    Stop,
    Wait(u64),
    Talk,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        Just(Op::Play),
        Just(Op::Stop),
        (0u64..70_000).prop_map(Op::Wait),
        Just(Op::Talk)
    ]
}

fn limits() -> impl Strategy<Value = ChannelLimits> {
    (500u16..1500, 0u16..1000, 0u16..=100, 1u16..200).prop_map(|(min, span, rest_at, step)| {
        ChannelLimits {
            min_us: min,
            max_us: min + span,
            rest_us: min + (span as u32 * rest_at as u32 / 100) as u16,
            max_step_us: step,
        }
    })
}

proptest! {
    #[test]
    fn pulses_stay_in_limits_and_within_the_slew_limit(
        channels in proptest::array::uniform8(limits()),
        rest_step in 1u16..50,
        keyframes in proptest::collection::vec(proptest::array::uniform8(500u16..=2500), 1..20),
        rate in 1u16..=200,
        ops in proptest::collection::vec(op(), 1..200),
    ) {
        let config = PlayerConfig { channels, watchdog_us: 150_000, rest_step_us: rest_step };
        let bytes = program_table(&keyframes, rate);
        let t = MotorTable::parse(&bytes).unwrap();
        let mut pwm = RecordingPwm::default();
        let mut p = Player::new(config).unwrap();
        let (mut now, mut last_rx) = (0u64, 0u64);
        let mut prev = p.pulses();
        for op in ops {
            match op {
                Op::Play => p.play(1, now),
                Op::Stop => p.stop(),
                Op::Wait(us) => now += us,
                Op::Talk => last_rx = now,
            }
            let resting_before = p.state() == PlayerState::Resting;
            if p.tick(t.find(1), now, last_rx, &mut pwm) {
                let out = p.pulses();
                let resting = resting_before || p.state() == PlayerState::Resting;
                for c in 0..8 {
                    let l = channels[c];
                    prop_assert!((l.min_us..=l.max_us).contains(&out[c]), "channel {} pulse {} outside {:?}", c, out[c], l);
                    let step = if resting { l.max_step_us.min(rest_step) } else { l.max_step_us };
                    prop_assert!((out[c] as i32 - prev[c] as i32).abs() <= step as i32, "channel {} jumped {} -> {}", c, prev[c], out[c]);
                }
                prev = out;
            }
        }
    }
}

#[test]
fn each_segment_takes_the_time_the_table_gives_it() {
    // 1000 -> 2000 in 100 ms, then 2000 -> 1000 in 200 ms, then the last pose held 60 ms.
    let kf = [[1000; 8], [2000; 8], [1000; 8]];
    let d = [100, 200, 60];
    let bytes = motor_table(&[ProgramSpec {
        concept_id: 1,
        timing: marionette_protocol::table::Timing::PerKeyframe(&d),
        keyframes: &kf,
    }])
    .unwrap();
    let t = MotorTable::parse(&bytes).unwrap();
    let mut pwm = RecordingPwm::default();
    let mut p = Player::new(wide()).unwrap();
    p.play(1, 0);
    let mut states = Vec::new();
    for k in 0..20u64 {
        let now = k * SERVO_FRAME_US;
        assert!(p.tick(t.find(1), now, now, &mut pwm));
        states.push(p.state());
    }
    let ch0: Vec<u16> = pwm.0.borrow().iter().map(|f| f[0]).collect();
    assert_eq!(
        &ch0[..19],
        &[
            1000, 1200, 1400, 1600, 1800, 2000, 1900, 1800, 1700, 1600, 1500, 1400, 1300, 1200,
            1100, 1000, 1000, 1000, 1000
        ]
    );
    // Playing through the hold (300..360 ms), over after it.
    assert!(matches!(states[17], PlayerState::Playing { .. }));
    assert_eq!(states[18], PlayerState::Idle);
}
