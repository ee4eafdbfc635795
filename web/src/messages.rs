//! What the page and the server say to each other over the WebSocket: JSON objects tagged by `type`.

use serde::{Deserialize, Serialize};

use marionette_host::teach::BabbleProgress;

use crate::view::MemoryView;

/// From the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum FromPage {
    /// The pen went down: a new stroke.
    Begin,
    /// Pointer events of the stroke, `[x, y, t_ms]` in data pixels (the page scales its area to
    /// [`crate::stroke::AREA`]) with the events' own time stamps, in order.
    Points {
        /// The events.
        points: Vec<[f64; 3]>,
    },
    /// The pen went up (its event was the last of `Points`).
    End,
    /// Yes (the robot's guess means what the person drew) or No.
    Answer {
        /// Yes.
        yes: bool,
    },
    /// The name of the new concept the robot asked for.
    Name {
        /// As typed.
        name: String,
    },
    /// Take back the last demonstration.
    Undo,
    /// Recall mode (the robot only recognises and performs) or teaching.
    Mode {
        /// Recall.
        recall: bool,
    },
}

/// What the page is waiting for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// A stroke.
    Draw,
    /// The server works (scoring, learning, the device's tables).
    Busy,
    /// Yes or No about a guess.
    Judge,
    /// A new concept's name.
    Name,
    /// Yes or No: is a demonstration the robot knows none of its concepts in a new concept?
    New,
}

/// To the page.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ToPage {
    /// Sent first: what the page needs to draw and say.
    Hello {
        /// The drawing area's side in data pixels.
        area: f64,
        /// Time between the points of a stroke in the data form (ms).
        step_ms: f64,
        /// The device reports its guess every this many frames while a stroke is drawn.
        report_every: u16,
        /// The device's link.
        link: String,
        /// The memory file.
        memory: String,
        /// The recording, when there is one.
        record: Option<String>,
        /// Whether a camera watches the hand (`--camera`): performances are shown as it sees them, and
        /// new concepts are babbled for.
        camera: bool,
    },
    /// What the page may do now.
    State {
        /// Waiting for what.
        phase: Phase,
        /// Whether Undo takes back the last demonstration.
        can_undo: bool,
        /// Recall mode.
        recall: bool,
        /// Index of the demonstration being taught or next.
        demo: usize,
    },
    /// The device's guess while the stroke is drawn, from the frames so far.
    Early {
        /// Frames scored so far.
        frames: u32,
        /// The leading concept's name as the device holds it (empty when it names none).
        name: String,
        /// That concept.
        concept: Option<u32>,
        /// How far it leads the best model of another concept (log-likelihood per frame), when known.
        margin: Option<f64>,
    },
    /// The stroke as the learner sees it (resampled and scaled), after pen-up.
    Stroke {
        /// `[x, y, t_ms]`.
        points: Vec<[f64; 3]>,
        /// Fraction of the stroke after which the device's early guesses named its answer for the whole
        /// stroke and nothing else, when it reported any.
        settled: Option<f64>,
    },
    /// The robot guesses `concept` for the demonstration (Figure 3) and performs it: say Yes or No.
    Guess {
        /// The demonstration.
        demo: usize,
        /// The concept.
        concept: u32,
        /// Its name.
        name: String,
        /// The path its model generates (data pixels, from the origin), which the page animates.
        path: Vec<[f32; 2]>,
        /// Whether the device played the concept's motor program.
        performed: bool,
    },
    /// The device plays a concept's motor program: the camera's view of the hand, live, a few times a
    /// second.
    Performing {
        /// The concept performed.
        concept: u32,
        /// The performance starts (the frames of earlier ones are over).
        start: bool,
        /// Camera frames since the last message: `[t_ms, x, y]`, the camera's clock and image pixels
        /// (x right, y down).
        frames: Vec<[f64; 3]>,
    },
    /// Babbling for a new concept (Figure 3, line 27) got a step further.
    Babbling {
        /// Goals reached, practice performances played, robot time.
        #[serde(flatten)]
        progress: BabbleProgress,
        /// Wall time since babbling for this concept began (s).
        elapsed_s: f64,
        /// Wall time left, estimated from the pace so far (s); unknown at the start.
        left_s: Option<f64>,
    },
    /// The robot knows none of its concepts in the demonstration (its memory rejects, and no concept's
    /// threshold is met): is it a new concept? Yes makes one (its name is asked next), No lets the robot
    /// guess.
    AskNew {
        /// The demonstration.
        demo: usize,
    },
    /// The robot made a new concept of the demonstration: name it.
    AskName {
        /// The demonstration.
        demo: usize,
        /// The new concept.
        concept: u32,
    },
    /// The demonstration is learned.
    Learned {
        /// The demonstration.
        demo: usize,
        /// The concept it went into.
        concept: u32,
        /// Its name.
        name: String,
        /// The first guess was rewarded (1), punished (-1), or there was none (0).
        first_reinforcement: i8,
    },
    /// The last demonstration was taken back.
    Undone {
        /// The demonstration.
        demo: usize,
    },
    /// Recall mode: what the robot recognised (and performed).
    Recognised {
        /// The concept, when the memory has any and the robot knows one in the stroke.
        concept: Option<u32>,
        /// The robot knows concepts but none of them in the stroke (its memory rejects).
        unknown: bool,
        /// Its name.
        name: String,
        /// Its model's generated path.
        path: Vec<[f32; 2]>,
        /// Whether the device played its motor program.
        performed: bool,
    },
    /// The memory panel.
    Memory(MemoryView),
    /// Something the person should know (a refused name, a failed step).
    Notice {
        /// What.
        text: String,
    },
    /// The session stopped on an error (the device, the memory, the journal...): the server ends too.
    /// Everything taught before is journaled, so `--resume` goes on from there.
    Failed {
        /// The error and its causes, as the server's log says them.
        text: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pages_messages_parse() {
        let m: FromPage =
            serde_json::from_str(r#"{"type":"points","points":[[1,2,3.5],[4,5,6]]}"#).unwrap();
        assert_eq!(
            m,
            FromPage::Points {
                points: vec![[1.0, 2.0, 3.5], [4.0, 5.0, 6.0]]
            }
        );
        let m: FromPage = serde_json::from_str(r#"{"type":"answer","yes":false}"#).unwrap();
        assert_eq!(m, FromPage::Answer { yes: false });
        assert!(serde_json::from_str::<FromPage>(r#"{"type":"fly"}"#).is_err());
        let s = serde_json::to_string(&ToPage::AskName {
            demo: 3,
            concept: 1,
        })
        .unwrap();
        assert_eq!(s, r#"{"type":"ask_name","demo":3,"concept":1}"#);
    }
}
