//! The inverse model: a small feed-forward network from the camera's view of the hand to the 8 servo
//! commands. Hand-written (two tanh hidden layers, linear output, mean squared error, Adam): a few thousand
//! weights need no framework, and candle or burn are heavy builds on two cores (NOTES.md).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// One dense layer: `out = W·in + b`, `W` row-major (`outs × ins`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Layer {
    ins: usize,
    outs: usize,
    w: Vec<f64>,
    b: Vec<f64>,
}

/// Inputs and outputs are standardised with the training set's mean and spread, kept with the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    layers: Vec<Layer>,
    in_mean: Vec<f64>,
    in_sd: Vec<f64>,
    out_mean: Vec<f64>,
    out_sd: Vec<f64>,
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Units per hidden layer.
    pub hidden: usize,
    /// Full-batch Adam steps.
    pub epochs: usize,
    /// Adam step size.
    pub learning_rate: f64,
    /// Seed of the initial weights.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            hidden: 24,
            epochs: 2500,
            learning_rate: 0.01,
            seed: 1,
        }
    }
}

fn stats(rows: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let d = rows[0].len();
    let n = rows.len() as f64;
    let mean: Vec<f64> = (0..d)
        .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
        .collect();
    let sd = (0..d)
        .map(|k| {
            let v = rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / n;
            v.sqrt().max(1e-6)
        })
        .collect();
    (mean, sd)
}

impl Mlp {
    /// Trains a network on `(input, target)` pairs (at least one). Same pairs and seed, same network.
    pub fn train(inputs: &[Vec<f64>], targets: &[Vec<f64>], cfg: &TrainConfig) -> Mlp {
        assert!(!inputs.is_empty() && inputs.len() == targets.len());
        let (in_mean, in_sd) = stats(inputs);
        let (out_mean, out_sd) = stats(targets);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let sizes = [inputs[0].len(), cfg.hidden, cfg.hidden, targets[0].len()];
        let layers = sizes
            .windows(2)
            .map(|s| {
                // Xavier-scaled Gaussian weights: tanh units start in their linear range.
                let scale = (1.0 / s[0] as f64).sqrt();
                Layer {
                    ins: s[0],
                    outs: s[1],
                    w: (0..s[0] * s[1])
                        .map(|_| scale * rng.sample::<f64, _>(StandardNormal))
                        .collect(),
                    b: vec![0.0; s[1]],
                }
            })
            .collect();
        let mut mlp = Mlp {
            layers,
            in_mean,
            in_sd,
            out_mean,
            out_sd,
        };
        let x: Vec<Vec<f64>> = inputs.iter().map(|v| mlp.norm_in(v)).collect();
        let y: Vec<Vec<f64>> = targets
            .iter()
            .map(|v| {
                v.iter()
                    .zip(&mlp.out_mean)
                    .zip(&mlp.out_sd)
                    .map(|((v, m), s)| (v - m) / s)
                    .collect()
            })
            .collect();
        mlp.fit(&x, &y, cfg);
        mlp
    }

    fn norm_in(&self, v: &[f64]) -> Vec<f64> {
        v.iter()
            .zip(&self.in_mean)
            .zip(&self.in_sd)
            .map(|((v, m), s)| (v - m) / s)
            .collect()
    }

    /// Activations of every layer for a standardised input (the last is the linear output).
    fn forward(&self, x: &[f64]) -> Vec<Vec<f64>> {
        let mut acts = vec![x.to_vec()];
        for (i, l) in self.layers.iter().enumerate() {
            let a = acts.last().expect("input");
            let mut z: Vec<f64> = (0..l.outs)
                .map(|o| l.b[o] + (0..l.ins).map(|k| l.w[o * l.ins + k] * a[k]).sum::<f64>())
                .collect();
            if i + 1 < self.layers.len() {
                z.iter_mut().for_each(|v| *v = v.tanh());
            }
            acts.push(z);
        }
        acts
    }

    fn fit(&mut self, x: &[Vec<f64>], y: &[Vec<f64>], cfg: &TrainConfig) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        let sizes: Vec<(usize, usize)> =
            self.layers.iter().map(|l| (l.w.len(), l.b.len())).collect();
        let zeros = || -> Vec<(Vec<f64>, Vec<f64>)> {
            sizes
                .iter()
                .map(|&(w, b)| (vec![0.0; w], vec![0.0; b]))
                .collect()
        };
        let (mut m, mut v) = (zeros(), zeros());
        let n = x.len() as f64;
        for epoch in 1..=cfg.epochs {
            let mut grad = zeros();
            for (xi, yi) in x.iter().zip(y) {
                let acts = self.forward(xi);
                // dLoss/d(output) for the mean squared error.
                let mut delta: Vec<f64> = acts
                    .last()
                    .expect("output")
                    .iter()
                    .zip(yi)
                    .map(|(o, t)| 2.0 * (o - t) / n)
                    .collect();
                for li in (0..self.layers.len()).rev() {
                    let l = &self.layers[li];
                    let a = &acts[li];
                    let (gw, gb) = &mut grad[li];
                    for o in 0..l.outs {
                        gb[o] += delta[o];
                        for k in 0..l.ins {
                            gw[o * l.ins + k] += delta[o] * a[k];
                        }
                    }
                    if li > 0 {
                        delta = (0..l.ins)
                            .map(|k| {
                                let back: f64 =
                                    (0..l.outs).map(|o| l.w[o * l.ins + k] * delta[o]).sum();
                                back * (1.0 - a[k] * a[k])
                            })
                            .collect();
                    }
                }
            }
            let t = epoch as i32;
            let lr = cfg.learning_rate * (1.0 - b2.powi(t)).sqrt() / (1.0 - b1.powi(t));
            for (li, l) in self.layers.iter_mut().enumerate() {
                let params = l.w.iter_mut().chain(l.b.iter_mut());
                let g = grad[li].0.iter().chain(&grad[li].1);
                let (mw, mb) = &mut m[li];
                let (vw, vb) = &mut v[li];
                for (((p, g), m), v) in params
                    .zip(g)
                    .zip(mw.iter_mut().chain(mb.iter_mut()))
                    .zip(vw.iter_mut().chain(vb.iter_mut()))
                {
                    *m = b1 * *m + (1.0 - b1) * g;
                    *v = b2 * *v + (1.0 - b2) * g * g;
                    *p -= lr * *m / (v.sqrt() + eps);
                }
            }
        }
    }

    /// The network's output for `input`, in the targets' units.
    pub fn predict(&self, input: &[f64]) -> Vec<f64> {
        let acts = self.forward(&self.norm_in(input));
        acts.last()
            .expect("output")
            .iter()
            .zip(&self.out_mean)
            .zip(&self.out_sd)
            .map(|((o, m), s)| o * s + m)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_learns_a_smooth_map_and_training_is_reproducible() {
        // A 2-D -> 3-D map with curvature, like the plant's inverse along a path.
        let f = |x: f64, y: f64| {
            vec![
                1500.0 + 200.0 * x - 50.0 * y * y,
                1500.0 + 120.0 * (x * y).sin(),
                1400.0 + 80.0 * y,
            ]
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xs: Vec<Vec<f64>> = (0..200)
            .map(|_| vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)])
            .collect();
        let ys: Vec<Vec<f64>> = xs.iter().map(|v| f(v[0], v[1])).collect();
        let cfg = TrainConfig {
            epochs: 1500,
            ..TrainConfig::default()
        };
        let net = Mlp::train(&xs, &ys, &cfg);
        assert_eq!(net, Mlp::train(&xs, &ys, &cfg));
        let worst = [(0.3, -0.2), (-0.7, 0.5), (0.1, 0.9)]
            .iter()
            .map(|&(x, y)| {
                let (p, t) = (net.predict(&[x, y]), f(x, y));
                p.iter()
                    .zip(&t)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(worst < 10.0, "worst error {worst} µs");
    }
}
