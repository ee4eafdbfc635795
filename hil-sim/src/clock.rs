//! The emulated clock: the host's monotonic clock, or one a test moves by hand.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use marionette_firmware::Clock;

/// Microseconds since the emulator started ([`SimClock::real`]) or as set by a test ([`SimClock::manual`]).
/// Clones share the same time.
#[derive(Debug, Clone)]
pub enum SimClock {
    /// Follows `std::time::Instant` from the moment it was made.
    Real(Instant),
    /// Like `Real`, but this many times faster (`hil-sim --speed`): the device, its player, the plant
    /// and the camera all live on it, so a babbling session runs in a fraction of the wall time.
    Scaled(Instant, f64),
    /// Stands still until [`SimClock::advance`].
    Manual(Arc<AtomicU64>),
    /// Moved in whole plant steps by the plant's thread (`plant_loop::run`), paced at this many times
    /// real time: the firmware's player is ticked and the plant stepped at every millisecond of it, so
    /// servo frames, the plant and the camera stay in step at any speed. When the machine cannot keep
    /// up, it runs slower than asked rather than jumping ahead.
    Paced(Arc<AtomicU64>, f64),
}

impl SimClock {
    /// A clock that runs in real time from now.
    pub fn real() -> Self {
        Self::Real(Instant::now())
    }

    /// A clock that runs `speed` times faster than real time from now (1 is [`SimClock::real`]).
    pub fn scaled(speed: f64) -> Self {
        if speed == 1.0 {
            Self::real()
        } else {
            Self::Scaled(Instant::now(), speed)
        }
    }

    /// A clock at 0 that the plant's thread moves at `speed` times real time ([`SimClock::Paced`]).
    pub fn paced(speed: f64) -> Self {
        Self::Paced(Arc::default(), speed)
    }

    /// The speed a [`SimClock::Paced`] clock is to be moved at; `None` for the others.
    pub fn pace(&self) -> Option<f64> {
        match self {
            Self::Paced(_, speed) => Some(*speed),
            _ => None,
        }
    }

    /// A clock at 0 that only moves when told.
    pub fn manual() -> Self {
        Self::Manual(Arc::default())
    }

    /// Moves a manual or paced clock forward; a running clock ignores it.
    pub fn advance(&self, us: u64) {
        if let Self::Manual(t) | Self::Paced(t, _) = self {
            t.fetch_add(us, Ordering::SeqCst);
        }
    }
}

impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        match self {
            Self::Real(start) => start.elapsed().as_micros() as u64,
            Self::Scaled(start, speed) => (start.elapsed().as_secs_f64() * speed * 1e6) as u64,
            Self::Manual(t) | Self::Paced(t, _) => t.load(Ordering::SeqCst),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_clock_runs_that_many_times_faster_and_speed_one_is_real_time() {
        let (real, fast) = (SimClock::scaled(1.0), SimClock::scaled(4.0));
        assert!(matches!(real, SimClock::Real(_)));
        let wall = Instant::now();
        std::thread::sleep(std::time::Duration::from_millis(100));
        let (r, f) = (real.now_us(), fast.now_us());
        let w = wall.elapsed().as_micros() as u64;
        assert!(
            r <= w + 1000 && r + 1000 >= 100_000,
            "real {r} µs over {w} µs"
        );
        assert!(
            f >= 4 * 100_000 && f <= 4 * (w + 1000),
            "fast {f} µs over {w} µs"
        );
    }
}
