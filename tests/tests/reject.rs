//! Rejection end to end: a device taught all concepts of a fold but one, `marionette recall --reject`
//! answers "unknown" (`recognized_as: null`) for most demos of the concept it never saw, as the host's own
//! rejection does on the same memory, and names most of the taught ones.

use marionette_host::data::{self, jsonl, FeatureConfig};
use marionette_host::learner::reject::{self, RejectConfig, Thresholds};
use marionette_host::learner::{Learner, Memory};
use marionette_tests::{ok, recall, recall_json_of, split, start_owned, teach};

#[test]
fn recall_with_reject_answers_unknown_for_a_concept_never_taught() {
    let dir = tempfile::tempdir().unwrap();
    let fold = 0;
    let (train, test) = split(dir.path(), fold);
    let unseen = "circle";
    let taught: Vec<_> = data::load(&train)
        .unwrap()
        .into_iter()
        .filter(|d| d.concept != unseen)
        .collect();
    let train = dir.path().join("taught.jsonl");
    jsonl::save(&train, &taught).unwrap();
    let sim = start_owned(&[] as &[&str]);
    let port = sim.serial().display().to_string();
    let memory = dir.path().join("memory.json");
    ok(
        teach(&port, false, &train, &memory, fold, &[])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "teach",
    );
    let mut c = recall(&port, false, &test);
    c.env("MARIONETTE_KEY", &sim.key)
        .arg("--reject")
        .arg("--memory")
        .arg(&memory);
    let r = recall_json_of(c);
    assert!(
        r["rejection"].as_str().unwrap().contains("quantile"),
        "{}",
        r["rejection"]
    );

    // The host's rejection on the same memory, from its own (f64) scores.
    let learner = Learner {
        memory: Memory::load(&memory).unwrap(),
    };
    let mem = &learner.memory;
    let thresholds = Thresholds::calibrate(mem, &RejectConfig::default());
    let feats = FeatureConfig::default();
    let test_demos = data::load(&test).unwrap();
    let decisions = r["decisions"].as_array().unwrap();
    assert_eq!(decisions.len(), test_demos.len());
    let (mut unseen_n, mut unseen_rejected, mut taught_n, mut taught_rejected) = (0, 0, 0, 0);
    let mut same = 0;
    for (d, got) in test_demos.iter().zip(decisions) {
        assert_eq!(got["id"], d.id.as_str());
        let x = feats.extract(d);
        let host = reject::decide(mem, &thresholds, &learner.score(&x), x.len());
        let host_name = host
            .recognized
            .map(|c| mem.concept(c).unwrap().name.clone());
        let device_name = got["recognized_as"].as_str().map(str::to_string);
        // The device scores in f32: only a demo within a hair of its threshold may go the other way.
        if host_name == device_name {
            same += 1;
        } else {
            assert!(
                host.slack.abs() < 1e-3,
                "{}: host {host:?}, device {got}",
                d.id
            );
        }
        let rejected = got["recognized_as"].is_null();
        assert_eq!(rejected, got["slack"].as_f64().unwrap() < 0.0, "{got}");
        if d.concept == unseen {
            unseen_n += 1;
            unseen_rejected += usize::from(rejected);
        } else {
            taught_n += 1;
            taught_rejected += usize::from(rejected);
        }
    }
    println!(
        "unseen rejected {unseen_rejected} of {unseen_n}, taught {taught_rejected} of {taught_n}; \
         device and host agree on {same} of {}",
        test_demos.len()
    );
    assert!(
        same + 1 >= test_demos.len(),
        "{same} of {}",
        test_demos.len()
    );
    assert!(unseen_n > 0 && taught_n > 0);
    assert_eq!(
        r["rejected"].as_u64().unwrap() as usize,
        unseen_rejected + taught_rejected
    );
    assert!(
        2 * unseen_rejected >= unseen_n && 5 * taught_rejected <= taught_n,
        "unseen rejected {unseen_rejected} of {unseen_n}, taught {taught_rejected} of {taught_n}"
    );
    // A rejected demo counts as not recognised.
    let accuracy = r["accuracy"].as_f64().unwrap();
    assert!(accuracy <= (taught_n - taught_rejected) as f64 / test_demos.len() as f64 + 1e-9);
}
