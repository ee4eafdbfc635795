//! Vision: the detector, the Kalman tracker, video files, and tracking rendered videos of
//! `data/dollar1/relational.jsonl` well enough that the learner learns from them as from the originals.

use std::path::Path;

use marionette_host::data::{self, Demo};
use marionette_host::eval::{self, EvalConfig};
use marionette_host::progress::Quiet;
use marionette_host::vision::check::{self, pooled_rms};
use marionette_host::vision::kalman::{Kalman, KalmanConfig};
use marionette_host::vision::render::{render_y4m, RenderConfig};
use marionette_host::vision::saliency::{Peak, Saliency, SaliencyConfig, Weights};
use marionette_host::vision::track::{split, SplitConfig, Tracker, TrackerConfig};
use marionette_host::vision::video::{self, Frame, Pixels, VideoSource, Y4mReader};

const DIAGONAL: f64 = 800.0; // 640x480

fn relational() -> Vec<Demo> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    data::load(&p).expect("bundled data")
}

fn threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(2)
}

/// A flat frame with one skin-coloured disc, as RGB.
fn disc_frame(cx: f64, cy: f64, r: f64) -> Frame {
    let (w, h) = (640, 480);
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let inside = (x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2) <= r * r;
            let c = if inside {
                [205, 152, 118]
            } else {
                [90, 110, 130]
            };
            rgb[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&c);
        }
    }
    Frame {
        width: w,
        height: h,
        pixels: Pixels::Rgb(rgb),
    }
}

#[test]
fn the_detector_finds_a_blob_on_a_known_background() {
    for (cx, cy) in [(400.0, 300.0), (120.0, 90.0), (333.0, 222.0)] {
        let mut s = Saliency::new(SaliencyConfig::default());
        let p = s.detect(&disc_frame(cx, cy, 30.0));
        let e = ((p[0].x - cx).powi(2) + (p[0].y - cy).powi(2)).sqrt();
        assert!(
            e < 3.0,
            "blob at ({cx}, {cy}) found at ({:.1}, {:.1})",
            p[0].x,
            p[0].y
        );
    }
    // A frame too small for a pyramid has no salient location (and does not panic).
    let tiny = Frame {
        width: 4,
        height: 4,
        pixels: Pixels::Rgb(vec![200; 48]),
    };
    assert!(Saliency::new(SaliencyConfig::default())
        .detect(&tiny)
        .is_empty());
}

#[test]
fn gating_rejects_an_injected_outlier() {
    // The hand moves right at 150 px/s; at frame 10 the only detection is 200 px away.
    let mut t = Tracker::new(TrackerConfig::default());
    let peak = |x: f64, y: f64| Peak { x, y, value: 1.0 };
    for k in 0..20 {
        let x = 100.0 + 5.0 * k as f64;
        let p = if k == 10 {
            peak(x, 440.0)
        } else {
            peak(x, 240.0)
        };
        t.push_peaks(vec![p], k as f64 * 1000.0 / 30.0);
    }
    let info = video::VideoInfo {
        width: 640,
        height: 480,
        fps: 30.0,
    };
    let track = t.finish(info);
    let p = track.points[10];
    assert!(!p.detected, "the outlier was taken");
    assert!(
        (p.x - 150.0).abs() < 2.0 && (p.y - 240.0).abs() < 2.0,
        "{p:?}"
    );
    assert!(track
        .points
        .iter()
        .enumerate()
        .all(|(k, p)| p.detected == (k != 10)));
    // And the filter alone: the outlier's squared Mahalanobis distance is far outside the gate.
    let mut k = Kalman::new(KalmanConfig::default(), 100.0, 240.0);
    for i in 1..10 {
        k.predict(1.0 / 30.0);
        k.update([100.0 + 5.0 * i as f64, 240.0]);
    }
    k.predict(1.0 / 30.0);
    assert!(k.mahalanobis2([150.0, 440.0]) > 3.0 * TrackerConfig::default().gate);
    assert!(k.mahalanobis2([150.0, 240.0]) < 1.0);
}

#[test]
fn a_start_on_a_distractor_is_dropped_and_the_hand_recovered_backwards() {
    // Frame 0 shows only a still distractor; from frame 1 the hand (moving right) outshines it 2:1.
    let mut t = Tracker::new(TrackerConfig::default());
    let peak = |x: f64, y: f64, value: f64| Peak { x, y, value };
    let hand = |k: usize| (100.0 + 6.0 * k as f64, 200.0);
    for k in 0..20 {
        let d = peak(500.0, 400.0, if k == 0 { 1.0 } else { 0.5 });
        let peaks = if k == 0 {
            vec![d]
        } else {
            vec![peak(hand(k).0, hand(k).1, 1.0), d]
        };
        t.push_peaks(peaks, k as f64 * 1000.0 / 30.0);
    }
    let info = video::VideoInfo {
        width: 640,
        height: 480,
        fps: 30.0,
    };
    let track = t.finish(info);
    assert_eq!(track.restarts, 1);
    for (k, p) in track.points.iter().enumerate().skip(1) {
        let (x, y) = hand(k);
        assert!(
            (p.x - x).abs() < 2.0 && (p.y - y).abs() < 2.0,
            "frame {k}: {p:?}"
        );
        assert!(p.detected);
    }
}

fn y4m_of(demo: &Demo, seed: u64) -> Vec<u8> {
    let cfg = RenderConfig {
        seed,
        ..RenderConfig::default()
    };
    render_y4m(&[demo], &cfg).0
}

#[test]
fn a_truncated_video_is_reported_with_its_file_and_frame() {
    let demos = relational();
    let bytes = y4m_of(&demos[0], 1);
    let frame_len = 6 + 640 * 480 * 3 / 2;
    let header = bytes.len() % frame_len;
    // Cut inside frame 2's Cb plane, then inside frame 3's header.
    for (cut, frame, what) in [
        (
            header + 2 * frame_len + 6 + 640 * 480 + 1000,
            2,
            "truncated: the Cb plane",
        ),
        (
            header + 3 * frame_len + 3,
            3,
            "truncated: incomplete frame header",
        ),
    ] {
        let mut r = Y4mReader::new(Path::new("cut.y4m"), &bytes[..cut]).unwrap();
        let mut f = Frame::empty();
        let mut n = 0;
        let err = loop {
            match r.read_frame(&mut f) {
                Ok(true) => n += 1,
                Ok(false) => panic!("a truncated video read as {n} whole frames"),
                Err(e) => break e,
            }
        };
        assert_eq!((n, err.frame), (frame, Some(frame)));
        let msg = err.to_string();
        assert!(
            msg.starts_with(&format!("cut.y4m: frame {frame}: {what}")),
            "{msg}"
        );
    }
}

#[test]
fn malformed_headers_are_refused_by_name() {
    for (text, what) in [
        (&b"RIFF...."[..], "not a YUV4MPEG2 file"),
        (b"YUV4MPEG2 W64 F30:1\n", "no valid height"),
        (
            b"YUV4MPEG2 W64 H48 F30:1 C420p10\n",
            "unsupported colour space \"420p10\"",
        ),
        (b"YUV4MPEG2 W64 H48 F30:0\n", "bad frame rate"),
        (b"YUV4MPEG2 W4 H2 F30:1 C444\nFRAMX\n", "bad frame header"),
    ] {
        let e = Y4mReader::new(Path::new("bad.y4m"), text)
            .and_then(|mut r| r.read_frame(&mut Frame::empty()).map(|_| ()))
            .unwrap_err();
        assert!(
            e.to_string().starts_with("bad.y4m") && e.to_string().contains(what),
            "{e}"
        );
    }
}

#[test]
fn reads_444_and_420_colour_spaces() {
    // A 4x2 4:4:4 frame, studio range: Y 235 is white, (Y 81, Cb 90, Cr 240) is BT.601 red.
    let mut bytes = b"YUV4MPEG2 W4 H2 F25:1 C444\nFRAME\n".to_vec();
    bytes.extend([235, 235, 81, 81, 235, 235, 81, 81]);
    bytes.extend([128, 128, 90, 90, 128, 128, 90, 90]);
    bytes.extend([128, 128, 240, 240, 128, 128, 240, 240]);
    let mut r = Y4mReader::new(Path::new("c444.y4m"), &bytes[..]).unwrap();
    assert_eq!(r.info().fps, 25.0);
    let mut f = Frame::empty();
    assert!(r.read_frame(&mut f).unwrap());
    let mut rgb = Default::default();
    f.downsample_rgb(2, &mut rgb);
    let (white, red) = (rgb.data[0], rgb.data[1]);
    assert!(white.iter().all(|&c| c > 250.0), "{white:?}");
    assert!(red[0] > 245.0 && red[1] < 10.0 && red[2] < 10.0, "{red:?}");
    assert!(!r.read_frame(&mut f).unwrap());
    // Our own 4:2:0 (C420jpeg, full range) reads back to what was written.
    let mut w = video::Y4mWriter::new(Vec::new(), 4, 2, 30).unwrap();
    w.write_rgb(&[[200u8, 30, 40]; 8].concat()).unwrap();
    let bytes = w.finish().unwrap();
    assert!(bytes.starts_with(b"YUV4MPEG2 W4 H2 F30:1 Ip A1:1 C420jpeg"));
    let mut r = Y4mReader::new(Path::new("c420.y4m"), &bytes[..]).unwrap();
    r.read_frame(&mut f).unwrap();
    f.downsample_rgb(2, &mut rgb);
    let p = rgb.data[0];
    assert!(
        (p[0] - 200.0).abs() < 3.0 && (p[1] - 30.0).abs() < 3.0 && (p[2] - 40.0).abs() < 3.0,
        "{p:?}"
    );
}

#[test]
fn png_folders_read_in_number_order_and_refuse_odd_frames() {
    let dir = tempfile::tempdir().unwrap();
    for (name, v) in [
        ("frame_10.png", 30u8),
        ("frame_2.png", 20),
        ("frame_1.png", 10),
    ] {
        video::write_png(&dir.path().join(name), 8, 4, &[v; 8 * 4 * 3]).unwrap();
    }
    let mut src = video::open(dir.path(), 30.0).unwrap();
    let mut f = Frame::empty();
    let mut seen = Vec::new();
    while src.read_frame(&mut f).unwrap() {
        let Pixels::Rgb(px) = &f.pixels else {
            panic!("PNG frames are RGB")
        };
        seen.push(px[0]);
    }
    assert_eq!(seen, [10, 20, 30]);
    video::write_png(&dir.path().join("frame_11.png"), 4, 4, &[0; 48]).unwrap();
    let mut src = video::open(dir.path(), 30.0).unwrap();
    let e = loop {
        if let Err(e) = src.read_frame(&mut f) {
            break e;
        }
    };
    assert_eq!(e.frame, Some(3));
    assert!(
        e.to_string()
            .contains("frame_11.png: frame 3: frame is 4x4, the first frame is 8x4"),
        "{e}"
    );
}

/// Renders and tracks demos (every `step`-th one) with the given weights.
fn trials(demos: &[Demo], weights: Weights) -> Vec<check::Trial> {
    let mut tc = TrackerConfig::default();
    tc.saliency.weights = weights;
    check::render_and_track_all(demos, &RenderConfig::default(), &tc, 1, threads()).unwrap()
}

#[test]
fn ablation_intensity_only_saliency_tracks_worse_on_clutter() {
    let demos: Vec<Demo> = relational().into_iter().step_by(25).collect();
    let full = pooled_rms(&trials(&demos, Weights::default()));
    let intensity = pooled_rms(&trials(&demos, Weights::INTENSITY_ONLY));
    eprintln!("ablation on {} cluttered renders: full model {full:.2} px, intensity only {intensity:.2} px", demos.len());
    assert!(full <= 0.01 * DIAGONAL, "full model {full:.2} px");
    assert!(
        intensity > 5.0 * full && intensity > 0.02 * DIAGONAL,
        "intensity only {intensity:.2} px vs {full:.2}"
    );
}

#[test]
fn tracked_relational_is_within_one_percent_and_learns_as_well_as_the_originals() {
    let demos = relational();
    let trials = trials(&demos, Weights::default());
    let rms = pooled_rms(&trials);
    let worst = trials.iter().map(|t| t.rms).fold(0.0, f64::max);
    let tracked: Vec<Demo> = trials.iter().zip(&demos).map(|(t, d)| t.demo(d)).collect();
    let cfg = EvalConfig {
        folds: 5,
        seed: 1,
        learner: Default::default(),
        features: Default::default(),
        orders: 1,
        teacher_error: None,
        baselines: false,
        threads: threads(),
        unseen_concepts: 0,
    };
    let orig = eval::evaluate("relational", &demos, &cfg, &Quiet)
        .unwrap()
        .accuracy
        .mean;
    let trk = eval::evaluate("relational tracked", &tracked, &cfg, &Quiet)
        .unwrap()
        .accuracy
        .mean;
    eprintln!(
        "200 renders: pooled RMS {rms:.2} px ({:.2} % of the diagonal), worst video {worst:.2} px; accuracy original {:.2} %, tracked {:.2} %",
        100.0 * rms / DIAGONAL,
        100.0 * orig,
        100.0 * trk
    );
    assert!(rms <= 0.01 * DIAGONAL, "pooled RMS {rms:.2} px");
    assert!(
        (trk - orig).abs() <= 0.03,
        "tracked {trk:.3} vs original {orig:.3}"
    );
}

#[test]
fn split_cuts_a_continuous_video_at_the_rests() {
    let demos = relational();
    let (a, b) = (&demos[0], &demos[60]);
    let cfg = RenderConfig {
        pause_ms: 600.0,
        seed: 7,
        ..RenderConfig::default()
    };
    let (bytes, truth) = render_y4m(&[a, b], &cfg);
    let mut src = Y4mReader::new(Path::new("two.y4m"), &bytes[..]).unwrap();
    let track = marionette_host::vision::track::track(&mut src, &TrackerConfig::default()).unwrap();
    let cuts = split(&track, &SplitConfig::default());
    assert_eq!(cuts.len(), 2, "{cuts:?} vs truth {:?}", truth.gestures);
    for (c, g) in cuts.iter().zip(&truth.gestures) {
        assert!(
            c.0.abs_diff(g.0) <= 3 && c.1.abs_diff(g.1) <= 3,
            "{cuts:?} vs truth {:?}",
            truth.gestures
        );
    }
}
