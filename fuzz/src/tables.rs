//! Table validation, in whatever format the protocol crate currently defines: the validator is the one
//! the device runs before it activates an upload, and everything the device then does with an accepted
//! table (score it, play it) must stay within bounds.

use marionette_firmware::player::SERVO_FRAME_US;
use marionette_firmware::{Player, PlayerConfig, Pwm, Scorer, CHANNELS};
use marionette_protocol::table::{ModelTable, MotorTable};

/// The bytes at a 4-byte aligned address, as tables are in flash.
pub(crate) fn aligned(bytes: &[u8]) -> Vec<u32> {
    let mut words = vec![0u32; bytes.len().div_ceil(4)];
    for (w, c) in words.iter_mut().zip(bytes.chunks(4)) {
        let mut b = [0u8; 4];
        b[..c.len()].copy_from_slice(c);
        *w = u32::from_ne_bytes(b);
    }
    words
}

/// View of [`aligned`]'s words as the original `len` bytes.
pub(crate) fn as_bytes(words: &[u32], len: usize) -> &[u8] {
    &bytemuck::cast_slice::<u32, u8>(words)[..len]
}

/// Servo outputs that check every pulse against the player's limits.
pub(crate) struct CheckedPwm(pub PlayerConfig);

impl Pwm for CheckedPwm {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        let l = self.0.channels[channel];
        assert!(
            channel < CHANNELS && (l.min_us..=l.max_us).contains(&pulse_us),
            "channel {channel} pulse {pulse_us} µs outside {}..={}",
            l.min_us,
            l.max_us
        );
    }
}

/// First byte even: a model table, odd: a motor table; the rest are the table's bytes.
pub fn table(data: &[u8]) {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    let words = aligned(bytes);
    let bytes = as_bytes(&words, bytes.len());
    if kind & 1 == 0 {
        if let Ok(t) = ModelTable::parse(bytes) {
            score(&t, kind);
        }
    } else if let Ok(t) = MotorTable::parse(bytes) {
        play(&t);
    }
}

/// Scores a short demo of frames made from the table's own numbers, then ranks.
pub(crate) fn score(t: &ModelTable<'_>, seed: u8) {
    let mut scorer = Scorer::new();
    scorer.begin(t);
    let d = t.dim().unwrap_or(2).clamp(1, marionette_firmware::MAX_DIM);
    for k in 0..8 {
        let x: Vec<f32> = (0..d)
            .map(|i| ((k * 7 + i * 3 + seed as usize) % 11) as f32 - 5.0)
            .collect();
        scorer.push(t, &x);
    }
    let _ = scorer.best(t);
    let r = scorer.ranking(t);
    assert!(r.scores.len() <= t.len());
    for m in t.models() {
        assert!(m.name().len() <= marionette_protocol::MAX_NAME);
    }
}

/// Plays every program of the table to its end with the default limits; every pulse must stay in them.
pub(crate) fn play(t: &MotorTable<'_>) {
    let config = PlayerConfig::DEFAULT;
    for i in 0..t.len().min(4) {
        let Some(p) = t.program(i) else {
            panic!("program {i} of a valid table of {} is missing", t.len());
        };
        let mut player = Player::new(config).expect("the default limits are valid");
        let mut pwm = CheckedPwm(config);
        player.play(p.concept_id, 0);
        // Up to 30 s of servo frames, watchdog kept quiet by a live link.
        for f in 0..1500u64 {
            let now = f * SERVO_FRAME_US;
            player.tick(t.find(p.concept_id), now, now, &mut pwm);
        }
    }
}

/// A small valid model table (`seed` picks its numbers): the current format, from the protocol's writer.
/// Diagonal Gaussians, so the precision factor is written by hand.
pub fn sample_model_table(seed: u8) -> Vec<u8> {
    use marionette_protocol::table::{model_table, ModelSpec};
    use marionette_protocol::ModelKind;
    const HALF_LN_2PI: f32 = 0.918_938_5;
    let (n, d) = (3usize, 2usize);
    let s = seed as f32;
    let log_init: Vec<f32> = vec![0.0, f32::NEG_INFINITY, f32::NEG_INFINITY];
    let mut log_trans = vec![f32::NEG_INFINITY; n * n];
    for i in 0..n {
        if i + 1 < n {
            log_trans[i * n + i] = 0.5f32.ln();
            log_trans[i * n + i + 1] = 0.5f32.ln();
        } else {
            log_trans[i * n + i] = 0.0;
        }
    }
    let means: Vec<f32> = (0..n * d).map(|k| (k as f32 - 2.0) * (1.0 + s)).collect();
    let sd = 0.5 + 0.25 * s;
    // Packed lower triangle of U = diag(1/sd) per state: U00, U10, U11.
    let chol: Vec<f32> = (0..n).flat_map(|_| [1.0 / sd, 0.0, 1.0 / sd]).collect();
    let log_norm = vec![-(d as f32) * HALF_LN_2PI - d as f32 * sd.ln(); n];
    let names = ["circle", "tick"];
    let specs: Vec<ModelSpec<'_>> = (0..2u16)
        .map(|m| ModelSpec {
            id: m + 1 + 10 * seed as u16,
            kind: if m == 0 {
                ModelKind::Prototype
            } else {
                ModelKind::Exemplar
            },
            concept_id: m + 1,
            name: names[m as usize],
            log_init: &log_init,
            log_trans: &log_trans,
            means: &means,
            chol: &chol,
            log_norm: &log_norm,
            calibration: marionette_protocol::recall::Calibration::DEFAULT,
        })
        .collect();
    model_table(&specs).expect("a valid model table")
}

/// A small valid motor table (`seed` picks its keyframes), from the protocol's writer.
pub fn sample_motor_table(seed: u8) -> Vec<u8> {
    use marionette_protocol::table::{motor_table, ProgramSpec};
    let frames: Vec<[u16; CHANNELS]> = (0..6u16)
        .map(|k| {
            core::array::from_fn(|c| 1100 + (k * 120 + c as u16 * 37 + seed as u16 * 50) % 800)
        })
        .collect();
    let programs: Vec<ProgramSpec<'_>> = (1..=2u16)
        .map(|concept_id| ProgramSpec {
            concept_id,
            timing: marionette_protocol::table::Timing::from_rate_hz(10 * seed as u16),
            keyframes: &frames[..3 + concept_id as usize],
        })
        .collect();
    motor_table(&programs).expect("a valid motor table")
}
