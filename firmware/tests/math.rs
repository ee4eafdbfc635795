//! The scorer's exp and ln (`marionette_firmware::math`, written for the M4) against f64, where the
//! scorer uses them: ln of scales c_t in (1e-30, 16] and of shares down to subnormals; exp of log-density
//! differences <= 0. And why neither libm's nor micromath's is used.

use marionette_firmware::log_add::{log_add, DEAD};
use marionette_firmware::math::{exp, ln};

fn worst<F: Fn(f32) -> f32, G: Fn(f64) -> f64>(f: F, g: G, xs: impl Iterator<Item = f32>) -> f64 {
    xs.map(|x| (f(x) as f64 - g(x as f64)).abs())
        .fold(0.0, f64::max)
}

fn ln_args() -> impl Iterator<Item = f32> {
    (0..20_000).map(|i| 10f32.powf(-30.0 + 31.2 * i as f32 / 20_000.0))
}

fn exp_args() -> impl Iterator<Item = f32> {
    (0..20_000).map(|i| -87.0 * i as f32 / 20_000.0)
}

#[test]
fn the_scorers_exp_and_ln_are_accurate() {
    let ln_err = worst(ln, f64::ln, ln_args());
    // Relative: the scorer multiplies by exp, so its relative error is what reaches log P.
    let exp_rel = exp_args()
        .map(|x| (exp(x) as f64 / (x as f64).exp() - 1.0).abs())
        .fold(0.0, f64::max);
    println!("ln abs error {ln_err:.2e}; exp relative error {exp_rel:.2e}");
    // ln of the scale adds straight into log P: an error of 1e-5 per frame is 1e-3 over 100 frames.
    assert!(ln_err < 4e-6, "ln error {ln_err}");
    assert!(exp_rel < 3e-7, "exp relative error {exp_rel}");
    // Within an ulp or two of libm (musl) everywhere it is used.
    for x in ln_args().step_by(7) {
        let (a, b) = (ln(x), libm::logf(x));
        assert!(
            (a - b).abs() <= 2.0 * f32::EPSILON * b.abs().max(1.0),
            "ln({x}): {a} vs {b}"
        );
    }
    for x in exp_args().step_by(7) {
        let (a, b) = (exp(x), libm::expf(x));
        assert!(
            (a - b).abs() <= 3.0 * f32::EPSILON * b,
            "exp({x}): {a} vs {b}"
        );
    }
}

#[test]
fn log_add_is_within_its_bound() {
    // Every difference the table covers (and beyond), at the magnitudes a chain's values have between
    // two shifts: the error is the table's (1.6e-7) plus a few ulp of the terms (the f32 rounding any
    // sum of them has).
    let mut worst_table = 0.0f64;
    for k in 0..40_000 {
        let d = -20.0 + 40.0 * k as f64 / 40_000.0;
        for a in [0.0f32, -3.7, 12.5, -60.25, -400.0] {
            let b = (a as f64 + d) as f32;
            let want = {
                let (a, b) = (a as f64, b as f64);
                let m = a.max(b);
                m + ((a - m).exp() + (b - m).exp()).ln()
            };
            let got = log_add(a, b) as f64;
            let ulp = f32::EPSILON as f64 * (a.abs().max(b.abs()) as f64).max(1.0);
            let err = (got - want).abs();
            assert!(
                err <= 2.5e-7 + 2.0 * ulp,
                "log_add({a}, {b}) = {got}, want {want}"
            );
            if a == 0.0 {
                worst_table = worst_table.max(err);
            }
        }
    }
    println!("log_add abs error, a = 0: {worst_table:.2e}");
    // Dead terms: finite, never counted, no NaN.
    assert_eq!(log_add(DEAD, DEAD), DEAD);
    assert_eq!(log_add(-5.0, DEAD), -5.0);
    assert_eq!(log_add(DEAD, -5.0), -5.0);
    assert_eq!(log_add(-1e30, 3.0), 3.0);
}

#[test]
fn special_arguments() {
    assert_eq!(ln(0.0), f32::NEG_INFINITY);
    assert!(ln(-1.0).is_nan() && ln(f32::NAN).is_nan());
    assert_eq!(ln(f32::INFINITY), f32::INFINITY);
    assert_eq!(ln(1.0), 0.0);
    // Subnormal shares.
    for x in [1e-40f32, 1.4e-45, 1e-39] {
        assert!((ln(x) as f64 - (x as f64).ln()).abs() < 1e-5, "ln({x})");
    }
    assert!(exp(f32::NAN).is_nan());
    assert_eq!(exp(0.0), 1.0);
    assert!((exp(88.0) as f64 / 88f64.exp() - 1.0).abs() < 1e-6);
    assert!(exp(1e6).is_finite());
    // Subnormal results, as expf gives them.
    for x in [-87.5f32, -95.0, -103.0] {
        let want = (x as f64).exp();
        assert!(
            (exp(x) as f64 - want).abs() <= want * 1e-6 + 1.5e-45,
            "exp({x})"
        );
    }
}

#[test]
fn exp_is_exactly_zero_where_the_scorer_skips_it() {
    // The scorer skips exp below -104 and uses 0, so it must be what exp returns there.
    let mut x = -104.0f32;
    while x > -400.0 {
        assert_eq!(exp(x), 0.0, "exp({x})");
        x = f32::from_bits(x.to_bits() + 1).min(x - 1e-3);
    }
    assert_eq!(exp(f32::NEG_INFINITY), 0.0);
    assert!(exp(-103.0) > 0.0);
}

#[test]
fn micromath_ln_is_not_accurate_enough() {
    use micromath::F32Ext;
    let micro_ln = worst(F32Ext::ln, f64::ln, ln_args());
    println!("micromath ln abs error {micro_ln:.2e}");
    assert!(
        micro_ln > 1e-3,
        "micromath ln became accurate ({micro_ln}): re-measure its cost on the M4"
    );
}
