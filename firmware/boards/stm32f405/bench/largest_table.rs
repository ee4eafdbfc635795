//! The largest model table the firmware takes (64 models × 16 states × 4-D, full covariance), written by
//! `build.rs` for the frame benchmark: seeded random models, either dense (ergodic: the scorer's scaled
//! fast path) or left-to-right with exact zeros (the log-domain path, the scorer's slowest).

use marionette_protocol::table::{model_table, precision_factor, ModelSpec, LOG_ZERO};
use marionette_protocol::table::{MAX_MODELS, MAX_STATES};
use marionette_protocol::{ModelKind, MAX_DIM};

/// splitmix64, so that the table is the same on every build.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Model {
    log_init: Vec<f32>,
    log_trans: Vec<f32>,
    means: Vec<f32>,
    chol: Vec<f32>,
    log_norm: Vec<f32>,
}

fn model(rng: &mut Rng, left_to_right: bool) -> Model {
    let (n, d) = (MAX_STATES, MAX_DIM);
    let ln = |p: f64| if p > 0.0 { p.ln() as f32 } else { LOG_ZERO };
    let log_init = (0..n)
        .map(|i| match left_to_right {
            true => ln(if i == 0 { 1.0 } else { 0.0 }),
            false => ln(1.0 / n as f64),
        })
        .collect();
    let mut log_trans = Vec::with_capacity(n * n);
    for i in 0..n {
        let row: Vec<f64> = (0..n)
            .map(|j| match left_to_right {
                true if i == n - 1 => f64::from(u8::from(j == i)),
                true if j == i => 0.6 + 0.3 * rng.next(),
                true if j == i + 1 => 1.0,
                true => 0.0,
                false => 0.05 + rng.next(),
            })
            .collect();
        let sum: f64 = row.iter().sum();
        log_trans.extend(row.iter().map(|p| ln(p / sum)));
    }
    let means = (0..n * d)
        .map(|_| (6.0 * rng.next() - 3.0) as f32)
        .collect();
    let (mut chol, mut log_norm) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let mut cov = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..=i {
                let v = if i == j {
                    0.5 + rng.next()
                } else {
                    0.2 * (rng.next() - 0.5)
                };
                cov[i * d + j] = v;
                cov[j * d + i] = v;
            }
        }
        let (u, norm) = precision_factor(&cov, d).expect("a diagonally dominant covariance");
        chol.extend(u.iter().map(|&x| x as f32));
        log_norm.push(norm as f32);
    }
    Model {
        log_init,
        log_trans,
        means,
        chol,
        log_norm,
    }
}

/// The table's bytes.
pub fn largest_table(seed: u64, left_to_right: bool) -> Vec<u8> {
    let mut rng = Rng(seed);
    let models: Vec<Model> = (0..MAX_MODELS)
        .map(|_| model(&mut rng, left_to_right))
        .collect();
    let specs: Vec<ModelSpec<'_>> = models
        .iter()
        .enumerate()
        .map(|(i, m)| ModelSpec {
            id: i as u16,
            kind: if i % 4 == 0 {
                ModelKind::Prototype
            } else {
                ModelKind::Exemplar
            },
            concept_id: (i % 16) as u16,
            name: "concept",
            log_init: &m.log_init,
            log_trans: &m.log_trans,
            means: &m.means,
            chol: &m.chol,
            log_norm: &m.log_norm,
            calibration: marionette_protocol::recall::Calibration::DEFAULT,
        })
        .collect();
    model_table(&specs).expect("64 models of 16 states in 4-D make a valid table")
}
