//! The `track` and `render-video` subcommands' arguments and drivers (kept here so `main.rs` stays thin).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use marionette_host::data;
use marionette_host::fsutil::{self, AtomicFile, Outputs};
use marionette_vision::render::{self, Clutter, RenderConfig};
use marionette_vision::saliency::Weights;
use marionette_vision::track::{self, SplitConfig, TrackerConfig};
use marionette_vision::video;

/// `marionette track`.
#[derive(Args)]
pub struct TrackArgs {
    /// A `.y4m` file or a folder of numbered PNG frames.
    pub video: PathBuf,
    /// Where to write the demonstration(s), JSON Lines. An existing file is replaced only when an earlier
    /// `track` wrote it and it is unchanged since (its folder's .marionette-outputs.json says so).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing file that is not track's own earlier output, or a symbolic link (never its
    /// target, never the video, never a device node).
    #[arg(long)]
    pub force: bool,
    /// The perceptual label of the gesture(s).
    #[arg(long, default_value = "unknown")]
    pub label: String,
    /// The concept (defaults to the label).
    #[arg(long)]
    pub concept: Option<String>,
    /// The demonstration's id (defaults to the video's file name without extension).
    #[arg(long)]
    pub id: Option<String>,
    /// Cut the video into one demonstration per gesture at the pauses where the hand rests.
    #[arg(long)]
    pub split: bool,
    /// Below this speed (px/s) the hand rests (with --split).
    #[arg(long, default_value_t = SplitConfig::default().rest_speed)]
    pub rest_speed: f64,
    /// A rest this long (ms) separates gestures (with --split).
    #[arg(long, default_value_t = SplitConfig::default().min_rest_ms)]
    pub min_rest_ms: f64,
    /// Frame rate of a PNG folder.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Weight of the intensity channel.
    #[arg(long, default_value_t = Weights::default().intensity)]
    pub w_intensity: f32,
    /// Weight of the colour-opponency channel.
    #[arg(long, default_value_t = Weights::default().color)]
    pub w_color: f32,
    /// Weight of the orientation channel.
    #[arg(long, default_value_t = Weights::default().orientation)]
    pub w_orientation: f32,
    /// Weight of the skin-colour channel.
    #[arg(long, default_value_t = Weights::default().skin)]
    pub w_skin: f32,
    /// Gate on the squared Mahalanobis distance of a detection.
    #[arg(long, default_value_t = TrackerConfig::default().gate)]
    pub gate: f64,
    /// Keep the causal filter's output (no Rauch-Tung-Striebel smoothing).
    #[arg(long)]
    pub no_smooth: bool,
}

impl TrackArgs {
    /// The tracker's configuration from the flags.
    pub fn config(&self) -> Result<TrackerConfig> {
        let w = [
            self.w_intensity,
            self.w_color,
            self.w_orientation,
            self.w_skin,
        ];
        anyhow::ensure!(
            w.iter().all(|v| v.is_finite() && *v >= 0.0) && w.iter().sum::<f32>() > 0.0,
            "channel weights must be non-negative with a positive sum, got {w:?}"
        );
        anyhow::ensure!(
            self.gate > 0.0,
            "--gate must be positive, got {}",
            self.gate
        );
        let mut cfg = TrackerConfig::default();
        cfg.saliency.weights = Weights {
            intensity: self.w_intensity,
            color: self.w_color,
            orientation: self.w_orientation,
            skin: self.w_skin,
        };
        cfg.gate = self.gate;
        cfg.smooth = !self.no_smooth;
        Ok(cfg)
    }
}

/// Tracks a video and writes its demonstration(s).
pub fn run_track(a: &TrackArgs) -> Result<()> {
    let cfg = a.config()?;
    let mut outputs = Outputs::new("track", a.force);
    outputs.input(&a.video)?;
    outputs.claim(&a.out)?;
    let mut src = video::open(&a.video, a.fps)?;
    let (w, h) = (src.info().width, src.info().height);
    anyhow::ensure!(
        w >= 64 && h >= 64,
        "{}: {w}x{h} is too small to track (at least 64x64)",
        a.video.display()
    );
    let started = Instant::now();
    let t = track::track(src.as_mut(), &cfg)?;
    let secs = started.elapsed().as_secs_f64();
    anyhow::ensure!(
        t.points.len() >= 2,
        "{}: {} frame(s), a demonstration needs at least 2",
        a.video.display(),
        t.points.len()
    );
    let id = a.id.clone().unwrap_or_else(|| stem(&a.video));
    let concept = a.concept.clone().unwrap_or_else(|| a.label.clone());
    let demos = if a.split {
        let sc = SplitConfig {
            rest_speed: a.rest_speed,
            min_rest_ms: a.min_rest_ms,
            ..SplitConfig::default()
        };
        let d = track::split_demos(&t, &sc, &id, &a.label, &concept);
        anyhow::ensure!(
            !d.is_empty(),
            "{}: the hand never moves (no gesture found)",
            a.video.display()
        );
        d
    } else {
        vec![t.demo(&id, &a.label, &concept)]
    };
    data::jsonl::save(&a.out, &demos)?;
    outputs.record()?;
    let seen = t.points.iter().filter(|p| p.detected).count();
    eprintln!(
        "{} frames at {}x{} tracked in {:.2} s ({:.0} frames/s); hand detected in {} frames, {} restarts; {} demo(s) -> {}",
        t.points.len(),
        t.info.width,
        t.info.height,
        secs,
        t.points.len() as f64 / secs.max(1e-9),
        seen,
        t.restarts,
        demos.len(),
        a.out.display()
    );
    Ok(())
}

/// `marionette render-video`.
#[derive(Args)]
pub struct RenderArgs {
    /// A JSON Lines file of demonstrations, or a folder of $1 XML logs.
    #[arg(long)]
    pub data: PathBuf,
    /// The demo(s) to render; several are drawn one after another with --pause-ms rests.
    #[arg(long, required = true)]
    pub id: Vec<String>,
    /// The video to write (`.y4m`); the truth goes beside it as `<stem>.truth.jsonl`. Existing files are
    /// replaced only when an earlier `render-video` wrote them and they are unchanged since (their folder's
    /// .marionette-outputs.json says so).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace existing files that are not render-video's own earlier outputs, and symbolic links (never
    /// their targets, never the data, never a device node).
    #[arg(long)]
    pub force: bool,
    /// Picks the background, distractors, skin tones and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Rest before, between and after gestures (ms).
    #[arg(long, default_value_t = 0.0)]
    pub pause_ms: f64,
    /// Sensor noise, grey levels.
    #[arg(long, default_value_t = Clutter::default().noise_sigma)]
    pub noise_sigma: f32,
    /// A flat grey background, no distractors, constant light (the noise stays).
    #[arg(long)]
    pub plain: bool,
    /// Also write every frame as a PNG into this folder.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

/// Renders a test video and its truth.
pub fn run_render(a: &RenderArgs) -> Result<()> {
    let all = data::load(&a.data)?;
    let demos =
        a.id.iter()
            .map(|id| {
                all.iter()
                    .find(|d| &d.id == id)
                    .with_context(|| format!("{}: no demo with id {id:?}", a.data.display()))
            })
            .collect::<Result<Vec<_>>>()?;
    anyhow::ensure!(
        a.pause_ms >= 0.0 && a.pause_ms.is_finite(),
        "--pause-ms must be non-negative"
    );
    anyhow::ensure!(a.noise_sigma >= 0.0, "--noise-sigma must be non-negative");
    let mut clutter = Clutter {
        noise_sigma: a.noise_sigma,
        ..Clutter::default()
    };
    if a.plain {
        clutter = Clutter {
            texture: false,
            distractors: false,
            lighting: [1.0, 1.0],
            noise_sigma: a.noise_sigma,
        };
    }
    let cfg = RenderConfig {
        seed: a.seed,
        pause_ms: a.pause_ms,
        clutter,
        ..RenderConfig::default()
    };
    let truth_path = truth_path(&a.out);
    let mut outputs = Outputs::new("render-video", a.force);
    outputs.input(&a.data)?;
    outputs.claim(&a.out)?;
    outputs.claim(&truth_path)?;
    if let Some(dir) = &a.png {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // The video appears at --out only once it is whole.
    let file =
        AtomicFile::create(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut w = video::Y4mWriter::new(file, cfg.width, cfg.height, cfg.fps)?;
    let mut k = 0;
    let mut failed: Option<anyhow::Error> = None;
    let truth = render::render(&demos, &cfg, |rgb| {
        if failed.is_some() {
            return;
        }
        let r = w
            .write_rgb(rgb)
            .with_context(|| format!("writing {}", a.out.display()))
            .and_then(|_| match &a.png {
                Some(dir) => {
                    let p = dir.join(format!("frame_{k:05}.png"));
                    outputs.claim(&p)?;
                    let bytes = video::encode_png(&p, cfg.width, cfg.height, rgb)?;
                    fsutil::write_atomic(&p, &bytes)
                        .with_context(|| format!("writing {}", p.display()))
                }
                None => Ok(()),
            });
        failed = r.err();
        k += 1;
    });
    if let Some(e) = failed {
        return Err(e);
    }
    w.finish()?
        .commit()
        .with_context(|| format!("writing {}", a.out.display()))?;
    let first = demos[0];
    let id = a.id.join("+");
    let (label, concept) = if demos.len() == 1 {
        (first.label.clone(), first.concept.clone())
    } else {
        ("sequence".to_string(), "sequence".to_string())
    };
    data::jsonl::save(&truth_path, &[truth.demo(&id, &label, &concept)])?;
    outputs.record()?;
    eprintln!(
        "{} frames at {}x{}, {} fps -> {}; truth -> {}",
        truth.points.len(),
        cfg.width,
        cfg.height,
        cfg.fps,
        a.out.display(),
        truth_path.display()
    );
    Ok(())
}

/// `clip.y4m` -> `clip.truth.jsonl`, beside it.
pub fn truth_path(video: &Path) -> PathBuf {
    video.with_file_name(format!("{}.truth.jsonl", stem(video)))
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".into())
}
