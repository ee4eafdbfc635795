//! Hand-eye coordination (paper section 4.2) and performing (4.3): motor babbling towards temporary goals
//! on the visual path of a concept's trajectory, an inverse model (camera position → 8 servo commands)
//! learned from what babbling saw, and open-loop performance of motor programs made with it.
//!
//! The body is reached only through [`Body`]: servo keyframes go out, camera frames come back. Nothing
//! here knows the plant's geometry.

pub mod babble;
pub mod body_model;
pub mod camera;
pub mod device_body;
pub mod figure;
pub mod mlp;
pub mod perceive;
pub mod perform;
pub mod plan;
pub mod playback;
pub mod practice;
#[cfg(test)]
mod tests;
pub mod timing;

use serde::{Deserialize, Serialize};

use crate::learner::ConceptId;
pub use marionette_protocol::CHANNELS;

/// A servo pose: one pulse width (µs) per channel.
pub type Pose = [u16; CHANNELS];

/// One camera frame: time in ms (from the start of the recording) and image position in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Milliseconds from when the program was started.
    pub t_ms: f64,
    /// Image position (x right, y down), pixels.
    pub xy: [f64; 2],
}

/// Why moving the body failed.
#[derive(Debug, thiserror::Error)]
pub enum MotorError {
    /// The device link failed.
    #[error(transparent)]
    Link(#[from] marionette_link::LinkError),
    /// The camera stream fell silent or saw nothing usable.
    #[error("camera {path}: {why}")]
    Camera {
        /// The camera's socket.
        path: String,
        /// What went wrong.
        why: String,
    },
    /// The camera's socket could not be used.
    #[error("camera {path}: {what}")]
    CameraIo {
        /// The camera's socket.
        path: String,
        /// What was tried.
        what: &'static str,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// The host fed the device's watchdog too late while a program played: the device may have cut it
    /// short and walked the strings to rest, so what the camera saw is not the program.
    #[error(
        "the host's keep-alive came up to {gap_ms:.0} ms of device time after the previous request (at speed {speed}); \
         the device's watchdog stops a program after {limit_ms:.0} ms of silence and walks the strings to rest: \
         run the device slower (a lower --speed) or on a less busy machine"
    )]
    Watchdog {
        /// The longest the device may have heard nothing, device ms.
        gap_ms: f64,
        /// The watchdog's limit, device ms.
        limit_ms: f64,
        /// The device's speed-up.
        speed: f64,
    },
    /// A motor program the device would refuse.
    #[error("the motor table is invalid")]
    Table(#[source] marionette_protocol::table::TableError),
    /// The concept cannot be performed.
    #[error("{0}")]
    Concept(String),
}

/// The robot's body as the motor system sees it: plays servo keyframes open loop, watching the camera.
pub trait Body {
    /// Plays `keyframes`, keyframe `k` reached `durations_ms[k - 1]` ms after keyframe `k - 1` (as many
    /// durations as keyframes, the last one's ignored; the device interpolates between them and applies
    /// its own limits), and returns the camera frames from the start until `tail_ms` after the last
    /// keyframe. The body then holds the last keyframe.
    fn play(
        &mut self,
        keyframes: &[Pose],
        durations_ms: &[u16],
        tail_ms: f64,
    ) -> Result<Vec<Frame>, MotorError>;

    /// Babbling got one step further (for a progress view; nothing by default).
    fn babbled(&mut self, step: BabbleStep) {
        let _ = step;
    }
}

/// A step of babbling for one concept, as [`Body::babbled`] hears of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BabbleStep {
    /// Babbling is done with `done` of its `goals` on the concept's path (reached or given up), `reached`
    /// of them within tolerance.
    Goal {
        /// Goals done.
        done: usize,
        /// Goals in all.
        goals: usize,
        /// Goals reached.
        reached: usize,
    },
    /// `done` of the program's `rounds` practice performances are played.
    Practice {
        /// Performances played.
        done: usize,
        /// Performances in all.
        rounds: usize,
    },
}

/// Per keyframe the milliseconds to the next one at `rate_hz` keyframes a second (the last: 0), as the
/// motor table's uniform timing plays them.
pub fn uniform_ms(keyframes: usize, rate_hz: u16) -> Vec<u16> {
    let ms = (1000 / rate_hz.max(1)).max(1);
    let mut d = vec![ms; keyframes];
    if let Some(last) = d.last_mut() {
        *last = 0;
    }
    d
}

/// When each keyframe is reached, ms from the first, given the durations to the next one.
pub fn keyframe_times_ms(durations_ms: &[u16]) -> Vec<f64> {
    let mut t = 0.0;
    durations_ms
        .iter()
        .map(|&d| {
            let at = t;
            t += d as f64;
            at
        })
        .collect()
}

/// A concept's motor program: what the device plays to perform it, and the frame it was planned in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotorProgram {
    /// The concept.
    pub concept: ConceptId,
    /// Keyframes a second when `durations_ms` is empty (programs made before durations were planned per
    /// segment); otherwise the rate of the segments no servo step slows down.
    pub rate_hz: u16,
    /// Keyframes held at the start while the hand gets to the first pose.
    pub lead_in: usize,
    /// Pulse widths.
    pub keyframes: Vec<Pose>,
    /// Per keyframe the milliseconds to the next one (the last: 0), as planned segment by segment; empty
    /// in programs made before (they play at `rate_hz`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub durations_ms: Vec<u16>,
    /// Camera pixels = `offset + scale · trajectory` (trajectory in the demonstrations' frame).
    pub scale: f64,
    /// See `scale`.
    pub offset: [f64; 2],
    /// The inverse model made from this concept's babbling.
    pub inverse: mlp::Mlp,
}

/// What babbling left in the memory (serialised with it; empty in memories made before it existed).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorMemory {
    /// One program per concept that has been babbled for.
    pub programs: Vec<MotorProgram>,
    /// Every pose tried for any concept and where the camera saw the hand (absent in memories babbled
    /// before the body model grew).
    #[serde(default, skip_serializing_if = "body_model::BodyModel::is_empty")]
    pub body: body_model::BodyModel,
}

impl MotorMemory {
    /// True when nothing has been babbled yet (then the memory file has no `motor` field).
    pub fn is_empty(&self) -> bool {
        self.programs.is_empty() && self.body.is_empty()
    }

    /// The program of a concept.
    pub fn program(&self, concept: ConceptId) -> Option<&MotorProgram> {
        self.programs.iter().find(|p| p.concept == concept)
    }

    /// Stores a program, replacing the concept's old one.
    pub fn set(&mut self, program: MotorProgram) {
        self.programs.retain(|p| p.concept != program.concept);
        self.programs.push(program);
    }
}

/// Mean camera position of the frames with `t_ms` in `[from, to]`; `None` when there are none.
pub fn mean_position(frames: &[Frame], from: f64, to: f64) -> Option<[f64; 2]> {
    let sel: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.t_ms >= from && f.t_ms <= to)
        .collect();
    (!sel.is_empty()).then(|| {
        let n = sel.len() as f64;
        [
            sel.iter().map(|f| f.xy[0]).sum::<f64>() / n,
            sel.iter().map(|f| f.xy[1]).sum::<f64>() / n,
        ]
    })
}

/// Euclidean distance between image points.
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The device's motor table for every program in `motor` (concept ids as the device's program ids): each
/// with its planned per-keyframe durations, or uniform at its rate when it has none.
pub fn motor_table_for(motor: &MotorMemory) -> Result<Vec<u8>, MotorError> {
    use marionette_protocol::table::Timing;
    let specs: Vec<marionette_protocol::table::ProgramSpec<'_>> = motor
        .programs
        .iter()
        .map(|p| marionette_protocol::table::ProgramSpec {
            concept_id: p.concept as u16,
            timing: if p.durations_ms.len() != p.keyframes.len() {
                Timing::from_rate_hz(p.rate_hz)
            } else {
                Timing::PerKeyframe(&p.durations_ms)
            },
            keyframes: &p.keyframes,
        })
        .collect();
    marionette_protocol::table::motor_table(&specs).map_err(MotorError::Table)
}

impl MotorProgram {
    /// Per keyframe the milliseconds to the next one, as the device plays them.
    pub fn timing_ms(&self) -> Vec<u16> {
        if self.durations_ms.len() == self.keyframes.len() {
            let mut d = self.durations_ms.clone();
            if let Some(last) = d.last_mut() {
                *last = 0;
            }
            d
        } else {
            uniform_ms(self.keyframes.len(), self.rate_hz)
        }
    }

    /// How long the device takes to play it.
    pub fn duration(&self) -> std::time::Duration {
        let ms: u64 = self.timing_ms().iter().map(|&d| d as u64).sum();
        std::time::Duration::from_millis(ms)
    }
}
