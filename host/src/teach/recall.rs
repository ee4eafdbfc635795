//! Recall through the device: it recognises every demo on its own (its tables name the concepts, and answer
//! "none of the concepts" when they carry rejection thresholds), scored against the demos' concepts as
//! `eval` scores the host's recall. With [`HostRejection`] the host reads the device's scores against the
//! memory the device was taught and decides by the device's own rule (`learner::reject::decide`): "none of
//! the concepts" where the best concept scores below its threshold. When the memory rejects itself
//! ([`Memory::reject`]) the device's table carries those very thresholds, and its own answer is taken,
//! checked against the host's.

use serde::Serialize;

use crate::data::{Demo, FeatureConfig};
use crate::learner::reject::{self, RejectConfig, Thresholds};
use crate::learner::{Memory, ModelId};
use crate::progress::Progress;
use marionette_link::{self as link, Client, LinkError};

/// Why recall stopped.
#[derive(Debug, thiserror::Error)]
pub enum RecallError {
    /// The device could not score a demo.
    #[error("demo {id}")]
    Link {
        /// The demo.
        id: String,
        /// Why.
        #[source]
        source: LinkError,
    },
    /// The device scored a model the memory does not hold as the device has it: its tables come from
    /// another memory.
    #[error(
        "demo {id}: the device's model {model} (concept {concept}) is not in the memory, or of another \
         concept there: the device holds another memory's tables (`marionette push` this one)"
    )]
    NotThisMemory {
        /// The demo.
        id: String,
        /// The device's model id.
        model: u16,
        /// Its concept id on the device.
        concept: u16,
    },
    /// The memory rejects, but the device decided otherwise on its own scores: its table does not carry
    /// this memory's thresholds.
    #[error(
        "demo {id}: the device answered {device:?}, the memory's thresholds {host:?} on the device's own \
         scores: the device's table does not carry this memory's thresholds (`marionette push` it)"
    )]
    Disagrees {
        /// The demo.
        id: String,
        /// The concept id the device recognised.
        device: Option<u16>,
        /// The one the memory's thresholds give.
        host: Option<u16>,
    },
}

/// Rejection on the host: the memory the device was taught, and its concepts' thresholds.
#[derive(Clone, Debug)]
pub struct HostRejection<'a> {
    /// The memory whose tables the device holds.
    pub memory: &'a Memory,
    /// Its concepts' thresholds.
    pub thresholds: Thresholds,
    /// How they were calibrated.
    pub config: RejectConfig,
}

impl<'a> HostRejection<'a> {
    /// Calibrates `memory`'s thresholds with `config` (the memory's own [`Memory::reject`] when it rejects:
    /// the thresholds its tables carry).
    pub fn calibrate(memory: &'a Memory, config: RejectConfig) -> Self {
        HostRejection {
            memory,
            thresholds: Thresholds::calibrate(memory, &config),
            config,
        }
    }
}

/// What was recognised in one demo.
#[derive(Serialize, Debug, Clone, PartialEq)]
pub struct DemoRecall {
    /// The demo.
    pub id: String,
    /// The best concept (before rejection): the device's own `best_name` (empty when the device rejected
    /// the demo), or with a memory its best concept by the device's scores (empty when no model was
    /// scored).
    pub best: String,
    /// The concept recognised: `null` when rejected ("none of the concepts").
    pub recognized_as: Option<String>,
    /// The best concept's calibrated (per-frame) score minus the runner-up concept's, as the device
    /// reports it (`null` with one concept).
    pub margin: Option<f64>,
    /// With rejection: the best concept's per-frame score minus its threshold (negative: rejected).
    pub slack: Option<f64>,
}

/// What `recall` reports.
#[derive(Serialize, Debug)]
pub struct RecallReport {
    /// Demos recognised.
    pub demos: usize,
    /// Fraction recognised as their concept (a rejected demo is not).
    pub accuracy: f64,
    /// As `eval`'s report: rows true concept, columns recognised, in percent of each row (rejected demos
    /// count in no column).
    pub confusion: crate::eval::report::Confusion,
    /// Per demo: its id and what was recognised (empty when rejected).
    pub recognised: Vec<(String, String)>,
    /// Per demo: the best concept, what was recognised, the margin and the threshold's slack.
    pub decisions: Vec<DemoRecall>,
    /// The rejection rule used (`null`: every demo is named as its nearest concept).
    pub rejection: Option<String>,
    /// Demos rejected.
    pub rejected: usize,
}

/// Has the device recognise every demo on its own (its tables name the concepts).
pub fn recall(
    client: &mut Client<impl link::Transport>,
    demos: &[Demo],
    features: &FeatureConfig,
    progress: &dyn Progress,
) -> Result<RecallReport, RecallError> {
    recall_with(client, demos, features, None, progress)
}

/// [`recall`], rejecting on the host with `rejection` when given.
pub fn recall_with(
    client: &mut Client<impl link::Transport>,
    demos: &[Demo],
    features: &FeatureConfig,
    rejection: Option<&HostRejection>,
    progress: &dyn Progress,
) -> Result<RecallReport, RecallError> {
    let labels = crate::eval::concept_names(demos);
    let n = labels.len();
    let mut counts = vec![vec![0usize; n]; n];
    let mut totals = vec![0usize; n];
    let mut recognised = Vec::new();
    let mut decisions = Vec::new();
    let mut correct = 0;
    progress.start(demos.len() as u64, 0);
    for d in demos {
        let x = features.extract(d);
        let frames: Vec<Vec<f32>> = x
            .frames()
            .map(|f| f.iter().map(|&v| v as f32).collect())
            .collect();
        let r = client.score(&frames).map_err(|source| RecallError::Link {
            id: d.id.clone(),
            source,
        })?;
        let decision = match rejection {
            None => {
                let name = full_name(&labels, &r.best_name);
                DemoRecall {
                    id: d.id.clone(),
                    best: name.clone(),
                    recognized_as: r
                        .recognized
                        .filter(|_| !name.is_empty())
                        .map(|_| name.clone()),
                    margin: r.margin.is_finite().then_some(f64::from(r.margin)),
                    slack: None,
                }
            }
            Some(h) => decide_on_host(h, d, &r)?,
        };
        let got = decision.recognized_as.clone().unwrap_or_default();
        let row = labels.iter().position(|c| *c == d.concept).expect("listed");
        totals[row] += 1;
        if let Some(col) = labels.iter().position(|c| *c == got) {
            counts[row][col] += 1;
        }
        correct += usize::from(got == d.concept);
        recognised.push((d.id.clone(), got));
        decisions.push(decision);
        progress.advance(1);
    }
    let percent = counts
        .iter()
        .zip(&totals)
        .map(|(row, &t)| {
            row.iter()
                .map(|&c| {
                    if t > 0 {
                        100.0 * c as f64 / t as f64
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    Ok(RecallReport {
        demos: demos.len(),
        accuracy: correct as f64 / demos.len().max(1) as f64,
        confusion: crate::eval::report::Confusion { labels, percent },
        recognised,
        rejected: decisions
            .iter()
            .filter(|d| d.recognized_as.is_none())
            .count(),
        decisions,
        rejection: rejection.map(|h| h.config.describe()),
    })
}

/// The concept a device's name stands for: a table holds at most the first 16 bytes of each name
/// (`tables::short_name`), so the one concept of the data with that short name; else the name as it came.
fn full_name(labels: &[String], device: &str) -> String {
    let mut matching = labels
        .iter()
        .filter(|l| crate::tables::short_name(l) == device);
    match (matching.next(), matching.next()) {
        (Some(one), None) => one.clone(),
        _ => device.to_string(),
    }
}

/// The memory's decision on the device's scores of one demo.
fn decide_on_host(
    h: &HostRejection,
    d: &Demo,
    r: &marionette_protocol::message::Ranking,
) -> Result<DemoRecall, RecallError> {
    let mem = h.memory;
    let mut scores: Vec<(ModelId, f64)> = Vec::with_capacity(r.scores.len());
    for s in &r.scores {
        let id = ModelId::from(s.model_id);
        if mem.model(id).map(|m| m.concept) != Some(s.concept_id.into()) {
            return Err(RecallError::NotThisMemory {
                id: d.id.clone(),
                model: s.model_id,
                concept: s.concept_id,
            });
        }
        scores.push((id, f64::from(s.log_likelihood)));
    }
    let decision = reject::decide(mem, &h.thresholds, &scores, r.frames as usize);
    // The same decision as the device's when its table carries these thresholds: bit for bit, from the
    // same f32 scores.
    let host = decision.recognized.map(|c| c as u16);
    if mem.reject == Some(h.config) && r.recognized != host {
        return Err(RecallError::Disagrees {
            id: d.id.clone(),
            device: r.recognized,
            host,
        });
    }
    let name = |c| mem.concept(c).map(|c| c.name.clone()).unwrap_or_default();
    Ok(DemoRecall {
        id: d.id.clone(),
        best: decision.best.map(|(c, _)| name(c)).unwrap_or_default(),
        recognized_as: decision.recognized.map(name),
        margin: decision.margin.is_finite().then_some(decision.margin),
        slack: decision.slack.is_finite().then_some(decision.slack),
    })
}

#[cfg(test)]
mod tests {
    use super::full_name;

    #[test]
    fn a_device_name_cut_at_16_bytes_reads_back_as_the_full_concept_name() {
        let labels = ["right_curly_brace".to_string(), "circle".to_string()];
        assert_eq!(full_name(&labels, "right_curly_brac"), "right_curly_brace");
        assert_eq!(full_name(&labels, "circle"), "circle");
        assert_eq!(full_name(&labels, "unknown"), "unknown");
        assert_eq!(full_name(&labels, ""), "");
        // Two concepts with the same first 16 bytes: the device's name stays as it came.
        let twins = [
            "abcdefghijklmnop_1".to_string(),
            "abcdefghijklmnop_2".to_string(),
        ];
        assert_eq!(full_name(&twins, "abcdefghijklmnop"), "abcdefghijklmnop");
    }
}
