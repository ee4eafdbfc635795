//! No command writes over one of its inputs, a file that is not its own earlier output, a symbolic link's
//! target or a device node (the real binary, each refusal before any work; `--force` where replacing is
//! meant).

use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_marionette"))
}

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl")
}

/// The first 20 demos of the bundled sample, copied into `dir`.
fn small_data(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(sample()).unwrap();
    let p = dir.join("d.jsonl");
    let lines: Vec<&str> = text.lines().take(20).collect();
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

fn split(data: &Path, train: &Path, test: &Path, extra: &[&str]) -> Output {
    bin()
        .args(["split", "--folds", "2", "--fold", "0", "--data"])
        .arg(data)
        .arg("--train")
        .arg(train)
        .arg("--test")
        .arg(test)
        .args(extra)
        .output()
        .unwrap()
}

/// Asserts the command failed and its error says each of `words`.
fn refused(out: &Output, words: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for w in words {
        assert!(err.contains(w), "error does not say {w:?}: {err}");
    }
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn split_never_writes_over_its_input_and_replaces_only_its_own_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let before = std::fs::read(&data).unwrap();
    let (train, test) = (
        dir.path().join("train.jsonl"),
        dir.path().join("test.jsonl"),
    );
    // The input as an output: refused, the input whole (it was halved).
    refused(
        &split(&data, &data, &test, &[]),
        &["d.jsonl", "is also an input"],
    );
    refused(
        &split(&data, &data, &test, &["--force"]),
        &["is also an input"],
    );
    assert_eq!(std::fs::read(&data).unwrap(), before);
    // A hard link to the input is the input too.
    let alias = dir.path().join("alias.jsonl");
    std::fs::hard_link(&data, &alias).unwrap();
    refused(&split(&data, &alias, &test, &[]), &["is also an input"]);
    assert_eq!(std::fs::read(&data).unwrap(), before);
    // Its own outputs: a second run replaces them.
    ok(&split(&data, &train, &test, &[]));
    ok(&split(&data, &train, &test, &[]));
    assert!(dir.path().join(".marionette-outputs.json").exists());
    // An output changed since: refused, kept; --force replaces it.
    std::fs::write(&train, "my edits\n").unwrap();
    refused(
        &split(&data, &train, &test, &[]),
        &["train.jsonl", "has changed", "--force"],
    );
    assert_eq!(std::fs::read(&train).unwrap(), b"my edits\n");
    ok(&split(&data, &train, &test, &["--force"]));
    assert_ne!(std::fs::read(&train).unwrap(), b"my edits\n");
    // A file no split wrote: refused, kept.
    let notes = dir.path().join("notes.jsonl");
    std::fs::write(&notes, "notes\n").unwrap();
    refused(
        &split(&data, &notes, &test, &[]),
        &["notes.jsonl", "did not write it", "--force"],
    );
    assert_eq!(std::fs::read(&notes).unwrap(), b"notes\n");
    // One file named as both outputs.
    let both = dir.path().join("both.jsonl");
    refused(&split(&data, &both, &both, &[]), &["named as two outputs"]);
}

#[test]
fn a_symbolic_link_is_never_written_through_and_force_replaces_only_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let target = dir.path().join("precious.txt");
    std::fs::write(&target, "precious\n").unwrap();
    let link = dir.path().join("train.jsonl");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let test = dir.path().join("test.jsonl");
    refused(
        &split(&data, &link, &test, &[]),
        &["train.jsonl", "symbolic link", "precious.txt"],
    );
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    ok(&split(&data, &link, &test, &["--force"]));
    assert_eq!(std::fs::read(&target).unwrap(), b"precious\n");
    assert!(std::fs::symlink_metadata(&link).unwrap().is_file());
}

#[test]
fn a_device_node_or_fifo_is_never_an_output_even_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let test = dir.path().join("test.jsonl");
    let fifo = dir.path().join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    refused(
        &split(&data, &fifo, &test, &["--force"]),
        &["fifo", "a FIFO, not a regular file"],
    );
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    // As root (who could replace /dev/full): a character device node of our own, never replaced.
    let root = std::fs::metadata(&data).unwrap().uid() == 0;
    let full = dir.path().join("full");
    if root
        && Command::new("mknod")
            .arg(&full)
            .args(["c", "1", "7"])
            .status()
            .is_ok_and(|s| s.success())
    {
        refused(
            &split(&data, &full, &test, &["--force"]),
            &["a character device"],
        );
        assert!(std::fs::symlink_metadata(&full)
            .unwrap()
            .file_type()
            .is_char_device());
    }
    // A folder.
    refused(
        &split(&data, dir.path(), &test, &[]),
        &["a folder, not a regular file"],
    );
}

#[test]
fn render_video_and_track_never_write_over_their_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let before = std::fs::read(&data).unwrap();
    let render = |out: &Path, extra: &[&str]| {
        bin()
            .args([
                "render-video",
                "--plain",
                "--id",
                "s02/medium/left_sq_bracket01",
            ])
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(out)
            .args(extra)
            .output()
            .unwrap()
    };
    refused(&render(&data, &["--force"]), &["is also an input"]);
    assert_eq!(std::fs::read(&data).unwrap(), before);
    let video = dir.path().join("v.y4m");
    ok(&render(&video, &[]));
    ok(&render(&video, &[]));
    let y4m = std::fs::read(&video).unwrap();
    let track = |out: &Path| {
        bin()
            .arg("track")
            .arg(&video)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    refused(&track(&video), &["v.y4m", "is also an input"]);
    assert_eq!(std::fs::read(&video).unwrap(), y4m);
    // render-video's truth is not track's: replacing it needs --force.
    refused(
        &track(&dir.path().join("v.truth.jsonl")),
        &["written by `marionette render-video`"],
    );
    ok(&track(&dir.path().join("tracked.jsonl")));
}

#[test]
fn eval_refuses_a_report_folder_holding_files_of_the_user_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("report.md"), "my report\n").unwrap();
    let started = std::time::Instant::now();
    let o = bin()
        .args(["eval", "--folds", "2", "--no-baselines", "--data"])
        .arg(sample())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    refused(&o, &["report.md", "did not write it", "--force"]);
    assert!(
        started.elapsed().as_secs() < 5,
        "refused only after the work"
    );
    assert_eq!(
        std::fs::read(out.join("report.md")).unwrap(),
        b"my report\n"
    );
}

#[test]
fn demo_leaves_a_memory_it_did_not_make_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    std::fs::create_dir(&out).unwrap();
    for (name, text) in [
        ("memory.json", "taught by hand\n"),
        ("memory.json.journal", "its journal\n"),
        ("report.md", "my report\n"),
    ] {
        std::fs::write(out.join(name), text).unwrap();
    }
    let o = bin()
        .args(["demo", "--hil-sim", "/nonexistent/hil-sim", "--data"])
        .arg(sample())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    refused(&o, &["did not write it", "--force"]);
    assert_eq!(
        std::fs::read(out.join("memory.json")).unwrap(),
        b"taught by hand\n"
    );
    assert_eq!(
        std::fs::read(out.join("memory.json.journal")).unwrap(),
        b"its journal\n"
    );
    assert_eq!(
        std::fs::read(out.join("report.md")).unwrap(),
        b"my report\n"
    );
}

#[test]
fn teach_babble_and_perform_check_their_files_before_reaching_the_device() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let before = std::fs::read(&data).unwrap();
    let port = ["--port", "/nonexistent/port"];
    // teach: the memory is never the data, never a link.
    let o = bin()
        .arg("teach")
        .args(port)
        .arg("--data")
        .arg(&data)
        .arg("--memory")
        .arg(&data)
        .output()
        .unwrap();
    refused(&o, &["is also an input"]);
    assert_eq!(std::fs::read(&data).unwrap(), before);
    let target = dir.path().join("elsewhere.json");
    let link = dir.path().join("m.json");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let o = bin()
        .arg("teach")
        .args(port)
        .arg("--data")
        .arg(&data)
        .arg("--memory")
        .arg(&link)
        .output()
        .unwrap();
    refused(&o, &["m.json", "symbolic link", "name the file itself"]);
    // babble: same for the memory it saves programs into.
    let o = bin()
        .args(["babble", "--camera", "/nonexistent/camera"])
        .args(port)
        .arg("--memory")
        .arg(&link)
        .output()
        .unwrap();
    refused(&o, &["m.json", "symbolic link"]);
    // perform: the picture is never the memory, never a file of the user's.
    let memory = dir.path().join("memory.json");
    std::fs::write(&memory, "{}").unwrap();
    let notes = dir.path().join("notes.svg");
    std::fs::write(&notes, "mine").unwrap();
    for (svg, why) in [(&memory, "is also an input"), (&notes, "did not write it")] {
        let o = bin()
            .args([
                "perform",
                "--camera",
                "/nonexistent/camera",
                "--concept",
                "x",
            ])
            .args(port)
            .arg("--memory")
            .arg(&memory)
            .arg("--svg")
            .arg(svg)
            .output()
            .unwrap();
        refused(&o, &[why]);
    }
    assert_eq!(std::fs::read(&notes).unwrap(), b"mine");
}
