//! Babbling and performing on the simulated plant.

use super::babble::{babble, observe, BabbleConfig};
use super::sim_body::SimBody;
use super::CHANNELS;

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
    let report = babble(&mut body, rest, &goals, &cfg).unwrap();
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
    let again = babble(&mut twin, rest, &goals, &cfg).unwrap();
    assert_eq!(again.steps, report.steps);
}

/// The figures: for every concept learned from the relational set, babble, then perform it five
/// times; the RMS error fraction and whether the learner recognises its own performance. Repeated over
/// several camera seed sets (the plant's pixel noise, hence babbling and every performance, differ), so the
/// figure is not one seed's luck. Slow (a few minutes):
/// `cargo test --release -p marionette-host --lib motor::tests::figures -- --ignored --nocapture`.
#[test]
#[ignore]
fn figures_on_the_relational_set() {
    use super::perform::{concept_hmm, learn_program, perceive, perform, target_path, PlanConfig};
    use crate::data::features::displacements;
    use crate::learner::{Learner, LearnerConfig, OracleTeacher};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/dollar1/relational.jsonl");
    let demos = crate::data::load(&path).unwrap();
    let feats = crate::data::FeatureConfig::default();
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
        let smoothed = learner.recall(&perceive(&target)).map(|r| r.concept);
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
            let (program, report) =
                learn_program(&mut body, concept.id, &hmm, rest, centre, &cfg).unwrap();
            let babble_wall = wall.elapsed().as_secs_f64();
            let mut errors = Vec::new();
            let mut guesses = Vec::new();
            for _ in 0..5 {
                let p = perform(&mut body, &program, &hmm).unwrap();
                let guess = learner.recall(&perceive(&p.performed)).map(|r| r.concept);
                recognised += usize::from(guess == Some(concept.id));
                total += 1;
                errors.push(p.rms_error_fraction);
                guesses.push(guess.map(name).unwrap_or_default());
            }
            let max = errors.iter().copied().fold(0.0, f64::max);
            worst = worst.max(max);
            best = errors.iter().copied().fold(best, f64::min);
            println!(
                "seeds +{offset:<3} {:>10}: rms_error_fraction max {:.3} mean {:.3}; recognised as {:?}; babbling {} steps, {} batches, {}/{} goals, {:.0} s robot time, practice {:.0} s ({:.1} s wall); {} keyframes at {} Hz",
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
                program.rate_hz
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

#[test]
fn memories_without_motor_programs_keep_their_file_and_programs_round_trip() {
    use super::mlp::{Mlp, TrainConfig};
    use super::{motor_table_for, MotorProgram};
    use crate::learner::{LearnerConfig, Memory};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let mut memory = Memory::new(LearnerConfig::default(), 3);
    memory.save(&path).unwrap();
    // An empty motor memory is not written, so files from before babbling and after are the same.
    assert!(!std::fs::read_to_string(&path)
        .unwrap()
        .contains("\"motor\""));
    assert_eq!(Memory::load(&path).unwrap(), memory);
    let inverse = Mlp::train(
        &[vec![0.0, 0.0], vec![1.0, 1.0]],
        &[vec![1500.0; CHANNELS], vec![1600.0; CHANNELS]],
        &TrainConfig {
            epochs: 5,
            ..TrainConfig::default()
        },
    );
    memory.motor.set(MotorProgram {
        concept: 4,
        rate_hz: 10,
        lead_in: 1,
        keyframes: vec![[1500; CHANNELS], [1520; CHANNELS], [1540; CHANNELS]],
        scale: 0.5,
        offset: [300.0, 200.0],
        inverse,
    });
    memory.save(&path).unwrap();
    let loaded = Memory::load(&path).unwrap();
    assert_eq!(loaded, memory);
    assert_eq!(
        loaded.motor.program(4).unwrap().duration(),
        std::time::Duration::from_millis(200)
    );
    let table = motor_table_for(&loaded.motor).unwrap();
    let parsed = marionette_protocol::table::MotorTable::parse(&table).unwrap();
    assert_eq!(parsed.find(4).unwrap().keyframe(2), [1540; CHANNELS]);
}
