//! `marionette web` with a person at the page, played by Debian's headless Chromium through the DevTools
//! protocol (`tests/python/browser_session.py`, Playwright for Python on the system's Chromium): 40 real
//! demonstrations drawn as pointer events at their recorded times, the oracle's answers, the server
//! killed mid-session and resumed, a mistaken answer undone, and recall mode at the end (the memory file
//! unchanged). Then the recording must be those demonstrations, and `marionette teach`
//! of it must make the same memory as the page did: one code path, whatever the front end.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use marionette_host::data::{jsonl, Demo};
use marionette_tests::{ok, python, relational, repo_root, start_owned, OwnedSim};

const DEMOS: usize = 40;
const SEED: u64 = 1;
/// The demonstration during which the server is killed and resumed.
const KILL_AT: usize = 20;
/// Before this demonstration is taught, it is taught with a mistaken first answer and undone.
const UNDO_AT: usize = 24;
/// At the end, this many of the demonstrations are drawn again in recall mode.
const RECALLED: usize = 4;
/// hil-sim's speed-up with the plant and camera (as `marionette demo` runs it).
const SPEED: &str = "8";

/// 40 demonstrations of the bundled sample, every fifth, in an order that mixes concepts and subjects.
fn shown() -> Vec<Demo> {
    let all = jsonl::load(&relational()).unwrap();
    let every_fifth: Vec<Demo> = all.into_iter().step_by(5).take(DEMOS).collect();
    assert_eq!(every_fifth.len(), DEMOS);
    (0..DEMOS)
        .map(|i| every_fifth[(i * 17) % DEMOS].clone())
        .collect()
}

/// Fails (does not skip) when the browser or Playwright is missing, saying how to get them.
fn require_browser() {
    assert!(
        Path::new("/usr/bin/chromium").is_file(),
        "no /usr/bin/chromium: apt-get install -y chromium (.ci/run does)"
    );
    let out = Command::new(python())
        .args(["-c", "import playwright"])
        .output();
    assert!(
        out.as_ref().is_ok_and(|o| o.status.success()),
        "Python package playwright is missing for {:?}: run scripts/python-env.sh and set MARIONETTE_PYTHON",
        python()
    );
}

/// Where `p` (position and time) of a recorded stroke lies from `d`'s path at the same time.
fn off_path(d: &Demo, x: f64, y: f64, t: f64) -> f64 {
    let pts = &d.points;
    let t0 = pts[0].t_ms.unwrap();
    let i = pts
        .windows(2)
        .position(|w| w[1].t_ms.unwrap() - t0 >= t)
        .unwrap_or(pts.len() - 2);
    let (a, b) = (&pts[i], &pts[i + 1]);
    let (ta, tb) = (a.t_ms.unwrap() - t0, b.t_ms.unwrap() - t0);
    let f = if tb > ta {
        ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let (px, py) = (a.x + f * (b.x - a.x), a.y + f * (b.y - a.y));
    ((px - x).powi(2) + (py - y).powi(2)).sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn a_person_at_the_page_teaches_what_teach_of_the_recording_teaches() {
    require_browser();
    let started = Instant::now();
    let sim = start_owned(&[] as &[&str]);
    let dir = tempfile::tempdir().unwrap();
    let demos = shown();
    let shown_path = dir.path().join("shown.jsonl");
    jsonl::save(&shown_path, &demos).unwrap();
    let (memory, record, report) = (
        dir.path().join("web.json"),
        dir.path().join("web.jsonl"),
        dir.path().join("report.json"),
    );
    let shots = repo_root().join("out/web");
    std::fs::create_dir_all(&shots).unwrap();
    let log = dir.path().join("server.log");
    let report = drive(&sim, &memory, &shown_path, &report, &log, |driver| {
        driver
            .arg("--record")
            .arg(&record)
            .args(["--seed", &SEED.to_string(), "--odd-rate"])
            .args(["--kill-at", &KILL_AT.to_string()])
            .args(["--undo-at", &UNDO_AT.to_string()])
            // A kill after the undo whichever demonstration first gets a No after KILL_AT (the page's
            // pointer events, and so its guesses, vary from run to run).
            .args(["--kill-after-answer", &(UNDO_AT + 2).to_string()])
            .args(["--recall", &RECALLED.to_string()])
            // The page hears from the server within a second or two; a minute of silence is a failure.
            .args(["--wait-s", "60"])
            .args(["--screenshot-at", "14", "--screenshot"])
            .arg(shots.join("screenshot.png"));
    });

    // A page elsewhere cannot reach the robot through the person's browser.
    let origin = &report["origin"];
    assert_eq!(origin["same_origin_page"], 200, "{origin}");
    assert_eq!(origin["foreign_origin_page"], 403, "{origin}");
    assert_eq!(origin["foreign_host_page"], 403, "{origin}");
    assert_eq!(origin["foreign_origin_socket"], 403, "{origin}");

    // Early guesses appeared while each stroke was drawn, once the device held a model.
    let entries = report["demos"].as_array().unwrap();
    assert_eq!(entries.len(), DEMOS);
    for (i, e) in entries.iter().enumerate().skip(1) {
        assert!(
            !e["early"].as_array().unwrap().is_empty(),
            "no early guess while demonstration {i} was drawn: {e}"
        );
    }
    // Once the memory holds two concepts, the device's early guesses carry their margin (the leader's lead
    // over the best model of any other concept, never negative), and the page shows it under the stroke.
    let later: Vec<&serde_json::Value> = entries
        .iter()
        .skip(10)
        .flat_map(|e| e["early"].as_array().unwrap())
        .collect();
    let margins: Vec<f64> = later.iter().filter_map(|g| g[2].as_f64()).collect();
    assert!(
        margins.len() * 2 >= later.len() && margins.iter().all(|m| *m >= 0.0),
        "{} of {} early guesses with a margin: {margins:?}",
        margins.len(),
        later.len()
    );
    let shown_margin = entries
        .iter()
        .filter(|e| {
            e["early_text"]
                .as_str()
                .is_some_and(|t| t.contains("ahead by"))
        })
        .count();
    assert!(
        shown_margin >= DEMOS / 2,
        "the page showed a margin under only {shown_margin} strokes"
    );
    // The server was killed while demonstration KILL_AT was being taught, and the resumed one asked about
    // it again; and (unless that kill already came after a No) once more after a journaled No, which the
    // resumed session replays.
    let killed = &entries[KILL_AT];
    assert_eq!(killed["resumed"], true, "{killed}");
    assert!(killed["resumed_question"].is_string(), "{killed}");
    let kills: Vec<(usize, &serde_json::Value)> = entries
        .iter()
        .enumerate()
        .filter(|(_, e)| e["resumed"] == true)
        .map(|(i, e)| (i, &e["killed_after"]))
        .collect();
    assert!(
        kills.iter().any(|(_, a)| *a == &serde_json::json!(["no"])),
        "no kill after a journaled No: {kills:?}"
    );

    // A mistaken answer changed the memory, and the undo put back exactly the memory from before that
    // demonstration (the later kill's --resume replays the journal with the undo in it, and the memory
    // `teach` of the recording makes, below, is the page's).
    let undo = &report["undo"];
    assert_eq!(undo["demo"], UNDO_AT, "{undo}");
    assert_eq!(undo["undone"], UNDO_AT, "{undo}");
    assert!(
        undo["answers"][0].as_str().unwrap().ends_with("(mistake)"),
        "{undo}"
    );
    assert_eq!(undo["changed_by_mistake"], true, "{undo}");
    assert_eq!(undo["restored"], true, "{undo}");
    assert!(
        kills.iter().any(|(k, _)| *k > UNDO_AT),
        "no kill and resume after the undo: {kills:?}"
    );

    // Recall mode: the robot only recognises; the memory file and the recording stay as they were.
    let recall = &report["recall"];
    let strokes = recall["strokes"].as_array().unwrap();
    assert_eq!(strokes.len(), RECALLED, "{recall}");
    let right = strokes
        .iter()
        .filter(|s| s["recognised"] == s["concept"])
        .count();
    assert!(
        right + 1 >= RECALLED,
        "recall mode recognised {right} of {RECALLED}: {recall}"
    );
    assert_eq!(recall["memory_unchanged"], true, "{recall}");
    assert_eq!(recall["recording_unchanged"], true, "{recall}");

    // The recording holds the demonstrations as drawn: each point within a pixel of the demo's path at
    // its time, the stroke's end within 20 ms, the concept as the answers made it.
    let recorded = jsonl::load(&record).unwrap();
    assert_eq!(recorded.len(), DEMOS, "one line per demonstration");
    for (r, d) in recorded.iter().zip(&demos) {
        assert_eq!(r.concept, d.concept, "{}", d.id);
        assert_eq!(r.subject.as_deref(), Some("browser"));
        let worst = r
            .points
            .iter()
            .map(|p| off_path(d, p.x, p.y, p.t_ms.unwrap()))
            .fold(0.0, f64::max);
        assert!(worst <= 1.0, "{}: a point {worst:.2} px off the path", d.id);
        let end = |x: &Demo| x.points.last().unwrap().t_ms.unwrap() - x.points[0].t_ms.unwrap();
        assert!(
            (end(r) - end(d)).abs() <= 20.0,
            "{}: lasts {} ms recorded, {} ms drawn",
            d.id,
            end(r),
            end(d)
        );
    }

    // The same memory from `teach` of the recording, with the same seed and the oracle's answers.
    let replayed = dir.path().join("teach.json");
    teach_recording(&sim, &record, &replayed, &[]);
    let (web, teach) = (load(&memory), load(&replayed));
    for key in ["concepts", "models", "demos_seen"] {
        assert_eq!(web[key], teach[key], "the memories differ in {key}");
    }
    assert_eq!(web, teach, "the memories differ");

    let settled: Vec<f64> = entries
        .iter()
        .filter_map(|e| e["settled"].as_f64())
        .collect();
    let question: Vec<f64> = entries
        .iter()
        .filter_map(|e| e["pen_up_to_question_ms"].as_f64())
        .collect();
    eprintln!(
        "browser session: {DEMOS} demonstrations in {:.0} s; the device's early guess settled at a median {:.0} % of \
         the stroke ({} strokes); pen-up to the first question: median {:.0} ms; the server killed during \
         demonstration {KILL_AT} after the answers {} and resumed, asked again: {}; kills (demo, answers before): {kills:?}",
        started.elapsed().as_secs_f64(),
        100.0 * median(settled.clone()),
        settled.len(),
        median(question),
        killed["killed_after"],
        killed["resumed_question"]
    );
}

/// With hil-sim's plant and camera: a tick (new: named, babbled for), a tick again (guessed, performed),
/// a circle (the tick guessed and performed, No, new: babbled for). The page must get babbling's progress
/// for each new concept, up to every goal done, and the camera's frames of the hand while the tick is
/// performed, the hand moving.
#[test]
fn the_page_shows_babbling_and_the_hand_as_the_camera_sees_it() {
    require_browser();
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let camera = dir.path().join("camera");
    let sim = start_owned(&[
        std::ffi::OsStr::new("--camera"),
        camera.as_os_str(),
        std::ffi::OsStr::new("--speed"),
        std::ffi::OsStr::new(SPEED),
    ]);
    let all = jsonl::load(&relational()).unwrap();
    let of = |c: &str, k: usize| {
        all.iter()
            .filter(|d| d.concept == c)
            .nth(k)
            .unwrap()
            .clone()
    };
    let demos = vec![of("tick", 0), of("tick", 5), of("circle", 0)];
    let shown_path = dir.path().join("shown.jsonl");
    jsonl::save(&shown_path, &demos).unwrap();
    let (memory, report, log) = (
        dir.path().join("web.json"),
        dir.path().join("report.json"),
        dir.path().join("server.log"),
    );
    let report = drive(&sim, &memory, &shown_path, &report, &log, |driver| {
        driver
            .arg("--camera")
            .arg(&camera)
            .args(["--speed", SPEED, "--seed", &SEED.to_string()])
            // Babbling a concept takes a minute or so of the device's time; the page hears of each goal.
            .args(["--wait-s", "120"]);
    });
    let entries = report["demos"].as_array().unwrap();
    assert_eq!(entries.len(), demos.len());

    // Babbling for each new concept, step by step to its end, the time left said once it is known.
    for i in [0, 2] {
        let b = entries[i]["babbling"].as_array().unwrap();
        let last = b
            .last()
            .unwrap_or_else(|| panic!("no babbling shown for demo {i}: {}", entries[i]));
        assert_eq!(last["done"], true, "demo {i}: {last}");
        let goals = last["goals"].as_u64().unwrap();
        assert!(goals > 0 && last["goals_done"] == goals, "demo {i}: {last}");
        assert!(
            last["reached"].as_u64().unwrap() <= goals
                && last["robot_seconds"].as_f64().unwrap() > 0.0,
            "demo {i}: {last}"
        );
        let done: Vec<u64> = b
            .iter()
            .map(|m| m["goals_done"].as_u64().unwrap())
            .collect();
        assert!(done.windows(2).all(|w| w[0] <= w[1]), "demo {i}: {done:?}");
        assert!(
            b.len() as u64 > goals,
            "demo {i}: a message per goal: {} for {goals}",
            b.len()
        );
        assert!(
            b.iter()
                .any(|m| m["left_s"].as_f64().is_some_and(|s| s > 0.0)),
            "demo {i}: never a time left"
        );
    }
    assert!(
        entries[1]["babbling"].as_array().unwrap().is_empty(),
        "{}",
        entries[1]
    );

    // The tick's program played for demo 1 (and as the first guess for the circle): the page got the
    // hand's camera frames while it played, and the hand moved.
    for i in [1, 2] {
        let e = &entries[i];
        assert_eq!(e["guesses"][0]["name"], "tick", "{e}");
        assert_eq!(e["guesses"][0]["performed"], true, "{e}");
        let p = &e["performances"][0];
        let frames = p["frames"].as_array().unwrap();
        let xy: Vec<[f64; 2]> = frames
            .iter()
            .map(|f| [f[1].as_f64().unwrap(), f[2].as_f64().unwrap()])
            .collect();
        let spread = |k: usize| {
            let (lo, hi) = xy.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p[k]), hi.max(p[k]))
            });
            hi - lo
        };
        assert!(
            xy.len() >= 10,
            "demo {i}: {} camera frames during the performance",
            xy.len()
        );
        assert!(
            spread(0).max(spread(1)) >= 5.0,
            "demo {i}: the hand did not move: {xy:?}"
        );
        let t: Vec<f64> = frames.iter().map(|f| f[0].as_f64().unwrap()).collect();
        assert!(
            t.windows(2).all(|w| w[0] <= w[1]),
            "demo {i}: frames out of order"
        );
    }
    assert_eq!(entries[2]["learned"], "circle");
    eprintln!(
        "browser session with the camera: {} demonstrations in {:.0} s; babbling: {}; performances: {} and {} camera frames over {:.1} and {:.1} s of the camera's clock",
        demos.len(),
        started.elapsed().as_secs_f64(),
        [0, 2]
            .map(|i| {
                let l = entries[i]["babbling"].as_array().unwrap().last().unwrap().clone();
                format!("{} of {} goals in {:.0} s robot time, {:.0} s wall", l["reached"], l["goals"], l["robot_seconds"].as_f64().unwrap(), l["elapsed_s"].as_f64().unwrap())
            })
            .join("; "),
        entries[1]["performances"][0]["frames"].as_array().unwrap().len(),
        entries[2]["performances"][0]["frames"].as_array().unwrap().len(),
        span(&entries[1]),
        span(&entries[2]),
    );
}

/// `marionette web --reject`: a brace, a tick, a circle and each again (a lone brace exemplar explains no
/// tick, and neither explains a circle; a lone circle exemplar would explain either). The device rejects
/// the tick and the circle, and the page asks "is it a new concept?" first: the tick's question is left open by a kill
/// and asked again after --resume; the circle is first answered "not new" by mistake and undone, then
/// answered "new" and the server killed before the name: the resumed page asks the name, not the question
/// again (the journaled answer is replayed). Each new concept after the question costs no punishment; the
/// settle figure follows the device's own "none of the concepts"; and `teach --reject` of the recording
/// makes the page's memory.
#[test]
fn the_page_asks_whether_a_drawing_the_robot_rejects_is_a_new_concept() {
    require_browser();
    let started = Instant::now();
    let sim = start_owned(&[] as &[&str]);
    let dir = tempfile::tempdir().unwrap();
    let all = jsonl::load(&relational()).unwrap();
    let of = |c: &str, k: usize| {
        all.iter()
            .filter(|d| d.concept == c)
            .nth(k)
            .unwrap()
            .clone()
    };
    let demos: Vec<Demo> = (0..2)
        .flat_map(|k| ["brace", "tick", "circle"].map(|c| of(c, k)))
        .collect();
    let shown_path = dir.path().join("shown.jsonl");
    jsonl::save(&shown_path, &demos).unwrap();
    let (memory, record, report, log) = (
        dir.path().join("web.json"),
        dir.path().join("web.jsonl"),
        dir.path().join("report.json"),
        dir.path().join("server.log"),
    );
    let report = drive(&sim, &memory, &shown_path, &report, &log, |driver| {
        driver
            .arg("--record")
            .arg(&record)
            .args(["--reject", "--seed", &SEED.to_string()])
            .args([
                "--kill-at",
                "1",
                "--undo-at",
                "2",
                "--kill-after-answer",
                "2",
            ])
            .args(["--wait-s", "60"]);
    });
    let entries = report["demos"].as_array().unwrap();
    assert_eq!(entries.len(), demos.len());
    // The tick: asked, killed with the question open, asked again, new, no guess punished.
    let (tick, circle) = (&entries[1], &entries[2]);
    assert_eq!(tick["asked_new"], true, "{tick}");
    assert_eq!(tick["resumed_question"], "ask_new", "{tick}");
    assert_eq!(
        tick["answers"],
        serde_json::json!(["new", "name"]),
        "{tick}"
    );
    // The mistaken "not new" for the circle was undone: the memory file is exactly what it was.
    let undo = &report["undo"];
    assert_eq!(undo["answers"][0], "not new (mistake)", "{undo}");
    assert_eq!(undo["changed_by_mistake"], true, "{undo}");
    assert_eq!(undo["restored"], true, "{undo}");
    // Then "new", the kill before the name; the resumed session replays the answer and asks the name.
    assert_eq!(
        circle["killed_after"],
        serde_json::json!(["new"]),
        "{circle}"
    );
    assert_eq!(circle["resumed_question"], "ask_name", "{circle}");
    assert_eq!(circle["learned"], "circle", "{circle}");
    for e in [tick, circle] {
        assert!(e["guesses"].as_array().unwrap().is_empty(), "{e}");
        // The device's early guesses ended on "none of the concepts", and the settle figure is that
        // answer's (not 1, as when it was measured against the nearest concept).
        let early = e["early"].as_array().unwrap();
        assert_eq!(early.last().unwrap()[1], "", "{e}");
        assert!(e["settled"].as_f64().is_some_and(|s| s < 1.0), "{e}");
    }
    // A taught concept's later drawings are guessed and rewarded.
    for e in &entries[3..] {
        assert_eq!(e["answers"][0], "yes", "{e}");
    }

    // `teach --reject` of the recording makes the page's memory.
    let replayed = dir.path().join("teach.json");
    teach_recording(&sim, &record, &replayed, &["--reject"]);
    assert_eq!(load(&memory), load(&replayed), "the memories differ");
    eprintln!(
        "browser session with rejection: {} demonstrations in {:.0} s; settled at {} and {} for the rejected \
         tick and circle",
        demos.len(),
        started.elapsed().as_secs_f64(),
        tick["settled"],
        circle["settled"]
    );
}

/// `marionette teach` of a page's recording into `memory`, with the oracle's answers and the page's seed:
/// what the page taught must be what this teaches.
fn teach_recording(sim: &OwnedSim, record: &Path, memory: &Path, extra: &[&str]) {
    ok(
        sim.marionette()
            .args(["teach", "--teacher", "oracle", "--timeout-ms", "2000"])
            .args(extra)
            .arg("--port")
            .arg(sim.serial())
            .arg("--data")
            .arg(record)
            .arg("--memory")
            .arg(memory)
            .args(["--seed", &SEED.to_string()])
            .output()
            .unwrap(),
        &format!("teach {} of the recording", extra.join(" ")),
    );
}

/// A memory file as JSON.
fn load(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Seconds of the camera's clock the first performance's frames span.
fn span(e: &serde_json::Value) -> f64 {
    let f = e["performances"][0]["frames"].as_array().unwrap();
    let t = |i: usize| f[i][0].as_f64().unwrap();
    (t(f.len() - 1) - t(0)) / 1000.0
}

/// Runs the page's driver (`tests/python/browser_session.py`) against `sim`: the server with `memory`,
/// the demonstrations in `shown`, its report to `report` and the server's log to `log`, and what `configure`
/// adds; bounded, and failing with the driver's output and the server's log. Returns the driver's report.
fn drive(
    sim: &OwnedSim,
    memory: &Path,
    shown: &Path,
    report: &Path,
    log: &Path,
    configure: impl FnOnce(&mut Command),
) -> serde_json::Value {
    let mut driver = Command::new(python());
    driver
        .arg(repo_root().join("tests/python/browser_session.py"))
        .arg("--marionette")
        .arg(sim.marionette().get_program())
        .arg("--port")
        .arg(sim.serial())
        .arg("--memory")
        .arg(memory)
        .arg("--demos")
        .arg(shown)
        .arg("--out")
        .arg(report)
        .arg("--server-log")
        .arg(log)
        .env("MARIONETTE_KEY", &sim.key);
    configure(&mut driver);
    let out = run_bounded(driver, Duration::from_secs(900));
    let server_log = std::fs::read_to_string(log).unwrap_or_default();
    assert!(
        out.status.success(),
        "the browser session failed ({}):\n{}\n{}\nserver:\n{server_log}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap()
}

/// Runs `c`; after `limit` asks it to stop (SIGTERM: the driver then stops its server and browser) and
/// kills it 20 s later.
fn run_bounded(mut c: Command, limit: Duration) -> std::process::Output {
    let mut child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starting the browser driver");
    // Read as it comes, so that a chatty driver never blocks on a full pipe.
    let readers = [read_all(child.stdout.take()), read_all(child.stderr.take())];
    let status = wait_bounded(&mut child, limit).unwrap_or_else(|| {
        terminate(&child);
        wait_bounded(&mut child, Duration::from_secs(20)).unwrap_or_else(|| {
            let _ = child.kill();
            child.wait().expect("the killed driver")
        })
    });
    let [stdout, stderr] = readers.map(|r| r.join().expect("a pipe reader"));
    std::process::Output {
        status,
        stdout,
        stderr,
    }
}

fn read_all(pipe: Option<impl std::io::Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut out = Vec::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_end(&mut out);
        }
        out
    })
}

fn wait_bounded(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().expect("the driver's status") {
            return Some(s);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn terminate(child: &Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
}
