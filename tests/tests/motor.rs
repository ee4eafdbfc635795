//! Babbling and performing end to end: `hil-sim --camera` on its ptys, a memory learned from the
//! bundled relational gestures, `marionette babble` for one concept and `marionette perform --json` for it.
//!
//! Babbling in real time takes minutes per concept, so hil-sim's clock runs 32 times faster (`--speed 32`,
//! `marionette demo`'s: the device, its player, the plant and the camera all live on that clock, device
//! time waits for a host the machine is slow to schedule, and the host's motor commands are told the same
//! speed), and babbling places 10 temporary goals with one practice round (`--goals`,
//! `--rehearsals`) instead of 40 and 3. Everything else is the same path as a real session.
//!
//! Babbling's and practice's programs are played once from the device's RAM: no motor table is uploaded
//! (the device's motor table stays empty) and hil-sim's `--flash-report` counts the sectors erased.

use std::path::Path;
use std::time::{Duration, Instant};

use marionette_host::data::{self, FeatureConfig};
use marionette_host::learner::{Learner, LearnerConfig, Memory, OracleTeacher};
use marionette_host::motor::babble::{observe, BabbleReport};
use marionette_host::motor::camera::CameraClient;
use marionette_host::motor::device_body::DeviceBody;
use marionette_host::motor::perform::{
    concept_hmm, learn_program, recognised_by, PlanConfig, Start,
};
use marionette_host::motor::{MotorError, MotorProgram};
use marionette_link::{Client, ClientConfig, Signer};
use marionette_protocol::TableKind;
use marionette_tests::{ok, repo_root, start_owned, OwnedSim};

const SPEED: &str = "32";

/// The memory of the motor figures (host/src/motor/tests.rs): every relational demo, oracle teacher,
/// learner seed 7.
fn learned_memory(path: &Path) -> Memory {
    let demos = data::load(&repo_root().join("data/dollar1/relational.jsonl")).unwrap();
    let feats = FeatureConfig::default();
    let mut learner = Learner::new(LearnerConfig::default(), 7);
    let mut teacher = OracleTeacher::new();
    for d in &demos {
        teacher.present(&d.concept);
        learner.observe(&feats.extract(d), &mut teacher).unwrap();
    }
    learner.memory.save(path).unwrap();
    learner.memory
}

#[test]
fn babble_then_perform_one_concept_through_hil_sim() {
    let dir = tempfile::tempdir().unwrap();
    let memory_path = dir.path().join("memory.json");
    let memory = learned_memory(&memory_path);
    let concept = "brace";
    let id = memory
        .concepts
        .iter()
        .find(|c| c.name == concept)
        .expect("the relational set has braces")
        .id;
    assert!(memory.motor.program(id).is_none());

    let camera = dir.path().join("camera.sock");
    let report = dir.path().join("flash.txt");
    let sim = start_owned(&[
        "--camera".as_ref(),
        camera.as_os_str(),
        "--speed".as_ref(),
        SPEED.as_ref(),
        "--flash-report".as_ref(),
        report.as_os_str(),
    ]);
    let port = sim.serial().display().to_string();
    let link = ["--port", &port, "--timeout-ms", "2000", "--speed", SPEED];

    let wall = Instant::now();
    let out = ok(
        sim.marionette()
            .arg("babble")
            .args(link)
            .arg("--camera")
            .arg(&camera)
            .arg("--memory")
            .arg(&memory_path)
            .args([
                "--concept",
                concept,
                "--goals",
                "10",
                "--rehearsals",
                "1",
                "--seed",
                "11",
            ])
            .output()
            .unwrap(),
        "babble",
    );
    let babble_s = wall.elapsed().as_secs_f64();
    let said = String::from_utf8_lossy(&out.stdout);
    eprintln!("babble ({babble_s:.1} s wall): {said}");
    assert!(said.contains("perturbation steps"), "{said}");

    // The memory file now holds the concept's motor program, and nothing else changed.
    let saved = Memory::load(&memory_path).unwrap();
    let program = saved
        .motor
        .program(id)
        .expect("babble saves the motor program");
    assert!(
        program.keyframes.len() > program.lead_in + 10,
        "{program:?}"
    );
    assert_eq!(saved.models, memory.models);
    assert_eq!(saved.motor.programs.len(), 1);
    assert_eq!(
        motor_table_of(&sim),
        None,
        "babbling uploaded a motor table (a sector erase) instead of playing from RAM"
    );

    let wall = Instant::now();
    let svg = dir.path().join("perform.svg");
    let out = ok(
        sim.marionette()
            .arg("perform")
            .args(link)
            .arg("--camera")
            .arg(&camera)
            .arg("--memory")
            .arg(&memory_path)
            .args(["--concept", concept, "--json"])
            .arg("--svg")
            .arg(&svg)
            .output()
            .unwrap(),
        "perform",
    );
    let perform_s = wall.elapsed().as_secs_f64();
    let json: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("perform --json prints one JSON object");
    eprintln!("perform ({perform_s:.1} s wall): {json}");
    assert_eq!(json["concept"], concept);
    let rms = json["rms_error_fraction"]
        .as_f64()
        .expect("rms_error_fraction is a number");
    assert!(rms.is_finite() && rms <= 0.10, "rms_error_fraction {rms}");
    assert_eq!(json["recognized_as"], concept, "{json}");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<polyline"));
    assert_eq!(motor_table_of(&sim), None, "perform uploaded a motor table");
    let (erased, programs) = wear_at_exit(sim, &report);
    eprintln!("flash: {erased} sectors erased, {programs} programs");
    // Only the key store's: the provisioning and the signed counter's lease.
    assert!(erased <= 2, "{erased} sectors erased");
}

/// A client of `sim` that signs with its key.
fn signed_client(sim: &OwnedSim) -> Client<marionette_link::AnyTransport> {
    let port = sim.serial().display().to_string();
    let mut client = marionette_link::open(&port, false, ClientConfig::default()).unwrap();
    client.set_signer(Some(Signer::from_key_file(&sim.key).unwrap()));
    client
}

/// Babbles for `concept` of `memory` from the rest pose, as `marionette babble` does.
fn babble_one(
    body: &mut DeviceBody<'_, marionette_link::AnyTransport>,
    memory: &Memory,
    concept: &str,
    cfg: &PlanConfig,
) -> Result<(MotorProgram, BabbleReport), MotorError> {
    let id = memory
        .concepts
        .iter()
        .find(|c| c.name == concept)
        .expect("the concept is in the memory")
        .id;
    let rest = [1500; 8];
    let centre = observe(body, rest, cfg.babble.rate_hz)?;
    let learner = Learner {
        memory: memory.clone(),
    };
    let hmm = concept_hmm(memory, id).unwrap().clone();
    let recognised = recognised_by(&learner, id);
    learn_program(
        body,
        id,
        &hmm,
        Start {
            pose: rest,
            seen: centre,
        },
        &mut Default::default(),
        cfg,
        &recognised,
    )
}

/// The device's active motor table (sequence, length), asked unsigned (`TableStatus` is open).
fn motor_table_of(sim: &OwnedSim) -> Option<(u32, u32)> {
    let port = sim.serial().display().to_string();
    let mut client = marionette_link::open(&port, false, ClientConfig::default()).unwrap();
    let status = client.table_status(TableKind::Motor).unwrap();
    status.active.map(|a| (a.sequence, a.len))
}

/// Stops hil-sim and reads its `--flash-report` line: (sectors erased, programs).
fn wear_at_exit(sim: OwnedSim, report: &Path) -> (usize, usize) {
    sim.sim.terminate().unwrap();
    let line = std::fs::read_to_string(report).unwrap();
    let field = |name: &str| -> usize {
        line.split_whitespace()
            .find_map(|f| f.strip_prefix(name))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {name} in the flash report {line:?}"))
    };
    (field("sectors_erased="), field("programs="))
}

/// Flash wear of babbling one concept as `marionette babble` does (40 goals, up to 5 practice rounds),
/// played once from RAM and, for comparison, as one motor-table upload per play (how babbling played
/// before `PlayOnce`). Prints the figures of hil-sim's README. Minutes of wall time:
/// `cargo test --release -p marionette-tests --test motor flash_wear -- --ignored --nocapture`.
#[test]
#[ignore]
fn flash_wear_of_babbling_one_concept() {
    let dir = tempfile::tempdir().unwrap();
    let memory = learned_memory(&dir.path().join("memory.json"));
    for concept in ["brace", "tick"] {
        for via_flash in [false, true] {
            let camera = dir.path().join("camera.sock");
            let report = dir.path().join(format!("flash-{concept}-{via_flash}.txt"));
            let sim = start_owned(&[
                "--camera".as_ref(),
                camera.as_os_str(),
                "--speed".as_ref(),
                "8".as_ref(),
                "--flash-report".as_ref(),
                report.as_os_str(),
            ]);
            let mut client = signed_client(&sim);
            let camera = CameraClient::connect(camera.to_str().unwrap()).unwrap();
            let (plays, uploads) = {
                let mut body = DeviceBody::new(&mut client, &camera, 8.0);
                body.via_flash = via_flash;
                let wall = Instant::now();
                let (_, r) =
                    babble_one(&mut body, &memory, concept, &PlanConfig::default()).unwrap();
                eprintln!(
                    "{concept}: {} batches, {} practice rounds, {:.0} s wall",
                    r.batches,
                    r.practice_rounds,
                    wall.elapsed().as_secs_f64()
                );
                (r.batches + r.practice_rounds, body.uploads)
            };
            drop(client);
            std::thread::sleep(Duration::from_millis(100));
            let (erased, programs) = wear_at_exit(sim, &report);
            eprintln!(
                "{concept} {}: ~{plays} plays, {uploads} motor-table uploads, {erased} sectors erased, {programs} programs",
                if via_flash { "as motor tables" } else { "played once from RAM" }
            );
            if via_flash {
                assert!(uploads > 0 && erased >= uploads, "{erased} {uploads}");
            } else {
                assert_eq!(uploads, 0);
            }
        }
    }
}

/// A keep-alive that reaches the device after its watchdog's 500 ms of device time fails babbling with the
/// watchdog error (after the plays' retries), at the demo's speed, a lower one and a low one, instead of
/// babbling on with what the camera saw of strings walking to rest. hil-sim holds bytes to the device
/// back (`--delay-ms` of wall time: that times `--speed` of device time, 800 ms in every run); they left
/// the host on time, so device time does not wait for them (`--wait-for-host-ms` waits only for a host
/// that is quiet).
#[test]
fn a_late_keep_alive_fails_babbling_with_the_watchdog_error() {
    let dir = tempfile::tempdir().unwrap();
    let memory_path = dir.path().join("memory.json");
    learned_memory(&memory_path);
    for (speed, delay_ms) in [("32", "25"), ("8", "100"), ("2", "400")] {
        let camera = dir.path().join(format!("camera-{speed}.sock"));
        let sim = start_owned(&[
            "--camera".as_ref(),
            camera.as_os_str(),
            "--speed".as_ref(),
            speed.as_ref(),
            "--delay-prob".as_ref(),
            "0.05".as_ref(),
            "--delay-ms".as_ref(),
            delay_ms.as_ref(),
            "--fault-dir".as_ref(),
            "to-device".as_ref(),
            "--fault-seed".as_ref(),
            "3".as_ref(),
        ]);
        let port = sim.serial().display().to_string();
        let out = sim
            .marionette()
            .arg("babble")
            .args(["--port", &port, "--timeout-ms", "3000", "--speed", speed])
            .arg("--camera")
            .arg(&camera)
            .arg("--memory")
            .arg(&memory_path)
            .args(["--concept", "tick", "--goals", "2", "--rehearsals", "0"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "babbling went on at speed {speed}: {err}"
        );
        assert!(
            err.contains("keep-alive came up to")
                && err.contains("watchdog stops a program after 500 ms"),
            "speed {speed}: {err}"
        );
    }
}

/// What bounds hil-sim's speed: one concept babbled (12 goals, one practice round) at 8, 16, 32 and 64
/// times real time, with device time waiting for a quiet host (hil-sim's default) and without
/// (`--wait-for-host-ms 0`, a board's clock). Prints per run the wall time, the robot time, the plays
/// repeated after a late feed, whether babbling failed, the load average and hil-sim's `--clock-report`
/// (how fast device time ran, the plant thread's CPU, the host's longest silence while a program played,
/// watchdog trips). Minutes of wall time:
/// `cargo test --release -p marionette-tests --test motor speed_bound -- --ignored --nocapture`
/// (`MARIONETTE_SPEEDS=8,64` and `MARIONETTE_WAITS=1000` choose the runs).
#[test]
#[ignore]
fn speed_bound_of_babbling_one_concept() {
    let dir = tempfile::tempdir().unwrap();
    let memory = learned_memory(&dir.path().join("memory.json"));
    let list = |name: &str, default: &str| -> Vec<String> {
        std::env::var(name)
            .unwrap_or_else(|_| default.into())
            .split(',')
            .map(str::to_owned)
            .collect()
    };
    for wait in list("MARIONETTE_WAITS", "1000,0") {
        for speed in list("MARIONETTE_SPEEDS", "8,16,32,64") {
            let camera = dir.path().join("camera.sock");
            let report = dir.path().join(format!("clock-{speed}-{wait}.txt"));
            let sim = start_owned(&[
                "--camera".as_ref(),
                camera.as_os_str(),
                "--speed".as_ref(),
                speed.as_ref(),
                "--wait-for-host-ms".as_ref(),
                wait.as_ref(),
                "--clock-report".as_ref(),
                report.as_os_str(),
            ]);
            let mut client = signed_client(&sim);
            let camera = CameraClient::connect(camera.to_str().unwrap()).unwrap();
            let k: f64 = speed.parse().unwrap();
            let wall = Instant::now();
            let (outcome, late) = {
                let mut body = DeviceBody::new(&mut client, &camera, k);
                let cfg = PlanConfig {
                    goals: 12,
                    rehearsals: 1,
                    ..PlanConfig::default()
                };
                let outcome = babble_one(&mut body, &memory, "tick", &cfg);
                (outcome, body.late_feeds)
            };
            let wall_s = wall.elapsed().as_secs_f64();
            let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
            drop(client);
            drop(camera);
            sim.sim.terminate().unwrap();
            let clock = std::fs::read_to_string(&report).unwrap_or_default();
            let said = match &outcome {
                Ok((_, r)) => format!(
                    "robot {:.0} s ({:.0} babbling, {:.0} practice), {} batches",
                    r.body_seconds + r.rehearsal_seconds,
                    r.body_seconds,
                    r.rehearsal_seconds,
                    r.batches
                ),
                Err(e) => format!("FAILED: {e}"),
            };
            eprintln!(
                "speed {speed} wait {wait} ms: wall {wall_s:.1} s, {said}, {late} plays repeated; load {}\n  {}",
                load.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
                clock.trim()
            );
        }
    }
}
