//! The open-set evaluation: `K` concepts drawn with the seed are left out of training and offered at test
//! time; the learner's rejection ("none of the concepts") should refuse their demos and keep the taught
//! ones. Every test demo is kept as a sample (taught or not, right or not, how far above its threshold), so
//! the trade-off of moving every threshold by the same shift is computed from the same run.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::EvalError;
use crate::data::Demo;
use crate::learner::reject::RejectConfig;

/// The concepts left out of training: `k` of the data's concepts, drawn with `seed`, sorted.
pub fn draw_unseen(demos: &[Demo], k: usize, seed: u64) -> Result<Vec<String>, EvalError> {
    if k == 0 {
        return Ok(Vec::new());
    }
    let mut concepts = super::concept_names(demos);
    if k + 2 > concepts.len() {
        return Err(EvalError::Protocol {
            why: format!(
                "--unseen-concepts {k} leaves fewer than 2 of the data's {} concepts to teach",
                concepts.len()
            ),
        });
    }
    concepts.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x0B5E_7C0C));
    let mut unseen = concepts[..k].to_vec();
    unseen.sort();
    Ok(unseen)
}

/// One test demo of an open-set run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Its concept was taught.
    pub taught: bool,
    /// The best concept (before rejection) is its concept.
    pub correct: bool,
    /// The best concept's calibrated score minus its threshold: rejected when negative (shifting every
    /// threshold by `s` rejects it when `slack < s`). `+inf` when the best concept never rejects.
    pub slack: f64,
}

/// One point of the threshold's trade-off: every threshold moved by `shift`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TradeOff {
    /// Added to every threshold (calibrated score units).
    pub shift: f64,
    /// Fraction of the unseen concepts' demos rejected.
    pub unseen_rejected: f64,
    /// Fraction of the taught concepts' demos rejected.
    pub taught_rejected: f64,
    /// Fraction of the taught concepts' demos recognised as their concept and not rejected.
    pub taught_accuracy: f64,
}

/// What the open-set run measured (`report.json`'s `"open_set"`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OpenSet {
    /// The concepts left out of training.
    pub unseen_concepts: Vec<String>,
    /// How the thresholds were calibrated.
    pub rule: String,
    /// Test demos of unseen concepts.
    pub unseen_demos: usize,
    /// Test demos of taught concepts.
    pub taught_demos: usize,
    /// At the calibrated thresholds (shift 0): unseen demos rejected.
    pub unseen_rejected: f64,
    /// At the calibrated thresholds: taught demos (falsely) rejected.
    pub taught_rejected: f64,
    /// At the calibrated thresholds: taught demos recognised as their concept and not rejected.
    pub taught_accuracy: f64,
    /// Taught demos whose best concept is theirs, rejection aside (closed-set recall).
    pub taught_accuracy_without_rejection: f64,
    /// The trade-off over shifts of every threshold, from always rejecting to never, shift 0 included.
    pub trade_off: Vec<TradeOff>,
}

/// The trade-off at one shift.
pub fn at_shift(samples: &[Sample], shift: f64) -> TradeOff {
    let (mut u, mut un, mut t, mut tn, mut ok) = (0usize, 0usize, 0usize, 0usize, 0usize);
    for s in samples {
        let rejected = s.slack < shift;
        if s.taught {
            tn += 1;
            t += usize::from(rejected);
            ok += usize::from(!rejected && s.correct);
        } else {
            un += 1;
            u += usize::from(rejected);
        }
    }
    let frac = |a: usize, n: usize| if n > 0 { a as f64 / n as f64 } else { 0.0 };
    TradeOff {
        shift,
        unseen_rejected: frac(u, un),
        taught_rejected: frac(t, tn),
        taught_accuracy: frac(ok, tn),
    }
}

/// Points of the trade-off: shift 0 and the samples' slacks at evenly spaced ranks (so the curve runs
/// from rejecting nearly everything to nearly nothing), sorted by shift.
pub fn trade_off(samples: &[Sample], points: usize) -> Vec<TradeOff> {
    let mut slacks: Vec<f64> = samples
        .iter()
        .map(|s| s.slack)
        .filter(|s| s.is_finite())
        .collect();
    slacks.sort_by(f64::total_cmp);
    let mut shifts = vec![0.0];
    if let (Some(&lo), Some(&hi)) = (slacks.first(), slacks.last()) {
        let n = points.max(2);
        for i in 0..n {
            shifts.push(slacks[i * (slacks.len() - 1) / (n - 1)]);
        }
        // One past each end: everything rejected, nothing rejected.
        shifts.push(hi + 1e-9 * hi.abs().max(1.0));
        shifts.push(lo - 1e-9 * lo.abs().max(1.0));
    }
    shifts.sort_by(f64::total_cmp);
    shifts.dedup();
    shifts.into_iter().map(|s| at_shift(samples, s)).collect()
}

impl OpenSet {
    /// The figures of a run's samples.
    pub fn of(unseen_concepts: Vec<String>, rule: &RejectConfig, samples: &[Sample]) -> OpenSet {
        let at0 = at_shift(samples, 0.0);
        let taught: Vec<&Sample> = samples.iter().filter(|s| s.taught).collect();
        OpenSet {
            unseen_concepts,
            rule: rule.describe(),
            unseen_demos: samples.len() - taught.len(),
            taught_demos: taught.len(),
            unseen_rejected: at0.unseen_rejected,
            taught_rejected: at0.taught_rejected,
            taught_accuracy: at0.taught_accuracy,
            taught_accuracy_without_rejection: taught.iter().filter(|s| s.correct).count() as f64
                / taught.len().max(1) as f64,
            trade_off: trade_off(samples, 41),
        }
    }

    /// The report's section.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "## Open set: {} concepts never taught ({})\n\n\
             Thresholds: {}.\n\n\
             | | demos | rejected |\n| --- | --- | --- |\n\
             | unseen concepts | {} | {:.2} % |\n| taught concepts | {} | {:.2} % |\n\n\
             Taught demos recognised as their concept and not rejected: {:.2} % \
             ({:.2} % without rejection).\n\n\
             The trade-off of moving every threshold by the same shift (`open_set.svg`):\n\n\
             | shift | unseen rejected | taught rejected | taught accuracy |\n| --- | --- | --- | --- |\n",
            self.unseen_concepts.len(),
            self.unseen_concepts.join(", "),
            self.rule,
            self.unseen_demos,
            100.0 * self.unseen_rejected,
            self.taught_demos,
            100.0 * self.taught_rejected,
            100.0 * self.taught_accuracy,
            100.0 * self.taught_accuracy_without_rejection,
        );
        let step = (self.trade_off.len() / 12).max(1);
        for (i, t) in self.trade_off.iter().enumerate() {
            if i % step == 0 || t.shift == 0.0 {
                s += &format!(
                    "| {:.3}{} | {:.2} % | {:.2} % | {:.2} % |\n",
                    t.shift,
                    if t.shift == 0.0 { " (calibrated)" } else { "" },
                    100.0 * t.unseen_rejected,
                    100.0 * t.taught_rejected,
                    100.0 * t.taught_accuracy
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(taught: bool, correct: bool, slack: f64) -> Sample {
        Sample {
            taught,
            correct,
            slack,
        }
    }

    #[test]
    fn figures_count_rejections_at_each_shift() {
        let samples = [
            s(true, true, 2.0),
            s(true, false, 0.5),
            s(true, true, -0.5),
            s(false, false, -1.0),
            s(false, false, 0.25),
        ];
        let o = OpenSet::of(vec!["x".into()], &RejectConfig::default(), &samples);
        assert_eq!((o.taught_demos, o.unseen_demos), (3, 2));
        assert_eq!(o.unseen_rejected, 0.5);
        assert!((o.taught_rejected - 1.0 / 3.0).abs() < 1e-12);
        assert!((o.taught_accuracy - 1.0 / 3.0).abs() < 1e-12);
        assert!((o.taught_accuracy_without_rejection - 2.0 / 3.0).abs() < 1e-12);
        let t = at_shift(&samples, 1.0);
        assert_eq!((t.unseen_rejected, t.taught_rejected), (1.0, 2.0 / 3.0));
        // The trade-off runs from rejecting everything to nothing, through shift 0, in order of shift.
        let first = o.trade_off.first().unwrap();
        let last = o.trade_off.last().unwrap();
        assert_eq!((first.unseen_rejected, first.taught_rejected), (0.0, 0.0));
        assert_eq!((last.unseen_rejected, last.taught_rejected), (1.0, 1.0));
        assert!(o.trade_off.windows(2).all(|w| w[0].shift < w[1].shift));
        assert!(o.trade_off.iter().any(|t| t.shift == 0.0));
    }

    #[test]
    fn unseen_concepts_are_drawn_with_the_seed_and_leave_two_to_teach() {
        let demos: Vec<Demo> = (0..6)
            .map(|i| Demo {
                id: format!("d{i}"),
                subject: None,
                label: format!("c{i}"),
                concept: format!("c{i}"),
                points: Vec::new(),
            })
            .collect();
        let a = draw_unseen(&demos, 2, 1).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a, draw_unseen(&demos, 2, 1).unwrap());
        assert!((2..40).any(|seed| draw_unseen(&demos, 2, seed).unwrap() != a));
        assert!(draw_unseen(&demos[..1], 0, 1).unwrap().is_empty());
        let e = draw_unseen(&demos, 5, 1).unwrap_err();
        assert!(
            e.to_string().contains("fewer than 2 of the data's 6"),
            "{e}"
        );
    }
}
