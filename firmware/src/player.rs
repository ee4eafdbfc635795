//! The player: 8 servo channels at 50 Hz, keyframes interpolated linearly in time (each segment as long as
//! the motor table says), every pulse clamped to its channel's range and slew limit, stop at once, and a
//! watchdog that walks the strings to the rest pose (at a lower rate) when the link falls silent during
//! playback.

use marionette_protocol::table::MotorProgram;
use marionette_protocol::CHANNELS;

use crate::hal::Pwm;

/// One servo frame: 50 Hz.
pub const SERVO_FRAME_US: u64 = 20_000;

/// Limits of one servo channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelLimits {
    /// Shortest pulse in µs.
    pub min_us: u16,
    /// Longest pulse in µs.
    pub max_us: u16,
    /// Pulse of the rest pose in µs (within min..=max).
    pub rest_us: u16,
    /// Largest change per servo frame in µs (at least 1).
    pub max_step_us: u16,
}

/// Player settings, owned by the device (never uploaded: safety limits do not come from the host).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlayerConfig {
    /// Per-channel limits.
    pub channels: [ChannelLimits; CHANNELS],
    /// Link silence during playback after which the watchdog takes over, in µs.
    pub watchdog_us: u64,
    /// Largest change per servo frame while the watchdog returns to rest, in µs.
    pub rest_step_us: u16,
}

impl PlayerConfig {
    /// 1000..2000 µs, rest 1500, 20 µs per frame (1 ms of travel in a second), watchdog after 500 ms,
    /// rest at 5 µs per frame.
    pub const DEFAULT: Self = Self {
        channels: [ChannelLimits {
            min_us: 1000,
            max_us: 2000,
            rest_us: 1500,
            max_step_us: 20,
        }; CHANNELS],
        watchdog_us: 500_000,
        rest_step_us: 5,
    };

    /// True when every channel has `min <= rest <= max` and a step of at least 1.
    pub fn is_valid(&self) -> bool {
        self.check().is_ok()
    }

    /// Checks the limits; the error names the first channel at fault.
    pub fn check(&self) -> Result<(), InvalidPlayerConfig> {
        if self.rest_step_us < 1 {
            return Err(InvalidPlayerConfig { channel: None });
        }
        match self
            .channels
            .iter()
            .position(|c| !(c.min_us <= c.rest_us && c.rest_us <= c.max_us && c.max_step_us >= 1))
        {
            Some(c) => Err(InvalidPlayerConfig { channel: Some(c) }),
            None => Ok(()),
        }
    }
}

/// Safety limits that contradict themselves: the player refuses them rather than guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidPlayerConfig {
    /// The first channel whose limits are wrong; `None` when the rest step is.
    pub channel: Option<usize>,
}

impl core::fmt::Display for InvalidPlayerConfig {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.channel {
            Some(c) => write!(
                f,
                "servo channel {c}: its limits need min <= rest <= max and a step of at least 1 µs"
            ),
            None => write!(f, "the rest step of the servo player must be at least 1 µs"),
        }
    }
}

/// What the player is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlayerState {
    /// Holding the current pose.
    Idle,
    /// Playing the program of a concept, started at `start_us`.
    Playing {
        /// The concept.
        concept_id: u16,
        /// When it started.
        start_us: u64,
    },
    /// The watchdog fired: walking to the rest pose.
    Resting,
}

/// The player.
pub struct Player {
    config: PlayerConfig,
    state: PlayerState,
    out: [u16; CHANNELS],
    last_frame_us: Option<u64>,
}

impl Player {
    /// A player at its rest pose; an invalid config is refused (the limits are the board's safety: a
    /// silent substitute could drive a servo past its end stop).
    pub fn new(config: PlayerConfig) -> Result<Self, InvalidPlayerConfig> {
        config.check()?;
        Ok(Self {
            config,
            state: PlayerState::Idle,
            out: config.channels.map(|c| c.rest_us),
            last_frame_us: None,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PlayerConfig {
        &self.config
    }

    /// What the player is doing.
    pub fn state(&self) -> PlayerState {
        self.state
    }

    /// The pulses of the last servo frame.
    pub fn pulses(&self) -> [u16; CHANNELS] {
        self.out
    }

    /// Starts playing the program of `concept_id` from its first keyframe.
    pub fn play(&mut self, concept_id: u16, now_us: u64) {
        self.state = PlayerState::Playing {
            concept_id,
            start_us: now_us,
        };
    }

    /// Stops at once: the strings hold the last pulses sent.
    pub fn stop(&mut self) {
        self.state = PlayerState::Idle;
    }

    /// The target of the current program `elapsed_us` after it started, interpolated linearly in time
    /// between the keyframes it lies between (each segment as long as the table says); `None` once it is
    /// over.
    fn target(program: &MotorProgram<'_>, elapsed_us: u64) -> Option<[u16; CHANNELS]> {
        let elapsed_ms = u32::try_from(elapsed_us / 1000).ok()?;
        let (k, into_ms) = program.position(elapsed_ms)?;
        let (a, b) = (program.keyframe(k), program.keyframe(k + 1));
        // Fraction of the segment in µs: `into` of `len`. The last keyframe's segment is its hold (b == a).
        let len = program.segment_ms(k).max(1) as i64 * 1000;
        let into = (into_ms as i64 * 1000 + (elapsed_us % 1000) as i64).min(len);
        let mut t = [0; CHANNELS];
        for c in 0..CHANNELS {
            let (a, b) = (a[c] as i64, b[c] as i64);
            t[c] = (a + (b - a) * into / len) as u16;
        }
        Some(t)
    }

    /// Emits a servo frame when one is due. `program` is the current concept's program (looked up in the
    /// active motor table by the caller), `last_rx_us` when the link last carried a valid packet.
    /// Returns true when a frame was emitted.
    pub fn tick(
        &mut self,
        program: Option<MotorProgram<'_>>,
        now_us: u64,
        last_rx_us: u64,
        pwm: &mut impl Pwm,
    ) -> bool {
        if self
            .last_frame_us
            .is_some_and(|t| now_us.saturating_sub(t) < SERVO_FRAME_US)
        {
            return false;
        }
        self.last_frame_us = Some(now_us);
        let (target, rest) = match self.state {
            PlayerState::Playing { .. }
                if now_us.saturating_sub(last_rx_us) > self.config.watchdog_us =>
            {
                self.state = PlayerState::Resting;
                (self.config.channels.map(|c| c.rest_us), true)
            }
            PlayerState::Playing {
                concept_id,
                start_us,
            } => {
                match program.filter(|p| p.concept_id == concept_id) {
                    Some(p) => match Self::target(&p, now_us.saturating_sub(start_us)) {
                        Some(t) => (t, false),
                        None => {
                            let last = p.keyframe(p.len().saturating_sub(1));
                            if self.reached(&last) {
                                self.state = PlayerState::Idle;
                            }
                            (last, false)
                        }
                    },
                    // The table changed under the program: hold still.
                    None => {
                        self.state = PlayerState::Idle;
                        (self.out, false)
                    }
                }
            }
            PlayerState::Resting => {
                let rest = self.config.channels.map(|c| c.rest_us);
                if self.reached(&rest) {
                    self.state = PlayerState::Idle;
                }
                (rest, true)
            }
            PlayerState::Idle => (self.out, false),
        };
        for (c, limits) in self.config.channels.iter().enumerate() {
            let step = if rest {
                limits.max_step_us.min(self.config.rest_step_us)
            } else {
                limits.max_step_us
            };
            let goal = target[c].clamp(limits.min_us, limits.max_us) as i32;
            let now = self.out[c] as i32;
            let next = now + (goal - now).clamp(-(step as i32), step as i32);
            self.out[c] = (next as u16).clamp(limits.min_us, limits.max_us);
            pwm.set_pulse_us(c, self.out[c]);
        }
        true
    }

    fn reached(&self, target: &[u16; CHANNELS]) -> bool {
        self.config
            .channels
            .iter()
            .zip(target)
            .zip(&self.out)
            .all(|((l, t), o)| t.clamp(&l.min_us, &l.max_us) == o)
    }
}
