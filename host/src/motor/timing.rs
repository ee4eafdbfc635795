//! How long each segment of a program lasts: the gesture lasts at least `PlanConfig::min_seconds`, and a
//! segment whose largest servo step needs more at the allowed servo speed is slowed by itself (not the
//! whole gesture). At the path's corners the allowed speed can be lower (`corner_rate_us_per_s`): the
//! hand overshoots a sharp turn played fast, and those few segments are what a learner tells a star or a
//! triangle by, while the straight stretches between them can play fast.

use super::plan::PlanConfig;
use super::{dist, Pose, CHANNELS};

/// How far along the path (pixels, either side of a point) its turn is measured.
pub const CORNER_REACH_PX: f64 = 6.0;

/// The shortest segment of a program of `keyframes` poses: the gesture lasts at least `min_seconds`
/// (ms, 20 to 1000: a servo frame at least, a second at most).
pub(super) fn base_segment_ms(keyframes: usize, cfg: &PlanConfig) -> u16 {
    (cfg.min_seconds * 1000.0 / keyframes.saturating_sub(1).max(1) as f64)
        .ceil()
        .clamp(20.0, 1000.0) as u16
}

/// Per point of `path` (camera pixels), whether the path turns there by more than `turn_deg` between
/// the directions from the point `CORNER_REACH_PX` before it and to the point as far after it (the ends
/// are no corners).
pub fn corners(path: &[[f64; 2]], turn_deg: f64) -> Vec<bool> {
    let mut acc = vec![0.0];
    for w in path.windows(2) {
        acc.push(acc.last().expect("one") + dist(w[0], w[1]));
    }
    let limit = turn_deg.to_radians();
    (0..path.len())
        .map(|i| {
            let back = (0..i).rev().find(|&j| acc[i] - acc[j] >= CORNER_REACH_PX);
            let ahead = (i + 1..path.len()).find(|&j| acc[j] - acc[i] >= CORNER_REACH_PX);
            let (Some(b), Some(a)) = (back, ahead) else {
                return false;
            };
            let (p, q, r) = (path[b], path[i], path[a]);
            let u = [q[0] - p[0], q[1] - p[1]];
            let v = [r[0] - q[0], r[1] - q[1]];
            let turn = (u[0] * v[1] - u[1] * v[0]).atan2(u[0] * v[0] + u[1] * v[1]);
            turn.abs() > limit
        })
        .collect()
}

/// Per pose the milliseconds to the next one (the last: 0): `base_ms`, or longer where a servo's step to
/// the next pose needs more at `max_rate_us_per_s` (at `corner_rate_us_per_s` when either end of the
/// segment is a corner: `corners`, one per pose; the player's slew limit, 1000 µs a second, is above
/// both), so one large step slows its own segment and not the whole gesture.
pub fn segment_durations_ms(
    poses: &[Pose],
    corners: &[bool],
    base_ms: u16,
    cfg: &PlanConfig,
) -> Vec<u16> {
    let corner = |k: usize| corners.get(k).copied().unwrap_or(false);
    let mut d: Vec<u16> = poses
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let step = (0..CHANNELS)
                .map(|c| w[0][c].abs_diff(w[1][c]))
                .max()
                .unwrap_or(0) as f64;
            let rate = match cfg.corner_rate_us_per_s {
                Some(r) if corner(k) || corner(k + 1) => r,
                _ => cfg.max_rate_us_per_s,
            };
            let by_speed = (step * 1000.0 / rate.max(1.0)).ceil();
            by_speed.clamp(base_ms as f64, 60_000.0) as u16
        })
        .collect();
    d.push(0);
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_right_angle_is_a_corner_and_a_straight_line_or_an_end_is_not() {
        // An L: 20 px right, then 20 px down, a point a pixel.
        let mut path: Vec<[f64; 2]> = (0..=20).map(|x| [x as f64, 0.0]).collect();
        path.extend((1..=20).map(|y| [20.0, y as f64]));
        let c = corners(&path, 45.0);
        assert!(c[20], "the turn");
        assert!(!c[10] && !c[30], "the straight stretches");
        assert!(!c[0] && !c[40], "the ends");
        assert!(
            !corners(&path, 120.0)[20],
            "a right angle turns less than 120°"
        );
    }

    #[test]
    fn corners_play_at_their_own_speed() {
        let cfg = PlanConfig {
            max_rate_us_per_s: 500.0,
            corner_rate_us_per_s: Some(250.0),
            ..PlanConfig::default()
        };
        let poses = [[1500; CHANNELS], [1600; CHANNELS], [1700; CHANNELS]];
        let d = segment_durations_ms(&poses, &[false, false, true], 20, &cfg);
        assert_eq!(d, vec![200, 400, 0]);
        let plain = PlanConfig {
            corner_rate_us_per_s: None,
            ..cfg
        };
        assert_eq!(
            segment_durations_ms(&poses, &[false, false, true], 20, &plain),
            vec![200, 200, 0]
        );
        // The base duration is the least a segment lasts.
        assert_eq!(
            segment_durations_ms(&poses, &[false; 3], 300, &plain),
            vec![300, 300, 0]
        );
    }
}
