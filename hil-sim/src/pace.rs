//! The paced clock against the host: how long device time waits for a host that has gone quiet while a
//! program plays, and what the plant's thread measured of the run (`hil-sim --clock-report`).
//!
//! A sped-up device gives the host `500 / speed` ms of wall time to feed its watchdog. The host is a
//! process on the same machine as the emulator, so a busy machine that does not schedule it for a few
//! milliseconds would trip a watchdog that a real device, in real time, would never trip. So while a
//! program plays, device time runs at most [`HOST_LEAD_US`] past the moment the host was last heard on a
//! link (bytes read from its pty, before the injected faults) and then waits for it — at most
//! `wait_for_host` of wall time per silence, after which it runs on and a host that is gone trips the
//! watchdog as on a board. Bytes the fault injection holds back (`--delay-ms`) were heard on time: a slow
//! link still trips the watchdog.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// While a program plays, device time runs at most this far past the host's last bytes before it waits
/// for the host (the host feeds every 100 ms of device time; the watchdog takes over after 500 ms).
pub const HOST_LEAD_US: u64 = 250_000;

/// How long device time waits for a quiet host by default, wall time per silence.
pub const DEFAULT_WAIT_FOR_HOST: Duration = Duration::from_millis(1000);

/// When the host was last heard on a link: device time and wall time.
#[derive(Debug, Clone, Copy)]
pub struct Heard {
    /// The device's clock then, µs.
    pub device_us: u64,
    /// The host's clock then.
    pub wall: Instant,
}

/// What the plant's thread measured, shared with the emulator (all times in µs).
#[derive(Debug, Default)]
pub struct PaceStats {
    device_us: AtomicU64,
    wall_us: AtomicU64,
    plant_cpu_us: AtomicU64,
    behind_us: AtomicU64,
    held_us: AtomicU64,
    holds: AtomicU64,
    holds_spent: AtomicU64,
    silence_device_us: AtomicU64,
    silence_wall_us: AtomicU64,
    watchdog_trips: AtomicU64,
}

impl PaceStats {
    /// One line: `speed=K device_s=.. wall_s=.. run_speed=.. plant_cpu_s=.. behind_s=.. held_s=..
    /// holds=N holds_spent=N longest_host_silence_device_ms=.. longest_host_silence_wall_ms=..
    /// watchdog_trips=N`.
    pub fn summary(&self, speed: f64) -> String {
        let s = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 / 1e6;
        let ms = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 / 1e3;
        let (device, wall) = (s(&self.device_us), s(&self.wall_us));
        format!(
            "speed={speed} device_s={device:.1} wall_s={wall:.1} run_speed={:.2} plant_cpu_s={:.2} \
             behind_s={:.1} held_s={:.2} holds={} holds_spent={} longest_host_silence_device_ms={:.0} \
             longest_host_silence_wall_ms={:.1} watchdog_trips={}",
            if wall > 0.0 { device / wall } else { 0.0 },
            s(&self.plant_cpu_us),
            s(&self.behind_us),
            s(&self.held_us),
            self.holds.load(Ordering::Relaxed),
            self.holds_spent.load(Ordering::Relaxed),
            ms(&self.silence_device_us),
            ms(&self.silence_wall_us),
            self.watchdog_trips.load(Ordering::Relaxed),
        )
    }

    /// Device time and wall time since the thread started, and its CPU time.
    pub fn ran(&self, device_us: u64, wall: Duration, cpu: Duration) {
        self.device_us.store(device_us, Ordering::Relaxed);
        self.wall_us
            .store(wall.as_micros() as u64, Ordering::Relaxed);
        self.plant_cpu_us
            .store(cpu.as_micros() as u64, Ordering::Relaxed);
    }

    /// Device time the thread gave up because it could not keep up with the speed asked.
    pub fn fell_behind(&self, device_us: u64) {
        self.behind_us.fetch_add(device_us, Ordering::Relaxed);
    }

    /// The host's silence while a program plays (since it was last heard), device and wall time.
    pub fn silence(&self, device_us: u64, wall: Duration) {
        self.silence_device_us
            .fetch_max(device_us, Ordering::Relaxed);
        self.silence_wall_us
            .fetch_max(wall.as_micros() as u64, Ordering::Relaxed);
    }

    /// The player's watchdog took over a program.
    pub fn watchdog_tripped(&self) {
        self.watchdog_trips.fetch_add(1, Ordering::Relaxed);
    }
}

/// The plant thread's wait for a quiet host.
#[derive(Debug)]
pub struct HostWait {
    wait: Duration,
    /// Since when the clock stands still, and for which silence (the host's last bytes then).
    held: Option<(Instant, u64)>,
    /// The silence already waited for to the end: the clock runs on until the host is heard again.
    spent: Option<u64>,
}

impl HostWait {
    /// Waits at most `wait` of wall time per silence (zero: never, as a real device).
    pub fn new(wait: Duration) -> Self {
        Self {
            wait,
            held: None,
            spent: None,
        }
    }

    /// True when device time is to stand still at `now_us`: a program plays, the host was last heard more
    /// than [`HOST_LEAD_US`] ago, and this silence has not yet been waited for `wait`.
    pub fn hold(&mut self, playing: bool, now_us: u64, heard_us: u64, stats: &PaceStats) -> bool {
        let quiet = playing && now_us.saturating_sub(heard_us) > HOST_LEAD_US;
        if !quiet || self.wait.is_zero() || self.spent == Some(heard_us) {
            self.end(stats);
            return false;
        }
        match self.held {
            Some((since, for_us)) if for_us == heard_us => {
                if since.elapsed() < self.wait {
                    return true;
                }
                self.end(stats);
                self.spent = Some(heard_us);
                stats.holds_spent.fetch_add(1, Ordering::Relaxed);
                false
            }
            _ => {
                self.end(stats);
                self.held = Some((Instant::now(), heard_us));
                stats.holds.fetch_add(1, Ordering::Relaxed);
                true
            }
        }
    }

    fn end(&mut self, stats: &PaceStats) {
        if let Some((since, _)) = self.held.take() {
            stats
                .held_us
                .fetch_add(since.elapsed().as_micros() as u64, Ordering::Relaxed);
        }
    }
}

/// The CPU time of the calling thread.
pub fn thread_cpu() -> Duration {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
        .map(Duration::from)
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quiet_host_is_waited_for_once_per_silence_and_only_while_a_program_plays() {
        let stats = PaceStats::default();
        let mut w = HostWait::new(Duration::from_millis(30));
        // Idle, or heard lately: the clock runs.
        assert!(!w.hold(false, 10_000_000, 0, &stats));
        assert!(!w.hold(true, HOST_LEAD_US, 0, &stats));
        // Playing and quiet: it stands still until the wait is over, then runs on for this silence.
        assert!(w.hold(true, HOST_LEAD_US + 1, 0, &stats));
        assert!(w.hold(true, HOST_LEAD_US + 1, 0, &stats));
        std::thread::sleep(Duration::from_millis(40));
        assert!(!w.hold(true, HOST_LEAD_US + 1, 0, &stats));
        assert!(!w.hold(true, 2 * HOST_LEAD_US, 0, &stats));
        // Heard again, then quiet again: a new wait.
        assert!(w.hold(true, 3 * HOST_LEAD_US, 2 * HOST_LEAD_US - 1, &stats));
        assert!(!w.hold(true, 3 * HOST_LEAD_US, 3 * HOST_LEAD_US, &stats));
        let line = stats.summary(8.0);
        assert!(line.contains("holds=2 holds_spent=1"), "{line}");
        // Zero: never waits.
        let mut never = HostWait::new(Duration::ZERO);
        assert!(!never.hold(true, 10 * HOST_LEAD_US, 0, &stats));
    }
}
