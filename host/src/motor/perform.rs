//! Performing a concept: its HMM generates a smooth trajectory, fitted into the part of the camera's view
//! the hand can reach; babbling's inverse model turns it into servo keyframes; the body plays them open
//! loop while the camera records; the recording is brought back into the demonstrations' frame (scale and
//! rate) and compared with the target.

use serde::{Deserialize, Serialize};

use super::babble::{babble, play_poses, BabbleConfig, BabbleReport, Pair};
use super::body_model::BodyModel;
use super::mlp::{Mlp, TrainConfig};
use super::{Body, Frame, MotorError, MotorProgram, Pose, CHANNELS};
use crate::data::features::bounds;
use crate::hmm::GaussianHmm;
use crate::learner::{ConceptId, Learner, Memory, ModelKind};

pub use super::figure::paths_svg;
pub use super::perceive::{perceive, smooth, PERCEIVE_SIGMA};

/// Planning settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanConfig {
    /// Diagonal of the target's bounding box in camera pixels.
    pub size_px: f64,
    /// Temporary goals along the path.
    pub goals: usize,
    /// Fastest servo change a program may ask for, µs a second (the device allows 1000).
    pub max_rate_us_per_s: f64,
    /// Shortest gesture, seconds.
    pub min_seconds: f64,
    /// Time the hand gets to reach the first pose, seconds.
    pub lead_in_seconds: f64,
    /// The inverse model's training.
    pub train: TrainConfig,
    /// Babbling.
    pub babble: BabbleConfig,
    /// Goals babbling adds past each end of the path, this far beyond it along the path's direction
    /// there (pixels), so that the inverse model interpolates at the ends instead of extrapolating.
    pub beyond_ends_px: f64,
    /// Practice rounds after babbling, at most: each plays the program and re-aims every point by where
    /// the hand missed it; the re-aimed program is played once more at the end, and the one that played
    /// best is kept (recognised as its concept first, then the smaller error; at most `rehearsals + 1`
    /// plays; none with 0). Practice stops early once a play is recognised with an error of at most
    /// `practised_rms`.
    pub rehearsals: usize,
    /// See `rehearsals`: an rms_error_fraction this small, recognised, needs no more practice.
    pub practised_rms: f64,
    /// How much of the miss a practice round re-aims by (halved after each round that played worse than
    /// the best, which is re-aimed from again).
    pub rehearsal_gain: f64,
    /// Whether a concept's babbling starts from what the robot knows of its body.
    pub body: BodyMode,
    /// Known poses whose hand position lies this close to a new path are what is known there: they
    /// train the inverse model that probes the path, and the concept's own (pixels).
    pub known_radius_px: f64,
    /// Probe the path with the known poses' inverse model only when at least this many lie near it.
    pub min_known_pairs: usize,
    /// The body model is forgotten when the camera sees the rest pose farther than this from where it
    /// saw it when the model was learned (pixels).
    pub rest_moved_px: f64,
    /// Rounds of probing the goals the known poses miss, at most (see `seeds_from`).
    #[serde(default = "default_probe_rounds")]
    pub probe_rounds: usize,
}

fn default_probe_rounds() -> usize {
    PlanConfig::default().probe_rounds
}

/// How a concept's babbling uses what babbling for other concepts found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum BodyMode {
    /// Every pose tried for any concept stays in the memory's body model; a new concept babbles only
    /// where its path leaves what is known.
    #[default]
    Growing,
    /// Each concept babbles from nothing (the body model is left as it is).
    PerConcept,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            size_px: 90.0,
            goals: 40,
            max_rate_us_per_s: 500.0,
            min_seconds: 6.0,
            lead_in_seconds: 1.0,
            train: TrainConfig::default(),
            babble: BabbleConfig::default(),
            beyond_ends_px: 6.0,
            rehearsals: 5,
            practised_rms: 0.03,
            rehearsal_gain: 0.8,
            body: BodyMode::Growing,
            known_radius_px: 10.0,
            min_known_pairs: 30,
            rest_moved_px: 3.0,
            probe_rounds: 3,
        }
    }
}

/// The model a concept is performed from: its prototype holding the most demos, else such an exemplar.
pub fn concept_hmm(memory: &Memory, concept: ConceptId) -> Option<&GaussianHmm> {
    let of = |kind| {
        memory
            .of_kind(kind)
            .filter(|m| m.concept == concept)
            .max_by_key(|m| m.demos.len())
    };
    of(ModelKind::Prototype)
        .or_else(|| of(ModelKind::Exemplar))
        .map(|m| &m.hmm)
}

/// The generated trajectory (positions in the demonstrations' frame, one per frame): the generated frames
/// integrated, or taken as they are when the perception's frames hold positions.
pub fn target_path(hmm: &GaussianHmm) -> Vec<[f64; 2]> {
    let positions = crate::data::shape::holds_positions(hmm.dim());
    hmm.generate(!positions)
        .iter()
        .map(|p| [p[0], p[1]])
        .collect()
}

fn diagonal(pts: &[[f64; 2]]) -> f64 {
    let (lo, hi) = bounds(pts);
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt()
}

/// `(scale, offset)` putting `path` at `size_px` of diagonal, centred on `centre` (camera pixels).
pub fn fit(path: &[[f64; 2]], centre: [f64; 2], size_px: f64) -> (f64, [f64; 2]) {
    let (lo, hi) = bounds(path);
    let scale = size_px / diagonal(path).max(1e-9);
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    (
        scale,
        [centre[0] - scale * mid[0], centre[1] - scale * mid[1]],
    )
}

/// `n` points equally spaced along the path's length (the first and last included).
pub fn along(path: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let mut acc = vec![0.0];
    for w in path.windows(2) {
        acc.push(acc.last().unwrap() + super::dist(w[0], w[1]));
    }
    let total = *acc.last().unwrap();
    (0..n)
        .map(|i| {
            let s = total * i as f64 / (n.max(2) - 1) as f64;
            let k = acc
                .partition_point(|&a| a < s)
                .clamp(1, path.len().max(2) - 1);
            let (a, b) = (acc[k - 1], acc[k]);
            let u = if b > a { (s - a) / (b - a) } else { 0.0 };
            let (p, q) = (path[k - 1], path[k.min(path.len() - 1)]);
            [p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])]
        })
        .collect()
}

fn train_inverse(pairs: &[Pair], cfg: &TrainConfig) -> Mlp {
    let inputs: Vec<Vec<f64>> = pairs.iter().map(|p| p.xy.to_vec()).collect();
    let targets: Vec<Vec<f64>> = pairs
        .iter()
        .map(|p| p.pose.iter().map(|&v| v as f64).collect())
        .collect();
    Mlp::train(&inputs, &targets, cfg)
}

fn pose_of(inverse: &Mlp, p: &[f64; 2], cfg: &BabbleConfig) -> Pose {
    let out = inverse.predict(p);
    std::array::from_fn(|c| out[c].round().clamp(cfg.min_us as f64, cfg.max_us as f64) as u16)
}

/// What is known for a path's goals before babbling for them.
struct Known {
    /// Per goal, the known pose that puts the hand nearest to it.
    seeds: Vec<Option<Pair>>,
    /// The poses probed for it, and where they put the hand.
    probes: Vec<Pair>,
    /// Robot time of the probes, seconds.
    seconds: f64,
}

/// What is known for each goal before babbling: the nearest known pose, or where the inverse model of
/// the known poses near the path puts the hand when it misses (probed on the body). Up to
/// `probe_rounds` times: the probes join the inverse model's data and the goals still missed are probed
/// again, while a round brings some goal nearer.
fn seeds_from(
    body: &mut impl Body,
    model: &BodyModel,
    near: &[Pair],
    start: Pose,
    goals: &[[f64; 2]],
    cfg: &PlanConfig,
) -> Result<Known, MotorError> {
    let mut known = Known {
        seeds: goals.iter().map(|g| model.nearest(*g)).collect(),
        probes: Vec::new(),
        seconds: 0.0,
    };
    if near.len() < cfg.min_known_pairs {
        return Ok(known);
    }
    let tolerance = cfg.babble.tolerance_px;
    let mut data = near.to_vec();
    let mut held = start;
    for _ in 0..cfg.probe_rounds {
        let misses: Vec<usize> = (0..goals.len())
            .filter(|&i| known.seeds[i].is_none_or(|s| super::dist(s.xy, goals[i]) > tolerance))
            .collect();
        if misses.is_empty() {
            break;
        }
        let inverse = train_inverse(&data, &cfg.train);
        let poses: Vec<Pose> = misses
            .iter()
            .map(|&i| pose_of(&inverse, &goals[i], &cfg.babble))
            .collect();
        let (seen, seconds) = play_poses(
            body,
            held,
            &poses,
            cfg.babble.rate_hz,
            cfg.babble.keyframes_per_pose,
        )?;
        held = *poses.last().expect("a miss");
        known.seconds += seconds;
        let mut nearer = false;
        for ((&i, pose), xy) in misses.iter().zip(&poses).zip(&seen) {
            let probe = Pair {
                xy: *xy,
                pose: *pose,
            };
            known.probes.push(probe);
            data.push(probe);
            let d = super::dist(probe.xy, goals[i]);
            if known.seeds[i].is_none_or(|s| d < super::dist(s.xy, goals[i])) {
                known.seeds[i] = Some(probe);
                nearer = true;
            }
        }
        if !nearer {
            break;
        }
    }
    Ok(known)
}

/// The shortest segment of a program of `keyframes` poses: the gesture lasts at least `min_seconds`
/// (ms, 20 to 1000: a servo frame at least, a second at most).
fn base_segment_ms(keyframes: usize, cfg: &PlanConfig) -> u16 {
    (cfg.min_seconds * 1000.0 / keyframes.saturating_sub(1).max(1) as f64)
        .ceil()
        .clamp(20.0, 1000.0) as u16
}

/// Per pose the milliseconds to the next one (the last: 0): `base_ms`, or longer where a servo's step to
/// the next pose needs more at `max_rate_us_per_s` (the player's slew limit, 1000 µs a second, is well
/// above it), so one large step slows its own segment and not the whole gesture.
pub fn segment_durations_ms(poses: &[Pose], base_ms: u16, cfg: &PlanConfig) -> Vec<u16> {
    let mut d: Vec<u16> = poses
        .windows(2)
        .map(|w| {
            let step = (0..CHANNELS)
                .map(|c| w[0][c].abs_diff(w[1][c]))
                .max()
                .unwrap_or(0) as f64;
            let by_speed = (step * 1000.0 / cfg.max_rate_us_per_s.max(1.0)).ceil();
            by_speed.clamp(base_ms as f64, 60_000.0) as u16
        })
        .collect();
    d.push(0);
    d
}

/// Where babbling starts: the pose the body holds, and where the camera sees the hand under it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Start {
    /// The pose.
    pub pose: Pose,
    /// Its camera position, pixels (the target is fitted around it).
    pub seen: [f64; 2],
}

/// Babbles along a concept's path (from `start`), trains the inverse model, makes the program and
/// practises it until `recognised` (whether the learner sees the concept in a performed path, in the
/// demonstrations' frame: see [`recognised_by`]) holds for a close enough play. With
/// [`BodyMode::Growing`] babbling starts from `known` (the memory's body model, forgotten when the start
/// is seen elsewhere than when it was learned) and every pose tried is added to it.
pub fn learn_program(
    body: &mut impl Body,
    concept: ConceptId,
    hmm: &GaussianHmm,
    start: Start,
    known: &mut BodyModel,
    cfg: &PlanConfig,
    recognised: &dyn Fn(&[[f64; 2]]) -> bool,
) -> Result<(MotorProgram, BabbleReport), MotorError> {
    let Start {
        pose: start,
        seen: centre,
    } = start;
    let path = target_path(hmm);
    let (scale, offset) = fit(&path, centre, cfg.size_px);
    let px: Vec<[f64; 2]> = path
        .iter()
        .map(|p| [offset[0] + scale * p[0], offset[1] + scale * p[1]])
        .collect();
    let mut goals = along(&px, cfg.goals);
    if cfg.beyond_ends_px > 0.0 && goals.len() >= 3 {
        let beyond = |a: [f64; 2], b: [f64; 2]| {
            let d = super::dist(a, b).max(1e-9);
            let k = cfg.beyond_ends_px / d;
            [a[0] + (a[0] - b[0]) * k, a[1] + (a[1] - b[1]) * k]
        };
        let n = goals.len();
        let (first, last) = (
            beyond(goals[0], goals[2]),
            beyond(goals[n - 1], goals[n - 3]),
        );
        goals.insert(0, first);
        goals.push(last);
    }
    let mut fresh = BodyModel::default();
    let model = match cfg.body {
        BodyMode::Growing => known,
        BodyMode::PerConcept => &mut fresh,
    };
    model.check_rest(centre, cfg.rest_moved_px);
    let near = model.near(&goals, cfg.known_radius_px);
    let known = seeds_from(body, model, &near, start, &goals, cfg)?;
    let mut report = babble(body, start, &goals, &known.seeds, &cfg.babble)?;
    report.probes = known.probes.len();
    report.body_seconds += known.seconds;
    report.pairs.extend(known.probes);
    model.pairs.extend(report.pairs.iter().copied());
    // The concept's inverse model: its own poses and what was known near its path.
    let mut training = near;
    training.extend(report.pairs.iter().copied());
    let inverse = train_inverse(&training, &cfg.train);
    let pose_of = |p: &[f64; 2]| pose_of(&inverse, p, &cfg.babble);
    let poses: Vec<Pose> = px.iter().map(pose_of).collect();
    let lead_ms = (cfg.lead_in_seconds * 1000.0).round().clamp(0.0, 60_000.0) as u16;
    let base_ms = base_segment_ms(poses.len(), cfg);
    let program_for = |poses: &[Pose]| {
        let mut keyframes = vec![poses[0]];
        keyframes.extend(poses);
        let mut durations_ms = vec![lead_ms.max(1)];
        durations_ms.extend(segment_durations_ms(poses, base_ms, cfg));
        MotorProgram {
            concept,
            rate_hz: (1000.0 / base_ms as f64).round().max(1.0) as u16,
            lead_in: 1,
            keyframes,
            durations_ms,
            scale,
            offset,
            inverse: inverse.clone(),
        }
    };
    // Practice (still open loop while playing): play the program, then aim each point off by where the
    // hand missed it, through the same inverse model. The inverse model alone leaves errors of a pixel
    // or two where its data are sparse or noisy (corners, the ends), enough to make a tick look like a
    // chevron to the learner.
    let mut program = program_for(&poses);
    if cfg.rehearsals == 0 {
        return Ok((program, report));
    }
    let mut aims = px.clone();
    // The best so far: recognised as the concept before not, then the smaller error; with the aims it
    // was made from and what the camera saw of it.
    let mut best: Option<Played> = None;
    let better = |a: (bool, f64), b: (bool, f64)| (a.0 && !b.0) || (a.0 == b.0 && a.1 < b.1);
    let mut gain = cfg.rehearsal_gain;
    for round in 0..=cfg.rehearsals {
        let p = perform_path(body, &program, &path)?;
        report.rehearsal_seconds += program.duration().as_secs_f64() + 0.4;
        body.babbled(super::BabbleStep::Practice {
            done: round + 1,
            rounds: cfg.rehearsals + 1,
        });
        let score = (recognised(&p.performed), p.rms_error_fraction);
        report.practice_rounds = round;
        report.practice.push(score);
        if best.as_ref().is_none_or(|b| better(score, b.score)) {
            best = Some(Played {
                score,
                program: program.clone(),
                aims: aims.clone(),
                seen: p.performed,
            });
        } else {
            // Re-aiming made it worse (the inverse model bends there, or the hand's lag moved): back
            // to the best play's aims, re-aimed by half as much.
            gain /= 2.0;
        }
        // Practised enough: the learner sees the concept in it, and it is close enough that the
        // camera's noise on another play does not change that.
        if round == cfg.rehearsals || (score.0 && score.1 <= cfg.practised_rms) {
            break;
        }
        let from = best.as_ref().expect("a play");
        aims = from.aims.clone();
        for ((aim, want), seen) in aims.iter_mut().zip(&px).zip(&from.seen) {
            let seen = [offset[0] + scale * seen[0], offset[1] + scale * seen[1]];
            aim[0] += gain * (want[0] - seen[0]);
            aim[1] += gain * (want[1] - seen[1]);
        }
        program = program_for(&aims.iter().map(pose_of).collect::<Vec<_>>());
    }
    let program = best.expect("at least one performance").program;
    Ok((program, report))
}

/// A practice play: whether it was recognised and its error, the program, the aims it was made from and
/// what the camera saw of it (the demonstrations' frame).
struct Played {
    score: (bool, f64),
    program: MotorProgram,
    aims: Vec<[f64; 2]>,
    seen: Vec<[f64; 2]>,
}

/// Whether `learner` recognises a performed path (the demonstrations' frame) as `concept`, seeing it as it
/// sees a demonstration ([`perceive`]).
pub fn recognised_by(learner: &Learner, concept: ConceptId) -> impl Fn(&[[f64; 2]]) -> bool + '_ {
    move |performed| {
        learner
            .recall(&perceive(performed, &learner.memory.features))
            .map(|r| r.concept)
            == Some(concept)
    }
}

/// A performance: the target and what the camera saw, both in the demonstrations' frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Performance {
    /// The generated trajectory.
    pub target: Vec<[f64; 2]>,
    /// The recording, resampled to the target's frames (equal times).
    pub performed: Vec<[f64; 2]>,
    /// See [`rms_error_fraction`].
    pub rms_error_fraction: f64,
    /// The camera and servo latency the recording was aligned with, ms.
    pub lag_ms: f64,
}

/// Positions at `n` equal steps of time from `t0` to `t1` (ms), linearly interpolated between frames.
pub fn resample_frames(frames: &[Frame], t0: f64, t1: f64, n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let t = t0 + (t1 - t0) * i as f64 / (n.max(2) - 1) as f64;
            let k = frames
                .partition_point(|f| f.t_ms < t)
                .clamp(1, frames.len().max(2) - 1);
            let (a, b) = (frames[k - 1], frames[k.min(frames.len() - 1)]);
            let u = if b.t_ms > a.t_ms {
                ((t - a.t_ms) / (b.t_ms - a.t_ms)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            [
                a.xy[0] + u * (b.xy[0] - a.xy[0]),
                a.xy[1] + u * (b.xy[1] - a.xy[1]),
            ]
        })
        .collect()
}

/// `n` times equally spaced in the gesture's keyframe index (`times` of its keyframes), shifted by `lag`:
/// the keyframes' own times when there are `n` of them.
fn resample_at(times: &[f64], n: usize, lag: f64) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let s = i as f64 * (times.len().max(2) - 1) as f64 / (n.max(2) - 1) as f64;
            let k = (s.floor() as usize).min(times.len().saturating_sub(2));
            let u = s - k as f64;
            let b = times.get(k + 1).copied().unwrap_or(times[k]);
            times[k] + u * (b - times[k]) + lag
        })
        .collect()
}

/// Positions at the given times (ms, rising), each the mean of the frames within half the spacing to its
/// neighbours (the camera's noise averages out over the interval a sample stands for); interpolated where
/// no frame falls that close.
pub fn frames_mean_at(frames: &[Frame], times: &[f64]) -> Vec<[f64; 2]> {
    (0..times.len())
        .map(|i| {
            let t = times[i];
            let before = if i > 0 {
                t - times[i - 1]
            } else {
                f64::INFINITY
            };
            let after = times.get(i + 1).map_or(f64::INFINITY, |n| n - t);
            let half = before.min(after).min(1e6) / 2.0;
            super::mean_position(frames, t - half, t + half)
                .unwrap_or_else(|| resample_frames(frames, t, t, 1)[0])
        })
        .collect()
}

fn resample_points(pts: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let frames: Vec<Frame> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| Frame {
            t_ms: i as f64,
            xy: *p,
        })
        .collect();
    resample_frames(&frames, 0.0, (pts.len() - 1) as f64, n)
}

/// The measure: both paths resampled to 64 points equally spaced in time, translated so that
/// their centroids coincide; the RMS point distance divided by the target's bounding-box diagonal.
pub fn rms_error_fraction(target: &[[f64; 2]], performed: &[[f64; 2]]) -> f64 {
    let (a, b) = (resample_points(target, 64), resample_points(performed, 64));
    let centroid = |p: &[[f64; 2]]| {
        let n = p.len() as f64;
        [
            p.iter().map(|v| v[0]).sum::<f64>() / n,
            p.iter().map(|v| v[1]).sum::<f64>() / n,
        ]
    };
    let (ca, cb) = (centroid(&a), centroid(&b));
    let ms = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p[0] - ca[0] - q[0] + cb[0]).powi(2) + (p[1] - ca[1] - q[1] + cb[1]).powi(2))
        .sum::<f64>()
        / 64.0;
    ms.sqrt() / diagonal(target).max(1e-9)
}

/// Plays a program open loop and measures it against the concept's target.
pub fn perform(
    body: &mut impl Body,
    program: &MotorProgram,
    hmm: &GaussianHmm,
) -> Result<Performance, MotorError> {
    perform_path(body, program, &target_path(hmm))
}

/// Plays a program open loop and measures it against `target` (in the demonstrations' frame).
pub fn perform_path(
    body: &mut impl Body,
    program: &MotorProgram,
    target: &[[f64; 2]],
) -> Result<Performance, MotorError> {
    let target = target.to_vec();
    let timing = program.timing_ms();
    let frames = body.play(&program.keyframes, &timing, 400.0)?;
    if frames.len() < 4 {
        return Err(MotorError::Camera {
            path: "(body)".into(),
            why: format!("only {} camera frames during the performance", frames.len()),
        });
    }
    // When each point of the gesture was asked for: its keyframe's time, so segments slowed for a large
    // step are read back at the pace of the target's frames.
    let times = super::keyframe_times_ms(&timing);
    let gesture = &times[program.lead_in.min(times.len() - 1)..];
    let back = |p: [f64; 2]| {
        [
            (p[0] - program.offset[0]) / program.scale,
            (p[1] - program.offset[1]) / program.scale,
        ]
    };
    // The hand follows the commands late (servo slew, string dynamics): align by the lag that fits best.
    let mut best: Option<Performance> = None;
    for lag in (-5..=15).map(|k| k as f64 * 20.0) {
        let at = resample_at(gesture, target.len(), lag);
        let performed: Vec<[f64; 2]> = frames_mean_at(&frames, &at).into_iter().map(back).collect();
        let e = rms_error_fraction(&target, &performed);
        if best.as_ref().is_none_or(|b| e < b.rms_error_fraction) {
            best = Some(Performance {
                target: target.clone(),
                performed,
                rms_error_fraction: e,
                lag_ms: lag,
            });
        }
    }
    Ok(best.expect("at least one lag"))
}
