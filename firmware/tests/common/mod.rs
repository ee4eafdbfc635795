//! Shared by the firmware tests: fixture models, an independent f64 reference scorer, fake peripherals.
#![allow(dead_code)]

use std::cell::Cell;
use std::rc::Rc;

use marionette_firmware::{Clock, Link, Pwm};
use marionette_protocol::table::{model_table, precision_factor, ModelSpec};
use marionette_protocol::ModelKind;

/// A deterministic generator (splitmix64), so fixtures need no rand crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// An HMM in f64, the reference's view.
#[derive(Clone, Debug)]
pub struct Hmm {
    pub n: usize,
    pub d: usize,
    pub init: Vec<f64>,
    pub trans: Vec<f64>,
    pub means: Vec<f64>,
    pub covs: Vec<Vec<f64>>,
}

impl Hmm {
    /// A random ergodic HMM; `left_to_right` zeroes the backward and skip transitions (floored at 1e-30
    /// so the logs stay finite).
    pub fn random(rng: &mut Rng, n: usize, d: usize, left_to_right: bool) -> Self {
        let mut trans = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let allowed = !left_to_right || j == i || j == i + 1;
                trans[i * n + j] = if allowed { 0.2 + rng.uniform() } else { 1e-30 };
            }
            let s: f64 = trans[i * n..(i + 1) * n].iter().sum();
            trans[i * n..(i + 1) * n].iter_mut().for_each(|v| *v /= s);
        }
        let mut init: Vec<f64> = (0..n)
            .map(|i| {
                if left_to_right && i > 0 {
                    1e-30
                } else {
                    0.2 + rng.uniform()
                }
            })
            .collect();
        let s: f64 = init.iter().sum();
        init.iter_mut().for_each(|v| *v /= s);
        let means = (0..n * d).map(|_| 3.0 * rng.normal()).collect();
        let covs = (0..n)
            .map(|_| {
                // A = random, cov = A A^T + 0.1 I.
                let a: Vec<f64> = (0..d * d).map(|_| rng.normal() * 0.7).collect();
                let mut c = vec![0.0; d * d];
                for r in 0..d {
                    for k in 0..d {
                        c[r * d + k] = (0..d).map(|m| a[r * d + m] * a[k * d + m]).sum::<f64>()
                            + if r == k { 0.1 } else { 0.0 };
                    }
                }
                c
            })
            .collect();
        Self {
            n,
            d,
            init,
            trans,
            means,
            covs,
        }
    }

    /// Samples `t` frames.
    pub fn sample(&self, rng: &mut Rng, t: usize) -> Vec<f32> {
        let pick = |rng: &mut Rng, p: &[f64]| {
            let u = rng.uniform();
            let mut acc = 0.0;
            for (i, v) in p.iter().enumerate() {
                acc += v;
                if u < acc {
                    return i;
                }
            }
            p.len() - 1
        };
        let mut s = pick(rng, &self.init);
        let mut out = vec![];
        for _ in 0..t {
            let (l, _) = cholesky(&self.covs[s], self.d);
            let z: Vec<f64> = (0..self.d).map(|_| rng.normal()).collect();
            for r in 0..self.d {
                let v = self.means[s * self.d + r]
                    + (0..=r).map(|c| l[r * self.d + c] * z[c]).sum::<f64>();
                out.push(v as f32);
            }
            s = pick(rng, &self.trans[s * self.n..(s + 1) * self.n]);
        }
        out
    }

    /// The f32 arrays of a model table.
    pub fn to_owned(&self) -> OwnedModel {
        let (mut chol, mut log_norm) = (vec![], vec![]);
        for c in &self.covs {
            let (u, ln) = precision_factor(c, self.d).expect("positive-definite");
            chol.extend(u.iter().map(|&v| v as f32));
            log_norm.push(ln as f32);
        }
        OwnedModel {
            log_init: self.init.iter().map(|p| p.ln() as f32).collect(),
            log_trans: self.trans.iter().map(|p| p.ln() as f32).collect(),
            means: self.means.iter().map(|&m| m as f32).collect(),
            chol,
            log_norm,
        }
    }

    /// log P(x | model) in f64, log domain, from the covariances directly (independent of the firmware).
    pub fn reference_log_likelihood(&self, frames: &[f32]) -> f64 {
        let (n, d) = (self.n, self.d);
        let logb = |x: &[f32], j: usize| {
            let (l, logdet) = cholesky(&self.covs[j], d);
            // Solve L y = (x - mu): q = |y|^2.
            let mut y = vec![0.0; d];
            for r in 0..d {
                let s: f64 = (0..r).map(|c| l[r * d + c] * y[c]).sum();
                y[r] = (x[r] as f64 - self.means[j * d + r] - s) / l[r * d + r];
            }
            -0.5 * (d as f64 * (2.0 * std::f64::consts::PI).ln()
                + logdet
                + y.iter().map(|v| v * v).sum::<f64>())
        };
        let lse = |v: &[f64]| {
            let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if m == f64::NEG_INFINITY {
                return m; // every term is a zero probability
            }
            m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
        };
        let mut la: Vec<f64> = (0..n)
            .map(|j| self.init[j].ln() + logb(&frames[..d], j))
            .collect();
        for x in frames.chunks_exact(d).skip(1) {
            la = (0..n)
                .map(|j| {
                    lse(&(0..n)
                        .map(|i| la[i] + self.trans[i * n + j].ln())
                        .collect::<Vec<_>>())
                        + logb(x, j)
                })
                .collect();
        }
        lse(&la)
    }
}

/// Cholesky factor L (row-major) and log det.
pub fn cholesky(c: &[f64], d: usize) -> (Vec<f64>, f64) {
    let mut l = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..=i {
            let s = c[i * d + j] - (0..j).map(|k| l[i * d + k] * l[j * d + k]).sum::<f64>();
            l[i * d + j] = if i == j { s.sqrt() } else { s / l[j * d + j] };
        }
    }
    let logdet = 2.0 * (0..d).map(|i| l[i * d + i].ln()).sum::<f64>();
    (l, logdet)
}

pub struct OwnedModel {
    pub log_init: Vec<f32>,
    pub log_trans: Vec<f32>,
    pub means: Vec<f32>,
    pub chol: Vec<f32>,
    pub log_norm: Vec<f32>,
}

impl OwnedModel {
    pub fn spec<'a>(&'a self, id: u16, concept_id: u16, name: &'a str) -> ModelSpec<'a> {
        ModelSpec {
            id,
            kind: if id.is_multiple_of(2) {
                ModelKind::Prototype
            } else {
                ModelKind::Exemplar
            },
            concept_id,
            name,
            log_init: &self.log_init,
            log_trans: &self.log_trans,
            means: &self.means,
            chol: &self.chol,
            log_norm: &self.log_norm,
            calibration: marionette_protocol::recall::Calibration::DEFAULT,
        }
    }
}

pub const NAMES: [&str; 6] = ["circle", "tick", "bracket", "arrow", "star", "pigtail"];

/// A model table of `hmms` (model id i, concept i % 6).
pub fn table_of(hmms: &[Hmm]) -> Vec<u8> {
    let owned: Vec<OwnedModel> = hmms.iter().map(Hmm::to_owned).collect();
    let specs: Vec<ModelSpec<'_>> = owned
        .iter()
        .enumerate()
        .map(|(i, o)| o.spec(i as u16, (i % 6) as u16, NAMES[i % 6]))
        .collect();
    model_table(&specs).unwrap()
}

/// Pulses recorded per channel.
#[derive(Default, Clone)]
pub struct RecordingPwm(pub Rc<std::cell::RefCell<Vec<[u16; 8]>>>, pub [u16; 8]);

impl Pwm for RecordingPwm {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        self.1[channel] = pulse_us;
        if channel == 7 {
            self.0.borrow_mut().push(self.1);
        }
    }
}

/// A clock the test moves.
#[derive(Default, Clone)]
pub struct TestClock(pub Rc<Cell<u64>>);

impl Clock for TestClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
}

impl TestClock {
    pub fn advance(&self, us: u64) {
        self.0.set(self.0.get() + us);
    }
}

/// A link that collects what the device writes.
#[derive(Default)]
pub struct VecLink {
    pub incoming: Vec<u8>,
    pub outgoing: Vec<u8>,
}

impl Link for VecLink {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        let n = buf.len().min(self.incoming.len());
        buf[..n].copy_from_slice(&self.incoming[..n]);
        self.incoming.drain(..n);
        n
    }

    fn write(&mut self, bytes: &[u8]) {
        self.outgoing.extend_from_slice(bytes);
    }
}
