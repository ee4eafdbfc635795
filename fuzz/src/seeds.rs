//! Seeds made by the real writers, so that they follow the current formats: tables, device scripts that
//! upload them, framed messages, a small learned memory and its journal lines. The committed corpus in
//! `fuzz/corpus/` holds the rest (hand-written edge cases and the crashes found).

use marionette_host::data::{Demo, FeatureConfig, Point};
use marionette_host::hmm::HmmConfig;
use marionette_host::learner::{Learner, LearnerConfig, OracleTeacher};
use marionette_host::teach::journal::Entry;
use marionette_protocol::host::encode_request;
use marionette_protocol::{Hello, Request, TableKind, PROTOCOL_VERSION};

use crate::tables::{sample_model_table, sample_motor_table};

/// `(target, file name, bytes)` of every generated seed.
pub fn generated() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out = Vec::new();
    for seed in 1..=2u8 {
        out.push((
            "table",
            format!("models-{seed}"),
            tagged(0, &sample_model_table(seed)),
        ));
        out.push((
            "table",
            format!("motor-{seed}"),
            tagged(1, &sample_motor_table(seed)),
        ));
    }
    let hello = Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    });
    let status = Request::TableStatus(TableKind::Models);
    for (name, r) in [("hello", &hello), ("status", &status)] {
        let body = postcard::to_allocvec(r).expect("requests encode");
        out.push(("frame", format!("body-{name}"), tagged(1, &body)));
        let frame = encode_request(3, r).expect("requests fit a frame");
        out.push(("frame", format!("stream-{name}"), tagged(0, &frame)));
    }
    out.push((
        "device",
        "upload-reboot-demo-play".into(),
        device_script(&hello),
    ));
    out.push(("device", "cut-uploads".into(), cut_script()));
    // A program played once from RAM, in one piece (its body fits the script's 63-byte request).
    let once = Request::PlayOnce(marionette_protocol::once::PlayOnce {
        total: 2,
        first: 0,
        keyframes: heapless::Vec::from_slice(&[
            marionette_protocol::once::OnceKeyframe {
                pulses_us: [1500; 8],
                ms: 100,
            },
            marionette_protocol::once::OnceKeyframe {
                pulses_us: [1800; 8],
                ms: 0,
            },
        ])
        .expect("two keyframes fit a piece"),
    });
    out.push(("device", "play-once".into(), device_script(&once)));
    let mem = small_memory();
    let value = serde_json::to_vec(&mem).expect("a memory serialises");
    out.push(("memory", "learned-json".into(), tagged(1, &value)));
    let file = marionette_host::learner::Memory::file_bytes(
        &serde_json::to_value(&mem).expect("a memory serialises"),
    );
    out.push(("memory", "learned-file".into(), tagged(0, &file)));
    out.push(("journal", "session".into(), journal_lines()));
    out
}

fn tagged(first: u8, rest: &[u8]) -> Vec<u8> {
    let mut v = vec![first];
    v.extend_from_slice(rest);
    v
}

/// Upload both kinds, reboot, a demo, noise, a request, playback.
fn device_script(request: &Request) -> Vec<u8> {
    let mut s = vec![0, 0, 0, 0, 2, 0, 1, 0, 0, 4, 2, 9, 5, 1, 20];
    s.extend_from_slice(&[2, 6, 0]);
    s.extend_from_slice(&[0x00, 0x4D, 0x01, 0x07, 0x00, 0x00]);
    let body = postcard::to_allocvec(request).expect("requests encode");
    s.extend_from_slice(&[3, body.len() as u8, 0]);
    s.extend_from_slice(&body);
    s.extend_from_slice(&[0, 1, 0, 1, 0, 0]);
    s
}

/// Uploads with power cut after 0, 1, 2, 5 and 9 writes, between clean ones.
fn cut_script() -> Vec<u8> {
    let mut s = vec![0, 0, 0];
    for (k, cut) in [0u8, 1, 2, 5, 9].iter().enumerate() {
        s.extend_from_slice(&[0, (k % 4) as u8, 0x80 | cut, 1, 0, 0]);
    }
    s.extend_from_slice(&[0, 1, 1]);
    s
}

fn stroke(id: &str, concept: &str, dx: f64, dy: f64, wobble: f64) -> Demo {
    let points = (0..24)
        .map(|i| Point {
            x: 100.0 + i as f64 * dx + (i as f64 * 1.7).sin() * wobble,
            y: 100.0 + i as f64 * dy + (i as f64 * 2.3).cos() * wobble,
            t_ms: Some(i as f64 * 16.0),
        })
        .collect();
    Demo {
        id: id.into(),
        subject: None,
        label: concept.into(),
        concept: concept.into(),
        points,
    }
}

/// A memory taught five strokes of two concepts (enough for an exemplar and a prototype).
fn small_memory() -> marionette_host::learner::Memory {
    let config = LearnerConfig {
        hmm: HmmConfig {
            n_states: 3,
            ..HmmConfig::default()
        },
        ..LearnerConfig::default()
    };
    let mut learner = Learner::new(config, 1);
    let mut teacher = OracleTeacher::new();
    let feats = FeatureConfig::default();
    let demos = [
        stroke("r1", "right", 3.0, 0.0, 0.5),
        stroke("d1", "down", 0.0, 3.0, 0.5),
        stroke("r2", "right", 3.1, 0.1, 0.6),
        stroke("r3", "right", 2.9, -0.1, 0.4),
        stroke("r4", "right", 3.0, 0.05, 0.7),
    ];
    for d in &demos {
        teacher.present(&d.concept);
        learner
            .observe(&feats.extract(d), &mut teacher)
            .expect("synthetic strokes learn");
    }
    learner.memory
}

fn journal_lines() -> Vec<u8> {
    let entries = [
        Entry::Session {
            data: "d.jsonl".into(),
            demos: 3,
            start_seen: 0,
        },
        Entry::Scores {
            demo: 0,
            id: "a".into(),
            scores: vec![(1, -12.5)],
        },
        Entry::Judgment {
            demo: 0,
            concept: 1,
            reward: false,
        },
        Entry::Name {
            demo: 0,
            concept: 2,
            name: "häkchen".into(),
        },
        Entry::Learned { demo: 0 },
    ];
    let mut out = Vec::new();
    for e in &entries {
        out.extend(serde_json::to_vec(e).expect("entries serialise"));
        out.push(b'\n');
    }
    // Cut inside the last line, as a kill during a write leaves it.
    out.truncate(out.len() - 5);
    out
}
