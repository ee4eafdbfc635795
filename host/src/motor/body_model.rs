//! What the robot knows of its body, grown by babbling for every concept: every pose tried and where the
//! camera saw the hand. A new concept's babbling starts from it (see `perform::learn_program`): goals the
//! known poses already reach cost no robot time, the others are probed with an inverse model of the known
//! poses near the path and babbled for only where that misses. It is kept with the camera's view of the
//! rest pose it was learned with, and forgotten when that has moved (a moved camera or body: its pairs no
//! longer hold).

use serde::{Deserialize, Serialize};

use super::babble::Pair;
use super::dist;

/// The robot's visuomotor memory.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BodyModel {
    /// Every pose tried, for any concept, and where the camera saw the hand.
    pub pairs: Vec<Pair>,
    /// Where the camera saw the hand at the rest pose when these pairs were learned.
    pub rest_view: Option<[f64; 2]>,
}

impl BodyModel {
    /// True when nothing is known yet.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty() && self.rest_view.is_none()
    }

    /// Keeps what is known when the camera sees the rest pose within `tolerance_px` of where it saw it
    /// when the pairs were learned; otherwise forgets every pair and starts again from `rest_view`.
    /// Returns true when the pairs were kept.
    pub fn check_rest(&mut self, rest_view: [f64; 2], tolerance_px: f64) -> bool {
        let kept = self
            .rest_view
            .is_some_and(|v| dist(v, rest_view) <= tolerance_px);
        if !kept {
            *self = BodyModel {
                pairs: Vec::new(),
                rest_view: Some(rest_view),
            };
        }
        kept
    }

    /// The known pairs within `radius_px` of any of `points`.
    pub fn near(&self, points: &[[f64; 2]], radius_px: f64) -> Vec<Pair> {
        self.pairs
            .iter()
            .filter(|p| points.iter().any(|q| dist(p.xy, *q) <= radius_px))
            .copied()
            .collect()
    }

    /// The known pair whose camera position is nearest to `goal`.
    pub fn nearest(&self, goal: [f64; 2]) -> Option<Pair> {
        self.pairs
            .iter()
            .min_by(|a, b| dist(a.xy, goal).total_cmp(&dist(b.xy, goal)))
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::CHANNELS;

    fn pair(x: f64, y: f64) -> Pair {
        Pair {
            xy: [x, y],
            pose: [1500; CHANNELS],
        }
    }

    #[test]
    fn a_moved_rest_view_forgets_the_pairs_and_a_still_one_keeps_them() {
        let mut m = BodyModel::default();
        assert!(!m.check_rest([100.0, 100.0], 3.0), "nothing to keep yet");
        m.pairs.push(pair(110.0, 100.0));
        assert!(m.check_rest([101.0, 101.0], 3.0));
        assert_eq!(m.pairs.len(), 1);
        assert!(!m.check_rest([110.0, 100.0], 3.0));
        assert!(m.pairs.is_empty());
        assert_eq!(m.rest_view, Some([110.0, 100.0]));
    }

    #[test]
    fn near_and_nearest_look_at_camera_positions() {
        let m = BodyModel {
            pairs: vec![pair(0.0, 0.0), pair(10.0, 0.0), pair(50.0, 0.0)],
            rest_view: Some([0.0, 0.0]),
        };
        assert_eq!(m.near(&[[9.0, 0.0]], 2.0), vec![pair(10.0, 0.0)]);
        assert_eq!(m.near(&[[0.0, 0.0], [50.0, 1.0]], 1.5).len(), 2);
        assert_eq!(m.nearest([40.0, 0.0]), Some(pair(50.0, 0.0)));
    }
}
