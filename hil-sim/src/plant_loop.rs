//! The plant in (sped-up) real time: a thread steps the plant with the pulse widths the firmware's player
//! puts on the PWM outputs, and streams camera frames to the clients of a Unix socket. With a paced clock
//! it is the device's time too (see [`run`]).

use std::io::{self, ErrorKind, Write};
use std::os::unix::fs::MetadataExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use marionette_firmware::Clock;

use crate::camera::{format_frame, Camera};
use crate::clock::SimClock;
use crate::device::SharedDevice;
use crate::pace::{thread_cpu, HostWait, PaceStats};
use crate::plant::{Plant, PlantConfig};
use marionette_firmware::PlayerState;

/// How long the thread sleeps between catch-ups (the plant still steps at its own fixed rate).
pub const PLANT_PERIOD: Duration = Duration::from_millis(2);

/// The camera's Unix socket: removed when dropped.
pub struct CameraSocket {
    listener: UnixListener,
    path: PathBuf,
    /// (device, inode) of the socket file bound, so that only it is removed.
    id: (u64, u64),
    clients: Vec<UnixStream>,
}

impl CameraSocket {
    /// Binds `path` (a stale socket there, one nobody listens on, is replaced; a live socket or any other
    /// file is an error).
    pub fn bind(path: &Path) -> io::Result<Self> {
        use std::os::unix::fs::FileTypeExt;
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            if !meta.file_type().is_socket() {
                return Err(io::Error::new(
                    ErrorKind::AlreadyExists,
                    format!("{} exists and is not a socket", path.display()),
                ));
            }
            if UnixStream::connect(path).is_ok() {
                return Err(io::Error::new(
                    ErrorKind::AddrInUse,
                    format!(
                        "{} is a live socket (another hil-sim's camera?); not replacing it",
                        path.display()
                    ),
                ));
            }
            std::fs::remove_file(path)?;
        }
        let listener = UnixListener::bind(path)?;
        listener.set_nonblocking(true)?;
        let id = std::fs::symlink_metadata(path).map(|m| (m.dev(), m.ino()))?;
        Ok(Self {
            listener,
            path: path.to_owned(),
            id,
            clients: Vec::new(),
        })
    }

    /// Sends one line to every client, taking in new ones first; clients that fail are dropped.
    pub fn broadcast(&mut self, line: &str) {
        while let Ok((stream, _)) = self.listener.accept() {
            // A short write timeout: a client that does not read must not stall the plant.
            let _ = stream.set_write_timeout(Some(Duration::from_millis(5)));
            self.clients.push(stream);
        }
        let bytes = format!("{line}\n");
        self.clients
            .retain_mut(|c| c.write_all(bytes.as_bytes()).is_ok());
    }
}

impl Drop for CameraSocket {
    /// Removes the socket file, if it is still this one's.
    fn drop(&mut self) {
        if std::fs::symlink_metadata(&self.path).is_ok_and(|m| (m.dev(), m.ino()) == self.id) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// The plant as the emulator runs it, shared with whoever wants to look (tests, pictures).
pub type SharedPlant = Arc<Mutex<Plant>>;

/// Runs the plant until `stop`, emitting camera frames at the camera's rate (time stamps on `clock`).
///
/// With a [`SimClock::Paced`] clock this thread is the device's time: it moves the clock in 1 ms steps,
/// `speed` times as fast as the wall clock, and at every step ticks the firmware (so its player emits a
/// servo frame every 20 ms of device time however fast the clock runs), commands the servos with the PWM
/// outputs and steps the plant. When the thread falls behind it does not catch up in a burst (the host's
/// keep-alives would then be far apart in device time): time runs slower instead. While a program plays
/// and the host has gone quiet, time waits for it (at most `wait_for_host` per silence, see
/// [`crate::pace`]). What it measured goes to `stats`.
///
/// With another clock the thread integrates the plant up to the clock's time every [`PLANT_PERIOD`],
/// commanding it with the outputs the player last set (the link threads tick the firmware).
pub fn run(
    plant: SharedPlant,
    device: SharedDevice,
    mut socket: Option<CameraSocket>,
    clock: SimClock,
    stop: Arc<AtomicBool>,
    wait_for_host: Duration,
    stats: Arc<PaceStats>,
) {
    let pwm = crate::device::lock(&device).pwm().clone();
    let start_us = clock.now_us();
    let config: PlantConfig = plant
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .config()
        .clone();
    let mut camera = Camera::new(config.camera.clone());
    let frame_s = 1.0 / config.camera.fps;
    let mut next_frame_s = 0.0;
    let mut emit = |p: &Plant| {
        if p.t_s >= next_frame_s {
            next_frame_s += frame_s;
            if let (Some(s), Some(xy)) = (socket.as_mut(), camera.observe(p.pos)) {
                s.broadcast(&format_frame((p.t_s * 1000.0).round() as u64, xy));
            }
        }
    };
    let pace = clock.pace();
    let (started, cpu_at_start) = (std::time::Instant::now(), thread_cpu());
    let mut host = HostWait::new(wait_for_host);
    // Paced: device time `origin_us + (wall since origin) · speed`, the origin moved up when behind.
    let (mut origin, mut origin_us) = (std::time::Instant::now(), clock.now_us());
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(PLANT_PERIOD);
        stats.ran(
            clock.now_us().saturating_sub(start_us),
            started.elapsed(),
            thread_cpu().saturating_sub(cpu_at_start),
        );
        let mut p = plant.lock().unwrap_or_else(|e| e.into_inner());
        let Some(speed) = pace else {
            let now_s = clock.now_us().saturating_sub(start_us) as f64 / 1e6;
            p.command(&pwm.log().current);
            while p.t_s + p.dt() <= now_s {
                p.step();
                emit(&p);
            }
            continue;
        };
        let step_us = (p.dt() * 1e6).round().max(1.0) as u64;
        // At most a few wake-ups' worth of device time at once.
        let most = (4.0 * PLANT_PERIOD.as_secs_f64() * speed * 1e6) as u64;
        let want = origin_us + (origin.elapsed().as_secs_f64() * speed * 1e6) as u64;
        let now = clock.now_us();
        if want > now + most {
            stats.fell_behind(want - (now + most));
            (origin, origin_us) = (std::time::Instant::now(), now + most);
        }
        let until = want.min(now + most);
        while clock.now_us() + step_us <= until {
            {
                let mut dev = crate::device::lock(&device);
                let playing =
                    matches!(dev.firmware().player().state(), PlayerState::Playing { .. });
                let heard = dev.heard();
                let now = clock.now_us();
                if playing {
                    stats.silence(now.saturating_sub(heard.device_us), heard.wall.elapsed());
                }
                if host.hold(playing, now, heard.device_us, &stats) {
                    // Standing still: the time waited is not owed when the host comes back.
                    (origin, origin_us) = (std::time::Instant::now(), now);
                    break;
                }
                clock.advance(step_us);
                if !dev.power().is_cut() {
                    dev.firmware_mut().tick();
                    if playing && dev.firmware().player().state() == PlayerState::Resting {
                        stats.watchdog_tripped();
                    }
                }
            }
            p.command(&pwm.log().current);
            p.step();
            emit(&p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use marionette_firmware::player::SERVO_FRAME_US;
    use marionette_firmware::{Player, PlayerConfig, CHANNELS};
    use marionette_protocol::table::{motor_table, MotorTable, ProgramSpec};

    use crate::pwm::RecordingPwm;

    #[test]
    fn the_player_to_plant_path_respects_the_servo_limits() {
        // A program that asks for far more than the device allows: beyond the range, in one jump.
        let keyframes = [[2500u16; CHANNELS], [500; CHANNELS], [2500; CHANNELS]];
        let table = motor_table(&[ProgramSpec {
            concept_id: 3,
            timing: marionette_protocol::table::Timing::from_rate_hz(2),
            keyframes: &keyframes,
        }])
        .unwrap();
        let table = MotorTable::parse(&table).unwrap();
        let limits = PlayerConfig::DEFAULT.channels[0];
        let clock = SimClock::manual();
        let mut pwm = RecordingPwm::new(clock.clone());
        let mut player = Player::new(PlayerConfig::DEFAULT).expect("the default limits are valid");
        let mut plant = Plant::new(PlantConfig::default_config());
        player.play(3, 0);
        let mut last = [limits.rest_us; CHANNELS];
        for _ in 0..(3 * 50) {
            player.tick(table.find(3), clock.now_us(), clock.now_us(), &mut pwm);
            let now = pwm.log().current;
            for c in 0..CHANNELS {
                assert!((limits.min_us..=limits.max_us).contains(&now[c]), "{now:?}");
                assert!(
                    now[c].abs_diff(last[c]) <= limits.max_step_us,
                    "{last:?} -> {now:?}"
                );
            }
            last = now;
            plant.command(&now);
            plant.run_for(SERVO_FRAME_US as f64 / 1e6);
            clock.advance(SERVO_FRAME_US);
            for c in 0..CHANNELS {
                // The servo itself never leaves the range, so neither does the string's length.
                let (lo, hi) = (limits.min_us as f64, limits.max_us as f64);
                assert!((lo..=hi).contains(&plant.servo_us[c]), "servo {c}");
                let len = plant.string_length(c, plant.servo_us[c]);
                assert!(len >= plant.string_length(c, hi) && len <= plant.string_length(c, lo));
            }
        }
        // It did move: up to the limit and back down.
        assert!(pwm.log().events.iter().any(|e| e.pulse_us == limits.max_us));
    }

    #[test]
    fn the_camera_socket_streams_lines_and_refuses_to_replace_a_file() {
        use std::io::{BufRead, BufReader};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cam");
        let mut socket = CameraSocket::bind(&path).unwrap();
        let client = UnixStream::connect(&path).unwrap();
        socket.broadcast("33 320.0 240.0");
        let mut line = String::new();
        BufReader::new(client).read_line(&mut line).unwrap();
        assert_eq!(line, "33 320.0 240.0\n");
        drop(socket);
        assert!(!path.exists(), "the socket is removed when dropped");
        let file = dir.path().join("plain");
        std::fs::write(&file, "x").unwrap();
        let e = CameraSocket::bind(&file).err().unwrap().to_string();
        assert!(e.contains("plain") && e.contains("not a socket"), "{e}");
    }
}
