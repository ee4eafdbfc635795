//! Table formats: building, reading in place, refusing malformed tables.

use marionette_protocol::table::*;
use marionette_protocol::{ModelKind, Request, TableKind};

pub struct Owned {
    pub log_init: Vec<f32>,
    pub log_trans: Vec<f32>,
    pub means: Vec<f32>,
    pub chol: Vec<f32>,
    pub log_norm: Vec<f32>,
}

/// A 3-state 2-D model with a full covariance per state.
fn owned(shift: f32) -> Owned {
    let n = 3;
    let covs = [
        [1.0, 0.3, 0.3, 0.5],
        [2.0, -0.4, -0.4, 1.0],
        [0.2, 0.0, 0.0, 0.2],
    ];
    let (mut chol, mut log_norm) = (vec![], vec![]);
    for c in covs {
        let (u, ln) = precision_factor(&c, 2).unwrap();
        chol.extend(u.iter().map(|&v| v as f32));
        log_norm.push(ln as f32);
    }
    let trans = [0.8f32, 0.15, 0.05, 0.1, 0.8, 0.1, 0.05, 0.15, 0.8];
    Owned {
        log_init: vec![(0.5f32).ln(), (0.3f32).ln(), (0.2f32).ln()],
        log_trans: trans.iter().map(|p| p.ln()).collect(),
        means: (0..n * 2).map(|i| i as f32 * 0.5 + shift).collect(),
        chol,
        log_norm,
    }
}

fn spec<'a>(o: &'a Owned, id: u16, name: &'a str) -> ModelSpec<'a> {
    ModelSpec {
        id,
        kind: ModelKind::Prototype,
        concept_id: id / 2,
        name,
        log_init: &o.log_init,
        log_trans: &o.log_trans,
        means: &o.means,
        chol: &o.chol,
        log_norm: &o.log_norm,
    }
}

#[test]
fn precision_factor_gives_the_quadratic_form() {
    let cov = [2.0, 0.6, 0.6, 1.0];
    let (u, log_norm) = precision_factor(&cov, 2).unwrap();
    // Sigma^-1 = 1/1.64 * [[1, -0.6], [-0.6, 2]]; check x^T Sigma^-1 x against ||U x||^2.
    let x = [0.7, -1.3];
    let q = (x[0] * x[0] - 1.2 * x[0] * x[1] + 2.0 * x[1] * x[1]) / 1.64;
    let z0 = u[0] * x[0];
    let z1 = u[1] * x[0] + u[2] * x[1];
    assert!((z0 * z0 + z1 * z1 - q).abs() < 1e-12);
    let expected = -(2.0 * std::f64::consts::PI).ln() - 0.5 * 1.64f64.ln();
    assert!((log_norm - expected).abs() < 1e-12);
    assert!(
        precision_factor(&[1.0, 2.0, 2.0, 1.0], 2).is_none(),
        "not positive-definite"
    );
}

#[test]
fn model_table_round_trips_in_place() {
    let (a, b) = (owned(0.0), owned(1.0));
    let bytes = model_table(&[spec(&a, 4, "circle"), spec(&b, 7, "tick")]).unwrap();
    let t = ModelTable::parse(&bytes).unwrap();
    assert_eq!(t.len(), 2);
    assert_eq!(t.dim(), Some(2));
    let m = t.model(1).unwrap();
    assert_eq!(
        (m.id, m.concept_id, m.name(), m.n_states, m.dim),
        (7, 3, "tick", 3, 2)
    );
    assert_eq!(m.means.iter().collect::<Vec<_>>(), b.means);
    assert!((m.trans.get(1) - 0.15).abs() < 1e-6);
    assert_eq!(bytes.len(), 8 + 2 * 4 + 2 * model_record_len(3, 2));
}

#[test]
fn every_truncation_is_refused_without_panic() {
    let a = owned(0.0);
    let bytes = model_table(&[spec(&a, 1, "a"), spec(&a, 2, "b")]).unwrap();
    for len in 0..bytes.len() {
        let r = ModelTable::parse(&bytes[..len]);
        assert!(
            matches!(r, Err(TableError::Truncated { .. })),
            "len {len}: {r:?}"
        );
    }
}

#[test]
fn malformed_models_are_refused() {
    let a = owned(0.0);
    let good = model_table(&[spec(&a, 1, "a")]).unwrap();
    let rec = 12; // record offset of the only model
    let f32_at = move |i: usize| rec + MODEL_RECORD_HEADER + 4 * i;
    type Mutation = Box<dyn Fn(&mut Vec<u8>)>;
    let cases: Vec<(Mutation, TableError)> = vec![
        (Box::new(|b| b[0] = b'X'), TableError::BadMagic),
        (Box::new(|b| b[4] = 9), TableError::UnknownVersion(9)),
        (
            Box::new(|b| b[6] = 65),
            TableError::TooMany { count: 65, max: 64 },
        ),
        (
            Box::new(move |b| b[rec + 2] = 7),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 7] = 17),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 8] = 0xFF),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[f32_at(0)..f32_at(1)].copy_from_slice(&f32::NAN.to_le_bytes())),
            TableError::BadNumber { index: 0 },
        ),
        (
            Box::new(move |b| b[f32_at(0)..f32_at(1)].copy_from_slice(&(-0.1f32).to_le_bytes())),
            TableError::BadProbabilities { index: 0 },
        ),
        // a linear transition that disagrees with its log
        (
            Box::new(move |b| b[f32_at(12)..f32_at(13)].copy_from_slice(&0.5f32.to_le_bytes())),
            TableError::BadProbabilities { index: 0 },
        ),
        // a Cholesky diagonal that is negative (state 0: U00 at array index 3 + 18 + 6)
        (
            Box::new(move |b| b[f32_at(27)..f32_at(28)].copy_from_slice(&(-1.0f32).to_le_bytes())),
            TableError::BadFactor { index: 0 },
        ),
    ];
    for (i, (mutate, want)) in cases.into_iter().enumerate() {
        let mut b = good.clone();
        mutate(&mut b);
        assert_eq!(ModelTable::parse(&b).err(), Some(want), "case {i}");
    }
    let dup = model_table(&[spec(&a, 1, "a"), spec(&a, 1, "b")]).unwrap();
    assert_eq!(
        ModelTable::parse(&dup).err(),
        Some(TableError::Duplicate { index: 1 })
    );
    assert!(model_table(&[spec(&a, 1, "seventeen bytes!!")]).is_err());
}

#[test]
fn motor_table_round_trips_and_refuses_bad_pulses() {
    let kf = [[1500u16; 8], [1600; 8], [1400; 8]];
    let bytes = motor_table(&[ProgramSpec {
        concept_id: 3,
        frame_rate_hz: 25,
        keyframes: &kf,
    }])
    .unwrap();
    let t = MotorTable::parse(&bytes).unwrap();
    let p = t.find(3).unwrap();
    assert_eq!(
        (p.len(), p.frame_rate_hz, p.keyframe(1)[0], p.duration_ms()),
        (3, 25, 1600, 80)
    );
    assert!(t.find(4).is_none());
    let bad = motor_table(&[ProgramSpec {
        concept_id: 3,
        frame_rate_hz: 25,
        keyframes: &[[3000; 8]],
    }])
    .unwrap();
    assert_eq!(
        MotorTable::parse(&bad).err(),
        Some(TableError::BadField { index: 0 })
    );
    for len in 0..bytes.len() {
        assert!(MotorTable::parse(&bytes[..len]).is_err());
    }
}

#[test]
fn table_chunks_cover_the_table() {
    let table: Vec<u8> = (0..1300u32).map(|i| i as u8).collect();
    let reqs = table_chunks(TableKind::Models, &table);
    assert_eq!(reqs.len(), 1 + 3 + 1);
    let mut joined = vec![];
    for r in &reqs[1..4] {
        let Request::TableChunk(c) = r else { panic!() };
        assert_eq!(c.offset as usize, joined.len());
        joined.extend_from_slice(&c.data);
    }
    assert_eq!(joined, table);
    assert!(
        matches!(reqs[0], Request::TableBegin(b) if b.crc == marionette_protocol::crc32(&table))
    );
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Mutated tables parse or are refused; they never panic, and every model of an accepted table can
        /// be read.
        #[test]
        fn mutated_tables_never_panic(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
            let (a, b) = (owned(0.0), owned(2.0));
            let mut bytes = model_table(&[spec(&a, 1, "a"), spec(&b, 2, "b")]).unwrap();
            for (at, v) in flips {
                let i = at % bytes.len();
                bytes[i] = v;
            }
            if let Ok(t) = ModelTable::parse(&bytes) {
                for m in t.models() {
                    prop_assert!(m.log_norm.iter().all(f32::is_finite));
                }
            }
            let _ = MotorTable::parse(&bytes);
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let _ = ModelTable::parse(&bytes);
            let _ = MotorTable::parse(&bytes);
            if let Ok(t) = ModelTable::open(&bytes) {
                let _ = t.models().count();
            }
        }
    }
}

#[test]
fn zero_probabilities_are_written_as_log_zero() {
    let mut o = owned(0.0);
    // A left-to-right first row: no way back from state 0 to state 2.
    o.log_trans[2] = f32::NEG_INFINITY;
    o.log_trans[1] = (0.2f32).ln();
    o.log_init[2] = f32::NEG_INFINITY;
    o.log_init[1] = (0.5f32).ln();
    let bytes = model_table(&[spec(&o, 1, "lr")]).unwrap();
    let t = ModelTable::parse(&bytes).unwrap();
    let m = t.model(0).unwrap();
    assert_eq!(
        (m.log_trans.get(2), m.trans.get(2), m.log_init.get(2)),
        (LOG_ZERO, 0.0, LOG_ZERO)
    );
}
