//! What the learner perceives: displacement of the hand per frame (translation invariant, as in the paper),
//! optionally after resampling to a fixed frame rate and normalising the gesture's size; or the stroke's
//! shape, resampled along its length ([`super::shape`]).

use serde::{Deserialize, Serialize};

use super::shape::{LiveShape, PathShape};
use super::Demo;
use crate::hmm::Sequence;
pub use marionette_demo::bounds;

/// How positions become feature frames: a memory records the one it was taught with
/// ([`crate::learner::Memory::features`]), and everything that turns strokes into frames for that memory
/// uses it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureConfig {
    /// Resample positions to this many frames per second (linear interpolation in time); `None` keeps the
    /// recorded points as frames.
    pub resample_hz: Option<f64>,
    /// Scale each gesture so that its bounding-box diagonal is this many units; `None` keeps pixels.
    pub scale_to: Option<f64>,
    /// The frame rate assumed for points without timestamps.
    pub untimed_hz: f64,
    /// Perceive the stroke's shape instead ([`PathShape`]: points equally spaced along its length, scaled
    /// by the box's larger side); it replaces `resample_hz` and `scale_to`, which must then be `None`.
    /// Memory files written before it existed perceive displacements.
    #[serde(default)]
    pub path: Option<PathShape>,
}

impl Default for FeatureConfig {
    /// The perception of a new memory taught with the measured rules (host/README.md).
    fn default() -> Self {
        FeatureConfig::paper()
    }
}

impl FeatureConfig {
    /// The paper's perception: displacements of the recorded positions, in pixels. Memory files written
    /// before the perception was recorded were taught with it.
    pub fn paper() -> Self {
        FeatureConfig {
            resample_hz: None,
            scale_to: None,
            untimed_hz: 30.0,
            path: None,
        }
    }

    /// Values per frame: 2, or 4 for a shape of positions and directions.
    pub fn dim(&self) -> usize {
        self.path.map_or(2, |p| p.frames.dim())
    }

    /// A short description for messages: "pixels, recorded points", "scaled to 100, 60 Hz".
    pub fn describe(&self) -> String {
        if let Some(p) = self.path {
            return format!(
                "shape of {} points along the stroke, {}, larger side {}",
                p.points,
                p.frames.name(),
                p.size
            );
        }
        let size = match self.scale_to {
            Some(s) => format!("scaled to {s}"),
            None => "pixels".into(),
        };
        let rate = match self.resample_hz {
            Some(hz) => format!("{hz} Hz"),
            None => "recorded points".into(),
        };
        format!("{size}, {rate}")
    }

    /// The (optionally scaled and resampled) positions of a demo.
    pub fn positions(&self, demo: &Demo) -> Vec<[f64; 2]> {
        let mut pts: Vec<[f64; 2]> = demo.points.iter().map(|p| [p.x, p.y]).collect();
        self.scale(&mut pts);
        if let Some(hz) = self.resample_hz {
            let times: Vec<f64> = demo
                .points
                .iter()
                .enumerate()
                .map(|(i, p)| p.t_ms.unwrap_or(i as f64 * 1000.0 / self.untimed_hz))
                .collect();
            pts = resample(&pts, &times, 1000.0 / hz);
        }
        pts
    }

    /// At most how many positions [`FeatureConfig::positions`] makes of `demo`, computed without making them.
    pub fn frames(&self, demo: &Demo) -> f64 {
        if let Some(p) = self.path {
            return p.points as f64;
        }
        match self.resample_hz {
            None => demo.points.len() as f64,
            Some(hz) => {
                let t = |i: usize| {
                    let p = &demo.points[i];
                    p.t_ms.unwrap_or(i as f64 * 1000.0 / self.untimed_hz)
                };
                let span = t(demo.points.len().saturating_sub(1)) - t(0);
                (span * hz / 1000.0).floor() + 2.0
            }
        }
    }

    /// Checks that these settings make at most [`MAX_FRAMES`] frames of every demo of `path`, and that the
    /// settings themselves are usable; the error names the file, the demo and the limit.
    pub fn check(&self, path: &std::path::Path, demos: &[Demo]) -> Result<(), super::DataError> {
        let bad = |what: String| super::DataError::new(path, None, what);
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if let Some(hz) = self.resample_hz.filter(|&v| !positive(v)) {
            return Err(bad(format!(
                "the resampling rate must be positive, got {hz} Hz"
            )));
        }
        if let Some(s) = self.scale_to.filter(|&v| !positive(v)) {
            return Err(bad(format!(
                "the size to scale to must be positive, got {s}"
            )));
        }
        if let Some(p) = self.path {
            if self.resample_hz.is_some() || self.scale_to.is_some() {
                return Err(bad(
                    "a shape perception (resampling along the stroke) replaces resampling in time and \
                     scaling: leave --resample-hz and --scale-to out"
                        .into(),
                ));
            }
            if p.points < 2 || p.points > MAX_FRAMES {
                return Err(bad(format!(
                    "a stroke's shape needs 2 to {MAX_FRAMES} points, got {}",
                    p.points
                )));
            }
            if !positive(p.size) {
                return Err(bad(format!(
                    "the shape's size must be positive, got {}",
                    p.size
                )));
            }
        }
        if !positive(self.untimed_hz) {
            return Err(bad(format!(
                "the rate of untimed points must be positive, got {} Hz",
                self.untimed_hz
            )));
        }
        for d in demos {
            let n = self.frames(d);
            if n.is_nan() || n > MAX_FRAMES as f64 {
                return Err(bad(format!(
                    "demo {:?} would make {n} frames at {} Hz, more than the limit of {MAX_FRAMES} frames \
                     per demo (MAX_FRAMES): its time stamps span too long",
                    d.id,
                    self.resample_hz.unwrap_or(self.untimed_hz)
                )));
            }
        }
        Ok(())
    }

    /// The frames of a demo: displacement per frame (`T − 1` frames of `(dx, dy)` for `T` positions), or
    /// its shape's frames.
    pub fn extract(&self, demo: &Demo) -> Sequence {
        match self.path {
            Some(p) => {
                let pts: Vec<[f64; 2]> = demo.points.iter().map(|p| [p.x, p.y]).collect();
                shape_sequence(&p, &pts)
            }
            None => displacements(&self.positions(demo)),
        }
    }

    /// Scales a whole path (when `scale_to` is set) so that its bounding-box diagonal is `scale_to`.
    pub fn scale(&self, pts: &mut [[f64; 2]]) {
        if let Some(target) = self.scale_to {
            let (lo, hi) = bounds(pts);
            let diag = diagonal(lo, hi);
            if diag > 0.0 {
                let k = target / diag;
                pts.iter_mut()
                    .for_each(|p| *p = [(p[0] - lo[0]) * k, (p[1] - lo[1]) * k]);
            }
        }
    }

    /// What the learner perceives of a path already at its frame rate (a performance brought back into
    /// the demonstrations' frame): its displacements after this perception's scaling, never resampled in
    /// time; or its shape's frames, as of a demo.
    pub fn perceive_path(&self, path: &[[f64; 2]]) -> Sequence {
        if let Some(p) = self.path {
            return shape_sequence(&p, path);
        }
        let mut pts = path.to_vec();
        self.scale(&mut pts);
        displacements(&pts)
    }

    /// Frames of a stroke that is still being drawn (see [`LiveFrames`]).
    pub fn live(&self) -> LiveFrames {
        LiveFrames {
            scale_to: self.scale_to,
            lo: [f64::INFINITY; 2],
            hi: [f64::NEG_INFINITY; 2],
            last: None,
            shape: self.path.map(|p| p.live()),
        }
    }
}

fn shape_sequence(shape: &PathShape, path: &[[f64; 2]]) -> Sequence {
    Sequence::from_frames(&shape.frames_of(path)).expect("finite shape frames")
}

fn diagonal(lo: [f64; 2], hi: [f64; 2]) -> f64 {
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt()
}

/// The frames of a stroke as its points arrive, for the device's early guesses while it is drawn.
///
/// Size normalisation needs the whole stroke, which a live stroke does not have yet: each frame is scaled
/// by the bounding box of the points so far (a frame once sent to the device cannot be rescaled). The
/// frames therefore equal [`FeatureConfig::extract`]'s only without scaling; with it, the stroke's
/// ranking is made again from the whole stroke at pen-up, and only the early guesses see these.
/// Resampling in time is the caller's (the points are taken as frames); a shape perception's live frames
/// are [`LiveShape`]'s.
#[derive(Clone, Debug)]
pub struct LiveFrames {
    scale_to: Option<f64>,
    lo: [f64; 2],
    hi: [f64; 2],
    last: Option<[f64; 2]>,
    shape: Option<LiveShape>,
}

impl LiveFrames {
    /// The next point; the frames it completes (for displacements, the one from the previous point; none
    /// for the first point).
    pub fn push(&mut self, p: [f64; 2]) -> Vec<Vec<f64>> {
        if let Some(s) = &mut self.shape {
            return s.push(p);
        }
        self.displacement(p)
            .map(|f| f.to_vec())
            .into_iter()
            .collect()
    }

    fn displacement(&mut self, p: [f64; 2]) -> Option<[f64; 2]> {
        for i in 0..2 {
            self.lo[i] = self.lo[i].min(p[i]);
            self.hi[i] = self.hi[i].max(p[i]);
        }
        let prev = self.last.replace(p)?;
        let d = [p[0] - prev[0], p[1] - prev[1]];
        let diag = diagonal(self.lo, self.hi);
        Some(match self.scale_to {
            Some(target) if diag > 0.0 => [d[0] * target / diag, d[1] * target / diag],
            _ => d,
        })
    }
}

/// Largest number of positions (so of feature frames) one demonstration makes: bounds what resampling
/// allocates when time stamps span hours. [`FeatureConfig::check`] refuses a demo that would make more;
/// unchecked, resampling stops there.
pub const MAX_FRAMES: usize = 100_000;

/// Frame-to-frame differences of a path.
pub fn displacements(pts: &[[f64; 2]]) -> Sequence {
    let frames: Vec<[f64; 2]> = pts
        .windows(2)
        .map(|w| [w[1][0] - w[0][0], w[1][1] - w[0][1]])
        .collect();
    let frames = if frames.is_empty() {
        vec![[0.0, 0.0]]
    } else {
        frames
    };
    Sequence::from_frames(&frames).expect("finite 2-D frames")
}

/// Positions at `0, step, 2·step, …` up to the last time, linearly interpolated; the last recorded point
/// is always kept so the stroke ends where it ended. At most [`MAX_FRAMES`] positions.
fn resample(pts: &[[f64; 2]], times: &[f64], step: f64) -> Vec<[f64; 2]> {
    let (t0, t_end) = (times[0], *times.last().unwrap());
    let mut out = Vec::new();
    let mut i = 0;
    let mut k = 0usize;
    loop {
        let t = t0 + k as f64 * step;
        if t > t_end || out.len() + 1 >= MAX_FRAMES {
            break;
        }
        while i + 1 < times.len() - 1 && times[i + 1] < t {
            i += 1;
        }
        let (ta, tb) = (times[i], times[(i + 1).min(times.len() - 1)]);
        let (a, b) = (pts[i], pts[(i + 1).min(pts.len() - 1)]);
        let u = if tb > ta {
            ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push([a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]);
        k += 1;
    }
    let last = *pts.last().unwrap();
    if out.last() != Some(&last) {
        out.push(last);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Point;

    fn demo(points: &[[f64; 3]]) -> Demo {
        Demo {
            id: "d".into(),
            subject: None,
            label: "l".into(),
            concept: "c".into(),
            points: points
                .iter()
                .map(|p| Point {
                    x: p[0],
                    y: p[1],
                    t_ms: Some(p[2]),
                })
                .collect(),
        }
    }

    #[test]
    fn displacement_per_frame_is_translation_invariant() {
        let a = demo(&[[0.0, 0.0, 0.0], [2.0, 1.0, 10.0], [5.0, 1.0, 20.0]]);
        let b = demo(&[[100.0, 50.0, 0.0], [102.0, 51.0, 10.0], [105.0, 51.0, 20.0]]);
        let f = FeatureConfig::paper();
        assert_eq!(f.extract(&a), f.extract(&b));
        assert_eq!(f.extract(&a).as_slice(), &[2.0, 1.0, 3.0, 0.0]);
    }

    #[test]
    fn resampling_interpolates_in_time_and_keeps_the_end() {
        let a = demo(&[[0.0, 0.0, 0.0], [10.0, 0.0, 100.0], [10.0, 10.0, 150.0]]);
        let f = FeatureConfig {
            resample_hz: Some(20.0),
            ..FeatureConfig::paper()
        };
        assert_eq!(
            f.positions(&a),
            vec![[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 10.0]]
        );
    }

    #[test]
    fn live_frames_are_the_features_without_scaling_and_scaled_by_the_box_so_far_with_it() {
        let a = demo(&[
            [0.0, 0.0, 0.0],
            [3.0, 4.0, 10.0],
            [3.0, 10.0, 20.0],
            [0.0, 8.0, 30.0],
        ]);
        let pts: Vec<[f64; 2]> = a.points.iter().map(|p| [p.x, p.y]).collect();
        let live = |f: &FeatureConfig| -> Vec<f64> {
            let mut l = f.live();
            pts.iter().flat_map(|&p| l.push(p)).flatten().collect()
        };
        let paper = FeatureConfig::paper();
        assert_eq!(live(&paper), paper.extract(&a).as_slice());
        let scaled = FeatureConfig {
            scale_to: Some(100.0),
            ..FeatureConfig::paper()
        };
        // Frame 1: the box so far is the frame itself (diagonal 5); frame 2: the box is 3 x 10.
        let k2 = 100.0 / (9.0f64 + 100.0).sqrt();
        let want = [60.0, 80.0, 0.0, 6.0 * k2, -3.0 * k2, -2.0 * k2];
        let got = live(&scaled);
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-9),
            "{got:?}"
        );
        // Once the stroke is whole, the whole stroke's scaling is the features.
        let whole = scaled.extract(&a);
        assert_eq!(whole.len(), 3);
        assert!((whole.as_slice()[0] - 3.0 * k2).abs() < 1e-9);
    }

    #[test]
    fn a_path_is_perceived_scaled_and_never_resampled() {
        let f = FeatureConfig {
            scale_to: Some(10.0),
            resample_hz: Some(1000.0),
            ..FeatureConfig::paper()
        };
        let x = f.perceive_path(&[[0.0, 0.0], [30.0, 40.0], [30.0, 0.0]]);
        assert_eq!(x.as_slice(), &[6.0, 8.0, 0.0, -8.0]);
        assert_eq!(
            FeatureConfig::paper()
                .perceive_path(&[[1.0, 1.0], [2.0, 3.0]])
                .as_slice(),
            &[1.0, 2.0]
        );
    }

    #[test]
    fn scale_normalisation_sets_the_diagonal() {
        let a = demo(&[[0.0, 0.0, 0.0], [30.0, 40.0, 10.0]]);
        let f = FeatureConfig {
            scale_to: Some(100.0),
            ..FeatureConfig::paper()
        };
        assert_eq!(f.positions(&a), vec![[0.0, 0.0], [60.0, 80.0]]);
    }

    /// Huge time stamps with `--resample-hz`: refused by name before anything is allocated.
    #[test]
    fn resampling_beyond_the_frame_limit_is_refused_naming_file_demo_and_limit() {
        let a = demo(&[[0.0, 0.0, 0.0], [1.0, 1.0, 1e15]]);
        let f = FeatureConfig {
            resample_hz: Some(100.0),
            ..FeatureConfig::paper()
        };
        let e = f
            .check(std::path::Path::new("d.jsonl"), std::slice::from_ref(&a))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("d.jsonl: demo \"d\"")
                && e.contains("limit of 100000 frames")
                && e.contains("MAX_FRAMES"),
            "{e}"
        );
        // Unchecked, resampling stops at the limit instead of filling memory.
        assert_eq!(f.positions(&a).len(), MAX_FRAMES);
        let ok = demo(&[[0.0, 0.0, 0.0], [1.0, 1.0, 1000.0]]);
        f.check(std::path::Path::new("d.jsonl"), std::slice::from_ref(&ok))
            .unwrap();
        assert!(f.positions(&ok).len() as f64 <= f.frames(&ok));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let f = FeatureConfig {
                resample_hz: Some(bad),
                ..FeatureConfig::paper()
            };
            assert!(
                f.check(std::path::Path::new("d"), std::slice::from_ref(&ok))
                    .is_err(),
                "{bad}"
            );
        }
    }
}
