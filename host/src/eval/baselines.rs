//! Baselines that are told the labels: a batch HMM classifier and DTW 1-nearest-neighbour.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::hmm::{GaussianHmm, HmmConfig, HmmError, Sequence};

/// One HMM per label, trained in batch on all of that label's training sequences.
pub struct BatchHmm {
    models: Vec<(String, GaussianHmm)>,
}

impl BatchHmm {
    /// Trains on `(label, sequence)` pairs.
    pub fn fit(cfg: &HmmConfig, train: &[(String, Sequence)], seed: u64) -> Result<Self, HmmError> {
        let mut by_label: BTreeMap<&str, Vec<Sequence>> = BTreeMap::new();
        for (l, s) in train {
            by_label.entry(l).or_default().push(s.clone());
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut models = Vec::new();
        for (label, seqs) in by_label {
            let w = vec![1.0; seqs.len()];
            models.push((label.to_string(), cfg.fit(&seqs, &w, &mut rng)?.0));
        }
        Ok(BatchHmm { models })
    }

    /// The label whose model gives `x` the highest likelihood.
    pub fn predict(&self, x: &Sequence) -> &str {
        let best = self
            .models
            .iter()
            .map(|(l, m)| (l, m.log_likelihood(x)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("at least one label");
        best.0
    }
}

/// Dynamic time warping distance with Euclidean frame costs (steps: match, insert, delete).
pub fn dtw(a: &Sequence, b: &Sequence) -> f64 {
    let (n, m) = (a.len(), b.len());
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for i in 1..=n {
        cur[0] = f64::INFINITY;
        let fa = a.frame(i - 1);
        for j in 1..=m {
            let fb = b.frame(j - 1);
            let cost: f64 = fa
                .iter()
                .zip(fb)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
                .sqrt();
            cur[j] = cost + prev[j - 1].min(prev[j]).min(cur[j - 1]);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m]
}

/// The label of the training sequence nearest to `x` by DTW.
pub fn dtw_1nn<'a>(train: &'a [(String, Sequence)], x: &Sequence) -> &'a str {
    let mut best = (f64::INFINITY, train[0].0.as_str());
    for (l, s) in train {
        let d = dtw(s, x);
        if d < best.0 {
            best = (d, l);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtw_absorbs_a_time_warp_but_not_a_different_shape() {
        let s = |f: &[[f64; 2]]| Sequence::from_frames(f).unwrap();
        let a = s(&[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        let warped = s(&[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]);
        let other = s(&[[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]]);
        assert_eq!(dtw(&a, &warped), 0.0);
        assert!(dtw(&a, &other) > 1.0);
        let train = vec![("a".to_string(), a), ("o".to_string(), other)];
        assert_eq!(dtw_1nn(&train, &warped), "a");
    }
}
