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
        calibration: marionette_protocol::recall::Calibration::DEFAULT,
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
    assert_eq!(m.band, DENSE_BAND, "ergodic transitions are dense");
    assert_eq!(
        m.calibration,
        marionette_protocol::recall::Calibration::DEFAULT
    );
    assert_eq!(
        bytes.len(),
        TABLE_HEADER + 2 * 4 + 2 * model_record_len(3, 2) + TRAILER_LEN
    );
    assert_eq!((t.sequence(), t.recall()), (1, Default::default()));
    assert_eq!(&bytes[bytes.len() - TRAILER_LEN..][..4], b"MTAG");
    assert_eq!(tag_of(&bytes), Some(&[0; 32]), "no key: a zero tag");
}

#[test]
fn the_header_carries_sequence_rule_and_flags() {
    use marionette_protocol::recall::{Calibration, RecallConfig, RecallRule, ScoreNorm};
    let a = owned(0.0);
    let cal = Calibration {
        norm: ScoreNorm::PerSqrtFrame,
        offset: -3.5,
        scale: 2.0,
        reject_below: -1.25,
    };
    let options = TableOptions {
        sequence: 77,
        recall: RecallConfig {
            rule: RecallRule::AllModels,
            reject: true,
        },
        key: None,
    };
    let bytes = model_table_with(
        &options,
        &[ModelSpec {
            calibration: cal,
            ..spec(&a, 1, "a")
        }],
    )
    .unwrap();
    assert_eq!(
        &bytes[8..24],
        &[77, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    );
    let t = ModelTable::parse(&bytes).unwrap();
    assert_eq!((t.sequence(), t.recall()), (77, options.recall));
    assert_eq!(t.model(0).unwrap().calibration, cal);
    // A calibration out of range is refused by the writer.
    let bad = Calibration { scale: 0.0, ..cal };
    assert!(model_table(&[ModelSpec {
        calibration: bad,
        ..spec(&a, 1, "a")
    }])
    .is_err());
}

#[test]
fn a_left_to_right_chain_has_its_jump_as_band() {
    let mut o = owned(0.0);
    // Row 0 may stay, step or skip; row 1 stay or step; row 2 stays.
    let z = f32::NEG_INFINITY;
    let l = |p: f32| p.ln();
    o.log_trans = vec![l(0.5), l(0.3), l(0.2), z, l(0.6), l(0.4), z, z, 0.0];
    let bytes = model_table(&[spec(&o, 1, "lr")]).unwrap();
    assert_eq!(ModelTable::parse(&bytes).unwrap().model(0).unwrap().band, 2);
    o.log_trans[2] = z;
    o.log_trans[1] = l(0.5);
    let bytes = model_table(&[spec(&o, 1, "lr")]).unwrap();
    assert_eq!(ModelTable::parse(&bytes).unwrap().model(0).unwrap().band, 1);
    assert_eq!(transition_band(2, [1.0, 0.0, 0.0, 1.0]), 0);
    assert_eq!(transition_band(2, [0.5, 0.5, 0.1, 0.9]), DENSE_BAND);
}

#[test]
fn seal_sets_the_sequence_and_the_tag_of_the_key() {
    use marionette_protocol::auth::{Authenticator, Key};
    let a = owned(0.0);
    let mut bytes = model_table(&[spec(&a, 1, "a")]).unwrap();
    let auth = Authenticator::new(&Key::from_bytes([7; 32]));
    let other = Authenticator::new(&Key::from_bytes([8; 32]));
    assert!(!verify_tag(&bytes, &auth), "a zero tag is no key's");
    seal(&mut bytes, 9, Some(&auth)).unwrap();
    assert_eq!(sequence_of(&bytes), Some(9));
    assert!(ModelTable::parse(&bytes).is_ok());
    assert!(verify_tag(&bytes, &auth));
    assert!(!verify_tag(&bytes, &other), "another device's key");
    let mut altered = bytes.clone();
    altered[8] = 10;
    assert!(!verify_tag(&altered, &auth), "an altered sequence");
    // The writer's key gives the same bytes as sealing afterwards.
    let written = model_table_with(
        &TableOptions {
            sequence: 9,
            key: Some(&auth),
            ..TableOptions::default()
        },
        &[spec(&a, 1, "a")],
    )
    .unwrap();
    assert_eq!(written, bytes);
    assert_eq!(
        seal(&mut bytes[..80], 1, None),
        Err(TableError::NoTrailer),
        "not a table's end"
    );
}

#[test]
fn every_truncation_is_refused_without_panic() {
    let a = owned(0.0);
    let bytes = model_table(&[spec(&a, 1, "a"), spec(&a, 2, "b")]).unwrap();
    for len in 0..bytes.len() {
        // A cut table has lost its trailer, or is shorter than its header and index.
        let r = ModelTable::parse(&bytes[..len]);
        assert!(
            matches!(r, Err(TableError::Truncated { .. } | TableError::NoTrailer)),
            "len {len}: {r:?}"
        );
    }
    // A table whose trailer is whole but whose last record is cut short.
    let mut cut = bytes[..bytes.len() - TRAILER_LEN - 4].to_vec();
    cut.extend_from_slice(&bytes[bytes.len() - TRAILER_LEN..]);
    assert!(matches!(
        ModelTable::parse(&cut),
        Err(TableError::Truncated { .. })
    ));
}

#[test]
fn malformed_models_are_refused() {
    let a = owned(0.0);
    let good = model_table(&[spec(&a, 1, "a")]).unwrap();
    let rec = TABLE_HEADER + 4; // record offset of the only model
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
            Box::new(|b| b[8..12].copy_from_slice(&[0; 4])),
            TableError::BadHeader { offset: 8 },
        ),
        (
            Box::new(|b| b[12] = 2),
            TableError::BadHeader { offset: 12 },
        ),
        (
            Box::new(|b| b[13] = 2),
            TableError::BadHeader { offset: 13 },
        ),
        (
            Box::new(|b| b[20] = 1),
            TableError::BadHeader { offset: 20 },
        ),
        (
            Box::new(|b| {
                let n = b.len();
                b[n - TRAILER_LEN] = b'X'
            }),
            TableError::NoTrailer,
        ),
        // the band of ergodic transitions is dense
        (
            Box::new(move |b| b[rec + 24] = 1),
            TableError::BadBand {
                index: 0,
                band: 1,
                expected: DENSE_BAND,
            },
        ),
        (
            Box::new(move |b| b[rec + 25] = 3),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 27] = 1),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 47] = 1),
            TableError::BadField { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 28..rec + 32].copy_from_slice(&f32::NAN.to_le_bytes())),
            TableError::BadNumber { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 32..rec + 36].copy_from_slice(&0f32.to_le_bytes())),
            TableError::BadNumber { index: 0 },
        ),
        (
            Box::new(move |b| b[rec + 36..rec + 40].copy_from_slice(&f32::INFINITY.to_le_bytes())),
            TableError::BadNumber { index: 0 },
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
        timing: marionette_protocol::table::Timing::from_rate_hz(25),
        keyframes: &kf,
    }])
    .unwrap();
    let t = MotorTable::parse(&bytes).unwrap();
    let p = t.find(3).unwrap();
    assert_eq!(
        (p.len(), p.segment_ms(0), p.keyframe(1)[0], p.duration_ms()),
        (3, 40, 1600, 80)
    );
    assert_eq!(p.durations().collect::<Vec<_>>(), [40, 40, 0]);
    assert_eq!(
        (
            p.position(0),
            p.position(39),
            p.position(40),
            p.position(80)
        ),
        (Some((0, 0)), Some((0, 39)), Some((1, 0)), None)
    );
    assert!(t.find(4).is_none());
    // Per-keyframe durations, the last pose held.
    let d = [100, 2000, 500];
    let timed = motor_table(&[ProgramSpec {
        concept_id: 3,
        timing: Timing::PerKeyframe(&d),
        keyframes: &kf,
    }])
    .unwrap();
    let p = MotorTable::parse(&timed).unwrap().find(3).unwrap();
    assert_eq!((p.duration_ms(), p.position(2100)), (2600, Some((2, 0))));
    // Durations out of range: none but the last may be 0, none over 60 s, one per keyframe.
    for d in [&[0, 10, 10][..], &[10, 60_001, 0], &[10, 10]] {
        assert!(motor_table(&[ProgramSpec {
            concept_id: 3,
            timing: Timing::PerKeyframe(d),
            keyframes: &kf,
        }])
        .is_err());
    }
    // In the bytes: a zero inner duration, non-zero padding, a reserved word.
    let rec = TABLE_HEADER + 4;
    for (at, v) in [
        (rec + 8, 0u8),
        (rec + 11, 0xFF),
        (rec + 14, 1),
        (rec + 4, 1),
    ] {
        let mut b = timed.clone();
        b[at] = v;
        if at == rec + 8 {
            b[at + 1] = 0;
        }
        assert_eq!(
            MotorTable::parse(&b).err(),
            Some(TableError::BadField { index: 0 }),
            "byte {at}"
        );
    }
    let bad = motor_table(&[ProgramSpec {
        concept_id: 3,
        timing: marionette_protocol::table::Timing::from_rate_hz(25),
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
