//! The real body: programs played open loop while the camera records, each sent to the device's RAM and
//! played once (`Request::PlayOnce`: no flash written; babbling's batches and practice plays), or, when
//! longer than the device's scratch buffer, uploaded as a motor table (one sector erase). The device's
//! watchdog is fed while a program plays, and a feed that came too late (the program may have been cut
//! short and the strings walked to rest) fails the play.

use std::time::{Duration, Instant};

use marionette_protocol::message::TableKind;
use marionette_protocol::once::{OnceKeyframe, ProgramError, MAX_ONCE_KEYFRAMES};
use marionette_protocol::table::{motor_table, ProgramSpec};

use super::camera::CameraClient;
use super::{Body, Frame, MotorError, Pose};
use marionette_link::{Client, Transport};

/// The concept id under which a program too long to be played once is uploaded.
pub const SCRATCH_ID: u16 = 0xFFFF;

/// The device's watchdog: a program stops, and the strings walk to rest, after this much link silence
/// (device time; `protocol/README.md`, playback).
pub const WATCHDOG_MS: f64 = 500.0;

/// How often the host feeds the watchdog while a program plays, device time.
pub const FEED_MS: f64 = 100.0;

/// The device and its camera.
pub struct DeviceBody<'a, T: Transport> {
    /// The link.
    pub client: &'a mut Client<T>,
    /// The camera.
    pub camera: &'a CameraClient,
    /// How many times faster than the host's clock the device's runs (`hil-sim --speed`; 1 for a real
    /// device): programs play, and camera time stamps advance, at most that much faster.
    pub speed: f64,
    /// Plays repeated because a feed of the watchdog may have come too late.
    pub late_feeds: usize,
    /// Programs uploaded to flash as a motor table (too long to be played once from RAM, or `via_flash`).
    pub uploads: usize,
    /// Every program goes to flash as a motor table, as before the device could play once from RAM: set
    /// when the device's firmware cannot decode `PlayOnce` (it answers `BadFrame`) or has no RAM for it
    /// (`NoRoom`), or to measure the flash wear that costs.
    pub via_flash: bool,
}

/// When the previous request went out: the host's clock, and the camera's (the device's, in hil-sim).
#[derive(Clone, Copy)]
struct Sent {
    wall: Instant,
    camera_ms: Option<f64>,
}

impl<T: Transport> DeviceBody<'_, T> {
    fn sent_now(&self) -> Sent {
        Sent {
            wall: Instant::now(),
            camera_ms: self.camera.newest_t_ms().map(|c| c.0),
        }
    }

    /// Feeds the watchdog; fails when the device may have heard nothing for longer than the watchdog
    /// allows between `since` (when the previous request went out) and this one's reply. The device's
    /// silence is bounded by the host's clock times `speed`, and, where the camera's time stamps are the
    /// device's clock (hil-sim), by the camera's time between the two plus a frame: a busy machine that
    /// stalls the emulator stalls its clock too.
    fn feed(&mut self, since: Sent) -> Result<Sent, MotorError> {
        let sent = self.sent_now();
        self.client.keep_alive()?;
        let mut gap_ms = since.wall.elapsed().as_secs_f64() * 1000.0 * self.speed.max(1.0);
        if let (Some(before), Some((after, frame))) = (since.camera_ms, self.camera.newest_t_ms()) {
            gap_ms = gap_ms.min(after - before + frame);
        }
        if gap_ms > WATCHDOG_MS {
            return Err(MotorError::Watchdog {
                gap_ms,
                limit_ms: WATCHDOG_MS,
                speed: self.speed,
            });
        }
        Ok(sent)
    }
}

/// Plays after a late feed: at most this many times more, then the error stands.
pub const LATE_FEED_RETRIES: usize = 5;

/// Wall time waited before the n-th play after a late feed, times n: a busy spell of the machine (other
/// programs taking both cores) is let pass rather than met again at once.
pub const LATE_FEED_PAUSE: Duration = Duration::from_millis(250);

impl<T: Transport> Body for DeviceBody<'_, T> {
    /// Plays the program; when a feed of the watchdog may have come too late, what the camera saw is
    /// thrown away and the program played again (at most [`LATE_FEED_RETRIES`] times, each after a
    /// [`LATE_FEED_PAUSE`] times the attempt; then the error), after a second holding its first pose,
    /// whatever the servos did meanwhile. The program goes to the device with its per-keyframe durations.
    fn play(
        &mut self,
        keyframes: &[Pose],
        durations_ms: &[u16],
        tail_ms: f64,
    ) -> Result<Vec<Frame>, MotorError> {
        let mut attempt = 0;
        loop {
            // Played again: a second holding the first pose first, wherever the servos were left.
            let lead_ms = if attempt == 0 { 0 } else { 1000 };
            let (mut played, mut timing) = (Vec::new(), Vec::new());
            if lead_ms > 0 {
                played.push(keyframes[0]);
                timing.push(lead_ms);
            }
            played.extend_from_slice(keyframes);
            timing.extend_from_slice(durations_ms);
            match self.play_once(&played, &timing, tail_ms) {
                Err(MotorError::Watchdog { .. }) if attempt < LATE_FEED_RETRIES => {
                    self.late_feeds += 1;
                    attempt += 1;
                    std::thread::sleep(LATE_FEED_PAUSE * attempt as u32);
                }
                Err(e) => return Err(e),
                Ok(frames) => {
                    let shift = lead_ms as f64;
                    return Ok(frames
                        .into_iter()
                        .map(|f| Frame {
                            t_ms: f.t_ms - shift,
                            xy: f.xy,
                        })
                        .filter(|f| f.t_ms >= 0.0)
                        .collect());
                }
            }
        }
    }
}

impl<'a, T: Transport> DeviceBody<'a, T> {
    /// A body on `client` and `camera`, whose device runs `speed` times real time.
    pub fn new(client: &'a mut Client<T>, camera: &'a CameraClient, speed: f64) -> Self {
        DeviceBody {
            client,
            camera,
            speed,
            late_feeds: 0,
            uploads: 0,
            via_flash: false,
        }
    }

    /// Uploads the program as a motor table (a sector erase) and plays it; returns when the play went out.
    fn upload_and_play(&mut self, keyframes: &[Pose], timing: &[u16]) -> Result<Sent, MotorError> {
        let table = motor_table(&[ProgramSpec {
            concept_id: SCRATCH_ID,
            timing: marionette_protocol::table::Timing::PerKeyframe(timing),
            keyframes,
        }])
        .map_err(MotorError::Table)?;
        self.client.upload(TableKind::Motor, &table)?;
        self.uploads += 1;
        let fed = self.sent_now();
        self.client.play(SCRATCH_ID)?;
        Ok(fed)
    }

    fn play_once(
        &mut self,
        keyframes: &[Pose],
        durations_ms: &[u16],
        tail_ms: f64,
    ) -> Result<Vec<Frame>, MotorError> {
        let mut timing = durations_ms.to_vec();
        if let Some(last) = timing.last_mut() {
            *last = 0;
        }
        let mut fed = None;
        if keyframes.len() <= MAX_ONCE_KEYFRAMES && !self.via_flash {
            let once: Vec<OnceKeyframe> = keyframes
                .iter()
                .zip(&timing)
                .map(|(&pulses_us, &ms)| OnceKeyframe { pulses_us, ms })
                .collect();
            let camera = self.camera;
            let mut at = None;
            match self.client.play_once(&once, || {
                at = Some(Sent {
                    wall: Instant::now(),
                    camera_ms: camera.newest_t_ms().map(|c| c.0),
                })
            }) {
                Ok(()) => fed = Some(at.unwrap_or_else(|| self.sent_now())),
                // A firmware from before `PlayOnce` cannot decode it; a board without RAM to spare
                // (whose tables then live in RAM too: no flash wear) has no room for it.
                Err(marionette_link::LinkError::Refused {
                    error:
                        marionette_protocol::WireError::BadFrame
                        | marionette_protocol::WireError::Program(ProgramError::NoRoom),
                    ..
                }) => self.via_flash = true,
                Err(e) => return Err(e.into()),
            }
        }
        let mut fed = match fed {
            Some(fed) => fed,
            None => self.upload_and_play(keyframes, &timing)?,
        };
        let (start, before) = (fed.wall, fed.camera_ms.unwrap_or(f64::MIN));

        let length_ms = timing.iter().map(|&d| d as f64).sum::<f64>() + tail_ms;
        let speed = self.speed.max(1e-3);
        // The camera's time at `start`, estimated from the frame that arrived quickest: the device's
        // clock runs at most `speed` times the host's, so every frame bounds it from below, and so does
        // the newest frame that had arrived at `start` (the camera's clock never runs back). A frame's
        // delay on its way costs `speed` times that in device time; the better bound of the two wins.
        let cam_start = |frames: &[super::camera::CameraFrame]| {
            frames
                .iter()
                .map(|f| {
                    f.t_ms as f64 - f.received.duration_since(start).as_secs_f64() * 1000.0 * speed
                })
                .fold(before, f64::max)
        };
        // Until the camera's clock (the device's) says the program is over: a device that runs slower
        // than `speed` (a busy emulator) is waited for. The watchdog is fed every `FEED_MS` of device
        // time at `speed`.
        let feed = Duration::from_secs_f64(FEED_MS / 1000.0 / speed);
        let least = start + Duration::from_secs_f64(length_ms / 1000.0 / speed);
        let give_up = least + Duration::from_secs_f64(2.0 + length_ms / 1000.0 / speed);
        loop {
            std::thread::sleep(feed);
            let now = Instant::now();
            if now >= least {
                let frames = self.camera.since(start);
                let t0 = cam_start(&frames);
                if frames
                    .last()
                    .is_some_and(|f| f.t_ms as f64 >= t0 + length_ms)
                {
                    break;
                }
                if now > give_up {
                    return Err(MotorError::Camera {
                        path: self.camera.path().into(),
                        why: format!(
                            "the camera's clock did not reach the end of a {length_ms:.0} ms program"
                        ),
                    });
                }
            }
            fed = self.feed(fed)?;
        }
        // Let the last frames arrive, then put them on the program's clock.
        std::thread::sleep(Duration::from_millis(20));
        let frames = self.camera.since(start);
        let t0 = cam_start(&frames);
        Ok(frames
            .iter()
            .map(|f| Frame {
                t_ms: f.t_ms as f64 - t0,
                xy: f.xy,
            })
            .filter(|f| f.t_ms <= length_ms)
            .collect())
    }
}
