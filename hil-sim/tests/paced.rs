//! The paced clock against a late host: the emulator on its ptys with the plant at 64 times real time,
//! a program played once, and the host (this test) feeding the watchdog every 30 ms of wall time — 1.9 s
//! of device time at that speed, far past the watchdog's 500 ms. Device time waits for the host, so the
//! program plays on; with `wait_for_host` zero (a board's clock) the same host trips the watchdog; and a
//! host that falls silent for good trips it even when device time waits.

use std::time::{Duration, Instant};

use marionette_firmware::Clock;
use marionette_hil_sim::{lock, Emulator, EmulatorConfig, PlantConfig, SimClock, SimConfig};
use marionette_link::ClientConfig;
use marionette_protocol::once::OnceKeyframe;

const SPEED: f64 = 64.0;

fn start(wait_for_host: Duration) -> Emulator {
    Emulator::start(EmulatorConfig {
        sim: SimConfig {
            clock: SimClock::paced(SPEED),
            // Unsigned plays and keep-alives count: no key to provision.
            provisioning: true,
            ..SimConfig::default()
        },
        plant: Some(PlantConfig::default_config()),
        wait_for_host,
        ..EmulatorConfig::default()
    })
    .unwrap()
}

fn device_ms(emu: &Emulator) -> f64 {
    lock(emu.device()).clock().now_us() as f64 / 1000.0
}

/// Plays a 3 s program and feeds the watchdog every `gap` of wall time (never, when `None`) until 4 s of
/// device time have passed (at most 20 s of wall time); returns the clock report's fields.
fn play_fed_every(emu: &Emulator, gap: Option<Duration>) -> String {
    let port = emu.endpoints().serial.display().to_string();
    let mut client = marionette_link::open(&port, false, ClientConfig::default()).unwrap();
    let keyframes: Vec<OnceKeyframe> = [1500u16, 1700, 1300, 1500]
        .iter()
        .map(|&us| OnceKeyframe {
            pulses_us: [us; 8],
            ms: 1000,
        })
        .collect();
    client.play_once(&keyframes, || {}).unwrap();
    let (start, wall) = (device_ms(emu), Instant::now());
    while device_ms(emu) < start + 4000.0 && wall.elapsed() < Duration::from_secs(20) {
        match gap {
            Some(gap) => {
                std::thread::sleep(gap);
                client.keep_alive().unwrap();
            }
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    emu.clock_summary().expect("a paced clock reports")
}

fn field(report: &str, name: &str) -> u64 {
    report
        .split_whitespace()
        .find_map(|f| f.strip_prefix(name)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in {report:?}"))
}

#[test]
fn device_time_waits_for_a_late_host_and_a_board_clock_does_not() {
    // A generous wait: this test's own thread may be late on a busy machine too.
    let emu = start(Duration::from_secs(1));
    let waited = play_fed_every(&emu, Some(Duration::from_millis(30)));
    eprintln!("waiting for the host: {waited}");
    assert_eq!(field(&waited, "watchdog_trips"), 0, "{waited}");
    assert!(field(&waited, "holds") > 0, "{waited}");
    drop(emu);

    let emu = start(Duration::ZERO);
    let board = play_fed_every(&emu, Some(Duration::from_millis(30)));
    eprintln!("a board's clock: {board}");
    assert!(field(&board, "watchdog_trips") >= 1, "{board}");
    assert_eq!(field(&board, "holds"), 0, "{board}");
}

#[test]
fn a_host_gone_silent_trips_the_watchdog_after_the_wait() {
    let emu = start(Duration::from_millis(200));
    let silent = play_fed_every(&emu, None);
    eprintln!("a silent host: {silent}");
    assert_eq!(field(&silent, "watchdog_trips"), 1, "{silent}");
    assert_eq!(field(&silent, "holds_spent"), 1, "{silent}");
}
