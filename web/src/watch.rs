//! What the page is shown of the robot's body: the camera's view of the hand while the robot performs,
//! and a new concept's babbling (goals reached, time left), as the device robot reports them
//! ([`BodyWatch`]).

use std::sync::Mutex;
use std::time::Instant;

use marionette_host::learner::ConceptId;
use marionette_host::motor::camera::CameraFrame;
use marionette_host::teach::{BabbleProgress, BodyWatch};

use crate::messages::ToPage;
use crate::outbox::Outbox;

/// Sends what the robot's body does to every page.
pub struct PageWatch {
    out: Outbox,
    /// When babbling for the concept began (wall clock), for the time left.
    babbling: Mutex<Option<(ConceptId, Instant)>>,
}

impl PageWatch {
    /// A watch telling the pages of `out`.
    pub fn new(out: Outbox) -> Self {
        PageWatch {
            out,
            babbling: Mutex::new(None),
        }
    }
}

impl BodyWatch for PageWatch {
    fn performing(&self, concept: ConceptId, frames: &[CameraFrame]) {
        self.out.send(ToPage::Performing {
            concept,
            start: frames.is_empty(),
            frames: frames
                .iter()
                .map(|f| [f.t_ms as f64, f.xy[0], f.xy[1]])
                .collect(),
        });
    }

    fn babbling(&self, p: &BabbleProgress) {
        let now = Instant::now();
        let mut b = self.babbling.lock().unwrap_or_else(|e| e.into_inner());
        let started = match *b {
            Some((c, t)) if c == p.concept => t,
            _ => {
                *b = Some((p.concept, now));
                now
            }
        };
        let elapsed_s = now.duration_since(started).as_secs_f64();
        self.out.send(ToPage::Babbling {
            progress: *p,
            elapsed_s,
            left_s: time_left(p, elapsed_s),
        });
        if p.done {
            *b = None;
        }
    }
}

/// Wall time left, estimated from the pace so far: each goal and each practice performance counted as one
/// step. `None` until the number of goals is known and a step is done.
pub fn time_left(p: &BabbleProgress, elapsed_s: f64) -> Option<f64> {
    if p.done {
        return Some(0.0);
    }
    let done = p.goals_done + p.practised;
    let all = p.goals + p.practice_rounds;
    (p.goals > 0 && done > 0).then(|| elapsed_s * all.saturating_sub(done) as f64 / done as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn progress(goals_done: usize, goals: usize, practised: usize) -> BabbleProgress {
        BabbleProgress {
            concept: 1,
            goals_done,
            goals,
            reached: goals_done,
            practised,
            practice_rounds: 4,
            robot_seconds: 0.0,
            done: false,
        }
    }

    #[test]
    fn time_left_follows_the_pace_so_far() {
        assert_eq!(time_left(&progress(0, 0, 0), 3.0), None);
        // 10 of 36 + 4 steps in 20 s: 30 steps to go at 2 s each.
        assert_eq!(time_left(&progress(10, 36, 0), 20.0), Some(60.0));
        assert_eq!(time_left(&progress(36, 36, 4), 80.0), Some(0.0));
    }

    #[test]
    fn the_pages_hear_of_babbling_and_of_the_hands_frames() {
        let out = Outbox::new();
        let (mut page, _) = out.subscribe();
        let w = PageWatch::new(out);
        w.babbling(&progress(0, 0, 0));
        w.babbling(&progress(2, 10, 0));
        let f = CameraFrame {
            received: Instant::now(),
            t_ms: 120,
            xy: [300.0, 200.5],
        };
        w.performing(3, &[]);
        w.performing(3, &[f]);
        let got: Vec<ToPage> = std::iter::from_fn(|| page.try_recv().ok()).collect();
        assert_eq!(got.len(), 4, "{got:?}");
        assert!(matches!(got[0], ToPage::Babbling { left_s: None, .. }));
        assert!(
            matches!(&got[1], ToPage::Babbling { progress, left_s: Some(_), .. } if progress.goals_done == 2)
        );
        assert!(
            matches!(&got[2], ToPage::Performing { start: true, frames, .. } if frames.is_empty())
        );
        assert!(
            matches!(&got[3], ToPage::Performing { concept: 3, start: false, frames, .. } if frames == &vec![[120.0, 300.0, 200.5]])
        );
    }
}
