//! Babbling and performing on the simulated plant, through the host's motor system: hil-sim's plant and
//! camera driven by the firmware's player in simulated time (`SimBody`: no threads, no ptys), so babbling and
//! performing run in a fraction of real time and reproducibly.

use marionette_firmware::player::SERVO_FRAME_US;
use marionette_firmware::{Player, PlayerConfig, Pwm};
use marionette_hil_sim::camera::Camera;
use marionette_hil_sim::{Plant, PlantConfig};
use marionette_host::data::{self, features::displacements};
use marionette_host::learner::{Learner, LearnerConfig, OracleTeacher};
use marionette_host::motor::babble::{babble, observe, BabbleConfig};
use marionette_host::motor::body_model::BodyModel;
use marionette_host::motor::perform::{
    concept_hmm, learn_program, perceive, perform, recognised_by, target_path, BodyMode,
    PlanConfig, Start,
};
use marionette_host::motor::{Body, Frame, MotorError, Pose, CHANNELS};
use marionette_protocol::table::{motor_table, MotorTable, ProgramSpec};

struct Outputs([u16; CHANNELS]);

impl Pwm for Outputs {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        self.0[channel] = pulse_us;
    }
}

/// The plant, its camera and the firmware's player, stepped together in simulated time.
pub struct SimBody {
    /// The marionette.
    pub plant: Plant,
    camera: Camera,
    player: Player,
    out: Outputs,
    now_us: u64,
    next_frame_us: f64,
}

impl SimBody {
    /// The default plant, its camera's noise seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        let mut config = PlantConfig::default_config();
        config.camera.seed = seed;
        SimBody {
            camera: Camera::new(config.camera.clone()),
            plant: Plant::new(config),
            player: Player::new(PlayerConfig::DEFAULT).expect("the default limits are valid"),
            out: Outputs([1500; CHANNELS]),
            now_us: 0,
            next_frame_us: 0.0,
        }
    }
}

impl Body for SimBody {
    fn play(
        &mut self,
        keyframes: &[Pose],
        durations_ms: &[u16],
        tail_ms: f64,
    ) -> Result<Vec<Frame>, MotorError> {
        let mut timing = durations_ms.to_vec();
        if let Some(last) = timing.last_mut() {
            *last = 0;
        }
        let table = motor_table(&[ProgramSpec {
            concept_id: 1,
            timing: marionette_protocol::table::Timing::PerKeyframe(&timing),
            keyframes,
        }])
        .map_err(MotorError::Table)?;
        let table = MotorTable::parse(&table).map_err(MotorError::Table)?;
        let start = self.now_us;
        let length_ms: f64 = timing.iter().map(|&d| d as f64).sum();
        let end = start + ((length_ms + tail_ms) * 1000.0) as u64;
        self.player.play(1, start);
        let frame_us = 1e6 / self.plant.config().camera.fps;
        let mut frames = Vec::new();
        while self.now_us < end {
            self.player
                .tick(table.find(1), self.now_us, self.now_us, &mut self.out);
            self.plant.command(&self.out.0);
            for _ in 0..(SERVO_FRAME_US / 1000) {
                self.plant.step();
                self.now_us += 1000;
                if self.now_us as f64 >= self.next_frame_us {
                    self.next_frame_us += frame_us;
                    if let Some(xy) = self.camera.observe(self.plant.pos) {
                        frames.push(Frame {
                            t_ms: (self.now_us - start) as f64 / 1000.0,
                            xy,
                        });
                    }
                }
            }
        }
        Ok(frames)
    }
}

#[test]
fn babbling_reaches_its_temporary_goals_within_the_tolerance() {
    let mut body = SimBody::new(5);
    let rest = [1500; CHANNELS];
    let centre = observe(&mut body, rest, 8).unwrap();
    // A circle of 30 px radius around where the hand hangs, entered from its rightmost point.
    let goals: Vec<[f64; 2]> = (0..16)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 16.0;
            [centre[0] + 30.0 * a.cos(), centre[1] + 30.0 * a.sin()]
        })
        .collect();
    let cfg = BabbleConfig::default();
    let report = babble(&mut body, rest, &goals, &[], &cfg).unwrap();
    eprintln!(
        "babbling: {} goals, {} reached, {} steps in {} batches, {:.1} s of robot time, errors {:?}",
        goals.len(),
        report.reached,
        report.steps,
        report.batches,
        report.body_seconds,
        report.goal_errors.iter().map(|e| (e * 10.0).round() / 10.0).collect::<Vec<_>>()
    );
    assert!(report.reached >= goals.len() - 1, "{report:?}");
    // Seeded: the same seeds give the same babbling.
    let mut twin = SimBody::new(5);
    observe(&mut twin, rest, 8).unwrap();
    let again = babble(&mut twin, rest, &goals, &[], &cfg).unwrap();
    assert_eq!(again.steps, report.steps);
}

/// The figures: for every concept learned from the relational set, babble, then perform it five
/// times; the RMS error fraction and whether the learner recognises its own performance. Repeated over
/// several camera seed sets (the plant's pixel noise, hence babbling and every performance, differ), so the
/// figure is not one seed's luck. Slow (a few minutes):
/// `cargo test --release -p marionette-hil-sim --test motor_sim figures -- --ignored --nocapture`.
#[test]
#[ignore]
fn figures_on_the_relational_set() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    let demos = data::load(&path).unwrap();
    let feats = data::FeatureConfig::default();
    let mut learner = Learner::new(LearnerConfig::default(), 7);
    let mut teacher = OracleTeacher::new();
    for d in &demos {
        teacher.present(&d.concept);
        learner.observe(&feats.extract(d), &mut teacher).unwrap();
    }
    let name = |id| {
        learner
            .memory
            .concept(id)
            .map(|c| c.name.clone())
            .unwrap_or_default()
    };
    let cfg = PlanConfig::default();
    // The generated targets themselves, as the learner sees them.
    for concept in &learner.memory.concepts {
        let hmm = concept_hmm(&learner.memory, concept.id).unwrap();
        let target = target_path(hmm);
        let raw = learner.recall(&displacements(&target)).map(|r| r.concept);
        let feats = &learner.memory.features;
        let smoothed = learner.recall(&perceive(&target, feats)).map(|r| r.concept);
        println!(
            "{:>10}: target {} frames, recognised as {} (raw), {} (perceived)",
            concept.name,
            target.len(),
            raw.map(name).unwrap_or_default(),
            smoothed.map(name).unwrap_or_default()
        );
    }
    let (mut worst, mut best) = (0.0f64, f64::INFINITY);
    let (mut all_recognised, mut all_total) = (0, 0);
    let mut lowest_set = 1.0f64;
    // Camera seed = concept id + the set's offset.
    for offset in [0u64, 100, 200, 300] {
        let (mut recognised, mut total) = (0, 0);
        for concept in learner.memory.concepts.clone() {
            let hmm = concept_hmm(&learner.memory, concept.id).unwrap().clone();
            let mut body = SimBody::new(concept.id as u64 + offset);
            let rest = [1500; CHANNELS];
            let centre = observe(&mut body, rest, 8).unwrap();
            let wall = std::time::Instant::now();
            let mut known = BodyModel::default();
            let (program, report) = learn_program(
                &mut body,
                concept.id,
                &hmm,
                Start {
                    pose: rest,
                    seen: centre,
                },
                &mut known,
                &cfg,
                &recognised_by(&learner, concept.id),
            )
            .unwrap();
            let babble_wall = wall.elapsed().as_secs_f64();
            let mut errors = Vec::new();
            let mut guesses = Vec::new();
            for _ in 0..5 {
                let p = perform(&mut body, &program, &hmm).unwrap();
                let guess = learner
                    .recall(&perceive(&p.performed, &learner.memory.features))
                    .map(|r| r.concept);
                recognised += usize::from(guess == Some(concept.id));
                total += 1;
                errors.push(p.rms_error_fraction);
                guesses.push(guess.map(name).unwrap_or_default());
            }
            let max = errors.iter().copied().fold(0.0, f64::max);
            worst = worst.max(max);
            best = errors.iter().copied().fold(best, f64::min);
            println!(
                "seeds +{offset:<3} {:>10}: rms_error_fraction max {:.3} mean {:.3}; recognised as {:?}; babbling {} steps, {} batches, {}/{} goals, {:.0} s robot time, practice {:.0} s ({:.1} s wall); {} keyframes in {:.1} s",
                concept.name,
                max,
                errors.iter().sum::<f64>() / 5.0,
                guesses,
                report.steps,
                report.batches,
                report.reached,
                report.goal_errors.len(),
                report.body_seconds,
                report.rehearsal_seconds,
                babble_wall,
                program.keyframes.len(),
                program.duration().as_secs_f64()
            );
        }
        println!("seeds +{offset}: self-recognition {recognised}/{total}");
        lowest_set = lowest_set.min(recognised as f64 / total as f64);
        all_recognised += recognised;
        all_total += total;
    }
    println!(
        "rms_error_fraction {best:.3}..{worst:.3}; self-recognition {all_recognised}/{all_total}, lowest seed set {:.1} %",
        100.0 * lowest_set
    );
    assert!(worst <= 0.10, "the issue asks for at most 0.10");
    assert!(lowest_set >= 0.9, "the issue asks for 90 %");
}

/// A memory learned (oracle teacher, learner seed 7) from `demos`.
fn learned(demos: &[data::Demo]) -> Learner {
    let feats = data::FeatureConfig::default();
    let mut learner = Learner::new(LearnerConfig::default(), 7);
    let mut teacher = OracleTeacher::new();
    for d in demos {
        teacher.present(&d.concept);
        learner.observe(&feats.extract(d), &mut teacher).unwrap();
    }
    learner
}

/// One data set's motor figures in one body mode.
struct ModeFigures {
    /// Robot time (babbling, probing and practice) per concept, in the order babbled.
    robot_seconds: Vec<f64>,
    recognised: usize,
    total: usize,
    worst_rms: f64,
}

/// Babbles every concept of `learner` in order on one body (camera seed `seed`), in `mode`, then performs
/// each five times; prints a line per concept.
fn run_mode(learner: &Learner, mode: BodyMode, seed: u64) -> ModeFigures {
    let name = |id| {
        learner
            .memory
            .concept(id)
            .map(|c| c.name.clone())
            .unwrap_or_default()
    };
    let cfg = with_overrides(PlanConfig {
        body: mode,
        ..PlanConfig::default()
    });
    let mut body = SimBody::new(seed);
    let rest = [1500; CHANNELS];
    let mut known = BodyModel::default();
    let mut figures = ModeFigures {
        robot_seconds: Vec::new(),
        recognised: 0,
        total: 0,
        worst_rms: 0.0,
    };
    for concept in &learner.memory.concepts {
        let hmm = concept_hmm(&learner.memory, concept.id).unwrap().clone();
        let centre = observe(&mut body, rest, 8).unwrap();
        let (program, report) = learn_program(
            &mut body,
            concept.id,
            &hmm,
            Start {
                pose: rest,
                seen: centre,
            },
            &mut known,
            &cfg,
            &recognised_by(learner, concept.id),
        )
        .unwrap();
        let robot = report.body_seconds + report.rehearsal_seconds;
        figures.robot_seconds.push(robot);
        let mut guesses = Vec::new();
        let mut worst = 0.0f64;
        let mut least_margin = f64::INFINITY;
        for _ in 0..5 {
            let p = perform(&mut body, &program, &hmm).unwrap();
            let seen = perceive(&p.performed, &learner.memory.features);
            let recall = learner.recall(&seen);
            let guess = recall.as_ref().map(|r| r.concept);
            if guess == Some(concept.id) {
                let m = recall.map_or(0.0, |r| r.margin) / seen.len() as f64;
                least_margin = least_margin.min(m);
            }
            figures.recognised += usize::from(guess == Some(concept.id));
            figures.total += 1;
            worst = worst.max(p.rms_error_fraction);
            guesses.push(guess.map(name).unwrap_or_default());
        }
        figures.worst_rms = figures.worst_rms.max(worst);
        println!(
            "{mode:?} {:>16}: {:.0} s robot time (babbling {:.0} s: {} goals known, {} probes, {} steps in {} batches {}, {}/{} goals; practice {:.0} s, {} rounds {:?}); program {} keyframes in {:.1} s; rms_error_fraction max {:.3}; recognised as {:?} (least margin {:.2} a frame); body model {} pairs",
            concept.name,
            robot,
            report.body_seconds,
            report.known_goals,
            report.probes,
            report.steps,
            report.batches,
            report
                .goal_batches
                .iter()
                .enumerate()
                .filter(|(_, &b)| b > 0)
                .map(|(i, b)| format!("{i}:{b}"))
                .collect::<Vec<_>>()
                .join(" "),
            report.reached,
            report.goal_errors.len(),
            report.rehearsal_seconds,
            report.practice_rounds,
            report
                .practice
                .iter()
                .map(|p| match p.margin {
                    Some(m) => format!("+{:.3}/{m:.2}", p.rms_error_fraction),
                    None => format!("-{:.3}", p.rms_error_fraction),
                })
                .collect::<Vec<_>>(),
            program.keyframes.len(),
            program.duration().as_secs_f64(),
            worst,
            guesses,
            least_margin,
            known.pairs.len(),
        );
    }
    figures
}

/// `cfg` with the settings named in MOTOR_PLAN (`name=value,...`) changed: alternatives measured without
/// a rebuild.
fn with_overrides(mut cfg: PlanConfig) -> PlanConfig {
    let Ok(spec) = std::env::var("MOTOR_PLAN") else {
        return cfg;
    };
    for item in spec.split(',').filter(|s| !s.trim().is_empty()) {
        let (k, v) = item.split_once('=').expect("MOTOR_PLAN: name=value");
        let f: f64 = v.trim().parse().expect("MOTOR_PLAN: a number");
        match k.trim() {
            "max_rate_us_per_s" => cfg.max_rate_us_per_s = f,
            "min_seconds" => cfg.min_seconds = f,
            "lead_in_seconds" => cfg.lead_in_seconds = f,
            "rehearsals" => cfg.rehearsals = f as usize,
            "practised_rms" => cfg.practised_rms = f,
            "goals" => cfg.goals = f as usize,
            "known_radius_px" => cfg.known_radius_px = f,
            "candidates" => cfg.babble.candidates = f as usize,
            "keyframes_per_pose" => cfg.babble.keyframes_per_pose = f as usize,
            "max_batches_per_goal" => cfg.babble.max_batches_per_goal = f as usize,
            "tolerance_px" => cfg.babble.tolerance_px = f,
            "confident_candidates" => cfg.babble.confident_candidates = f as usize,
            "lookahead" => cfg.babble.lookahead = f as usize,
            "probe_rounds" => cfg.probe_rounds = f as usize,
            "practised_margin" => cfg.practised_margin = Some(f).filter(|m| m.is_finite()),
            "margin_rms_ceiling" => cfg.margin_rms_ceiling = f,
            "close_margin" => cfg.close_margin = f,
            "reaim_above_px" => cfg.reaim_above_px = f,
            "corner_rate_us_per_s" => cfg.corner_rate_us_per_s = Some(f).filter(|r| r.is_finite()),
            "corner_turn_deg" => cfg.corner_turn_deg = f,
            other => panic!("MOTOR_PLAN: no setting {other}"),
        }
    }
    println!("plan: {cfg:?}");
    cfg
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The growing body model against babbling each concept from nothing: robot time per new concept after
/// the first (median, most) and self-recognition over five performances per concept, on the relational
/// set's six concepts and on six gestures of `classes.jsonl` (20 demos each), concepts babbled in the
/// data's order on one body. Slow (minutes):
/// `cargo test --release -p marionette-hil-sim --test motor_sim body_model -- --ignored --nocapture`.
#[test]
#[ignore]
fn figures_of_the_growing_body_model_and_the_per_concept_mode() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1");
    let relational = data::load(&root.join("relational.jsonl")).unwrap();
    let six = ["star", "pigtail", "triangle", "question_mark", "x", "arrow"];
    let mut taken = std::collections::HashMap::<String, usize>::new();
    let classes: Vec<data::Demo> = data::load(&root.join("classes.jsonl"))
        .unwrap()
        .into_iter()
        .filter(|d| six.contains(&d.label.as_str()))
        // Every seventh: all five subjects and three speeds, 20 a gesture.
        .enumerate()
        .filter(|(i, _)| i % 7 == 0)
        .map(|(_, d)| d)
        .filter(|d| {
            let n = taken.entry(d.label.clone()).or_default();
            *n += 1;
            *n <= 20
        })
        .collect();
    // MOTOR_FIGURES_SETS=relational|classes, MOTOR_FIGURES_MODES=growing|per-concept pick one of each
    // (each run of the four takes minutes); both by default.
    let picked = |var: &str, name: &str| {
        std::env::var(var).map_or(true, |v| v.split(',').any(|w| w.trim() == name))
    };
    let mut failures = Vec::new();
    for (set, demos) in [("relational", &relational), ("classes", &classes)] {
        if !picked("MOTOR_FIGURES_SETS", set) {
            continue;
        }
        let learner = learned(demos);
        for mode in [BodyMode::Growing, BodyMode::PerConcept] {
            let label = if mode == BodyMode::Growing {
                "growing"
            } else {
                "per-concept"
            };
            if !picked("MOTOR_FIGURES_MODES", label) {
                continue;
            }
            let f = run_mode(&learner, mode, 5);
            let after = &f.robot_seconds[1..];
            let (med, most) = (median(after), after.iter().copied().fold(0.0, f64::max));
            println!(
                "{set} {mode:?}: robot time per new concept after the first: median {med:.0} s, most {most:.0} s (first {:.0} s); self-recognition {}/{}; rms_error_fraction at most {:.3}",
                f.robot_seconds[0], f.recognised, f.total, f.worst_rms
            );
            if mode == BodyMode::Growing {
                if med > 60.0 || most > 180.0 {
                    failures.push(format!("{set}: median {med:.0} s, most {most:.0} s"));
                }
                if f.recognised + 1 < f.total {
                    failures.push(format!("{set}: {}/{} recognised", f.recognised, f.total));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
