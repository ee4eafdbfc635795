//! Performing a concept: its HMM generates a smooth trajectory, fitted into the part of the camera's view
//! the hand can reach; babbling's inverse model turns it into servo keyframes; the body plays them open
//! loop while the camera records; the recording is brought back into the demonstrations' frame (scale and
//! rate) and compared with the target.

use super::babble::{babble, play_poses, BabbleConfig, BabbleReport, Pair};
use super::body_model::BodyModel;
use super::mlp::{Mlp, TrainConfig};
use super::{Body, MotorError, MotorProgram, Pose};
use crate::data::features::bounds;
use crate::hmm::GaussianHmm;
use crate::learner::{ConceptId, Learner, Memory, ModelKind};

pub use super::babble::PracticePlay;
pub use super::figure::paths_svg;
pub use super::perceive::{perceive, smooth, PERCEIVE_SIGMA};
pub use super::plan::{BodyMode, PlanConfig};
use super::playback::diagonal;
pub use super::playback::{
    frames_mean_at, perform_path, resample_frames, rms_error_fraction, Performance,
};
use super::practice::Practice;
use super::timing::base_segment_ms;
pub use super::timing::{corners, segment_durations_ms};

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
    recognised: &dyn Fn(&[[f64; 2]]) -> Option<f64>,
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
    let corners = corners(&px, cfg.corner_turn_deg);
    let program_for = |poses: &[Pose]| {
        let mut keyframes = vec![poses[0]];
        keyframes.extend(poses);
        let mut durations_ms = vec![lead_ms.max(1)];
        durations_ms.extend(segment_durations_ms(poses, &corners, base_ms, cfg));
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
    let program = program_for(&poses);
    let practice = Practice {
        path: &path,
        px: &px,
        scale,
        offset,
        cfg,
    };
    let program = practice.practise(body, program, &mut report, recognised, |aims| {
        program_for(&aims.iter().map(pose_of).collect::<Vec<_>>())
    })?;
    Ok((program, report))
}

/// Whether `learner` recognises a performed path (the demonstrations' frame) as `concept`, seeing it as it
/// sees a demonstration ([`perceive`]): its margin over the runner-up concept per frame of what it
/// perceives (infinite with no other concept), `None` when it sees another concept.
pub fn recognised_by(
    learner: &Learner,
    concept: ConceptId,
) -> impl Fn(&[[f64; 2]]) -> Option<f64> + '_ {
    move |performed| {
        let seen = perceive(performed, &learner.memory.features);
        learner
            .recall(&seen)
            .filter(|r| r.concept == concept)
            .map(|r| r.margin / seen.len().max(1) as f64)
    }
}

/// Plays a program open loop and measures it against the concept's target.
pub fn perform(
    body: &mut impl Body,
    program: &MotorProgram,
    hmm: &GaussianHmm,
) -> Result<Performance, MotorError> {
    perform_path(body, program, &target_path(hmm))
}
