//! The teach session behind the page, on a thread of its own: the same [`Session`] as `marionette teach`
//! (journal, memory file, undo, resume, recording), fed the strokes a person draws. While a stroke is
//! drawn its frames stream to the device, which reports its guess every few frames; at pen-up the
//! device's ranking of the whole stroke goes to the learner, which searches with it exactly as `teach`
//! does (Figure 3), and every question the search asks (Yes/No, a new concept's name) waits for the page.

use std::collections::HashMap;
use std::sync::mpsc::Receiver;

use marionette_host::data::{Demo, Point};
use marionette_host::hmm::Sequence;
use marionette_host::learner::reject::{self, Thresholds};
use marionette_host::learner::{ConceptId, Judgment, Learner, Memory, ModelId, Teacher};
use marionette_host::teach::{EarlyGuess, Session, SessionError};

use crate::messages::{FromPage, Phase, ToPage};
use crate::outbox::Outbox;
use crate::stroke::{Resampler, StrokeError};
use crate::view::{concept_path, memory_view};

/// Longest name of a concept (characters).
pub const MAX_NAME: usize = 40;

/// How the worker runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The `subject` of every recorded demonstration, and the start of its id.
    pub subject: String,
    /// The device reports its guess every this many frames while a stroke is drawn.
    pub report_every: u16,
    /// Makes demonstration ids unique across sessions on one recording (seconds since 1970 at start).
    pub started: u64,
}

/// The worker's state between messages.
struct Worker<'s, 'r> {
    session: &'s mut Session<'r>,
    inbox: &'s Receiver<FromPage>,
    out: &'s Outbox,
    cfg: &'s WorkerConfig,
    recall: bool,
    history: Vec<[usize; 2]>,
    /// Punishments per demonstration learned in this session (an undo takes its own back).
    punished: Vec<usize>,
}

/// Runs the session until the pages' side closes (`Ok`) or a step fails.
pub fn run(
    session: &mut Session<'_>,
    inbox: &Receiver<FromPage>,
    out: &Outbox,
    cfg: &WorkerConfig,
) -> Result<(), SessionError> {
    let m = session.memory();
    let mut w = Worker {
        history: vec![[m.wm_size(), m.ltm_size()]],
        session,
        inbox,
        out,
        cfg,
        recall: false,
        punished: Vec::new(),
    };
    w.show_memory();
    if let Some(demo) = w.session.take_interrupted() {
        w.out.send(ToPage::Notice {
            text: format!(
                "going on with demonstration {} where the session stopped",
                w.session.next_index()
            ),
        });
        w.out.send(ToPage::Stroke {
            points: demo
                .points
                .iter()
                .map(|p| [p.x, p.y, p.t_ms.unwrap_or(0.0)])
                .collect(),
            settled: None,
        });
        w.learn(&demo, None)?;
    }
    loop {
        w.state(Phase::Draw);
        let Ok(m) = w.inbox.recv() else {
            return Ok(());
        };
        match m {
            FromPage::Begin => w.stroke()?,
            FromPage::Undo => w.undo()?,
            FromPage::Mode { recall } => w.recall = recall,
            FromPage::Points { .. } | FromPage::End => {}
            FromPage::Answer { .. } | FromPage::Name { .. } => w.notice("nothing was asked"),
        }
    }
}

impl Worker<'_, '_> {
    fn state(&self, phase: Phase) {
        self.out.send(ToPage::State {
            phase,
            can_undo: phase == Phase::Draw && !self.recall && self.session.can_undo(),
            recall: self.recall,
            demo: self.session.next_index(),
        });
    }

    fn notice(&self, text: impl Into<String>) {
        self.out.send(ToPage::Notice { text: text.into() });
    }

    fn show_memory(&self) {
        let p = self.punished.iter().sum();
        self.out.send(ToPage::Memory(memory_view(
            self.session.memory(),
            &self.history,
            p,
        )));
    }

    /// One stroke, from pen-down to pen-up, then what it is for (teaching or recall).
    fn stroke(&mut self) -> Result<(), SessionError> {
        let mut r = Resampler::default();
        let dim = self.session.features().dim();
        let streaming = self
            .session
            .robot()
            .stream_begin(dim, self.cfg.report_every)?;
        // The memory's perception of the stroke so far (a size-normalised memory: by its box so far).
        let mut live = self.session.features().live();
        let mut pushed = 0;
        let mut streamed: Vec<Vec<f64>> = Vec::new();
        let mut early: Vec<(u32, Option<ConceptId>)> = Vec::new();
        let mut failed: Option<StrokeError> = None;
        loop {
            let Ok(m) = self.inbox.recv() else {
                return Ok(());
            };
            let done = match m {
                FromPage::Points { points } => {
                    for e in points {
                        if failed.is_none() {
                            if let Err(e) = r.push(e) {
                                failed = Some(e);
                            }
                        }
                    }
                    false
                }
                FromPage::End => {
                    if failed.is_none() {
                        if let Err(e) = r.finish() {
                            failed = Some(e);
                        }
                    }
                    true
                }
                // The page lost the stroke (a reload): this one starts again.
                FromPage::Begin => {
                    r = Resampler::default();
                    if streaming {
                        self.session.robot().stream_end()?;
                        self.session
                            .robot()
                            .stream_begin(dim, self.cfg.report_every)?;
                    }
                    live = self.session.features().live();
                    pushed = 0;
                    streamed.clear();
                    early.clear();
                    false
                }
                _ => false,
            };
            if streaming && failed.is_none() {
                let pts = r.points();
                while pushed < pts.len() {
                    let p = pts[pushed];
                    pushed += 1;
                    for f in live.push([p[0], p[1]]) {
                        if let Some(g) = self.session.robot().stream_frame(&f)? {
                            early.push((g.frames, g.concept));
                            self.early(&g);
                        }
                        streamed.push(f);
                    }
                }
            }
            if done {
                break;
            }
        }
        let scores = if streaming {
            Some(self.session.robot().stream_end()?)
        } else {
            None
        };
        if let Some(e) = failed {
            self.notice(e.to_string());
            return Ok(());
        }
        let points = r.points().to_vec();
        let demo = self.demo_of(&points);
        // The streamed scores hold when the memory's features of the whole stroke are the streamed frames
        // (they are unless its perception resamples or normalises the size, which needs the whole
        // stroke); else the session scores the stroke itself.
        let x = self.session.features().extract(&demo);
        let same = x.len() == streamed.len() && x.frames().zip(&streamed).all(|(a, b)| a == &b[..]);
        let scores = scores.filter(|_| same);
        let settled = scores
            .as_ref()
            .and_then(|s| device_answer(self.session.memory(), s, x.len()))
            .and_then(|c| settled(&early, x.len(), c));
        self.out.send(ToPage::Stroke { points, settled });
        if self.recall {
            return self.recall_stroke(&x, scores);
        }
        self.learn(&demo, scores)
    }

    fn early(&self, g: &EarlyGuess) {
        self.out.send(ToPage::Early {
            frames: g.frames,
            name: g.name.clone(),
            concept: g.concept,
            margin: g.margin,
        });
    }

    fn demo_of(&self, points: &[[f64; 3]]) -> Demo {
        let s = &self.cfg.subject;
        Demo {
            id: format!(
                "{s}/web-{}/{:03}",
                self.cfg.started,
                self.session.next_index()
            ),
            subject: Some(s.clone()),
            label: String::new(),
            concept: String::new(),
            points: points
                .iter()
                .map(|p| Point {
                    x: p[0],
                    y: p[1],
                    t_ms: Some(p[2]),
                })
                .collect(),
        }
    }

    /// Recall mode: recognises the stroke perceived as `x` (scored `scores` while it was drawn, if they
    /// hold) and performs what it names.
    fn recall_stroke(
        &mut self,
        x: &Sequence,
        scores: Option<Vec<(ModelId, f64)>>,
    ) -> Result<(), SessionError> {
        self.state(Phase::Busy);
        let scores = match scores {
            Some(s) => s,
            None if self.session.memory().models.is_empty() => Vec::new(),
            None => self.session.robot().score(x)?,
        };
        let answer = device_answer(self.session.memory(), &scores, x.len());
        let Some(Some(concept)) = answer else {
            self.out.send(ToPage::Recognised {
                concept: None,
                unknown: answer.is_some(),
                name: String::new(),
                path: Vec::new(),
                performed: false,
            });
            return Ok(());
        };
        let m = self.session.memory();
        let name = name_of(m, concept);
        let path = concept_path(m, concept);
        let performed = self.session.robot().perform(concept)?;
        self.out.send(ToPage::Recognised {
            concept: Some(concept),
            unknown: false,
            name,
            path,
            performed,
        });
        Ok(())
    }

    fn learn(
        &mut self,
        demo: &Demo,
        scores: Option<Vec<(ModelId, f64)>>,
    ) -> Result<(), SessionError> {
        self.state(Phase::Busy);
        let memory = self.session.memory();
        let mut teacher = PageTeacher {
            inbox: self.inbox,
            out: self.out,
            demo: self.session.next_index(),
            known: memory
                .concepts
                .iter()
                .map(|c| {
                    let program = memory.motor.program(c.id).is_some();
                    (c.id, (c.name.clone(), concept_path(memory, c.id), program))
                })
                .collect(),
            recall: self.recall,
            can_undo: false,
        };
        let demo_index = self.session.next_index();
        let outcome = self.session.learn(demo, scores, &mut teacher)?;
        self.punished.push(outcome.punishments);
        let m = self.session.memory();
        self.history.push([m.wm_size(), m.ltm_size()]);
        self.out.send(ToPage::Learned {
            demo: demo_index,
            concept: outcome.concept,
            name: name_of(m, outcome.concept),
            first_reinforcement: outcome.first_reinforcement,
        });
        self.show_memory();
        Ok(())
    }

    fn undo(&mut self) -> Result<(), SessionError> {
        if self.recall {
            return Ok(());
        }
        match self.session.undo()? {
            Some(k) => {
                // This session's counts lose the undone demo; one learned before a restart has none here.
                if self.history.len() > 1 {
                    self.history.pop();
                    self.punished.pop();
                }
                self.out.send(ToPage::Undone { demo: k });
                self.show_memory();
            }
            None => self.notice("nothing to undo"),
        }
        Ok(())
    }
}

/// The device's own answer for a whole stroke of `frames` frames scored `scores`, which its early guesses
/// settle on or not: `None` when no model was scored; `Some(None)` when it knows none of its concepts (a
/// memory that rejects: the table carries its thresholds). The model table carries the memory's recall
/// rule and rejection, so the device decides as [`reject::decide`] does.
pub fn device_answer(
    memory: &Memory,
    scores: &[(ModelId, f64)],
    frames: usize,
) -> Option<Option<ConceptId>> {
    if memory.reject.is_some() {
        let d = reject::decide(memory, &Thresholds::of_memory(memory), scores, frames);
        return d.best.map(|_| d.recognized);
    }
    Learner {
        memory: memory.clone(),
    }
    .recall_scored(scores)
    .map(|r| Some(r.concept))
}

fn name_of(memory: &Memory, c: ConceptId) -> String {
    memory
        .concept(c)
        .map_or_else(|| format!("concept {c}"), |c| c.name.clone())
}

/// The fraction of a stroke of `frames` frames after which the early guesses named `last` (`None`: none
/// of the concepts) and nothing else: the frames of the first guess of the final run of `last`, over
/// `frames`. `None` without guesses; 1 when the last guess was another answer.
pub fn settled(
    early: &[(u32, Option<ConceptId>)],
    frames: usize,
    last: Option<ConceptId>,
) -> Option<f64> {
    if early.is_empty() || frames == 0 {
        return None;
    }
    let run_start = early
        .iter()
        .rposition(|g| g.1 != last)
        .map_or(Some(0), |i| (i + 1 < early.len()).then_some(i + 1));
    Some(match run_start {
        Some(i) => early[i].0 as f64 / frames as f64,
        None => 1.0,
    })
}

/// The person at the page as the learner's teacher: each question goes to every page, and the session
/// waits for the answer.
struct PageTeacher<'a> {
    inbox: &'a Receiver<FromPage>,
    out: &'a Outbox,
    demo: usize,
    /// Name, generated path and whether it has a motor program, of each concept before this demo.
    known: HashMap<ConceptId, (String, Vec<[f32; 2]>, bool)>,
    recall: bool,
    can_undo: bool,
}

impl PageTeacher<'_> {
    fn ask(&self, phase: Phase, question: ToPage) {
        self.out.send(ToPage::State {
            phase,
            can_undo: self.can_undo,
            recall: self.recall,
            demo: self.demo,
        });
        self.out.send(question);
    }

    /// The next message, or never when the pages' side closed: the process is ending, and an answer made
    /// up here would be journaled as the person's.
    fn next(&self) -> FromPage {
        match self.inbox.recv() {
            Ok(m) => m,
            Err(_) => loop {
                std::thread::park();
            },
        }
    }
}

impl Teacher for PageTeacher<'_> {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        let (name, path, performed) = self
            .known
            .get(&concept)
            .cloned()
            .unwrap_or_else(|| (format!("concept {concept}"), Vec::new(), false));
        self.ask(
            Phase::Judge,
            ToPage::Guess {
                demo: self.demo,
                concept,
                name,
                path,
                performed,
            },
        );
        loop {
            match self.next() {
                FromPage::Answer { yes: true } => break Judgment::Reward,
                FromPage::Answer { yes: false } => break Judgment::Punish,
                FromPage::Undo => self.out.send(ToPage::Notice {
                    text: "answer Yes or No first; Undo takes back a whole demonstration once it is learned".into(),
                }),
                _ => {}
            }
        }
    }

    fn is_new_concept(&mut self) -> bool {
        self.ask(Phase::New, ToPage::AskNew { demo: self.demo });
        loop {
            match self.next() {
                FromPage::Answer { yes } => break yes,
                FromPage::Undo => self.out.send(ToPage::Notice {
                    text: "answer Yes or No first; Undo takes back a whole demonstration once it is learned".into(),
                }),
                _ => {}
            }
        }
    }

    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        self.ask(
            Phase::Name,
            ToPage::AskName {
                demo: self.demo,
                concept,
            },
        );
        loop {
            if let FromPage::Name { name } = self.next() {
                let name = name.trim();
                let taken = self.known.values().any(|k| k.0 == name);
                let why = if name.is_empty() {
                    Some("type a name for the new concept".to_string())
                } else if name.chars().count() > MAX_NAME || name.chars().any(char::is_control) {
                    Some(format!(
                        "a name is at most {MAX_NAME} characters, on one line"
                    ))
                } else if taken {
                    Some(format!(
                        "a concept {name:?} exists already: this drawing was said not to mean it; choose another name"
                    ))
                } else {
                    None
                };
                match why {
                    Some(text) => self.out.send(ToPage::Notice { text }),
                    None => break name.to_string(),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::settled;

    #[test]
    fn a_guess_settles_at_the_start_of_its_last_run() {
        let g = |v: &[(u32, u32)]| v.iter().map(|&(f, c)| (f, Some(c))).collect::<Vec<_>>();
        assert_eq!(
            settled(&g(&[(4, 1), (8, 2), (12, 2)]), 16, Some(2)),
            Some(0.5)
        );
        assert_eq!(settled(&g(&[(4, 2), (8, 2)]), 10, Some(2)), Some(0.4));
        assert_eq!(settled(&g(&[(4, 2), (8, 1)]), 10, Some(2)), Some(1.0));
        assert_eq!(settled(&[], 10, Some(2)), None);
        // A rejecting device settles on "none of the concepts" as on any answer.
        let r = [(4, Some(2)), (8, None), (12, None)];
        assert_eq!(settled(&r, 16, None), Some(0.5));
        assert_eq!(settled(&r, 16, Some(2)), Some(1.0));
    }
}
