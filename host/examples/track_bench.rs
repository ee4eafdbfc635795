//! Tracking speed on one core: renders 640x480, 30 fps cluttered video of a few demos into memory, then
//! times decoding, saliency and tracking alone and prints frames per second.
//!
//! `cargo run --release -p marionette-host --example track_bench [-- REPEATS]`

use std::path::Path;
use std::time::Instant;

use marionette_host::data;
use marionette_host::vision::render::{render_y4m, RenderConfig};
use marionette_host::vision::track::{track, TrackerConfig};
use marionette_host::vision::video::Y4mReader;

fn main() -> anyhow::Result<()> {
    let repeats: usize = std::env::args().nth(1).map_or(Ok(5), |s| s.parse())?;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    let demos = data::load(&path)?;
    let chosen: Vec<&data::Demo> = demos.iter().step_by(40).collect();
    let cfg = RenderConfig {
        pause_ms: 300.0,
        ..RenderConfig::default()
    };
    let (bytes, truth) = render_y4m(&chosen, &cfg);
    let frames = truth.points.len();
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let started = Instant::now();
        let mut src = Y4mReader::new(Path::new("memory"), &bytes[..])?;
        let t = track(&mut src, &TrackerConfig::default())?;
        assert_eq!(t.points.len(), frames);
        best = best.min(started.elapsed().as_secs_f64());
    }
    println!(
        "tracked {frames} frames of {}x{} at {} fps in {:.3} s (best of {repeats}): {:.0} frames/s on one core ({:.1}x real time)",
        cfg.width,
        cfg.height,
        cfg.fps,
        best,
        frames as f64 / best,
        frames as f64 / best / cfg.fps as f64
    );
    Ok(())
}
