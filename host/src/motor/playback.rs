//! Playing a motor program open loop and measuring it: the camera's record at each keyframe's time,
//! shifted by the lag that fits best, brought back into the demonstrations' frame, against the target.

use super::{Body, Frame, MotorError, MotorProgram};
use crate::data::features::bounds;

/// The diagonal of a path's bounding box.
pub(super) fn diagonal(pts: &[[f64; 2]]) -> f64 {
    let (lo, hi) = bounds(pts);
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt()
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
