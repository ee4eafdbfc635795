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
    /// Stands still until [`SimClock::advance`].
    Manual(Arc<AtomicU64>),
}

impl SimClock {
    /// A clock that runs in real time from now.
    pub fn real() -> Self {
        Self::Real(Instant::now())
    }

    /// A clock at 0 that only moves when told.
    pub fn manual() -> Self {
        Self::Manual(Arc::default())
    }

    /// Moves a manual clock forward; a real clock ignores it.
    pub fn advance(&self, us: u64) {
        if let Self::Manual(t) = self {
            t.fetch_add(us, Ordering::SeqCst);
        }
    }
}

impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        match self {
            Self::Real(start) => start.elapsed().as_micros() as u64,
            Self::Manual(t) => t.load(Ordering::SeqCst),
        }
    }
}
