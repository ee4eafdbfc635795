//! Rejection end to end: a device taught with `teach --reject` all concepts of a fold but one answers
//! "unknown" on its own (`recognized: None`, empty `best_name`, in its `Ranking` and in every early `Guess`)
//! for most demos of the concept it never saw, exactly where the host's rejection (`learner::reject`) on
//! the same memory does, and names most of the taught ones. `marionette recall` reports the device's own
//! answers; `recall --reject --memory` decides on the device's scores and checks that the device agrees.

use marionette_host::data::{self, jsonl};
use marionette_host::hmm::Sequence;
use marionette_host::learner::reject::{self, Thresholds};
use marionette_host::learner::{Learner, Memory};
use marionette_host::teach::{Entry, Journal};
use marionette_link::{self as link, ClientConfig, Signer};
use marionette_tests::{marionette, ok, recall, recall_json_of, split, start_owned, teach};

/// How far the device's f32 per-frame score of a prefix of `frames` frames may be from the host's f64 one:
/// the device/host agreement test's 1e-3 relative or 1e-2 absolute on the log-likelihood.
fn tolerance(per_frame: f64, frames: usize) -> f64 {
    1e-3 * per_frame.abs() + 1e-2 / frames.max(1) as f64
}

/// The host's decision on the first `k` frames of `x`, and whether a device scoring in f32 could decide
/// otherwise (the best concept's score within [`tolerance`] of its threshold or of the runner-up's).
fn host_decision(
    learner: &Learner,
    th: &Thresholds,
    x: &Sequence,
    k: usize,
) -> (reject::Decision, bool) {
    let frames: Vec<&[f64]> = x.frames().take(k).collect();
    let prefix = Sequence::from_frames(&frames).unwrap();
    let scores = learner.score(&prefix);
    let d = reject::decide(&learner.memory, th, &scores, k);
    let best = d.best.map_or(0.0, |(_, m)| {
        let ll = scores.iter().find(|s| s.0 == m).unwrap().1;
        reject::per_frame(ll, k)
    });
    let tol = tolerance(best, k);
    (d, d.slack.abs() < tol || d.margin.abs() < tol)
}

#[test]
fn a_device_taught_with_reject_answers_unknown_for_a_concept_never_taught_as_the_host_does() {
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
        teach(&port, false, &train, &memory, fold, &["--reject"])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "teach",
    );
    let learner = Learner {
        memory: Memory::load(&memory).unwrap(),
    };
    let mem = &learner.memory;
    assert!(mem.reject.is_some(), "teach --reject records it");
    let th = Thresholds::of_memory(mem);
    assert!(!th.per_concept.is_empty());

    // The device's own answers.
    let mut c = recall(&port, false, &test);
    c.env("MARIONETTE_KEY", &sim.key);
    let own = recall_json_of(c);
    assert!(own["rejection"].is_null(), "{}", own["rejection"]);
    // The host deciding on the device's scores: it checks the device's answer on every demo (the command
    // fails otherwise) and gives the same report.
    let mut c = recall(&port, false, &test);
    c.env("MARIONETTE_KEY", &sim.key)
        .arg("--reject")
        .arg("--memory")
        .arg(&memory);
    let checked = recall_json_of(c);
    assert!(checked["rejection"].as_str().unwrap().contains("quantile"));
    assert_eq!(own["recognised"], checked["recognised"]);
    assert_eq!(own["rejected"], checked["rejected"]);

    // The memory's own perception (the frames it was taught with).
    let feats = mem.features.clone();
    let test_demos = data::load(&test).unwrap();
    let (own_d, checked_d) = (
        own["decisions"].as_array().unwrap(),
        checked["decisions"].as_array().unwrap(),
    );
    assert_eq!(own_d.len(), test_demos.len());
    let name = |c: Option<u32>| c.map(|c| mem.concept(c).unwrap().name.clone());

    // Every test demo streamed with a guess after every frame: the device's early guesses (ll/T of the
    // frames so far against the threshold), its final ranking and `recall`'s report agree with the host.
    let signer = Signer::from_key_file(&sim.key).unwrap();
    let mut client = link::open_with(&port, false, ClientConfig::default(), Some(signer)).unwrap();
    let (mut unseen_n, mut unseen_rejected, mut taught_n, mut taught_rejected) = (0, 0, 0, 0);
    let (mut prefixes, mut close_calls) = (0, 0);
    for ((d, o), h) in test_demos.iter().zip(own_d).zip(checked_d) {
        assert_eq!(o["id"], d.id.as_str());
        let x = feats.extract(d);
        let frames: Vec<Vec<f32>> = x
            .frames()
            .map(|f| f.iter().map(|&v| v as f32).collect())
            .collect();
        client.demo_begin(x.dim(), 1).unwrap();
        let mut last = None;
        for (k, f) in frames.iter().enumerate() {
            let g = client
                .demo_frame(f, true)
                .unwrap()
                .unwrap_or_else(|| panic!("{}: no guess after frame {}", d.id, k + 1));
            assert_eq!(g.frames as usize, k + 1);
            // The name follows the decision: empty when rejected.
            assert_eq!(g.name.is_empty(), g.recognized.is_none(), "{g:?}");
            let k = k + 1;
            if k % 4 == 0 || k == frames.len() {
                let (host, close) = host_decision(&learner, &th, &x, k);
                prefixes += 1;
                if host.recognized.map(|c| c as u16) != g.recognized {
                    assert!(close, "{} at frame {k}: host {host:?}, device {g:?}", d.id);
                    close_calls += 1;
                } else if let Some(c) = host.recognized {
                    assert_eq!(g.name.as_str(), name(Some(c)).unwrap());
                }
            }
            last = Some(g);
        }
        let ranking = client.demo_end().unwrap();
        assert_eq!(ranking.frames as usize, frames.len());
        let last = last.unwrap();
        // The guess at the last frame is the ranking's decision.
        assert_eq!(
            (last.recognized, last.name.as_str(), last.margin.to_bits()),
            (
                ranking.recognized,
                ranking.best_name.as_str(),
                ranking.margin.to_bits()
            ),
            "{}",
            d.id
        );
        // `recall` reports what the device answered, with its best_name.
        let device_name = ranking
            .recognized
            .map(|_| ranking.best_name.to_string())
            .filter(|n| !n.is_empty());
        assert_eq!(o["recognized_as"].as_str(), device_name.as_deref(), "{o}");
        assert_eq!(o["best"].as_str().unwrap(), ranking.best_name.as_str());
        assert_eq!(h["recognized_as"], o["recognized_as"], "{h}");
        // The host's decision on the device's own scores is the device's, bit for bit.
        let scores: Vec<(u32, f64)> = ranking
            .scores
            .iter()
            .map(|s| (u32::from(s.model_id), f64::from(s.log_likelihood)))
            .collect();
        let on_device_scores = reject::decide(mem, &th, &scores, frames.len());
        assert_eq!(
            on_device_scores.recognized.map(|c| c as u16),
            ranking.recognized
        );
        let rejected = ranking.recognized.is_none();
        assert_eq!(rejected, h["slack"].as_f64().unwrap() < 0.0, "{h}");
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
         {prefixes} prefixes compared, {close_calls} decided otherwise within f32 rounding"
    );
    assert!(unseen_n > 0 && taught_n > 0);
    assert!(100 * close_calls <= prefixes, "{close_calls} of {prefixes}");
    assert_eq!(
        own["rejected"].as_u64().unwrap() as usize,
        unseen_rejected + taught_rejected
    );
    assert!(
        2 * unseen_rejected >= unseen_n && 5 * taught_rejected <= taught_n,
        "unseen rejected {unseen_rejected} of {unseen_n}, taught {taught_rejected} of {taught_n}"
    );
    // A rejected demo counts as not recognised.
    let accuracy = own["accuracy"].as_f64().unwrap();
    assert!(accuracy <= (taught_n - taught_rejected) as f64 / test_demos.len() as f64 + 1e-9);
}

/// The entries of `journal`'s last session.
fn last_session(journal: &std::path::Path) -> Vec<Entry> {
    let all = Journal::read(journal).unwrap();
    let start = all
        .iter()
        .rposition(|e| matches!(e, Entry::Session { .. }))
        .unwrap();
    all[start..].to_vec()
}

/// Punishments of demo `k` in `entries`.
fn punished(entries: &[Entry], k: usize) -> usize {
    entries
        .iter()
        .filter(|e| matches!(e, Entry::Judgment { demo, reward: false, .. } if *demo == k))
        .count()
}

/// `teach --reject` through hil-sim: when the device rejects a demo, the teacher is asked first whether it
/// is a new concept; a new concept so made costs no punishment, a known concept said not to be new is
/// guessed and rewarded. A session killed after the answer was journaled resumes without asking again:
/// the resumed teacher (a terminal whose only line is the concept's name) is never asked the question.
#[test]
fn teach_with_reject_asks_if_a_rejected_demo_is_new_and_a_resume_replays_the_answer() {
    let dir = tempfile::tempdir().unwrap();
    let fold = 0;
    let (train, _) = split(dir.path(), fold);
    let unseen = "circle";
    let all = data::load(&train).unwrap();
    let taught: Vec<_> = all
        .iter()
        .filter(|d| d.concept != unseen)
        .cloned()
        .collect();
    let first = dir.path().join("taught.jsonl");
    jsonl::save(&first, &taught).unwrap();
    let sim = start_owned(&[] as &[&str]);
    let port = sim.serial().display().to_string();
    let memory = dir.path().join("memory.json");
    let journal = Journal::path_for(&memory);
    let out = ok(
        teach(&port, false, &first, &memory, fold, &["--reject"])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "teach",
    );
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    let entries = last_session(&journal);
    let asked: Vec<(usize, bool)> = entries.iter().filter_map(Entry::unknown).collect();
    let new_ones: Vec<usize> = asked.iter().filter(|a| a.1).map(|a| a.0).collect();
    // Concepts made after the question (the oracle says new only of a meaning it does not know) cost no
    // punishment; a new concept's first demo the device did not reject is searched as before.
    let before = Memory::load(&memory).unwrap();
    let named: Vec<usize> = entries
        .iter()
        .filter_map(|e| match e {
            Entry::Name { demo, .. } => Some(*demo),
            _ => None,
        })
        .collect();
    assert_eq!(named.len(), before.concepts.len());
    assert!(new_ones.iter().all(|k| named.contains(k)), "{asked:?}");
    assert!(2 * new_ones.len() >= named.len() - 1, "{asked:?}");
    for &k in &new_ones {
        assert_eq!(punished(&entries, k), 0, "demo {k}");
    }
    // A taught concept's demo the device rejected, said not to be new, is guessed and rewarded.
    for &(k, new) in asked.iter().filter(|a| !a.1) {
        let rewarded = entries
            .iter()
            .any(|e| matches!(e, Entry::Judgment { demo, reward: true, .. } if *demo == k));
        assert!(rewarded && !new, "demo {k}");
    }
    let total: usize = (0..taught.len()).map(|k| punished(&entries, k)).sum();
    assert!(
        said.contains(&format!("{total} punishments"))
            && said.contains(&format!(
                "asked \"a new concept?\" {} times (yes {})",
                asked.len(),
                new_ones.len()
            )),
        "{said}"
    );

    // A demo of the unseen concept the host (deciding as the device does) rejects.
    let learner = Learner {
        memory: before.clone(),
    };
    let th = Thresholds::of_memory(&before);
    let feats = before.features.clone();
    let circle = all
        .iter()
        .filter(|d| d.concept == unseen)
        .find(|d| {
            let x = feats.extract(d);
            reject::decide(&before, &th, &learner.score(&x), x.len()).slack < -0.05
        })
        .expect("a circle the memory rejects")
        .clone();
    let second = dir.path().join("circle.jsonl");
    jsonl::save(&second, std::slice::from_ref(&circle)).unwrap();
    let saved = std::fs::read(&memory).unwrap();
    let journal_before = std::fs::read(&journal).unwrap();
    let out = ok(
        teach(&port, false, &second, &memory, fold, &[])
            .env("MARIONETTE_KEY", &sim.key)
            .output()
            .unwrap(),
        "teach the circle",
    );
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .contains("0 punishments; asked \"a new concept?\" 1 times (yes 1)"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let whole = Memory::load(&memory).unwrap();
    assert_eq!(whole.concepts.len(), before.concepts.len() + 1);
    let entries = last_session(&journal);
    assert!(
        matches!(
            entries.as_slice(),
            [
                Entry::Session { .. },
                Entry::Scores { .. },
                Entry::Unknown { demo: 0, new: true },
                Entry::Name { .. },
                ..,
                Entry::Learned { demo: 0 }
            ]
        ),
        "{entries:?}"
    );

    // The kill: after the answer was journaled, before the name. The memory is the one before the demo.
    std::fs::write(&memory, &saved).unwrap();
    let mut cut = journal_before.clone();
    let kept = Journal::read(&journal).unwrap();
    let answered = kept
        .iter()
        .rposition(|e| matches!(e, Entry::Unknown { .. }))
        .unwrap();
    for e in &kept[Journal::parse(&journal, &journal_before).unwrap().len()..=answered] {
        cut.extend(serde_json::to_vec(e).unwrap());
        cut.push(b'\n');
    }
    std::fs::write(&journal, &cut).unwrap();
    let mut resume = marionette();
    resume
        .args([
            "teach",
            "--port",
            &port,
            "--teacher",
            "terminal",
            "--resume",
        ])
        .args(["--timeout-ms", "2000"])
        .arg("--data")
        .arg(&second)
        .arg("--memory")
        .arg(&memory)
        .env("MARIONETTE_KEY", &sim.key)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut child = resume.spawn().unwrap();
    // Asked the question instead of replaying it, the terminal would take this line for no answer and
    // then punish every guess (end of input) and name the concept by its default.
    std::io::Write::write_all(
        &mut child.stdin.take().unwrap(),
        format!("{unseen}\n").as_bytes(),
    )
    .unwrap();
    let out = ok(child.wait_with_output().unwrap(), "teach --resume");
    let asked = String::from_utf8_lossy(&out.stderr);
    assert!(!asked.contains("Is it a new concept?"), "{asked}");
    assert_eq!(Memory::load(&memory).unwrap(), whole);
    let entries = last_session(&journal);
    assert_eq!(punished(&entries, 0), 0);
    assert_eq!(
        entries
            .iter()
            .filter(|e| matches!(e, Entry::Unknown { .. }))
            .count(),
        1,
        "{entries:?}"
    );
    println!(
        "teach --reject of {} demos: asked {} times, {} of {} new concepts with no punishment, {total} punishments; \
         the unseen circle: asked once, new, 0 punishments, replayed on resume",
        taught.len(),
        asked_count(&said),
        new_ones.len(),
        named.len()
    );
}

/// The question count `teach` printed.
fn asked_count(said: &str) -> String {
    said.split("asked \"a new concept?\" ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap_or("0")
        .to_string()
}
