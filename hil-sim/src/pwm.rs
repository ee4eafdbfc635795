//! The emulated servo outputs: every change of a channel's pulse width, with its time.

use std::collections::VecDeque;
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
    }
}
