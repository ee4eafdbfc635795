//! How rejection thresholds are calibrated: the settings a memory records when it rejects.

use serde::{Deserialize, Serialize};

/// How thresholds are calibrated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RejectConfig {
    /// Quantile of the concept's held-out per-frame scores the threshold starts from.
    pub quantile: f64,
    /// Subtracted from it (nats per frame).
    pub margin: f64,
    /// Subtracted from a lone exemplar's own per-frame score (nats per frame).
    pub single_margin: f64,
}

impl Default for RejectConfig {
    fn default() -> Self {
        RejectConfig {
            quantile: 0.1,
            margin: 0.25,
            single_margin: 1.6,
        }
    }
}

impl RejectConfig {
    /// The rule in words, for reports.
    pub fn describe(&self) -> String {
        format!(
            "per concept, on the per-frame log-likelihood (ll/T) of its best model: the {} % quantile of \
             the concept's own training demos' scores (each scored without the exemplar made from it) \
             minus {} nats per frame; a concept of one exemplar: that exemplar's own score minus {}",
            100.0 * self.quantile,
            self.margin,
            self.single_margin
        )
    }
}
