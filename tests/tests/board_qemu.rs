//! The STM32F405 board image, unchanged, under QEMU `netduinoplus2` (issue 11), end to end: started by
//! `firmware/boards/stm32f405/qemu.sh` through marionette-link's launcher, `marionette info` names the
//! board, its capacities and its fallbacks; one fold of the relational sample taught and recalled through
//! it gives the recall `hil-sim` gives; a motor program pushed and played sets TIM3/TIM4's compare registers
//! (read from outside through QEMU's monitor, QMP `xp`) to the pulses the player computes, within limits
//! and slew; `stop` holds them; a silent link walks them to rest. The board boots provisionable under QEMU
//! (its provisioning input reads low): the test gives it a key first, as its owner would, and signs every
//! command after that.
//!
//! Ignored by default: it takes about 6 minutes, most of them the taught fold's table uploads through QEMU's
//! emulated USART (about 16 KB/s). `.ci/run` runs it with `--ignored` after building the image. Without
//! `qemu-system-arm` it says so and passes, except under CI (`CI` set), where it fails.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use marionette_link::{ClientConfig, EmulatorProcess, Signer, READY_TIMEOUT};
use marionette_protocol::table::{motor_table, ProgramSpec};
use marionette_protocol::{TableKind, CHANNELS};
use marionette_tests::{
    chain, marionette, ok, recall, recall_json_of, repo_root, split, start_owned, teach,
    teach_with_timeout,
};

/// Reply timeout for the commands sent to the emulated board (see where `teach` runs).
const BOARD_TIMEOUT_MS: u32 = 10_000;

/// TIM3's CCR1..CCR4 (servos 0–3) and TIM4's (servos 4–7).
const CCR: [u32; 2] = [0x4000_0434, 0x4000_0834];
/// The player's defaults (firmware `PlayerConfig::DEFAULT`): limits, rest, slew per 20 ms frame, and the
/// slower slew of the watchdog's walk to rest.
const MIN_US: u32 = 1000;
const MAX_US: u32 = 2000;
const REST_US: u32 = 1500;
const STEP_US: u32 = 20;
const REST_STEP_US: u32 = 5;

fn board_elf() -> PathBuf {
    std::env::var_os("MARIONETTE_BOARD_ELF").map_or_else(
        || {
            repo_root().join(
                "firmware/boards/stm32f405/target/thumbv7em-none-eabihf/release/marionette-stm32f405",
            )
        },
        PathBuf::from,
    )
}

/// QEMU's machine protocol over its Unix socket: one JSON object per line.
struct Qmp {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Qmp {
    fn connect(path: &Path) -> Self {
        let stream = UnixStream::connect(path)
            .unwrap_or_else(|e| panic!("connecting to QMP at {}: {e}", path.display()));
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut q = Qmp {
            reader: BufReader::new(stream.try_clone().unwrap()),
            writer: stream,
        };
        let mut greeting = String::new();
        q.reader.read_line(&mut greeting).unwrap();
        assert!(greeting.contains("QMP"), "QMP greeting: {greeting}");
        q.execute(serde_json::json!({"execute": "qmp_capabilities"}));
        q
    }

    /// Sends a command and returns its `return`, skipping asynchronous events.
    fn execute(&mut self, cmd: serde_json::Value) -> serde_json::Value {
        writeln!(self.writer, "{cmd}").unwrap();
        loop {
            let mut line = String::new();
            self.reader
                .read_line(&mut line)
                .expect("a QMP reply within 10 s");
            let v: serde_json::Value =
                serde_json::from_str(&line).unwrap_or_else(|e| panic!("QMP sent {line:?}: {e}"));
            if let Some(r) = v.get("return") {
                return r.clone();
            }
            assert!(v.get("error").is_none(), "QMP refused {cmd}: {v}");
        }
    }

    /// What the monitor prints for `command` (`info registers`, `xp ...`).
    fn monitor(&mut self, command: &str) -> String {
        let r = self.execute(serde_json::json!({
            "execute": "human-monitor-command",
            "arguments": {"command-line": command}
        }));
        r.as_str().unwrap_or_default().to_owned()
    }

    /// `n` words of guest memory at `addr`, through the monitor's `xp`.
    fn words(&mut self, addr: u32, n: usize) -> Vec<u32> {
        let text = self.monitor(&format!("xp /{n}wx {addr:#x}"));
        let text = text.as_str();
        let words: Vec<u32> = text
            .lines()
            .flat_map(|l| l.split_once(':').map_or("", |(_, w)| w).split_whitespace())
            .map(|w| u32::from_str_radix(w.trim_start_matches("0x"), 16).unwrap())
            .collect();
        assert_eq!(words.len(), n, "xp printed {text:?}");
        words
    }

    /// The eight compare registers, with the time they were read.
    fn pulses(&mut self) -> Sample {
        let mut us = [0; CHANNELS];
        for (t, addr) in CCR.iter().enumerate() {
            us[4 * t..4 * t + 4].copy_from_slice(&self.words(*addr, 4));
        }
        Sample {
            at: Instant::now(),
            us,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    at: Instant,
    us: [u32; CHANNELS],
}

/// Where the player's walk from `from` toward `goal` (clamped to the limits) is after `k` frames of `step`.
fn walk(from: u32, goal: u32, step: u32, k: u32) -> u32 {
    let goal = goal.clamp(MIN_US, MAX_US);
    if goal >= from {
        (from + step * k).min(goal)
    } else {
        from.saturating_sub(step * k).max(goal)
    }
}

/// Checks that every sample is a frame of the walk `from` → `goal` (each timer's four channels at one
/// frame count, frame counts never going back) and within the limits; returns the last frame count per
/// timer.
fn check_walk(
    samples: &[Sample],
    from: [u32; CHANNELS],
    goal: [u32; CHANNELS],
    step: u32,
) -> [u32; 2] {
    let mut last_k = [0u32; 2];
    for s in samples {
        assert!(
            s.us.iter().all(|&p| (MIN_US..=MAX_US).contains(&p)),
            "pulses {:?} outside {MIN_US}..={MAX_US} µs",
            s.us
        );
        for (t, last) in last_k.iter_mut().enumerate() {
            let ch = 4 * t..4 * t + 4;
            let k = (*last..=400)
                .find(|&k| ch.clone().all(|c| walk(from[c], goal[c], step, k) == s.us[c]))
                .unwrap_or_else(|| {
                    panic!(
                        "TIM{} registers {:?} are no frame (from frame {}) of the walk {:?} -> {:?} at {step} µs/frame",
                        3 + t,
                        &s.us[ch.clone()],
                        *last,
                        &from[ch.clone()],
                        &goal[ch.clone()]
                    )
                });
            *last = k;
        }
    }
    last_k
}

/// Samples the registers for `span`, feeding the link watchdog every 100 ms when `client` is given.
fn sample_for(
    qmp: &mut Qmp,
    mut client: Option<&mut marionette_link::Client<marionette_link::AnyTransport>>,
    span: Duration,
) -> Vec<Sample> {
    let (start, mut fed) = (Instant::now(), Instant::now());
    let mut out = Vec::new();
    while start.elapsed() < span {
        out.push(qmp.pulses());
        if let Some(c) = client.as_deref_mut() {
            if fed.elapsed() > Duration::from_millis(100) {
                c.keep_alive()
                    .unwrap_or_else(|e| panic!("keep-alive: {}", chain(&e)));
                fed = Instant::now();
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

/// The pulses the player's walk reaches: `goal` within the limits.
fn clamped(goal: [u32; CHANNELS]) -> [u32; CHANNELS] {
    goal.map(|g| g.clamp(MIN_US, MAX_US))
}

fn motor_checks(serial: &str, key: &Path, qmp_path: &Path) {
    // Program 1 spreads the channels over the range, one beyond the upper limit (clamped to 2000 µs);
    // program 2 sends every channel to 1900 µs. Constant keyframes: each frame is a slew step toward
    // them, whatever the frame's phase, so every register value is predictable exactly.
    let p1: [u16; CHANNELS] = [1000, 1200, 1400, 1600, 1800, 2000, 2400, 1100];
    let p2: [u16; CHANNELS] = [1900; CHANNELS];
    let table = motor_table(&[
        ProgramSpec {
            concept_id: 1,
            timing: marionette_protocol::table::Timing::from_rate_hz(1),
            keyframes: &[p1, p1, p1],
        },
        ProgramSpec {
            concept_id: 2,
            timing: marionette_protocol::table::Timing::from_rate_hz(1),
            keyframes: &[p2, p2, p2],
        },
    ])
    .unwrap();
    let cfg = ClientConfig {
        timeout: Duration::from_millis(2000),
        ..ClientConfig::default()
    };
    let signer = Signer::from_key_file(key).unwrap_or_else(|e| panic!("{}", chain(&e)));
    let mut client = marionette_link::open_with(serial, false, cfg, Some(signer))
        .unwrap_or_else(|e| panic!("connecting to the board: {}", chain(&e)));
    client
        .upload(TableKind::Motor, &table)
        .unwrap_or_else(|e| panic!("uploading the motor table: {}", chain(&e)));
    let mut qmp = Qmp::connect(qmp_path);
    let rest = [REST_US; CHANNELS];
    assert_eq!(
        qmp.pulses().us,
        rest,
        "the servos rest at 1500 µs before any program"
    );

    // Play program 1: a slew-limited walk from rest to its (clamped) pose.
    let goal1 = p1.map(u32::from);
    client.play(1).unwrap();
    let played = sample_for(&mut qmp, Some(&mut client), Duration::from_millis(1500));
    check_walk(&played, rest, goal1, STEP_US);
    let reached = played.last().unwrap().us;
    assert_eq!(
        reached,
        clamped(goal1),
        "program 1's pose, clamped to the limits, within 1.5 s"
    );
    // 500 µs at 20 µs per 20 ms frame: the walk takes 25 frames, half a second of device time.
    let moving = played.iter().filter(|s| s.us != reached).count();
    let first_at = played.iter().find(|s| s.us == reached).unwrap().at;
    let walk_time = first_at.duration_since(played[0].at);
    eprintln!(
        "program 1: {} samples, {moving} while moving, pose reached after {walk_time:?} (25 frames = 500 ms)",
        played.len()
    );
    assert!(
        walk_time >= Duration::from_millis(350) && walk_time <= Duration::from_millis(1200),
        "the 25-frame walk took {walk_time:?} of wall time: the device's 20 ms frames do not keep time"
    );

    // Program 2, then stop mid-walk: the registers hold where they are.
    let goal2 = p2.map(u32::from);
    client.play(2).unwrap();
    let before = sample_for(&mut qmp, Some(&mut client), Duration::from_millis(150));
    client.stop().unwrap();
    let stopped_at = Instant::now();
    let after = sample_for(&mut qmp, Some(&mut client), Duration::from_millis(600));
    let mut walked = before.clone();
    walked.extend(&after);
    check_walk(&walked, reached, goal2, STEP_US);
    let settled: Vec<&Sample> = after
        .iter()
        .filter(|s| s.at > stopped_at + Duration::from_millis(50))
        .collect();
    let held = settled[0].us;
    assert!(
        settled.iter().all(|s| s.us == held),
        "after stop the registers keep changing: {:?}",
        settled.iter().map(|s| s.us).collect::<Vec<_>>()
    );
    assert!(
        held[0] < 1900,
        "stop came mid-walk (servo 0 at {} µs)",
        held[0]
    );
    eprintln!("stop: held at {held:?}");

    // Play again and let the link fall silent: after 500 ms the watchdog walks the strings to rest.
    client.play(2).unwrap();
    let silent = Instant::now();
    let mut watched = Vec::new();
    while silent.elapsed() < Duration::from_secs(6) {
        let s = qmp.pulses();
        watched.push(s);
        if s.us == rest && silent.elapsed() > Duration::from_millis(500) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let rested = watched.last().unwrap();
    assert_eq!(
        rested.us, rest,
        "a silent link walks every servo to rest within 6 s"
    );
    for w in watched.windows(2) {
        let frames = (w[1].at.duration_since(w[0].at).as_millis() as u32).div_ceil(20) + 2;
        for c in 0..CHANNELS {
            let d = w[1].us[c].abs_diff(w[0].us[c]);
            assert!(
                d <= STEP_US * frames,
                "servo {c} jumped {d} µs in {frames} frames"
            );
        }
    }
    let back: Vec<Sample> = watched
        .iter()
        .skip_while(|s| s.at < silent + Duration::from_millis(700))
        .copied()
        .collect();
    if let Some(first) = back.first() {
        check_walk(&back, first.us, rest, REST_STEP_US);
    }
    eprintln!(
        "watchdog: at rest {:?} after the link fell silent",
        rested.at.duration_since(silent)
    );
}

#[test]
#[ignore = "about 6 minutes under QEMU; .ci/run runs it with --ignored after building the board image"]
fn the_board_image_under_qemu_is_taught_recalls_like_hil_sim_and_drives_its_servo_timers() {
    let qemu = Command::new("qemu-system-arm").arg("--version").output();
    if !qemu.is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "qemu-system-arm is missing, and CI must run this test (apt-get install -y qemu-system-arm)"
        );
        eprintln!("SKIPPED: qemu-system-arm is not installed (Debian: apt-get install -y qemu-system-arm)");
        return;
    }
    let elf = board_elf();
    assert!(
        elf.is_file(),
        "no board image at {}: run `cargo build --release` in firmware/boards/stm32f405 (or set MARIONETTE_BOARD_ELF)",
        elf.display()
    );
    let script = repo_root().join("firmware/boards/stm32f405/qemu.sh");
    let board = EmulatorProcess::spawn(&script, [&elf], &["serial", "qmp"], READY_TIMEOUT)
        .unwrap_or_else(|e| panic!("starting {}: {}", script.display(), chain(&e)));
    let serial = board.ready().get("serial").unwrap().display().to_string();
    let qmp = board.ready().get("qmp").unwrap().to_owned();

    let info = ok(
        marionette()
            .args(["info", "--timeout-ms", "10000", "--port", &serial])
            .output()
            .unwrap(),
        "info",
    );
    let info = String::from_utf8_lossy(&info.stdout).into_owned();
    eprintln!("{info}");
    for line in [
        "board: pyboard v1.1 (STM32F405RG)",
        "capacities: 64 models of up to 16 states in 4 dimensions, 8 servo channels, 64 motor programs, model table 40928 B, motor table 3040 B, packets 1024 B",
        "clock: internal oscillator, 16 MHz (the crystal and the PLL did not start)",
        "storage: volatile RAM (tables are lost at reset: the flash did not answer)",
        "CAN: none (no controller answered)",
        "provisioning input: asserted at boot",
    ] {
        assert!(info.lines().any(|l| l == line), "info lacks {line:?}:\n{info}");
    }

    // The owner's key, given to the board in its provisioning state (which the key ends).
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("board.key");
    ok(
        marionette()
            .arg("keygen")
            .arg("--out")
            .arg(&key)
            .output()
            .unwrap(),
        "marionette keygen",
    );
    ok(
        marionette()
            .args(["provision", "--port", &serial])
            .args(["--timeout-ms", &BOARD_TIMEOUT_MS.to_string()])
            .arg("--key")
            .arg(&key)
            .output()
            .unwrap(),
        "marionette provision of the board",
    );

    // One fold taught and recalled through the board, then through hil-sim: the same recall.
    let fold = 0;
    let (train, test) = split(dir.path(), fold);
    let started = Instant::now();
    // QEMU delivers the emulated USART's bytes one per guest read, at the pace its I/O thread is scheduled:
    // on a loaded machine a reply can take seconds, never lost (the pty is flow-controlled). Long reply
    // timeouts cost nothing there and keep a starved emulator from being taken for a lost device.
    ok(
        teach_with_timeout(
            &serial,
            false,
            &train,
            &dir.path().join("board.json"),
            fold,
            BOARD_TIMEOUT_MS,
            &[],
        )
        .env("MARIONETTE_KEY", &key)
        .output()
        .unwrap(),
        "teach through the board under QEMU",
    );
    let mut on_board = marionette();
    on_board
        .args(["recall", "--json", "--port", &serial])
        .args(["--timeout-ms", &BOARD_TIMEOUT_MS.to_string()])
        .arg("--data")
        .arg(&test)
        .env("MARIONETTE_KEY", &key);
    let on_board = recall_json_of(on_board);
    let board_time = started.elapsed();
    // hil-sim as its owner runs it: provisioned, every request signed.
    let sim = start_owned(&[] as &[&str]);
    let sim_port = sim.serial().display().to_string();
    let started = Instant::now();
    ok(
        teach(
            &sim_port,
            false,
            &train,
            &dir.path().join("sim.json"),
            fold,
            &[],
        )
        .env("MARIONETTE_KEY", &sim.key)
        .output()
        .unwrap(),
        "teach through hil-sim",
    );
    let mut on_sim = recall(&sim_port, false, &test);
    on_sim.env("MARIONETTE_KEY", &sim.key);
    let on_sim = recall_json_of(on_sim);
    let sim_time = started.elapsed();
    eprintln!(
        "fold {fold}: accuracy {} through the board under QEMU ({board_time:?}), {} through hil-sim ({sim_time:?})",
        on_board["accuracy"], on_sim["accuracy"]
    );
    assert_eq!(on_board["demos"], on_sim["demos"]);
    assert_eq!(
        on_board["recognised"], on_sim["recognised"],
        "the board and hil-sim recognise the held-out demos differently"
    );
    assert_eq!(on_board["accuracy"], on_sim["accuracy"]);
    assert!(on_board["accuracy"].as_f64().unwrap() >= 0.9);

    motor_checks(&serial, &key, &qmp);
}
