//! Few demonstrations end to end: one run of the user-dependent protocol at k = 9 (one subject and speed
//! of `classes.jsonl`, 9 demos of each of its 16 gestures, drawn as `eval --protocol user-dependent` draws
//! them) taught to `hil-sim` over the serial pty. The device must then recognise every test demo as the
//! host's recall does on the memory it was taught — the whole demo (`recall --json`, the ranking's
//! `best_name`) and every early `Guess` while the demo streams — under the memory's own rule (all models,
//! prototypes and exemplars alike), which travels to the device in the model table.

use marionette_host::data::{self, jsonl, Demo};
use marionette_host::eval::protocols;
use marionette_host::hmm::Sequence;
use marionette_host::learner::{Learner, Memory, ModelKind, Rules};
use marionette_host::tables;
use marionette_link::{ClientConfig, Signer};
use marionette_tests::{ok, recall, recall_json_of, repo_root, start_owned};

/// The protocol's draw: group 0 in name order, k = 9, repeat 0, seed 1.
const K: usize = 9;

/// Host recall of `x` under the memory's rules: the concept's name and the margin over the runner-up concept.
fn host_answer(learner: &Learner, x: &Sequence) -> (String, f64) {
    let r = learner.recall(x).expect("a taught memory recalls");
    let name = learner.memory.concept(r.concept).unwrap().name.clone();
    (name, r.margin)
}

/// What the paper's rule (the best prototype once any exists) would name: the test must be able to tell
/// the rules apart.
fn paper_answer(learner: &Learner, x: &Sequence) -> String {
    let mem = &learner.memory;
    let scores = learner.score(x);
    let has_prototype = mem.models.iter().any(|m| m.kind == ModelKind::Prototype);
    let (id, _) = scores
        .iter()
        .filter(|(id, _)| !has_prototype || mem.model(*id).unwrap().kind == ModelKind::Prototype)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let concept = mem.model(*id).unwrap().concept;
    mem.concept(concept).unwrap().name.clone()
}

/// The device scores in f32: only a near tie (in the host's f64 scores) may go the other way.
fn near_tie(margin: f64, ll: f64) -> bool {
    margin.abs() <= 1e-3 + 1e-5 * ll.abs()
}

fn frames_f32(x: &Sequence) -> Vec<Vec<f32>> {
    x.frames()
        .map(|f| f.iter().map(|&v| v as f32).collect())
        .collect()
}

#[test]
fn device_and_host_recall_agree_on_every_test_demo_at_k_9() {
    let demos = data::load(&repo_root().join("data/dollar1/classes.jsonl")).unwrap();
    let groups = protocols::groups(&demos, false).unwrap();
    let (group_name, group) = groups.iter().next().unwrap();
    let (train, test, learner_seed) = protocols::user_dependent_draw(group, 1, K, 0, 0);
    assert_eq!(train.len(), 16 * K, "{group_name}: 16 gestures, {K} each");
    assert_eq!(test.len(), 16);

    let dir = tempfile::tempdir().unwrap();
    let save = |name: &str, ds: &[&Demo]| {
        let path = dir.path().join(name);
        jsonl::save(&path, &ds.iter().map(|&d| d.clone()).collect::<Vec<_>>()).unwrap();
        path
    };
    let (train_path, test_path) = (save("train.jsonl", &train), save("test.jsonl", &test));
    let memory_path = dir.path().join("memory.json");

    let sim = start_owned(&[] as &[&str]);
    let port = sim.serial().display().to_string();
    ok(
        sim.marionette()
            .args(["teach", "--port", &port, "--teacher", "oracle"])
            .args(["--timeout-ms", "2000", "--seed", &learner_seed.to_string()])
            .arg("--data")
            .arg(&train_path)
            .arg("--memory")
            .arg(&memory_path)
            .output()
            .unwrap(),
        "teach",
    );
    let learner = Learner {
        memory: Memory::load(&memory_path).unwrap(),
    };
    let mem = &learner.memory;
    assert_eq!(mem.config.rules, Rules::AllModels, "the default rules");
    assert!(
        mem.models.len() <= 64 && mem.ltm_size() > 0 && mem.wm_size() > 0,
        "k = {K}: a memory of prototypes and exemplars within the device's 64 models (WM {}, LTM {})",
        mem.wm_size(),
        mem.ltm_size()
    );

    // The whole demo: `marionette recall --json` (the device's own best_name).
    let mut c = recall(&port, false, &test_path);
    c.env("MARIONETTE_KEY", &sim.key);
    let r = recall_json_of(c);
    let recognised = r["recognised"].as_array().unwrap();
    assert_eq!(recognised.len(), test.len());
    // The memory's own perception (the frames it was taught with).
    let feats = mem.features.clone();
    let mut rules_differ = 0;
    let mut ties = 0;
    for (d, got) in test.iter().zip(recognised) {
        assert_eq!(got[0], d.id.as_str());
        let x = feats.extract(d);
        let (host, margin) = host_answer(&learner, &x);
        let ll = learner.recall(&x).unwrap().log_likelihood;
        if got[1] != host.as_str() {
            assert!(
                near_tie(margin, ll),
                "{}: device recalls {}, host {host} (margin {margin})",
                d.id,
                got[1]
            );
            ties += 1;
        }
        rules_differ += usize::from(paper_answer(&learner, &x) != host);
    }

    // Every early guess while each test demo streams: the host's recall of the frames seen so far.
    let every = 4;
    let signer = Signer::from_key_file(&sim.key).unwrap();
    let mut client = marionette_link::open_with(
        &port,
        false,
        ClientConfig {
            timeout: std::time::Duration::from_millis(2000),
            tries: 4,
        },
        Some(signer),
    )
    .unwrap();
    let mut guesses = 0;
    for d in &test {
        let x = feats.extract(d);
        let frames = frames_f32(&x);
        client.demo_begin(x.dim(), every as u16).unwrap();
        for (i, f) in frames.iter().enumerate() {
            let due = (i + 1) % every == 0;
            let Some(g) = client.demo_frame(f, due).unwrap() else {
                assert!(!due, "{}: no guess after {} frames", d.id, i + 1);
                continue;
            };
            assert_eq!(g.frames as usize, i + 1);
            let seen = Sequence::from_frames(&x.frames().take(i + 1).collect::<Vec<_>>()).unwrap();
            let (host, margin) = host_answer(&learner, &seen);
            let ll = learner.recall(&seen).unwrap().log_likelihood;
            let model = mem
                .model(g.score.model_id.into())
                .expect("a model of the memory");
            assert_eq!(
                g.recognized,
                Some(model.concept as u16),
                "no rejection in the table"
            );
            let device = mem.concept(model.concept).unwrap().name.clone();
            assert_eq!(
                g.name.as_str(),
                tables::short_name(&device),
                "{}: the guess's name",
                d.id
            );
            if device != host {
                assert!(
                    near_tie(margin, ll),
                    "{} after {} frames: device guesses {device}, host {host} (margin {margin})",
                    d.id,
                    i + 1
                );
                ties += 1;
            }
            rules_differ += usize::from(paper_answer(&learner, &seen) != host);
            guesses += 1;
        }
        let ranking = client.demo_end().unwrap();
        assert_eq!(ranking.frames as usize, frames.len());
        assert_eq!(
            ranking.scores.len(),
            mem.models.len(),
            "every model of the memory is on the device"
        );
    }
    eprintln!(
        "{group_name}, k = {K}: {} test demos and {guesses} early guesses, device = host on all but {ties} \
         near ties; the paper's rule would answer otherwise {rules_differ} times (WM {}, LTM {})",
        test.len(),
        mem.wm_size(),
        mem.ltm_size()
    );
    assert!(guesses >= test.len() * 5, "{guesses} guesses");
    assert!(
        rules_differ > 0,
        "no demo or guess where the rules differ: this run cannot tell whether the device follows the rule"
    );
    drop(client);
    drop(sim);
}
