//! The learner on a small scripted sequence of demos and judgments, its independence from labels, and its
//! memory file.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::hmm::Sequence;

/// A stroke of `len` frames moving by `(dx, dy)` per frame, with seeded noise.
fn stroke(rng: &mut ChaCha8Rng, dx: f64, dy: f64, len: usize) -> Sequence {
    let frames: Vec<[f64; 2]> = (0..len)
        .map(|_| [dx + rng.gen_range(-0.6..0.6), dy + rng.gen_range(-0.6..0.6)])
        .collect();
    Sequence::from_frames(&frames).unwrap()
}

fn learner() -> Learner {
    let cfg = LearnerConfig {
        hmm: crate::hmm::HmmConfig {
            n_states: 3,
            ..Default::default()
        },
        ..Default::default()
    };
    Learner::new(cfg, 42)
}

#[test]
fn scripted_demos_make_a_concept_an_exemplar_a_prototype_and_update_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut l = learner();
    let mut t = OracleTeacher::new();
    let rights: Vec<Sequence> = (0..3).map(|_| stroke(&mut rng, 3.0, 0.0, 30)).collect();
    let down = stroke(&mut rng, 0.0, 3.0, 30);

    // 1. Empty memory: no guess (first reinforcement 0), a new concept.
    t.present("x");
    let o = l.observe(&rights[0], &mut t).unwrap();
    assert_eq!(o.first_reinforcement, 0);
    assert!(matches!(o.action, Action::NewConcept(1, _)));
    assert_eq!(l.memory.concept(1).unwrap().name, "x");

    // 2. Same meaning: the WM exemplar's concept is guessed and rewarded, a second exemplar.
    let o = l.observe(&rights[1], &mut t).unwrap();
    assert_eq!((o.first_reinforcement, o.punishments, o.concept), (1, 0, 1));
    assert!(matches!(o.action, Action::NewExemplar(_)));

    // 3. A perceptually different drawing with the same meaning: a third exemplar. Clustering runs
    //    (3 exemplars = Num_th) but the two rights alone are too few for a prototype.
    let o = l.observe(&down, &mut t).unwrap();
    assert!(matches!(o.action, Action::NewExemplar(_)) && o.consolidated.is_empty());
    assert_eq!((l.memory.wm_size(), l.memory.ltm_size()), (3, 0));

    // 4. A third right: the three rights form a prototype and leave WM; the down stays an exemplar.
    let o = l.observe(&rights[2], &mut t).unwrap();
    assert_eq!(o.consolidated.len(), 1, "{o:?}");
    assert_eq!((l.memory.wm_size(), l.memory.ltm_size()), (1, 1));
    let proto = l.memory.model(o.consolidated[0]).unwrap();
    assert_eq!(proto.demos.len(), 3);
    assert!(proto.demos.contains(&rights[0]) && proto.demos.contains(&rights[2]));
    assert!(!l
        .memory
        .models
        .iter()
        .any(|m| m.kind == ModelKind::Exemplar && m.demos[0] == rights[0]));

    // 5. A demo as likely as the prototype's own: the LTM guess is rewarded and the prototype absorbs it.
    let pid = proto.id;
    let o = l.observe(&rights[1].clone(), &mut t).unwrap();
    assert_eq!(o.action, Action::UpdatedPrototype(pid));
    assert_eq!(l.memory.model(pid).unwrap().demos.len(), 4);
    assert_eq!(l.memory.model(pid).unwrap().revision, 1);

    // 6. Another meaning: the LTM guess is punished, x's WM exemplar is of a tried concept, so a new one.
    t.present("y");
    let o = l.observe(&stroke(&mut rng, -3.0, 0.0, 30), &mut t).unwrap();
    assert_eq!((o.first_reinforcement, o.punishments), (-1, 1));
    assert!(matches!(o.action, Action::NewConcept(2, _)));

    // Recall names the concept of the most likely prototype.
    assert_eq!(
        l.recall(&stroke(&mut rng, 3.0, 0.0, 30)).unwrap().concept,
        1
    );
}

fn sample_demos() -> Vec<crate::data::Demo> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    let all = crate::data::load(&path).unwrap();
    // Four subjects' first two demos of every type: 80 demos.
    all.into_iter()
        .filter(|d| d.id.ends_with("01") || d.id.ends_with("02") || d.id.ends_with("05"))
        .collect()
}

fn run(demos: &[crate::data::Demo], rename: bool) -> Memory {
    let feats = crate::data::FeatureConfig::default();
    let mut l = Learner::new(LearnerConfig::default(), 7);
    let mut t = OracleTeacher::new();
    for d in demos {
        let meaning = if rename {
            format!("renamed-{}", d.concept.len() * 31 + d.concept.len()) + &d.concept
        } else {
            d.concept.clone()
        };
        t.present(&meaning);
        l.observe(&feats.extract(d), &mut t).unwrap();
    }
    l.memory
}

#[test]
fn renaming_labels_and_concepts_changes_nothing_the_learner_does() {
    let demos = sample_demos();
    let renamed: Vec<_> = demos
        .iter()
        .map(|d| crate::data::Demo {
            id: format!("other/{}", d.id),
            label: format!("L-{}", d.label.chars().rev().collect::<String>()),
            ..d.clone()
        })
        .collect();
    let a = run(&demos, false);
    let mut b = run(&renamed, true);
    assert!(a.ltm_size() > 0, "the sample should consolidate something");
    // Only the teacher's names differ.
    for (ca, cb) in a.concepts.iter().zip(b.concepts.iter_mut()) {
        assert!(cb.name.ends_with(&ca.name) && cb.name != ca.name);
        cb.name = ca.name.clone();
    }
    assert_eq!(a, b);
}

#[test]
fn memory_saves_and_loads_and_refuses_foreign_or_damaged_files() {
    let demos = sample_demos();
    let mem = run(&demos[..20], false);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mem.json");
    mem.save(&path).unwrap();
    let back = Memory::load(&path).unwrap();
    assert_eq!(back, mem);

    let text = std::fs::read_to_string(&path).unwrap();
    let cases: Vec<(&str, String)> = vec![
        ("not a marionette memory file", "{\"hello\": 1}".into()),
        ("not JSON", "\u{1}\u{2}garbage".into()),
        (
            "version 99",
            text.replacen("\"version\":1", "\"version\":99", 1),
        ),
        ("corrupt", text[..text.len() / 2].to_string()),
        (
            "checksum",
            text.replacen("\"demos_seen\":20", "\"demos_seen\":21", 1),
        ),
    ];
    for (want, body) in cases {
        let p = dir.path().join("bad.json");
        std::fs::write(&p, body).unwrap();
        let e = chain(&Memory::load(&p).unwrap_err());
        assert!(e.contains(want) && e.contains("bad.json"), "{want}: {e}");
    }
    // The good file is untouched by the failed loads.
    assert_eq!(Memory::load(&path).unwrap(), mem);
}

/// A file written before memories recorded their perception (no `features`) was taught with the paper's:
/// it loads with it, and recalls exactly as it did.
#[test]
fn an_older_memory_file_keeps_the_paper_perception_and_recalls_as_before() {
    let demos = sample_demos();
    let paper = crate::data::FeatureConfig::paper();
    let mut l = Learner::with_features(LearnerConfig::default(), paper.clone(), 7);
    let mut t = OracleTeacher::new();
    for d in &demos[..30] {
        t.present(&d.concept);
        l.observe(&paper.extract(d), &mut t).unwrap();
    }
    let mut old = serde_json::to_value(&l.memory).unwrap();
    assert!(old.as_object_mut().unwrap().remove("features").is_some());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.json");
    std::fs::write(&path, Memory::file_bytes(&old)).unwrap();
    let back = Learner {
        memory: Memory::load(&path).unwrap(),
    };
    assert_eq!(back.memory.features, paper);
    assert_eq!(back.memory, l.memory);
    for d in &demos[30..] {
        let (a, b) = (
            l.recall(&paper.extract(d)),
            back.recall(&back.memory.features.extract(d)),
        );
        assert_eq!(a, b, "{}", d.id);
    }
    // A new memory records its perception; the paper's rules keep the paper's.
    let scaled = crate::data::FeatureConfig {
        scale_to: Some(100.0),
        ..paper.clone()
    };
    let m = Memory::with_features(LearnerConfig::default(), scaled.clone(), 1);
    m.save(&path).unwrap();
    assert_eq!(Memory::load(&path).unwrap().features, scaled);
    // A file written before shape perceptions existed (no `path`) perceives displacements.
    let mut v = serde_json::to_value(&m).unwrap();
    assert!(v["features"]
        .as_object_mut()
        .unwrap()
        .remove("path")
        .is_some());
    std::fs::write(&path, Memory::file_bytes(&v)).unwrap();
    assert_eq!(Memory::load(&path).unwrap().features, scaled);
    let shaped = crate::data::FeatureConfig {
        path: Some(crate::data::PathShape {
            points: 32,
            frames: crate::data::ShapeFrames::PositionsAndDirections,
            size: 100.0,
        }),
        ..paper.clone()
    };
    Memory::with_features(LearnerConfig::default(), shaped.clone(), 1)
        .save(&path)
        .unwrap();
    assert_eq!(Memory::load(&path).unwrap().features, shaped);
    assert_eq!(Memory::new(LearnerConfig::paper(), 1).features, paper);
    assert_eq!(
        Memory::new(LearnerConfig::default(), 1).features,
        crate::data::FeatureConfig::default()
    );
}

/// An error and its causes, as the command line prints them.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s += &format!(": {c}");
        cause = c.source();
    }
    s
}

/// Edits that keep the checksum right (as a tool rewriting the file would) still meet the models' own
/// checks: an HMM without states, `start` or `trans` of the wrong length, a demo of another dimension.
#[test]
fn a_memory_whose_models_fail_their_own_checks_is_refused_by_name() {
    let demos = sample_demos();
    let mem = run(&demos[..6], false);
    let dir = tempfile::tempdir().unwrap();
    let value = serde_json::to_value(&mem).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let edits: [(&str, Edit); 5] = [
        ("at least one state", |m| {
            m["models"][0]["hmm"]["states"] = serde_json::json!([])
        }),
        ("start", |m| {
            m["models"][0]["hmm"]["start"].as_array_mut().unwrap().pop();
        }),
        ("transition", |m| {
            m["models"][0]["hmm"]["trans"].as_array_mut().unwrap().pop();
        }),
        ("frames of dimension 0", |m| {
            m["models"][0]["demos"][0] = serde_json::json!({"dim": 0, "data": []})
        }),
        ("keeps a demo of dimension 1", |m| {
            m["models"][0]["demos"][0] = serde_json::json!({"dim": 1, "data": [1.0, 2.0]})
        }),
    ];
    for (want, edit) in edits {
        let mut v = value.clone();
        edit(&mut v);
        let p = dir.path().join("edited.json");
        std::fs::write(&p, Memory::file_bytes(&v)).unwrap();
        let e = chain(&Memory::load(&p).unwrap_err());
        assert!(
            e.contains("corrupt memory file") && e.contains(want) && e.contains("edited.json"),
            "{want}: {e}"
        );
    }
    let p = dir.path().join("unedited.json");
    std::fs::write(&p, Memory::file_bytes(&value)).unwrap();
    assert_eq!(Memory::load(&p).unwrap(), mem);
}

fn all_models_learner(states: usize) -> Learner {
    let cfg = LearnerConfig {
        hmm: crate::hmm::HmmConfig {
            n_states: states,
            ..Default::default()
        },
        ..LearnerConfig::default()
    };
    assert_eq!(cfg.rules, Rules::AllModels);
    Learner::new(cfg, 42)
}

/// Teaches `demos` (meaning, sequence) in order with the oracle.
fn teach(l: &mut Learner, demos: &[(&str, Sequence)]) {
    let mut t = OracleTeacher::new();
    for (meaning, x) in demos {
        t.present(meaning);
        l.observe(x, &mut t).unwrap();
    }
}

#[test]
fn a_concept_without_a_prototype_is_recognised_from_its_exemplars() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut demos: Vec<(&str, Sequence)> = (0..8)
        .map(|_| ("right", stroke(&mut rng, 3.0, 0.0, 30)))
        .collect();
    demos.push(("down", stroke(&mut rng, 0.0, 3.0, 30)));
    let mut l = all_models_learner(3);
    teach(&mut l, &demos);
    assert!(l.memory.ltm_size() >= 1, "the rights consolidated");
    let down = l
        .memory
        .concepts
        .iter()
        .find(|c| c.name == "down")
        .unwrap()
        .id;
    assert!(l
        .memory
        .models
        .iter()
        .all(|m| m.concept != down || m.kind == ModelKind::Exemplar));
    let x = stroke(&mut rng, 0.0, 3.0, 30);
    let r = l.recall(&x).unwrap();
    assert_eq!(r.concept, down);
    assert!(r.margin > 0.0);
    // The paper's rule names the only prototype's concept: what the new rules fix.
    l.memory.config.rules = Rules::Paper;
    assert_ne!(l.recall(&x).unwrap().concept, down);
}

#[test]
fn a_broad_prototype_does_not_take_a_clear_demo_of_another_concept() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // One concept drawn in every direction at many speeds: its prototype is broad.
    let mut demos: Vec<(&str, Sequence)> = (0..24)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 24.0;
            let v = 1.0 + (i % 4) as f64;
            (
                "scribble",
                stroke(&mut rng, v * a.cos(), v * a.sin(), 20 + i),
            )
        })
        .collect();
    demos.push(("up", stroke(&mut rng, 0.3, -3.0, 30)));
    let mut l = all_models_learner(3);
    teach(&mut l, &demos);
    let broad = l
        .memory
        .of_kind(ModelKind::Prototype)
        .max_by_key(|m| m.demos.len())
        .unwrap();
    assert!(broad.demos.len() >= 3, "{}", broad.demos.len());
    let up = l
        .memory
        .concepts
        .iter()
        .find(|c| c.name == "up")
        .unwrap()
        .id;
    for _ in 0..10 {
        let x = stroke(&mut rng, 0.3, -3.0, 30);
        assert_eq!(l.recall(&x).unwrap().concept, up);
    }
}

#[test]
fn memory_never_holds_more_models_than_allowed() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dirs = [(3.0, 0.0), (0.0, 3.0), (-3.0, 0.0)];
    let demos: Vec<(&str, Sequence)> = (0..30)
        .map(|i| {
            let (dx, dy) = dirs[i % 3];
            let name = ["right", "down", "left"][i % 3];
            // Every other demo of a concept is much longer: many stay exemplars.
            (name, stroke(&mut rng, dx, dy, 10 + 25 * (i / 3 % 2)))
        })
        .collect();
    let mut l = Learner::new(
        LearnerConfig {
            max_models: Some(5),
            // Clustering never starts: only the capacity rule merges.
            num_th: 1000,
            ..all_models_learner(3).memory.config
        },
        1,
    );
    let mut t = OracleTeacher::new();
    for (meaning, x) in &demos {
        t.present(meaning);
        l.observe(x, &mut t).unwrap();
        assert!(l.memory.models.len() <= 5, "{}", l.memory.models.len());
    }
    assert_eq!(l.memory.concepts.len(), 3);
    // Every demo is still held by some model of its concept.
    assert_eq!(
        l.memory.models.iter().map(|m| m.demos.len()).sum::<usize>(),
        demos.len()
    );
    for (meaning, x) in &demos {
        let r = l.recall(x).unwrap();
        assert_eq!(&l.memory.concept(r.concept).unwrap().name, meaning);
    }
}

/// The user-dependent protocol's draw of one group of the $1 study: 16 gestures, `k` demos each.
fn gestures(group: &str, k: usize, seed: u64) -> Vec<crate::data::Demo> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/classes.jsonl");
    let all: Vec<crate::data::Demo> = crate::data::load(&path)
        .unwrap()
        .into_iter()
        .filter(|d| d.id.starts_with(group))
        .collect();
    let refs: Vec<&crate::data::Demo> = all.iter().collect();
    let (train, _) = crate::eval::protocols::user_dependent_split(&refs, k, seed);
    train.into_iter().cloned().collect()
}

#[test]
fn first_guesses_do_not_get_worse_as_more_concepts_are_taught() {
    let demos = gestures("s02/medium/", 5, 11);
    let feats = crate::data::FeatureConfig::default();
    let mut l = Learner::new(LearnerConfig::default(), 11);
    let mut t = OracleTeacher::new();
    let mut seen = std::collections::HashSet::new();
    // (rewarded first guesses, demos of known concepts) in each half of training.
    let mut halves = [(0usize, 0usize); 2];
    for (i, d) in demos.iter().enumerate() {
        t.present(&d.concept);
        let o = l.observe(&feats.extract(d), &mut t).unwrap();
        if !seen.insert(d.concept.clone()) {
            let h = &mut halves[usize::from(i >= demos.len() / 2)];
            h.0 += usize::from(o.first_reinforcement == 1);
            h.1 += 1;
        }
    }
    assert_eq!(seen.len(), 16);
    let rate = |(r, n): (usize, usize)| r as f64 / n as f64;
    assert!(
        rate(halves[1]) >= rate(halves[0]),
        "first-reward rate fell from {:?} to {:?}",
        halves[0],
        halves[1]
    );
}
