//! The motor memory's file format and tables. Babbling and performing on the simulated plant live in
//! `hil-sim/tests/motor_sim.rs` (they link hil-sim's plant and the firmware's player).

use super::CHANNELS;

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
        durations_ms: Vec::new(),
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

/// A program made before durations were planned per segment (no `durations_ms` in the file) still loads
/// and plays at its rate; a planned one goes to the device with its own durations.
#[test]
fn old_programs_play_at_their_rate_and_planned_ones_with_their_durations() {
    use super::mlp::{Mlp, TrainConfig};
    use super::{motor_table_for, MotorMemory, MotorProgram};
    use marionette_protocol::table::MotorTable;
    let inverse = Mlp::train(
        &[vec![0.0, 0.0], vec![1.0, 1.0]],
        &[vec![1500.0; CHANNELS], vec![1600.0; CHANNELS]],
        &TrainConfig {
            epochs: 2,
            ..TrainConfig::default()
        },
    );
    let old = MotorProgram {
        concept: 2,
        rate_hz: 4,
        lead_in: 1,
        keyframes: vec![[1500; CHANNELS], [1500; CHANNELS], [1600; CHANNELS]],
        durations_ms: Vec::new(),
        scale: 1.0,
        offset: [0.0, 0.0],
        inverse,
    };
    // As an older memory file wrote it: no durations field at all.
    let mut json = serde_json::to_value(&old).unwrap();
    assert!(json.get("durations_ms").is_none());
    json.as_object_mut().unwrap().remove("durations_ms");
    let loaded: MotorProgram = serde_json::from_value(json).unwrap();
    assert_eq!(loaded, old);
    assert_eq!(loaded.timing_ms(), vec![250, 250, 0]);
    assert_eq!(loaded.duration(), std::time::Duration::from_millis(500));
    let planned = MotorProgram {
        concept: 3,
        durations_ms: vec![1000, 40, 0],
        ..old.clone()
    };
    let motor = MotorMemory {
        programs: vec![loaded, planned],
        ..MotorMemory::default()
    };
    let table = motor_table_for(&motor).unwrap();
    let parsed = MotorTable::parse(&table).unwrap();
    let durations = |id| parsed.find(id).unwrap().durations().collect::<Vec<u16>>();
    assert_eq!(durations(2), vec![250, 250, 0]);
    assert_eq!(durations(3), vec![1000, 40, 0]);
    assert_eq!(
        motor.programs[1].duration(),
        std::time::Duration::from_millis(1040)
    );
}
