//! Labels are the teacher's free text: `report.md` shows them as text, never as Markdown or table syntax.

use std::path::Path;

use marionette_host::data::{self, FeatureConfig};
use marionette_host::eval::{evaluate, EvalConfig};
use marionette_host::hmm::HmmConfig;
use marionette_host::learner::LearnerConfig;
use marionette_host::progress::Quiet;

#[test]
fn labels_with_markdown_syntax_stay_one_cell_of_text() {
    let all =
        data::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl"))
            .unwrap();
    let mut demos: Vec<_> = ["circle", "rectangle"]
        .iter()
        .flat_map(|l| all.iter().filter(move |d| d.label == *l).take(4).cloned())
        .collect();
    for d in &mut demos {
        d.concept = if d.label == "circle" {
            "a|b <i>x</i>".into()
        } else {
            "*bold*\n# heading".into()
        };
    }
    let cfg = EvalConfig {
        folds: 2,
        seed: 1,
        learner: LearnerConfig {
            hmm: HmmConfig {
                n_states: 3,
                ..HmmConfig::default()
            },
            ..LearnerConfig::default()
        },
        features: FeatureConfig::default(),
        orders: 1,
        teacher_error: None,
        baselines: false,
        threads: 1,
        unseen_concepts: 0,
    };
    let md = evaluate("data|set`.jsonl", &demos, &cfg, &Quiet)
        .unwrap()
        .markdown();
    assert!(md.contains("a\\|b \\<i\\>x\\</i\\>"), "{md}");
    assert!(md.contains("\\*bold\\* \\# heading"), "{md}");
    assert!(
        md.starts_with("# Evaluation of data\\|set\\`.jsonl\n"),
        "{md}"
    );
    assert!(!md.contains("<i>") && !md.contains("\n# heading"));
    // Table 1's header: fold, the two concepts, total: four cells, so five unescaped pipes.
    let header = md.lines().find(|l| l.starts_with("| fold |")).unwrap();
    let pipes = header.matches('|').count() - header.matches("\\|").count();
    assert_eq!(pipes, 5, "{header}");
}
