//! Seeded, stratified k-fold splits: the folds `eval` uses and `split` writes.

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::data::Demo;

/// The fold (0-based) of every demo: within each label, demos are shuffled with `seed` and dealt round-robin,
/// so each fold holds about `1/k` of every perceptual type.
pub fn assign(demos: &[Demo], k: usize, seed: u64) -> Vec<usize> {
    let mut by_label: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, d) in demos.iter().enumerate() {
        by_label.entry(&d.label).or_default().push(i);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut fold = vec![0; demos.len()];
    let mut next = 0;
    for idx in by_label.values_mut() {
        idx.shuffle(&mut rng);
        for &i in idx.iter() {
            fold[i] = next % k;
            next += 1;
        }
    }
    fold
}

/// Training and test demos of fold `i`; training demos in a seeded random presentation order.
pub fn split(
    demos: &[Demo],
    k: usize,
    i: usize,
    seed: u64,
    order_seed: u64,
) -> (Vec<Demo>, Vec<Demo>) {
    let fold = assign(demos, k, seed);
    let mut train: Vec<Demo> = Vec::new();
    let mut test = Vec::new();
    for (d, &f) in demos.iter().zip(&fold) {
        if f == i {
            test.push(d.clone());
        } else {
            train.push(d.clone());
        }
    }
    train.shuffle(&mut ChaCha8Rng::seed_from_u64(order_seed));
    (train, test)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Point;

    #[test]
    fn folds_partition_the_data_and_are_stratified_and_reproducible() {
        let demos: Vec<Demo> = (0..50)
            .map(|i| Demo {
                id: format!("d{i}"),
                subject: None,
                label: format!("l{}", i % 5),
                concept: "c".into(),
                points: vec![
                    Point {
                        x: 0.0,
                        y: 0.0,
                        t_ms: None
                    };
                    2
                ],
            })
            .collect();
        let a = assign(&demos, 5, 3);
        assert_eq!(a, assign(&demos, 5, 3));
        assert_ne!(a, assign(&demos, 5, 4));
        for f in 0..5 {
            let (train, test) = split(&demos, 5, f, 3, 9);
            assert_eq!(train.len() + test.len(), 50);
            assert_eq!(test.len(), 10);
            for l in 0..5 {
                assert_eq!(
                    test.iter().filter(|d| d.label == format!("l{l}")).count(),
                    2
                );
            }
        }
    }
}
