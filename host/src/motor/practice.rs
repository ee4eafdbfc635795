//! Practice after babbling (still open loop while the program plays): play the program, then aim each
//! point off by where the hand missed it, through the same inverse model. The inverse model alone leaves
//! errors of a pixel or two where its data are sparse or noisy (corners, the ends), enough to make a tick
//! look like a chevron to the learner.
//!
//! Practice stops at the first play the learner recognises either closely (`practised_rms`, by at least
//! `close_margin`) or with a clear margin over the runner-up concept (`practised_margin`, per frame,
//! within `margin_rms_ceiling`): re-aiming levels off at 0.03–0.05 on sharp corners, and plays recognised by a
//! nat or more a frame were played six times over for an error the learner does not need.

use super::babble::{BabbleReport, PracticePlay};
use super::plan::PlanConfig;
use super::playback::perform_path;
use super::{Body, MotorError, MotorProgram};

impl PracticePlay {
    /// Whether the learner recognised the concept in it.
    pub fn recognised(&self) -> bool {
        self.margin.is_some()
    }

    /// Recognised before not; of two recognised plays within `margin_rms_ceiling`, the wider margin when
    /// practice stops on margins (`practised_margin`: a narrow margin is what another play's noise
    /// overturns), else the smaller error.
    fn better_than(&self, other: &PracticePlay, cfg: &PlanConfig) -> bool {
        let (a, b) = (self.recognised(), other.recognised());
        if a != b {
            return a;
        }
        let within = |p: &PracticePlay| p.rms_error_fraction <= cfg.margin_rms_ceiling;
        match (self.margin, other.margin) {
            (Some(m), Some(n))
                if cfg.practised_margin.is_some() && within(self) && within(other) =>
            {
                m > n
            }
            (Some(_), Some(_))
                if cfg.practised_margin.is_some() && within(self) != within(other) =>
            {
                within(self)
            }
            _ => self.rms_error_fraction < other.rms_error_fraction,
        }
    }

    /// Practised enough: the learner sees the concept in it, and either it is close enough or the
    /// learner's margin is wide enough that the camera's noise on another play does not change what it
    /// sees.
    fn enough(&self, cfg: &PlanConfig) -> bool {
        self.margin.is_some_and(|m| match cfg.practised_margin {
            None => self.rms_error_fraction <= cfg.practised_rms,
            Some(least) => {
                (self.rms_error_fraction <= cfg.practised_rms && m >= cfg.close_margin)
                    || (m >= least && self.rms_error_fraction <= cfg.margin_rms_ceiling)
            }
        })
    }
}

/// What a concept's practice works on: its target in the demonstrations' frame and in camera pixels
/// (`px = offset + scale · path`).
pub(super) struct Practice<'a> {
    pub path: &'a [[f64; 2]],
    pub px: &'a [[f64; 2]],
    pub scale: f64,
    pub offset: [f64; 2],
    pub cfg: &'a PlanConfig,
}

/// A practice play kept as the best so far, with the aims it was made from and what the camera saw of it
/// (the demonstrations' frame).
struct Played {
    play: PracticePlay,
    program: MotorProgram,
    aims: Vec<[f64; 2]>,
    seen: Vec<[f64; 2]>,
}

impl Practice<'_> {
    /// Plays `program` and re-aims it (`program_for` makes the program for a list of aims in camera
    /// pixels) at most `cfg.rehearsals` times, until a play is practised enough ([`PracticePlay`]);
    /// returns the best play's program. Every play is recorded in `report`.
    pub fn practise(
        &self,
        body: &mut impl Body,
        mut program: MotorProgram,
        report: &mut BabbleReport,
        recognised: &dyn Fn(&[[f64; 2]]) -> Option<f64>,
        program_for: impl Fn(&[[f64; 2]]) -> MotorProgram,
    ) -> Result<MotorProgram, MotorError> {
        let cfg = self.cfg;
        if cfg.rehearsals == 0 {
            return Ok(program);
        }
        let mut aims = self.px.to_vec();
        let mut best: Option<Played> = None;
        let mut gain = cfg.rehearsal_gain;
        for round in 0..=cfg.rehearsals {
            let p = perform_path(body, &program, self.path)?;
            report.rehearsal_seconds += program.duration().as_secs_f64() + 0.4;
            body.babbled(super::BabbleStep::Practice {
                done: round + 1,
                rounds: cfg.rehearsals + 1,
            });
            let play = PracticePlay {
                margin: recognised(&p.performed),
                rms_error_fraction: p.rms_error_fraction,
            };
            report.practice_rounds = round;
            report.practice.push(play);
            if best.as_ref().is_none_or(|b| play.better_than(&b.play, cfg)) {
                best = Some(Played {
                    play,
                    program: program.clone(),
                    aims: aims.clone(),
                    seen: p.performed,
                });
            } else {
                // Re-aiming made it worse (the inverse model bends there, or the hand's lag moved): back
                // to the best play's aims, re-aimed by half as much.
                gain /= 2.0;
            }
            if round == cfg.rehearsals || play.enough(cfg) {
                break;
            }
            let from = best.as_ref().expect("a play");
            aims = from.aims.clone();
            for ((aim, want), seen) in aims.iter_mut().zip(self.px).zip(&from.seen) {
                let seen = [
                    self.offset[0] + self.scale * seen[0],
                    self.offset[1] + self.scale * seen[1],
                ];
                let miss = [want[0] - seen[0], want[1] - seen[1]];
                // Points the hand already hits closely stay as they were aimed: re-aiming them only
                // moves them by the camera's noise.
                if super::dist(*want, seen) < cfg.reaim_above_px {
                    continue;
                }
                aim[0] += gain * miss[0];
                aim[1] += gain * miss[1];
            }
            program = program_for(&aims);
        }
        Ok(best.expect("at least one performance").program)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn play(margin: Option<f64>, rms: f64) -> PracticePlay {
        PracticePlay {
            margin,
            rms_error_fraction: rms,
        }
    }

    #[test]
    fn a_wide_margin_ends_practice_within_the_ceiling_and_wins_over_a_closer_narrow_one() {
        let by_rms = PlanConfig {
            practised_margin: None,
            ..PlanConfig::default()
        };
        let by_margin = PlanConfig {
            practised_rms: 0.03,
            practised_margin: Some(0.5),
            margin_rms_ceiling: 0.05,
            ..PlanConfig::default()
        };
        let wide = play(Some(1.2), 0.045);
        assert!(!wide.enough(&by_rms));
        assert!(wide.enough(&by_margin));
        assert!(
            !play(Some(1.2), 0.055).enough(&by_margin),
            "above the ceiling"
        );
        assert!(
            !play(Some(0.3), 0.045).enough(&by_margin),
            "a narrow margin"
        );
        assert!(
            play(Some(0.3), 0.02).enough(&by_margin),
            "close enough anyway"
        );
        assert!(
            !play(Some(0.1), 0.02).enough(&by_margin),
            "close, but by too narrow a margin"
        );
        assert!(play(Some(0.1), 0.02).enough(&by_rms));
        assert!(!play(None, 0.01).enough(&by_margin), "not recognised");
        let narrow_closer = play(Some(0.04), 0.044);
        let wide_farther = play(Some(0.31), 0.047);
        assert!(wide_farther.better_than(&narrow_closer, &by_margin));
        assert!(narrow_closer.better_than(&wide_farther, &by_rms));
        assert!(play(Some(0.01), 0.2).better_than(&play(None, 0.01), &by_margin));
        assert!(play(Some(0.1), 0.04).better_than(&play(Some(2.0), 0.06), &by_margin));
    }
}
