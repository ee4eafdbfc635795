//! Goal-directed motor babbling (Ajallooeian et al. 2009, paper section 4.2): temporary goals lie on the
//! visual path of the teaching trajectory; from an initial pose the robot tries small seeded perturbations
//! of its 8 servo commands and keeps the one that brings the hand closest to the current goal, until the
//! goal is reached, then moves on to the next. Every pose tried and where the camera saw the hand is a
//! visuomotor pair for the inverse model.
//!
//! Each batch of perturbations is one motor program (each pose moved to, then held while the hand
//! settles, the hand measured at the end of the hold), so babbling runs through the same upload-and-play path as performing. Besides
//! the random perturbations, a batch tries one step along a local linear estimate of the visuomotor map
//! fitted to the previous batch: that is what makes the search converge in a few batches per goal.

use nalgebra::{DMatrix, Matrix2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::{dist, mean_position, uniform_ms, Body, Frame, MotorError, Pose, CHANNELS};

/// Babbling settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BabbleConfig {
    /// Random perturbations per batch.
    pub candidates: usize,
    /// Standard deviation of a perturbation per channel, µs.
    pub sigma_us: f64,
    /// Give up on a goal after this many batches.
    pub max_batches_per_goal: usize,
    /// A goal is reached when the hand is this close, pixels.
    pub tolerance_px: f64,
    /// Keyframes a second of a batch.
    pub rate_hz: u16,
    /// Keyframes each pose of a batch lasts (at least 2): the first moves to it, the rest hold it while
    /// the hand settles, and the hand is measured at the end. With 2 (a 125 ms hold) the hand was still
    /// swinging: the settled position of the poses kept was up to 10 px from where the camera had seen them.
    pub keyframes_per_pose: usize,
    /// Pulse range babbling stays in.
    pub min_us: u16,
    /// See `min_us`.
    pub max_us: u16,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Random perturbations per batch while the local linear estimate's last step reached its goal (it
    /// stays fitted with fewer).
    #[serde(default = "default_confident_candidates")]
    pub confident_candidates: usize,
    /// Goals past the current one a batch also aims at along the local linear estimate while its last
    /// step reached its goal: babbling for each of them starts from the pose found for it, so a smooth
    /// stretch of the path costs one batch for several goals.
    #[serde(default = "default_lookahead")]
    pub lookahead: usize,
}

fn default_confident_candidates() -> usize {
    BabbleConfig::default().confident_candidates
}

fn default_lookahead() -> usize {
    BabbleConfig::default().lookahead
}

impl Default for BabbleConfig {
    fn default() -> Self {
        BabbleConfig {
            candidates: 6,
            sigma_us: 20.0,
            max_batches_per_goal: 10,
            tolerance_px: 3.0,
            rate_hz: 8,
            keyframes_per_pose: 3,
            min_us: 1000,
            max_us: 2000,
            seed: 11,
            confident_candidates: 2,
            lookahead: 4,
        }
    }
}

/// A visuomotor pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    /// Where the camera saw the hand.
    pub xy: [f64; 2],
    /// The pose that put it there.
    pub pose: Pose,
}

/// What babbling did.
#[derive(Clone, Debug, PartialEq)]
pub struct BabbleReport {
    /// Every pose tried.
    pub pairs: Vec<Pair>,
    /// The pose kept at each goal and where the hand was, in goal order.
    pub kept: Vec<Pair>,
    /// Perturbation steps (poses tried).
    pub steps: usize,
    /// Batches (motor programs played).
    pub batches: usize,
    /// Goals reached within the tolerance.
    pub reached: usize,
    /// Distance to each goal when babbling left it, pixels.
    pub goal_errors: Vec<f64>,
    /// Batches played for each goal, in goal order.
    pub goal_batches: Vec<usize>,
    /// Robot time spent playing, seconds.
    pub body_seconds: f64,
    /// Robot time spent practising the program made from it (see `perform::learn_program`), seconds.
    pub rehearsal_seconds: f64,
    /// Practice rounds (re-aims) it took.
    pub practice_rounds: usize,
    /// Each practice play: what the learner saw in it, and its rms_error_fraction.
    pub practice: Vec<PracticePlay>,
    /// Goals a known pose reached before any babbling for them (see `body_model`).
    pub known_goals: usize,
    /// Poses of the inverse model of what was known, tried before babbling (in `pairs` and
    /// `body_seconds` too).
    pub probes: usize,
}

/// One practice play (see `practice`): what the learner saw in it and how close it came.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PracticePlay {
    /// The learner's margin per frame over the runner-up concept when it recognised the concept in the
    /// play, `None` when it saw another concept.
    pub margin: Option<f64>,
    /// The play's rms_error_fraction.
    pub rms_error_fraction: f64,
}

/// Where the hand is under `pose` (held for a second).
pub fn observe(body: &mut impl Body, pose: Pose, rate_hz: u16) -> Result<[f64; 2], MotorError> {
    let timing = uniform_ms(3, rate_hz.min(2));
    let frames = body.play(&[pose; 3], &timing, 0.0)?;
    let end = timing.iter().map(|&d| d as f64).sum::<f64>();
    mean_position(&frames, end - 150.0, end + 1.0).ok_or_else(|| MotorError::Camera {
        path: "(body)".into(),
        why: "no camera frame while holding a pose".into(),
    })
}

/// How far a servo moves in one keyframe at `rate_hz` under the device's slew limit (1000 µs a second).
fn reach_per_keyframe(rate_hz: u16) -> f64 {
    1000.0 / rate_hz.max(1) as f64
}

/// Plays `poses` one after another, starting from `from` (the pose the body holds), and returns where the
/// hand was at the end of each one's hold, and the robot time it took (s). Each pose lasts `per_pose`
/// keyframes (at least 2: one to move, the rest to settle), plus one more for every keyframe's worth of
/// travel the servos need to get there beyond the first.
pub fn play_poses(
    body: &mut impl Body,
    from: Pose,
    poses: &[Pose],
    rate_hz: u16,
    per_pose: usize,
) -> Result<(Vec<[f64; 2]>, f64), MotorError> {
    let per_pose = per_pose.max(2);
    let reach = reach_per_keyframe(rate_hz);
    let mut keyframes: Vec<Pose> = Vec::new();
    let mut ends = Vec::new();
    let mut last = from;
    for p in poses {
        let jump = (0..CHANNELS)
            .map(|c| p[c].abs_diff(last[c]))
            .max()
            .unwrap_or(0) as f64;
        let extra = ((jump / reach).ceil() as usize).saturating_sub(1);
        keyframes.extend(std::iter::repeat_n(*p, per_pose + extra));
        ends.push(keyframes.len() - 1);
        last = *p;
    }
    let period = uniform_ms(2, rate_hz)[0] as f64;
    let mut played_keyframes = 0;
    let mut attempt = 0;
    loop {
        // Played again: the body holds the batch's last pose, so a second of the first pose first.
        let lead = if attempt == 0 { 0 } else { rate_hz as usize };
        let mut played = vec![keyframes[0]; lead];
        played.extend_from_slice(&keyframes);
        played_keyframes += played.len();
        let frames: Vec<Frame> = body
            .play(&played, &uniform_ms(played.len(), rate_hz), 20.0)?
            .into_iter()
            .map(|f| Frame {
                t_ms: f.t_ms - lead as f64 * period,
                xy: f.xy,
            })
            .collect();
        let seen = ends
            .iter()
            .map(|&k| {
                let end = k as f64 * period;
                mean_position(&frames, end - 0.45 * period, end + 15.0).ok_or_else(|| {
                    MotorError::Camera {
                        path: "(body)".into(),
                        why: format!("no camera frame at {end:.0} ms of a babbling batch"),
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>();
        match seen {
            Ok(seen) => {
                return Ok((seen, played_keyframes as f64 * period / 1000.0 + 0.02));
            }
            // A hole in the camera's record (its frames were late to the host on a busy machine).
            Err(_) if attempt < CAMERA_HOLE_RETRIES => attempt += 1,
            Err(e) => return Err(e),
        }
    }
}

/// Plays of a batch again after its camera record had a hole where a pose was to be seen, at most.
pub const CAMERA_HOLE_RETRIES: usize = 2;

/// Least-squares local map: image displacement ≈ J · pose change, ridge-regularised.
fn fit_jacobian(deltas: &[[f64; CHANNELS]], moves: &[[f64; 2]]) -> DMatrix<f64> {
    let d = DMatrix::from_fn(CHANNELS, deltas.len(), |r, c| deltas[c][r]);
    let m = DMatrix::from_fn(2, moves.len(), |r, c| moves[c][r]);
    let gram = &d * d.transpose() + DMatrix::identity(CHANNELS, CHANNELS) * 1.0;
    let inv = gram
        .try_inverse()
        .unwrap_or_else(|| DMatrix::zeros(CHANNELS, CHANNELS));
    m * d.transpose() * inv
}

/// The pose change `J⁺ · error`, at most `limit` µs on any channel.
fn jacobian_step(j: &DMatrix<f64>, error: [f64; 2], limit: f64) -> [f64; CHANNELS] {
    let jjt = j * j.transpose();
    let a = Matrix2::new(jjt[(0, 0)], jjt[(0, 1)], jjt[(1, 0)], jjt[(1, 1)])
        + Matrix2::identity() * 1e-3;
    let Some(inv) = a.try_inverse() else {
        return [0.0; CHANNELS];
    };
    let w = inv * Vector2::new(error[0], error[1]);
    let mut step = [0.0; CHANNELS];
    for (c, s) in step.iter_mut().enumerate() {
        *s = j[(0, c)] * w[0] + j[(1, c)] * w[1];
    }
    let big = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if big > limit {
        step.iter_mut().for_each(|v| *v *= limit / big);
    }
    step
}

fn offset(pose: &Pose, delta: &[f64; CHANNELS], cfg: &BabbleConfig) -> Pose {
    std::array::from_fn(|c| {
        (pose[c] as f64 + delta[c])
            .round()
            .clamp(cfg.min_us as f64, cfg.max_us as f64) as u16
    })
}

/// Babbles from `start` through `goals` (camera pixels, in order). `seeds[i]`, when given, is a known pose
/// and where it put the hand: babbling for goal `i` starts from it, or from a pose tried for an earlier
/// goal, whichever put the hand nearest, when that is nearer the goal than where the hand is (so a goal
/// already reached costs nothing).
pub fn babble(
    body: &mut impl Body,
    start: Pose,
    goals: &[[f64; 2]],
    seeds: &[Option<Pair>],
    cfg: &BabbleConfig,
) -> Result<BabbleReport, MotorError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let normal = Normal::new(0.0, cfg.sigma_us).expect("a positive sigma");
    let mut pose = start;
    let mut here = observe(body, pose, cfg.rate_hz)?;
    let mut report = BabbleReport {
        pairs: vec![Pair { xy: here, pose }],
        kept: Vec::new(),
        steps: 0,
        batches: 0,
        reached: 0,
        goal_errors: Vec::new(),
        goal_batches: Vec::new(),
        body_seconds: 1.0,
        rehearsal_seconds: 0.0,
        practice_rounds: 0,
        practice: Vec::new(),
        known_goals: 0,
        probes: 0,
    };
    let mut jac: Option<DMatrix<f64>> = None;
    // Whether the linear estimate's last step reached its goal.
    let mut confident = false;
    // The pose the body holds (babbling moves only to poses it keeps or tries).
    let mut held = pose;
    for (i, &goal) in goals.iter().enumerate() {
        let seed = seeds.get(i).copied().flatten();
        report.known_goals +=
            usize::from(seed.is_some_and(|s| dist(s.xy, goal) <= cfg.tolerance_px));
        if let Some(near) = seed
            .into_iter()
            .chain(report.pairs.iter().copied())
            .min_by(|a, b| dist(a.xy, goal).total_cmp(&dist(b.xy, goal)))
        {
            if dist(near.xy, goal) < dist(here, goal) {
                pose = near.pose;
                here = near.xy;
            }
        }
        let batches_before = report.batches;
        for _ in 0..cfg.max_batches_per_goal {
            let error = dist(here, goal);
            if error <= cfg.tolerance_px {
                break;
            }
            let random = if confident && jac.is_some() {
                cfg.confident_candidates
            } else {
                cfg.candidates
            };
            let mut deltas: Vec<[f64; CHANNELS]> = (0..random)
                .map(|_| std::array::from_fn(|_| normal.sample(&mut rng)))
                .collect();
            if let Some(j) = &jac {
                // The linear estimate's step, and half of it in case the map bends.
                let limit = 6.0 * cfg.sigma_us;
                let step = jacobian_step(j, [goal[0] - here[0], goal[1] - here[1]], limit);
                deltas.push(step);
                deltas.push(step.map(|v| v / 2.0));
                if confident {
                    // On along the estimate through the next goals, as if each were reached.
                    let (mut sum, mut from) = (step, goal);
                    for next in goals[i + 1..].iter().take(cfg.lookahead) {
                        let s = jacobian_step(j, [next[0] - from[0], next[1] - from[1]], limit);
                        sum = std::array::from_fn(|c| sum[c] + s[c]);
                        deltas.push(sum);
                        from = *next;
                    }
                }
            }
            if deltas.is_empty() {
                deltas.push([0.0; CHANNELS]);
            }
            let poses: Vec<Pose> = deltas.iter().map(|d| offset(&pose, d, cfg)).collect();
            let (seen, seconds) =
                play_poses(body, held, &poses, cfg.rate_hz, cfg.keyframes_per_pose)?;
            held = *poses.last().expect("at least one candidate");
            report.batches += 1;
            report.steps += poses.len();
            report.body_seconds += seconds;
            let applied: Vec<[f64; CHANNELS]> = poses
                .iter()
                .map(|p| std::array::from_fn(|c| p[c] as f64 - pose[c] as f64))
                .collect();
            let moves: Vec<[f64; 2]> = seen
                .iter()
                .map(|s| [s[0] - here[0], s[1] - here[1]])
                .collect();
            jac = Some(fit_jacobian(&applied, &moves));
            report.pairs.extend(
                poses
                    .iter()
                    .zip(&seen)
                    .map(|(p, s)| Pair { xy: *s, pose: *p }),
            );
            let (best, d) = seen
                .iter()
                .enumerate()
                .map(|(k, s)| (k, dist(*s, goal)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("at least one candidate");
            // The estimate's own step (right after the random ones) reached the goal.
            confident = seen
                .get(random)
                .is_some_and(|s| dist(*s, goal) <= cfg.tolerance_px);
            if d < error {
                pose = poses[best];
                here = seen[best];
            }
        }
        let error = dist(here, goal);
        report.reached += usize::from(error <= cfg.tolerance_px);
        report.goal_errors.push(error);
        report.goal_batches.push(report.batches - batches_before);
        report.kept.push(Pair { xy: here, pose });
        body.babbled(super::BabbleStep::Goal {
            done: i + 1,
            goals: goals.len(),
            reached: report.reached,
        });
    }
    Ok(report)
}
