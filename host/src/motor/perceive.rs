//! What the learner sees of a performance: the camera's path smoothed, as displacements per frame.

use crate::data::FeatureConfig;
use crate::hmm::Sequence;

/// Gaussian smoothing of a path (`sigma` in frames, the ends renormalised): the camera's track jitters
/// from frame to frame (noise, string vibration) where a drawn stroke does not, and displacement features
/// amplify jitter. (Perception's Kalman smoother in `vision` does the same job for video input.)
pub fn smooth(path: &[[f64; 2]], sigma: f64) -> Vec<[f64; 2]> {
    let reach = (3.0 * sigma).ceil() as isize;
    (0..path.len() as isize)
        .map(|i| {
            let (mut acc, mut wsum) = ([0.0; 2], 0.0);
            for j in (i - reach).max(0)..=(i + reach).min(path.len() as isize - 1) {
                let w = (-((j - i) as f64).powi(2) / (2.0 * sigma * sigma)).exp();
                acc[0] += w * path[j as usize][0];
                acc[1] += w * path[j as usize][1];
                wsum += w;
            }
            [acc[0] / wsum, acc[1] / wsum]
        })
        .collect()
}

/// How much [`perceive`] smooths, in frames.
pub const PERCEIVE_SIGMA: f64 = 1.5;

/// What the learner perceives of a performance: displacements per frame of the smoothed path, as for a
/// demonstration, by the memory's perception `features` (its size normalisation; the path is already at
/// the demonstrations' frame rate).
pub fn perceive(performed: &[[f64; 2]], features: &FeatureConfig) -> Sequence {
    features.perceive_path(&smooth(performed, PERCEIVE_SIGMA))
}
