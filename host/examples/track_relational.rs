//! The full figures of the README's Vision section: renders every demo of `data/dollar1/relational.jsonl`
//! over clutter (in memory), tracks it, and prints the tracked paths' RMS error against the truth and the
//! learner's cross-validated accuracy on the tracked and on the original trajectories.
//!
//! `cargo run --release -p marionette-host --example track_relational [-- SEED [THREADS]]`

use std::path::Path;

use marionette_host::data;
use marionette_host::eval::{self, EvalConfig};
use marionette_host::progress::Quiet;
use marionette_host::vision::check;
use marionette_host::vision::render::RenderConfig;
use marionette_host::vision::track::TrackerConfig;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let threads: usize = args.get(2).map_or(Ok(2), |s| s.parse())?;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    let mut demos = data::load(&path)?;
    if let Ok(ids) = std::env::var("ONLY") {
        let keep: Vec<usize> = ids.split(',').map(|v| v.parse().unwrap()).collect();
        demos = keep.iter().map(|&i| demos[i].clone()).collect();
    }
    let mut tc = TrackerConfig::default();
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().unwrap());
    if let Some(v) = env("Q") {
        tc.kalman.q = v;
    }
    if let Some(v) = env("R") {
        tc.kalman.r = v;
    }
    if let Some(v) = env("GATE") {
        tc.gate = v;
    }
    if let Some(v) = env("COAST") {
        tc.max_coast = v as usize;
    }
    let started = std::time::Instant::now();
    let trials = check::render_and_track_all(&demos, &RenderConfig::default(), &tc, seed, threads)?;
    let frames: usize = trials.iter().map(|t| t.track.points.len()).sum();
    let track_s: f64 = trials.iter().map(|t| t.track_seconds).sum();
    let mut per: Vec<f64> = trials.iter().map(|t| t.rms).collect();
    per.sort_by(f64::total_cmp);
    let diag = (640.0f64 * 640.0 + 480.0 * 480.0).sqrt();
    let pooled = check::pooled_rms(&trials);
    println!(
        "{} videos, {frames} frames, rendered and tracked in {:.1} s on {threads} threads; tracking alone {:.0} frames/s per core",
        trials.len(),
        started.elapsed().as_secs_f64(),
        frames as f64 / track_s
    );
    println!(
        "RMS error: pooled {pooled:.2} px ({:.2} % of the diagonal), median video {:.2} px, worst video {:.2} px ({:.2} %)",
        100.0 * pooled / diag,
        per[per.len() / 2],
        per[per.len() - 1],
        100.0 * per[per.len() - 1] / diag
    );
    let mut worst: Vec<usize> = (0..trials.len()).collect();
    worst.sort_by(|&a, &b| trials[b].rms.total_cmp(&trials[a].rms));
    for &i in worst
        .iter()
        .take(std::env::var("WORST").map_or(0, |v| v.parse().unwrap_or(0)))
    {
        let t = &trials[i];
        let seen = t.track.points.iter().filter(|p| p.detected).count();
        println!(
            "  worst: #{i} {} rms {:.1} px, {} restarts, detected {seen}/{}",
            demos[i].id,
            t.rms,
            t.track.restarts,
            t.track.points.len()
        );
    }
    if std::env::var("NOEVAL").is_ok() {
        return Ok(());
    }
    let tracked: Vec<data::Demo> = trials.iter().zip(&demos).map(|(t, d)| t.demo(d)).collect();
    let cfg = EvalConfig {
        folds: 5,
        seed,
        learner: Default::default(),
        features: Default::default(),
        orders: 1,
        teacher_error: None,
        baselines: false,
        threads,
        unseen_concepts: 0,
    };
    let orig = eval::evaluate("relational.jsonl", &demos, &cfg, &Quiet)?;
    let trk = eval::evaluate("relational.jsonl tracked", &tracked, &cfg, &Quiet)?;
    // The true paths at the video's frame times: what sampling and scaling alone change.
    let truths: Vec<data::Demo> = trials
        .iter()
        .zip(&demos)
        .map(|(t, d)| t.truth.demo(&d.id, &d.label, &d.concept))
        .collect();
    let tru = eval::evaluate("relational.jsonl truth", &truths, &cfg, &Quiet)?;
    println!(
        "accuracy on the true paths at 30 frames/s: {:.2} %",
        100.0 * tru.accuracy.mean
    );
    println!(
        "cross-validated accuracy (5 folds, seed {seed}): original {:.2} %, tracked {:.2} % (difference {:+.2} points)",
        100.0 * orig.accuracy.mean,
        100.0 * trk.accuracy.mean,
        100.0 * (trk.accuracy.mean - orig.accuracy.mean)
    );
    Ok(())
}
