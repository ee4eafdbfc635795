//! libm or micromath for the scorer's exp and ln: decided by accuracy where the scorer uses them.
//! ln is taken of the scale c_t in (1e-30, 16] and of alphas; exp of log-density differences <= 0.

fn worst<F: Fn(f32) -> f32, G: Fn(f64) -> f64>(f: F, g: G, xs: impl Iterator<Item = f32>) -> f64 {
    xs.map(|x| (f(x) as f64 - g(x as f64)).abs())
        .fold(0.0, f64::max)
}

fn ln_args() -> impl Iterator<Item = f32> {
    (0..20_000).map(|i| 10f32.powf(-30.0 + 31.2 * i as f32 / 20_000.0))
}

fn exp_args() -> impl Iterator<Item = f32> {
    (0..20_000).map(|i| -80.0 * i as f32 / 20_000.0)
}

#[test]
fn libm_is_accurate_enough_and_micromath_is_not() {
    use micromath::F32Ext;
    let libm_ln = worst(libm::logf, f64::ln, ln_args());
    let micro_ln = worst(F32Ext::ln, f64::ln, ln_args());
    let libm_exp = worst(libm::expf, f64::exp, exp_args());
    let micro_exp = worst(F32Ext::exp, f64::exp, exp_args());
    println!("ln abs error: libm {libm_ln:.2e} micromath {micro_ln:.2e}; exp: libm {libm_exp:.2e} micromath {micro_exp:.2e}");
    // ln of the scale adds straight into log P: an error of 1e-5 per frame is 1e-3 over 100 frames.
    assert!(libm_ln < 1e-5, "libm ln error {libm_ln}");
    assert!(libm_exp < 1e-6, "libm exp error {libm_exp}");
    assert!(
        micro_ln > 1e-3,
        "micromath ln became accurate ({micro_ln}): re-measure its cost on the M4"
    );
}

#[test]
fn the_scorer_uses_libm() {
    for x in ln_args().step_by(97) {
        assert_eq!(marionette_firmware::math::ln(x), libm::logf(x));
    }
    for x in exp_args().step_by(97) {
        assert_eq!(marionette_firmware::math::exp(x), libm::expf(x));
    }
}

#[test]
fn expf_is_exactly_zero_where_the_scorer_skips_it() {
    // The scorer skips expf below -104 and uses 0, so it must be what expf returns there.
    let mut x = -104.0f32;
    while x > -400.0 {
        assert_eq!(libm::expf(x), 0.0, "expf({x})");
        x = f32::from_bits(x.to_bits() + 1).min(x - 1e-3);
    }
    assert_eq!(libm::expf(f32::NEG_INFINITY), 0.0);
    assert!(libm::expf(-103.0) > 0.0);
}
