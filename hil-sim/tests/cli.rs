//! The `hil-sim` binary's command line: help, refusals that name the culprit, the ready block, links,
//! and a clean exit on SIGINT and SIGTERM.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use marionette_link::{HilSim, Signal, READY_TIMEOUT};

const BIN: &str = env!("CARGO_BIN_EXE_hil-sim");

fn spawn(args: &[&str]) -> HilSim {
    HilSim::spawn(Path::new(BIN), args, READY_TIMEOUT).expect("hil-sim gets ready")
}

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code().unwrap_or(-1), text)
}

#[test]
fn help_documents_the_ports_the_ready_block_and_every_fault() {
    let (code, text) = run(&["--help"]);
    assert_eq!(code, 0, "{text}");
    for word in [
        "--serial",
        "--can",
        "--flash",
        "--drop-prob",
        "--flip-prob",
        "--delay-prob",
        "--delay-ms",
        "--fault-seed",
        "--power-cut-after",
        "ready",
        "SIGTERM",
    ] {
        assert!(
            text.contains(word),
            "--help does not mention {word}:\n{text}"
        );
    }
}

#[test]
fn bad_options_exit_2_and_say_what_is_wrong() {
    let (code, text) = run(&["--drop-prob", "1.5"]);
    assert_eq!(code, 2, "{text}");
    assert!(
        text.contains("1.5") && text.contains("probability"),
        "{text}"
    );
    let (code, text) = run(&["--can-rx-id", "zz"]);
    assert_eq!(code, 2, "{text}");
}

#[test]
fn sigterm_and_sigint_exit_0_and_remove_the_links() {
    let dir = tempfile::tempdir().unwrap();
    for signal in [Signal::SIGTERM, Signal::SIGINT] {
        let serial = dir.path().join("serial");
        let can = dir.path().join("can");
        let mut sim = spawn(&[
            "--serial",
            serial.to_str().unwrap(),
            "--can",
            can.to_str().unwrap(),
        ]);
        assert_eq!((sim.serial(), sim.can()), (serial.as_path(), can.as_path()));
        let flash = sim.flash().to_owned();
        for link in [&serial, &can] {
            let target = std::fs::read_link(link).unwrap();
            assert!(target.starts_with("/dev/pts/"), "{target:?}");
        }
        assert!(flash.exists(), "a temporary flash file while running");
        let status = sim.stop_with(signal, Duration::from_secs(10)).unwrap();
        assert_eq!(status.code(), Some(0), "{signal}");
        assert!(!serial.exists() && !can.exists(), "links removed at exit");
        assert!(
            !flash.exists(),
            "the temporary flash file is deleted at exit"
        );
    }
}

#[test]
fn a_stale_link_is_replaced_and_a_regular_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let serial = dir.path().join("serial");
    std::os::unix::fs::symlink("/nonexistent/pty", &serial).unwrap();
    let sim = spawn(&["--serial", serial.to_str().unwrap()]);
    assert!(std::fs::read_link(&serial)
        .unwrap()
        .starts_with("/dev/pts/"));
    assert_eq!(sim.terminate().unwrap().code(), Some(0));

    let file = dir.path().join("not-a-link");
    std::fs::write(&file, b"keep me").unwrap();
    let (code, text) = run(&["--serial", file.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert!(text.contains(file.to_str().unwrap()), "{text}");
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
}

#[test]
fn a_live_link_is_refused_and_left_to_the_emulator_it_belongs_to() {
    let dir = tempfile::tempdir().unwrap();
    let serial = dir.path().join("serial");
    let first = spawn(&["--serial", serial.to_str().unwrap()]);
    let pty = std::fs::read_link(&serial).unwrap();
    // A second emulator on the same link refuses it, and at its exit does not remove it.
    let (code, text) = run(&["--serial", serial.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains(serial.to_str().unwrap()) && text.contains("live"),
        "{text}"
    );
    assert_eq!(std::fs::read_link(&serial).unwrap(), pty);
    // A link to a user's file is live too: the file and the link stay.
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, b"keep me").unwrap();
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&notes, &link).unwrap();
    let (code, text) = run(&["--can", link.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert_eq!(std::fs::read_link(&link).unwrap(), notes);
    assert_eq!(std::fs::read(&notes).unwrap(), b"keep me");
    assert_eq!(first.terminate().unwrap().code(), Some(0));
    assert!(
        std::fs::symlink_metadata(&serial).is_err(),
        "removed at exit"
    );
}

#[test]
fn a_flash_file_of_another_size_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let flash = dir.path().join("flash.bin");
    std::fs::write(&flash, [0xFFu8; 1000]).unwrap();
    let (code, text) = run(&["--flash", flash.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("flash.bin") && text.contains("1000"),
        "{text}"
    );
}

#[test]
fn a_missing_flash_file_is_created_erased_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let flash = dir.path().join("new.bin");
    let sim = spawn(&["--flash", flash.to_str().unwrap()]);
    assert_eq!(sim.flash(), flash);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
    let bytes = std::fs::read(&flash).unwrap();
    assert_eq!(
        bytes.len(),
        648 * 1024,
        "the default layout: table slots and key store"
    );
    assert!(bytes.iter().all(|&b| b == 0xFF));
}
