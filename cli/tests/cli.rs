//! The `marionette` binary end to end: `eval` on the bundled real gestures (the figures), `split`,
//! and errors that name what is wrong.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_marionette"))
}

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl")
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("marionette runs");
    assert!(
        out.status.success(),
        "failed: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn eval_with_unseen_concepts_rejects_most_of_their_demos_and_few_taught_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("open");
    run(bin()
        .args([
            "eval",
            "--seed",
            "1",
            "--unseen-concepts",
            "2",
            "--no-baselines",
        ])
        .arg("--data")
        .arg(sample())
        .arg("--out")
        .arg(&out));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let o = &r["open_set"];
    let unseen: Vec<&str> = o["unseen_concepts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert_eq!(unseen.len(), 2);
    // Unseen concepts are never taught: no prototype of theirs in any fold.
    for fold in r["prototypes_per_concept"].as_array().unwrap() {
        assert!(unseen.iter().all(|c| fold.get(*c).is_none()), "{fold}");
    }
    // Every demo is tested once: the unseen concepts' demos and the taught ones.
    let n = |k: &str| o[k].as_u64().unwrap();
    assert!(n("unseen_demos") > 0);
    assert_eq!(n("unseen_demos") + n("taught_demos"), 200);
    let f = |k: &str| o[k].as_f64().unwrap();
    assert!(f("unseen_rejected") >= 0.6, "{o}");
    assert!(f("taught_rejected") <= 0.15, "{o}");
    assert!(f("taught_accuracy") <= f("taught_accuracy_without_rejection"));
    let curve = o["trade_off"].as_array().unwrap();
    assert_eq!(curve.first().unwrap()["unseen_rejected"], 0.0);
    assert_eq!(curve.last().unwrap()["taught_rejected"], 1.0);
    assert!(out.join("open_set.svg").exists());
    assert!(std::fs::read_to_string(out.join("report.md"))
        .unwrap()
        .contains("## Open set: 2 concepts never taught"));
}

#[test]
fn eval_on_relational_reaches_the_accuracy_and_writes_every_artefact() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    run(bin()
        .args([
            "eval",
            "--folds",
            "5",
            "--seed",
            "1",
            "--orders",
            "2",
            "--teacher-error",
            "0.1",
        ])
        .arg("--data")
        .arg(sample())
        .arg("--out")
        .arg(&out));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["demos"], 200);
    assert_eq!(r["folds"], 5);
    assert_eq!(r["seed"], 1);
    let acc = r["accuracy"]["mean"].as_f64().unwrap();
    let batch = r["baselines"]["batch_hmm"]["accuracy"]["mean"]
        .as_f64()
        .unwrap();
    let dtw = r["baselines"]["dtw_1nn"]["accuracy"]["mean"]
        .as_f64()
        .unwrap();
    assert!(acc >= 0.95, "accuracy {acc}");
    assert!(
        (acc - batch).abs() <= 0.03,
        "learner {acc} vs batch HMM {batch}"
    );
    assert!(dtw > 0.9, "DTW 1-NN {dtw}");
    assert_eq!(r["accuracy"]["per_fold"].as_array().unwrap().len(), 5);
    for key in ["wm_size", "ltm_size"] {
        assert!(r[key]["mean"].as_f64().unwrap() > 0.0 && r[key]["std"].is_number());
    }
    assert_eq!(r["prototypes_per_concept"].as_array().unwrap().len(), 5);
    let labels: Vec<&str> = r["confusion"]["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        labels,
        ["brace", "bracket", "chevron", "circle", "rectangle", "tick"]
    );
    for row in r["confusion"]["percent"].as_array().unwrap() {
        let sum: f64 = row
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .sum();
        assert!(sum <= 100.0 + 1e-9 && sum > 80.0, "row sums to {sum}");
    }
    let first = r["teacher"]["first_reinforcement"].as_array().unwrap();
    assert_eq!(first.len(), 160);
    assert_eq!(
        first[0].as_f64().unwrap(),
        0.0,
        "the first demo meets an empty memory"
    );
    assert!(r["teacher"]["punishments_per_demo"].as_f64().unwrap() > 0.0);
    assert_eq!(
        r["orders"]["accuracy_per_order"].as_array().unwrap().len(),
        2
    );
    assert_eq!(r["teacher_error"]["p"], 0.1);
    for f in [
        "report.md",
        "first_reinforcement.svg",
        "memory.svg",
        "proto_symbols.svg",
        "confusion.svg",
    ] {
        let text = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(text.len() > 500, "{f} is nearly empty");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Table 1") && md.contains("Table 2") && md.contains("Table 3"));
}

/// `--rules paper` reproduces the paper's rules' figures on the bundled sample exactly (host/README.md), and
/// the report names the rules.
#[test]
fn the_paper_rules_reproduce_their_figures_and_the_report_names_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    run(bin()
        .args(["eval", "--seed", "1", "--no-baselines", "--rules", "paper"])
        .arg("--data")
        .arg(sample())
        .arg("--out")
        .arg(&out));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["learner"]["rules"], "paper");
    let close = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-9;
    assert!(close(&r["accuracy"]["mean"], 0.98), "{}", r["accuracy"]);
    assert!(close(&r["wm_size"]["mean"], 8.4), "{}", r["wm_size"]);
    assert!(close(&r["ltm_size"]["mean"], 10.0), "{}", r["ltm_size"]);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Learner rules: `paper`"), "{md}");
}

#[test]
fn split_writes_the_folds_that_eval_uses() {
    let dir = tempfile::tempdir().unwrap();
    let (train, test) = (
        dir.path().join("train.jsonl"),
        dir.path().join("test.jsonl"),
    );
    run(bin()
        .args(["split", "--folds", "5", "--fold", "2", "--seed", "1"])
        .arg("--data")
        .arg(sample())
        .arg("--train")
        .arg(&train)
        .arg("--test")
        .arg(&test));
    let demos = marionette_host::data::load(&sample()).unwrap();
    let assigned = marionette_host::eval::folds::assign(&demos, 5, 1);
    let want: Vec<&str> = demos
        .iter()
        .zip(&assigned)
        .filter(|(_, f)| **f == 2)
        .map(|(d, _)| d.id.as_str())
        .collect();
    let got = marionette_host::data::load(&test).unwrap();
    assert_eq!(got.iter().map(|d| d.id.as_str()).collect::<Vec<_>>(), want);
    let tr = marionette_host::data::load(&train).unwrap();
    assert_eq!(tr.len() + got.len(), 200);
    let (lib_train, _) = marionette_host::eval::folds::split(
        &demos,
        5,
        2,
        1,
        marionette_host::eval::order_seed(1, 2, 0),
    );
    assert_eq!(
        tr, lib_train,
        "the training file is in eval's presentation order"
    );
}

#[test]
fn bad_input_gets_an_error_naming_the_file_line_or_argument() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.jsonl");
    std::fs::write(&bad, "{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0],[1,1]]}\n{\"id\":\"b\",\"label\":\"v\",\"points\":[[0,0]]}\n").unwrap();
    let extreme = dir.path().join("extreme.jsonl");
    std::fs::write(
        &extreme,
        "{\"id\":\"a\",\"label\":\"v\",\"points\":[[1.7e308,0],[-1.7e308,0]]}\n",
    )
    .unwrap();
    let long = dir.path().join("long.jsonl");
    std::fs::write(&long, "{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,0],[1,1,1e15]]}\n{\"id\":\"b\",\"label\":\"v\",\"points\":[[0,0,0],[1,1,10]]}\n").unwrap();
    let a_file = dir.path().join("a-file");
    std::fs::write(&a_file, "not a folder").unwrap();
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            vec![
                "eval".into(),
                "--data".into(),
                extreme.display().to_string(),
            ],
            format!(
                "{}:1: demo \"a\" point 0: x = 1.7e308 is beyond",
                extreme.display()
            ),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                long.display().to_string(),
                "--resample-hz".into(),
                "100".into(),
            ],
            "demo \"a\" would make".into(),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                sample().display().to_string(),
                "--out".into(),
                a_file.display().to_string(),
            ],
            a_file.display().to_string(),
        ),
        (
            vec!["eval".into(), "--data".into(), bad.display().to_string()],
            format!("{}:2: demo \"b\" has 1 point(s)", bad.display()),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                "/nonexistent/demos.jsonl".into(),
            ],
            "/nonexistent/demos.jsonl".into(),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                sample().display().to_string(),
                "--folds".into(),
                "1".into(),
            ],
            "cannot make 1 folds".into(),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                sample().display().to_string(),
                "--teacher-error".into(),
                "2".into(),
            ],
            "--teacher-error".into(),
        ),
        (
            vec![
                "eval".into(),
                "--data".into(),
                sample().display().to_string(),
                "--unseen-concepts".into(),
                "5".into(),
            ],
            "--unseen-concepts 5 leaves fewer than 2 of the data's 6 concepts".into(),
        ),
        (
            vec![
                "split".into(),
                "--data".into(),
                sample().display().to_string(),
                "--fold".into(),
                "7".into(),
                "--train".into(),
                "a".into(),
                "--test".into(),
                "b".into(),
            ],
            "--fold 7".into(),
        ),
    ];
    for (args, want) in cases {
        // In the temporary folder: a refused eval leaves its claimed out/eval there, not in the crate.
        let out = bin().args(&args).current_dir(dir.path()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(&want), "{args:?}: expected {want:?} in {err}");
    }
    let out = bin().args(["eval", "--bogus"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}
