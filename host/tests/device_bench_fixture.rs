//! The left-to-right model table of the firmware's QEMU benchmark and self-test
//! (`firmware/qemu-m4/fixtures/models_lr.bin`, `expected_lr.rs`): 12 models of 10 states in 2-D, fitted
//! by the learner's own HMM configuration (left-to-right, full covariance) on real demos, written by the
//! host's table writer. This test rebuilds them and fails when the committed files are not what the
//! code makes now; `MARIONETTE_WRITE_FIXTURES=1 cargo test --release -p marionette-host --test
//! device_bench_fixture` rewrites them.
//!
//! The models are the ones `fixtures/generate.py` fits by hand for the ergodic table: one prototype per
//! perceptual label from the demos of subjects s02-s04, and WM exemplars of a rectangle and a circle from
//! one s05 demo each. The self-test demo is the first s06 circle.

use std::path::{Path, PathBuf};

use marionette_host::data::{self, Demo, FeatureConfig};
use marionette_host::hmm::{HmmConfig, Sequence, Topology};
use marionette_host::tables::ModelArrays;
use marionette_protocol::message::ModelKind;
use marionette_protocol::table::{model_table, ModelSpec, ModelTable, ModelView, LOG_ZERO};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TRAIN: [&str; 3] = ["s02", "s03", "s04"];
const CONCEPTS: [&str; 6] = ["bracket", "brace", "chevron", "tick", "rectangle", "circle"];
const LABELS: [&str; 10] = [
    "left_sq_bracket",
    "right_sq_bracket",
    "left_curly_brace",
    "right_curly_brace",
    "caret",
    "v",
    "check",
    "check_reversed",
    "rectangle",
    "circle",
];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fixtures() -> PathBuf {
    repo().join("firmware/qemu-m4/fixtures")
}

/// The table bytes and the text of `expected_lr.rs`.
fn build() -> (Vec<u8>, String) {
    let demos = data::load(&repo().join("data/dollar1/relational.jsonl")).unwrap();
    let feats = FeatureConfig::default();
    let subject = |d: &Demo, s: &str| d.subject.as_deref() == Some(s);
    let mut specs: Vec<(ModelKind, &str, Vec<Sequence>)> = LABELS
        .iter()
        .map(|&label| {
            let train = demos
                .iter()
                .filter(|d| d.label == label && TRAIN.iter().any(|s| subject(d, s)))
                .map(|d| feats.extract(d))
                .collect();
            (ModelKind::Prototype, label, train)
        })
        .collect();
    for label in ["rectangle", "circle"] {
        let one = demos
            .iter()
            .find(|d| d.label == label && subject(d, "s05"))
            .unwrap();
        specs.push((ModelKind::Exemplar, label, vec![feats.extract(one)]));
    }
    let cfg = HmmConfig::default();
    assert_eq!(cfg.n_states, 10);
    assert!(matches!(cfg.topology, Topology::LeftToRight { .. }));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut hmms = Vec::new();
    let mut arrays = Vec::new();
    for (id, (kind, label, train)) in specs.iter().enumerate() {
        let concept = &demos.iter().find(|d| d.label == *label).unwrap().concept;
        let concept_id = CONCEPTS.iter().position(|c| c == concept).unwrap();
        let (hmm, _) = cfg.fit(train, &vec![1.0; train.len()], &mut rng).unwrap();
        arrays.push(ModelArrays::new(
            id as u16,
            *kind,
            concept_id as u16,
            concept,
            &hmm,
        ));
        hmms.push(hmm);
    }
    let table = model_table(&arrays.iter().map(|a| a.spec()).collect::<Vec<ModelSpec>>()).unwrap();
    let probe = demos
        .iter()
        .find(|d| d.label == "circle" && subject(d, "s06"))
        .unwrap();
    let x = feats.extract(probe);
    let mut expected: Vec<(f64, usize)> = hmms
        .iter()
        .enumerate()
        .map(|(i, h)| (h.log_likelihood(&x), i))
        .collect();
    expected.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut text = format!(
        "// Written by host/tests/device_bench_fixture.rs (the learner's left-to-right models); do not edit.\n\
         // Self-test demo: {} ({} frames).\n\
         /// (model id, host f64 log-likelihood) of the self-test demo under models_lr.bin, best first.\n\
         pub const EXPECTED_LR: [(u16, f64); {}] = [\n",
        probe.id,
        x.len(),
        expected.len()
    );
    for (ll, id) in &expected {
        text += &format!("    ({id}, {ll:?}),\n");
    }
    text += "];\n";
    (table, text)
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-4 * (1.0 + b.abs())
}

/// Same models, with numbers equal up to what another machine's f64 libm may change.
fn same_models(a: &ModelView<'_>, b: &ModelView<'_>) -> bool {
    let arrays = |m: &ModelView<'_>| {
        [
            m.log_init,
            m.log_trans,
            m.trans,
            m.means,
            m.chol,
            m.log_norm,
        ]
        .map(|v| v.iter().collect())
    };
    let (xa, xb): ([Vec<f32>; 6], [Vec<f32>; 6]) = (arrays(a), arrays(b));
    (a.id, a.kind, a.concept_id, a.name(), a.n_states, a.dim)
        == (b.id, b.kind, b.concept_id, b.name(), b.n_states, b.dim)
        && xa
            .iter()
            .zip(&xb)
            .all(|(u, v)| u.len() == v.len() && u.iter().zip(v).all(|(&p, &q)| close(p, q)))
}

fn expected_values(text: &str) -> Vec<(u16, f64)> {
    text.lines()
        .filter_map(|l| l.trim().strip_prefix('(')?.strip_suffix("),"))
        .map(|pair| {
            let (id, ll) = pair.split_once(", ").unwrap();
            (id.parse().unwrap(), ll.parse().unwrap())
        })
        .collect()
}

#[test]
fn the_left_to_right_bench_table_is_up_to_date() {
    let (table, text) = build();
    let (bin, rs) = (
        fixtures().join("models_lr.bin"),
        fixtures().join("expected_lr.rs"),
    );
    if std::env::var_os("MARIONETTE_WRITE_FIXTURES").is_some() {
        std::fs::write(&bin, &table).unwrap();
        std::fs::write(&rs, &text).unwrap();
    }
    let parsed = ModelTable::parse(&table).unwrap();
    assert_eq!(parsed.len(), 12);
    for m in parsed.models() {
        assert_eq!((m.n_states, m.dim), (10, 2));
        // Left-to-right with exact zeros: nothing below the diagonal, nothing beyond one step.
        for i in 0..10 {
            for j in 0..10 {
                let non_zero = m.log_trans.get(i * 10 + j) > LOG_ZERO;
                assert_eq!(non_zero, j == i || j == i + 1, "model {} a_{i}{j}", m.id);
            }
        }
    }
    let stale =
        "is stale: MARIONETTE_WRITE_FIXTURES=1 cargo test --release -p marionette-host --test \
                 device_bench_fixture rewrites it";
    let committed = std::fs::read(&bin).unwrap();
    let committed = ModelTable::parse(&committed)
        .unwrap_or_else(|e| panic!("{} does not parse ({e}) and {stale}", bin.display()));
    assert_eq!(committed.len(), parsed.len(), "{} {stale}", bin.display());
    for (a, b) in committed.models().zip(parsed.models()) {
        assert!(
            same_models(&a, &b),
            "{} (model {}) {stale}",
            bin.display(),
            b.id
        );
    }
    let (want, got) = (
        expected_values(&text),
        expected_values(&std::fs::read_to_string(&rs).unwrap()),
    );
    assert_eq!(want.len(), 12);
    assert_eq!(got.len(), want.len(), "{} {stale}", rs.display());
    for ((ia, la), (ib, lb)) in got.iter().zip(&want) {
        assert!(
            ia == ib && (la - lb).abs() <= 1e-6 * lb.abs().max(1.0),
            "{} {stale}",
            rs.display()
        );
    }
}
