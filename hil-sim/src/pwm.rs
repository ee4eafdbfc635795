//! The emulated servo outputs: every change of a channel's pulse width, with its time.

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};

use marionette_firmware::{Clock, Pwm, CHANNELS};

use crate::clock::SimClock;

/// How many changes the log keeps (the oldest go first): minutes of playback at 50 Hz on 8 channels.
pub const PWM_LOG_CAPACITY: usize = 1 << 16;

/// One change of one channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PwmEvent {
    /// When, on the device's clock, in microseconds.
    pub t_us: u64,
    /// Channel 0..8.
    pub channel: u8,
    /// New pulse width in microseconds.
    pub pulse_us: u16,
}

/// What the outputs did: the current pulse widths and the recent changes.
#[derive(Debug, Clone, Default)]
pub struct PwmLog {
    /// Pulse width per channel now (0 before the firmware set one).
    pub current: [u16; CHANNELS],
    /// Changes, oldest first, at most [`PWM_LOG_CAPACITY`].
    pub events: VecDeque<PwmEvent>,
    /// Changes recorded since boot (the newest event is number `total - 1`).
    pub total: u64,
}

impl PwmLog {
    /// The events numbered `from` and later that are still kept, and the number to ask for next time.
    pub fn since(&self, from: u64) -> (Vec<PwmEvent>, u64) {
        let first = self.total - self.events.len() as u64;
        let skip = from.saturating_sub(first) as usize;
        (self.events.iter().skip(skip).copied().collect(), self.total)
    }
}

/// PWM outputs that record into a shared [`PwmLog`]; clones share the log.
#[derive(Debug, Clone)]
pub struct RecordingPwm {
    log: Arc<Mutex<PwmLog>>,
    clock: SimClock,
}

impl RecordingPwm {
    /// Outputs stamped with `clock`.
    pub fn new(clock: SimClock) -> Self {
        Self {
            log: Arc::default(),
            clock,
        }
    }

    /// The log (a poisoned lock still yields the data: the log is only ever appended to).
    pub fn log(&self) -> MutexGuard<'_, PwmLog> {
        self.log.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Pwm for RecordingPwm {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        let t_us = self.clock.now_us();
        let mut log = self.log();
        let Some(slot) = log.current.get_mut(channel) else {
            return;
        };
        // The timer repeats the pulse every servo frame; only changes are news.
        if *slot == pulse_us {
            return;
        }
        *slot = pulse_us;
        if log.events.len() == PWM_LOG_CAPACITY {
            log.events.pop_front();
        }
        log.events.push_back(PwmEvent {
            t_us,
            channel: channel as u8,
            pulse_us,
        });
        log.total += 1;
    }
}

/// Appends PWM changes to a text file, one `t_us channel pulse_us` line each, as they happen.
pub struct PwmLogWriter {
    pwm: RecordingPwm,
    out: BufWriter<File>,
    next: u64,
}

impl PwmLogWriter {
    /// Creates `path` (a regular file there is truncated) for the changes of `pwm`. A symbolic link,
    /// a folder, a device or a FIFO there is refused and left alone: the log is not written through a
    /// link into whatever it points at (opened with `O_NOFOLLOW`, so a link made meanwhile is refused too).
    pub fn create(pwm: RecordingPwm, path: &Path) -> io::Result<Self> {
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            let what = match meta.file_type() {
                t if t.is_symlink() => Some("a symbolic link"),
                t if t.is_dir() => Some("a folder"),
                t if !t.is_file() => Some("not a regular file (a device, FIFO or socket)"),
                _ => None,
            };
            if let Some(what) = what {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("{what}: the PWM log goes only to a new or regular file"),
                ));
            }
        }
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
            .open(path)?;
        let mut out = BufWriter::new(file);
        writeln!(out, "# t_us channel pulse_us")?;
        Ok(Self { pwm, out, next: 0 })
    }

    /// Writes the changes since the last call and flushes.
    pub fn drain(&mut self) -> io::Result<()> {
        let (events, next) = self.pwm.log().since(self.next);
        self.next = next;
        for e in events {
            writeln!(self.out, "{} {} {}", e.t_us, e.channel, e.pulse_us)?;
        }
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_changes_are_logged_with_the_clock_and_since_skips_what_was_read() {
        let clock = SimClock::manual();
        let mut pwm = RecordingPwm::new(clock.clone());
        pwm.set_pulse_us(0, 1500);
        clock.advance(20_000);
        pwm.set_pulse_us(0, 1500);
        pwm.set_pulse_us(1, 1600);
        pwm.set_pulse_us(99, 1600);
        let log = pwm.log();
        let times: Vec<(u64, u8)> = log.events.iter().map(|e| (e.t_us, e.channel)).collect();
        assert_eq!(times, [(0, 0), (20_000, 1)]);
        let (all, next) = log.since(0);
        assert_eq!((all.len(), next), (2, 2));
        let (rest, next) = log.since(1);
        assert_eq!((rest[0].pulse_us, next), (1600, 2));
        assert!(log.since(2).0.is_empty());
    }

    #[test]
    fn the_log_refuses_a_link_or_a_folder_and_leaves_them_alone() {
        let dir = tempfile::tempdir().unwrap();
        let pwm = RecordingPwm::new(SimClock::manual());
        let target = dir.path().join("precious.txt");
        std::fs::write(&target, "keep me").unwrap();
        let link = dir.path().join("pwm.log");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = PwmLogWriter::create(pwm.clone(), &link).err().unwrap();
        assert!(e.to_string().starts_with("a symbolic link"), "{e}");
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
        let e = PwmLogWriter::create(pwm.clone(), dir.path()).err().unwrap();
        assert!(e.to_string().starts_with("a folder"), "{e}");
        // A regular file is the log's: truncated, then the header.
        let mut w = PwmLogWriter::create(pwm, &target).unwrap();
        w.drain().unwrap();
        assert_eq!(
            std::fs::read_to_string(&target).unwrap(),
            "# t_us channel pulse_us\n"
        );
    }
}
