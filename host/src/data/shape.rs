//! A stroke perceived as its shape rather than its timing: a fixed number of points equally spaced along
//! its length (as the $1 recognizer resamples), scaled uniformly so that its bounding box's larger side is
//! a fixed size. The aspect ratio is kept (a bracket and a brace, a tick and a chevron differ in it), and
//! neither the drawing speed nor the size changes the frames.

use serde::{Deserialize, Serialize};

/// What one frame of a [`PathShape`] holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeFrames {
    /// `(dx, dy)` from one resampled point to the next: `points − 1` frames. Integrating them gives the
    /// shape back, as the paper's displacements give the path back.
    Steps,
    /// `(x, y, ux, uy)`: the position of each point but the last relative to the centroid, and the unit
    /// direction to the next one times half the size: `points − 1` frames.
    PositionsAndDirections,
}

impl ShapeFrames {
    /// The name options and messages use.
    pub fn name(self) -> &'static str {
        match self {
            ShapeFrames::Steps => "steps",
            ShapeFrames::PositionsAndDirections => "positions-and-directions",
        }
    }

    /// Values per frame.
    pub fn dim(self) -> usize {
        match self {
            ShapeFrames::Steps => 2,
            ShapeFrames::PositionsAndDirections => POSITIONS_DIM,
        }
    }
}

/// Frames of this many values hold `(x, y, ux, uy)`, positions first; every other perception's frames are
/// 2-D steps or displacements.
const POSITIONS_DIM: usize = 4;

/// Whether frames of `dim` values (a model's) start with positions, rather than steps that add up to the
/// path: how a model's generated frames become a trajectory.
pub fn holds_positions(dim: usize) -> bool {
    dim == POSITIONS_DIM
}

/// The shape perception's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathShape {
    /// Points equally spaced along the stroke's length (the first and last included); at least 2.
    pub points: usize,
    /// What a frame holds.
    pub frames: ShapeFrames,
    /// The larger side of the bounding box after scaling (units).
    pub size: f64,
}

impl PathShape {
    /// The frames of a whole stroke.
    pub fn frames_of(&self, path: &[[f64; 2]]) -> Vec<Vec<f64>> {
        let pts = along(path, self.points);
        let (lo, hi) = marionette_demo::bounds(&pts);
        let side = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let k = if side > 0.0 { self.size / side } else { 1.0 };
        let n = pts.len() as f64;
        let c = [
            pts.iter().map(|p| p[0]).sum::<f64>() / n,
            pts.iter().map(|p| p[1]).sum::<f64>() / n,
        ];
        self.frames_from(&pts, c, k)
    }

    /// Frames of resampled points `pts` with centroid `c` and scale `k`.
    fn frames_from(&self, pts: &[[f64; 2]], c: [f64; 2], k: f64) -> Vec<Vec<f64>> {
        let pos = |p: [f64; 2]| [(p[0] - c[0]) * k, (p[1] - c[1]) * k];
        match self.frames {
            ShapeFrames::Steps => pts
                .windows(2)
                .map(|w| vec![(w[1][0] - w[0][0]) * k, (w[1][1] - w[0][1]) * k])
                .collect(),
            ShapeFrames::PositionsAndDirections => pts
                .windows(2)
                .map(|w| {
                    let [x, y] = pos(w[0]);
                    let u = self.direction(w[0], w[1]);
                    vec![x, y, u[0], u[1]]
                })
                .collect(),
        }
    }

    /// The unit direction from `a` to `b` times half the size (zero for no move).
    fn direction(&self, a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]);
        if len > 0.0 {
            let s = self.size / 2.0 / len;
            [d[0] * s, d[1] * s]
        } else {
            [0.0, 0.0]
        }
    }

    /// Frames of a stroke that is still being drawn (see [`LiveShape`]).
    pub fn live(&self) -> LiveShape {
        LiveShape {
            shape: *self,
            last: None,
            since: 0.0,
            kept: Vec::new(),
            lo: [f64::INFINITY; 2],
            hi: [f64::NEG_INFINITY; 2],
        }
    }
}

/// How long a stroke is for its box, typically: the median of arc length over the box's larger side is
/// 2.29 on `classes.jsonl`, 1.93 on `relational.jsonl`. A live stroke keeps a point every `side` so far
/// times this over the points.
const LENGTH_PER_SIDE: f64 = 2.2;

/// The shape frames of a stroke as its points arrive, for the device's early guesses.
///
/// The whole stroke's length, centroid and box are not known before pen-up: a point is kept every
/// `LENGTH_PER_SIDE · side / (points − 1)` of arc, `side` being the larger side of the box so far, and each
/// frame is placed relative to the centroid of the points kept so far and scaled by the box so far (a frame
/// once sent cannot be moved). Only the early guesses see these; at pen-up the whole stroke's frames
/// ([`PathShape::frames_of`]) are scored again.
#[derive(Clone, Debug)]
pub struct LiveShape {
    shape: PathShape,
    last: Option<[f64; 2]>,
    since: f64,
    kept: Vec<[f64; 2]>,
    lo: [f64; 2],
    hi: [f64; 2],
}

impl LiveShape {
    /// The next point; the frames it completes (none or more).
    pub fn push(&mut self, p: [f64; 2]) -> Vec<Vec<f64>> {
        for i in 0..2 {
            self.lo[i] = self.lo[i].min(p[i]);
            self.hi[i] = self.hi[i].max(p[i]);
        }
        let side = (self.hi[0] - self.lo[0]).max(self.hi[1] - self.lo[1]);
        let Some(prev) = self.last.replace(p) else {
            self.kept.push(p);
            return Vec::new();
        };
        let mut out = Vec::new();
        if side <= 0.0 {
            return out;
        }
        let step = LENGTH_PER_SIDE * side / (self.shape.points.max(2) - 1) as f64;
        let seg = (p[0] - prev[0]).hypot(p[1] - prev[1]);
        let mut from = 0.0;
        // Keep a point every `step` of arc; a live stroke keeps at most 4 times the whole stroke's points.
        while self.since + (seg - from) >= step && self.kept.len() < 4 * self.shape.points {
            from += step - self.since;
            self.since = 0.0;
            let u = from / seg;
            let q = [
                prev[0] + u * (p[0] - prev[0]),
                prev[1] + u * (p[1] - prev[1]),
            ];
            self.kept.push(q);
            let n = self.kept.len();
            let k = self.shape.size / side;
            let c = [
                self.kept.iter().map(|p| p[0]).sum::<f64>() / n as f64,
                self.kept.iter().map(|p| p[1]).sum::<f64>() / n as f64,
            ];
            // The frame the new point completes: the one before it with the step or direction to it.
            out.extend(self.shape.frames_from(&self.kept[n - 2..], c, k));
        }
        self.since += seg - from;
        out
    }
}

/// `n` points equally spaced along the path's length, the first and last included (a path of one point,
/// or of no length, gives `n` copies of its first point). Written here rather than taken from a crate: it
/// is the $1 recognizer's resampling, a dozen lines.
pub fn along(path: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let n = n.max(2);
    let Some(&first) = path.first() else {
        return vec![[0.0, 0.0]; n];
    };
    let mut acc = Vec::with_capacity(path.len());
    acc.push(0.0);
    for w in path.windows(2) {
        acc.push(acc.last().unwrap() + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
    }
    let total = *acc.last().unwrap();
    if total <= 0.0 {
        return vec![first; n];
    }
    (0..n)
        .map(|i| {
            let s = total * i as f64 / (n - 1) as f64;
            let k = acc.partition_point(|&a| a < s).clamp(1, path.len() - 1);
            let (a, b) = (acc[k - 1], acc[k]);
            let u = if b > a {
                ((s - a) / (b - a)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (p, q) = (path[k - 1], path[k]);
            [p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(frames: ShapeFrames) -> PathShape {
        PathShape {
            points: 5,
            frames,
            size: 100.0,
        }
    }

    #[test]
    fn points_are_equally_spaced_along_the_length_whatever_the_recorded_spacing() {
        // An L of length 20 recorded unevenly.
        let path = [
            [0.0, 0.0],
            [1.0, 0.0],
            [10.0, 0.0],
            [10.0, 9.0],
            [10.0, 10.0],
        ];
        let pts = along(&path, 5);
        let want = [
            [0.0, 0.0],
            [5.0, 0.0],
            [10.0, 0.0],
            [10.0, 5.0],
            [10.0, 10.0],
        ];
        for (p, w) in pts.iter().zip(want) {
            assert!(
                (p[0] - w[0]).abs() < 1e-9 && (p[1] - w[1]).abs() < 1e-9,
                "{pts:?}"
            );
        }
        assert_eq!(along(&[[3.0, 4.0]], 3), vec![[3.0, 4.0]; 3]);
        assert_eq!(along(&[[1.0, 1.0], [1.0, 1.0]], 2), vec![[1.0, 1.0]; 2]);
    }

    #[test]
    fn frames_do_not_depend_on_size_position_or_speed_but_keep_the_aspect_ratio() {
        // An L 30 x 10 drawn slowly (points 0.5 apart), and twice as big, elsewhere, in three points.
        let slow: Vec<[f64; 2]> = (0..=60)
            .map(|i| [i as f64 * 0.5, 0.0])
            .chain((1..=20).map(|i| [30.0, i as f64 * 0.5]))
            .collect();
        let fast_big = [[7.0, -3.0], [67.0, -3.0], [67.0, 17.0]];
        for kind in [ShapeFrames::Steps, ShapeFrames::PositionsAndDirections] {
            let a = shape(kind).frames_of(&slow);
            let b = shape(kind).frames_of(&fast_big);
            assert_eq!(a.len(), 4);
            assert!(
                a.iter()
                    .flatten()
                    .zip(b.iter().flatten())
                    .all(|(x, y)| (x - y).abs() < 1e-9),
                "{kind:?}"
            );
            assert!(a.iter().all(|f| f.len() == kind.dim()));
        }
        // Points (0,0) (10,0) (20,0) (30,0) (30,10): the box 30 x 10 becomes 100 x 33.3 (not a square),
        // positions about the centroid (18, 2).
        let k = 100.0 / 30.0;
        let near = |got: &[Vec<f64>], want: &[[f64; 4]], d: usize| {
            got.iter()
                .zip(want)
                .all(|(g, w)| g.iter().zip(&w[..d]).all(|(a, b)| (a - b).abs() < 1e-9))
        };
        let pd = shape(ShapeFrames::PositionsAndDirections).frames_of(&slow);
        let want = [
            [-18.0 * k, -2.0 * k, 50.0, 0.0],
            [-8.0 * k, -2.0 * k, 50.0, 0.0],
            [2.0 * k, -2.0 * k, 50.0, 0.0],
            [12.0 * k, -2.0 * k, 0.0, 50.0],
        ];
        assert!(near(&pd, &want, 4), "{pd:?}");
        let steps = shape(ShapeFrames::Steps).frames_of(&slow);
        let want = [
            [10.0 * k, 0.0, 0.0, 0.0],
            [10.0 * k, 0.0, 0.0, 0.0],
            [10.0 * k, 0.0, 0.0, 0.0],
            [0.0, 10.0 * k, 0.0, 0.0],
        ];
        assert!(near(&steps, &want, 2), "{steps:?}");
        assert!(holds_positions(ShapeFrames::PositionsAndDirections.dim()));
        assert!(!holds_positions(ShapeFrames::Steps.dim()));
    }

    #[test]
    fn a_live_stroke_sends_frames_of_the_kind_and_at_most_four_times_the_points() {
        let path: Vec<[f64; 2]> = (0..200)
            .map(|i| [i as f64, (i as f64 / 10.0).sin() * 30.0])
            .collect();
        for kind in [ShapeFrames::Steps, ShapeFrames::PositionsAndDirections] {
            let mut live = shape(kind).live();
            let frames: Vec<Vec<f64>> = path.iter().flat_map(|&p| live.push(p)).collect();
            assert!(
                !frames.is_empty() && frames.len() <= 20,
                "{kind:?}: {}",
                frames.len()
            );
            assert!(frames
                .iter()
                .all(|f| f.len() == kind.dim() && f.iter().all(|v| v.is_finite())));
        }
        // A dot sends nothing.
        let mut live = shape(ShapeFrames::Steps).live();
        assert!((0..5).all(|_| live.push([1.0, 1.0]).is_empty()));
    }
}
