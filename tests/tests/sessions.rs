//! Teach and recall sessions end to end: the `marionette` binary against the `hil-sim` binary over
//! the serial pseudo-terminal and over the SLCAN pseudo-terminal, on the folds `marionette split` writes.

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use marionette_host::data;
use marionette_host::eval::{self, EvalConfig};
use marionette_host::learner::{Learner, LearnerConfig, Memory};
use marionette_tests::{
    ok, recall, recall_json_of, relational, split, start_owned, teach, OwnedSim,
};

/// `recall --json` signed with the device's key.
fn recall_json(sim: &OwnedSim, port: &str, can: bool, test: &Path) -> serde_json::Value {
    let mut c = recall(port, can, test);
    c.env("MARIONETTE_KEY", &sim.key);
    recall_json_of(c)
}

/// Teach then recall through the device; device recall against host recall and against `eval`'s fold.
fn teach_and_recall(can: bool) {
    let dir = tempfile::tempdir().unwrap();
    let fold = 0;
    let (train, test) = split(dir.path(), fold);
    let sim = start_owned(&[] as &[&str]);
    let port = if can { sim.can() } else { sim.serial() };
    let port = port.display().to_string();
    let memory = dir.path().join("memory.json");
    ok(
        teach(&port, can, &train, &memory, fold, &[])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "teach",
    );
    let r = recall_json(&sim, &port, can, &test);
    let test_demos = data::load(&test).unwrap();
    assert_eq!(r["demos"], test_demos.len());
    let accuracy = r["accuracy"].as_f64().unwrap();
    assert!(r["confusion"]["labels"].is_array() && r["confusion"]["percent"].is_array());

    // Host-side recall with the same memory.
    let learner = Learner {
        memory: Memory::load(&memory).unwrap(),
    };
    // The memory's own perception (the frames it was taught with).
    let feats = learner.memory.features.clone();
    let recognised = r["recognised"].as_array().unwrap();
    let mut same = 0;
    for (d, rec) in test_demos.iter().zip(recognised) {
        assert_eq!(rec[0], d.id.as_str());
        let host = learner
            .recall(&feats.extract(d))
            .map(|x| learner.memory.concept(x.concept).unwrap().name.clone());
        same += usize::from(host.as_deref() == rec[1].as_str());
    }
    let agreement = same as f64 / test_demos.len() as f64;
    assert!(
        agreement >= 0.99,
        "device and host recall agree on {same} of {}",
        test_demos.len()
    );

    // eval's accuracy on the same fold.
    let cfg = EvalConfig {
        folds: 5,
        seed: 1,
        learner: LearnerConfig::default(),
        features: feats,
        orders: 1,
        teacher_error: None,
        baselines: false,
        threads: 1,
        unseen_concepts: 0,
    };
    let demos = data::load(&relational()).unwrap();
    let fr = eval::run_fold(
        &demos,
        &cfg,
        fold,
        0,
        0.0,
        &marionette_host::progress::Quiet,
    )
    .unwrap();
    assert!(
        (accuracy - fr.accuracy).abs() <= 0.02,
        "device recall {accuracy} vs eval's fold {}",
        fr.accuracy
    );
    eprintln!(
        "{}: device {accuracy}, eval {}, agreement {agreement}",
        if can { "CAN" } else { "serial" },
        fr.accuracy
    );

    // Corrupt, through the protocol, every model of the concept the device named most often: each is
    // moved far from every gesture, so each demo it named must now be named otherwise.
    let mut named: std::collections::BTreeMap<&str, usize> = Default::default();
    for rec in recognised {
        if let Some(name) = rec[1].as_str() {
            *named.entry(name).or_default() += 1;
        }
    }
    let (victim_name, victim_count) = named.into_iter().max_by_key(|&(_, c)| c).unwrap();
    let mut mem = learner.memory.clone();
    let victim = mem
        .concepts
        .iter()
        .find(|c| c.name == victim_name)
        .unwrap()
        .id;
    for m in mem.models.iter_mut().filter(|m| m.concept == victim) {
        let h = &m.hmm;
        let states = h
            .states()
            .iter()
            .map(|_| {
                marionette_host::hmm::Gaussian::new(vec![1e4, 1e4], nalgebra_identity(1.0)).unwrap()
            })
            .collect();
        m.hmm = marionette_host::hmm::GaussianHmm::new(
            h.start().to_vec(),
            h.trans().to_vec(),
            states,
            h.occupancy().to_vec(),
        )
        .unwrap();
    }
    let corrupt_path = dir.path().join("corrupt.json");
    mem.save(&corrupt_path).unwrap();
    let mut c = sim.marionette();
    c.args(["push", "--timeout-ms", "2000", "--port", &port])
        .arg("--memory")
        .arg(&corrupt_path);
    if can {
        c.arg("--can");
    }
    ok(c.output().unwrap(), "push corrupted");
    let r2 = recall_json(&sim, &port, can, &test);
    let changed = recognised
        .iter()
        .zip(r2["recognised"].as_array().unwrap())
        .filter(|(a, b)| a[1] != b[1])
        .count();
    assert!(
        changed >= victim_count,
        "corrupting the models of {victim_name} on the device changed {changed} of the {victim_count} \
         guesses it named: the device's scores are not used"
    );
    drop(sim);
}

fn nalgebra_identity(v: f64) -> marionette_host::hmm::CovMatrix {
    marionette_host::hmm::CovMatrix::identity(2, 2) * v
}

#[test]
fn teach_then_recall_over_the_serial_pty() {
    teach_and_recall(false);
}

#[test]
fn teach_then_recall_over_slcan() {
    teach_and_recall(true);
}

/// A teach session killed (SIGKILL) at a random demo and resumed ends with the memory of an uninterrupted one.
#[test]
fn a_killed_teach_session_resumes_to_the_same_memory() {
    let dir = tempfile::tempdir().unwrap();
    let (train, _) = split(dir.path(), 1);
    let sim = start_owned(&[] as &[&str]);
    let port = sim.serial().display().to_string();
    let whole = dir.path().join("whole.json");
    ok(
        teach(&port, false, &train, &whole, 1, &[])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "uninterrupted teach",
    );

    // Kill at a demo drawn from the clock (logged, so a failure can be replayed by hand).
    let cut = 10
        + (std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos() as usize
            % 140);
    eprintln!("killing the session after {cut} learned demos");
    let killed = dir.path().join("killed.json");
    let journal = dir.path().join("killed.json.journal");
    let mut child = teach(&port, false, &train, &killed, 1, &[])
        .env("MARIONETTE_KEY", &sim.key)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let learned = std::fs::read_to_string(&journal)
            .map(|t| t.matches("\"event\":\"learned\"").count())
            .unwrap_or(0);
        if learned >= cut {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the session ended before demo {cut}"
        );
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the session is too slow"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = Memory::load(&killed).unwrap().demos_seen;
    assert!(before < 160, "killed before the end");
    ok(
        teach(&port, false, &train, &killed, 1, &["--resume"])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "resumed teach",
    );
    assert_eq!(
        Memory::load(&killed).unwrap(),
        Memory::load(&whole).unwrap(),
        "resumed at {before}"
    );
    drop(sim);
}
