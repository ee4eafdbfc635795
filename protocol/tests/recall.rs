//! The recall decision both sides of the link compute: the rule, calibrated scores, rejection, the margin.

use marionette_protocol::recall::*;
use marionette_protocol::ModelKind;

fn c(model_id: u16, kind: ModelKind, concept_id: u16, ll: f32) -> Candidate {
    Candidate {
        model_id,
        kind,
        concept_id,
        calibration: Calibration::DEFAULT,
        log_likelihood: ll,
    }
}

const P: ModelKind = ModelKind::Prototype;
const E: ModelKind = ModelKind::Exemplar;
const PAPER: RecallConfig = RecallConfig {
    rule: RecallRule::Paper,
    reject: false,
};
const ALL: RecallConfig = RecallConfig {
    rule: RecallRule::AllModels,
    reject: false,
};

#[test]
fn the_paper_rule_prefers_any_prototype_over_a_better_exemplar() {
    let models = [c(1, P, 10, -50.0), c(2, E, 20, -10.0), c(3, P, 30, -40.0)];
    let d = decide(PAPER, 10, models);
    assert_eq!((d.best, d.recognized), (Some(2), Some(30)));
    // Per frame: -4 against the other prototype concept's -5.
    assert!(
        (d.score + 4.0).abs() < 1e-6 && (d.margin - 1.0).abs() < 1e-6,
        "{d:?}"
    );
    // Every model: the exemplar wins.
    let d = decide(ALL, 10, models);
    assert_eq!((d.best, d.recognized), (Some(1), Some(20)));
    assert!((d.margin - 3.0).abs() < 1e-6, "{d:?}");
}

#[test]
fn without_prototypes_the_paper_rule_takes_the_best_exemplar() {
    let d = decide(PAPER, 4, [c(1, E, 1, -9.0), c(2, E, 2, -8.0)]);
    assert_eq!((d.best, d.recognized), (Some(1), Some(2)));
    assert!((d.margin - 0.25).abs() < 1e-6);
}

#[test]
fn ties_go_to_the_lower_model_id_and_the_margin_is_between_concepts() {
    let d = decide(
        ALL,
        1,
        [c(9, P, 1, -3.0), c(4, P, 2, -3.0), c(5, P, 2, -1.0)],
    );
    assert_eq!(d.recognized, Some(2));
    assert_eq!(
        d.margin, 2.0,
        "concept 2's -1 against concept 1's -3, not its own -3"
    );
    let d = decide(ALL, 1, [c(9, P, 1, -3.0), c(4, P, 2, -3.0)]);
    assert_eq!((d.best, d.margin), (Some(1), 0.0));
    // One concept: nothing competes.
    let d = decide(ALL, 1, [c(1, P, 1, -3.0), c(2, E, 1, -4.0)]);
    assert_eq!((d.recognized, d.margin), (Some(1), f32::INFINITY));
}

#[test]
fn no_model_no_decision() {
    let d = decide(PAPER, 5, []);
    assert_eq!((d.best, d.recognized, d.margin), (None, None, 0.0));
}

#[test]
fn calibration_normalises_and_thresholds_reject() {
    let cal = Calibration {
        norm: ScoreNorm::PerSqrtFrame,
        offset: -2.0,
        scale: 4.0,
        reject_below: 0.0,
    };
    assert_eq!(cal.score(-16.0, 16), (-4.0 + 2.0) / 4.0);
    assert_eq!(ScoreNorm::Raw.apply(-7.0, 3), -7.0);
    assert_eq!(
        ScoreNorm::PerFrame.apply(-7.0, 0),
        -7.0,
        "no frame counts as one"
    );
    let model = |ll| Candidate {
        calibration: cal,
        ..c(1, P, 3, ll)
    };
    let on = RecallConfig {
        reject: true,
        ..PAPER
    };
    // -16 over 16 frames: (-4 + 2) / 4 = -0.5, below 0: rejected, but only when the table says so.
    let d = decide(on, 16, [model(-16.0)]);
    assert_eq!((d.concept, d.recognized), (Some(3), None));
    assert_eq!(decide(PAPER, 16, [model(-16.0)]).recognized, Some(3));
    assert_eq!(decide(on, 16, [model(-4.0)]).recognized, Some(3));
    // The winner's own threshold decides: a lenient runner-up does not take over.
    let lenient = c(2, P, 4, -40.0);
    assert_eq!(decide(on, 16, [model(-16.0), lenient]).recognized, None);
}

#[test]
fn calibrations_out_of_range_are_invalid() {
    let ok = Calibration::DEFAULT;
    assert!(ok.is_valid());
    for bad in [
        Calibration { scale: 0.0, ..ok },
        Calibration { scale: -1.0, ..ok },
        Calibration {
            offset: f32::NAN,
            ..ok
        },
        Calibration {
            reject_below: f32::INFINITY,
            ..ok
        },
        Calibration {
            reject_below: f32::NAN,
            ..ok
        },
    ] {
        assert!(!bad.is_valid(), "{bad:?}");
    }
    assert!(Calibration {
        reject_below: -3.0,
        ..ok
    }
    .is_valid());
}
