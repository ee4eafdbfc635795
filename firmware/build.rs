//! Writes the scorer's softplus table (`src/log_add.rs`): `ln(1 + e^d)` for `d` in [-16, 16) in 128
//! intervals of 1/4, each a cubic in the offset `u` in [0, 1) interpolating at its Chebyshev nodes
//! (within 1.6e-7 of the function: h^4 max|f''''| / (2^7 4!) with h = 1/4 and |f''''| <= 1/8). Computed
//! here in f64 with std's `exp`/`ln`; the firmware reads the f32 coefficients.

use std::fmt::Write as _;

/// Intervals per unit of `d`, and the half-width of the tabulated range.
const PER_UNIT: usize = 4;
const HALF_RANGE: usize = 16;

fn softplus(d: f64) -> f64 {
    if d > 0.0 {
        d + (-d).exp().ln_1p()
    } else {
        d.exp().ln_1p()
    }
}

/// The cubic `c0 + c1 u + c2 u^2 + c3 u^3` through `(u_k, y_k)` (Newton's divided differences, then
/// expanded).
fn cubic_through(u: [f64; 4], y: [f64; 4]) -> [f64; 4] {
    let mut dd = y;
    for level in 1..4 {
        for k in (level..4).rev() {
            dd[k] = (dd[k] - dd[k - 1]) / (u[k] - u[k - level]);
        }
    }
    // p(u) = dd0 + (u - u0)(dd1 + (u - u1)(dd2 + (u - u2) dd3)), expanded from the inside out.
    let mut c = [dd[3], 0.0, 0.0, 0.0];
    for k in (0..3).rev() {
        // c(u) := c(u) * (u - u_k) + dd_k
        let mut next = [0.0; 4];
        for p in (0..4).rev() {
            let shifted = if p > 0 { c[p - 1] } else { 0.0 };
            next[p] = shifted - u[k] * c[p];
        }
        next[0] += dd[k];
        c = next;
    }
    c
}

fn main() {
    let intervals = 2 * HALF_RANGE * PER_UNIT;
    let mut out = String::new();
    writeln!(out, "/// `ln(1 + e^d)` on interval `i`: `d = {HALF_RANGE} * -1 + (i + u) / {PER_UNIT}`, cubic in `u`.").unwrap();
    writeln!(
        out,
        "pub(crate) static SOFTPLUS: [[f32; 4]; {intervals}] = ["
    )
    .unwrap();
    for i in 0..intervals {
        let u: [f64; 4] = core::array::from_fn(|k| {
            0.5 + 0.5 * ((2 * k + 1) as f64 * std::f64::consts::PI / 8.0).cos()
        });
        let y = u.map(|u| softplus(-(HALF_RANGE as f64) + (i as f64 + u) / PER_UNIT as f64));
        let c = cubic_through(u, y);
        writeln!(
            out,
            "    [{:e}, {:e}, {:e}, {:e}],",
            c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32
        )
        .unwrap();
    }
    writeln!(out, "];").unwrap();
    let path = std::path::Path::new(&std::env::var("OUT_DIR").unwrap()).join("softplus.rs");
    std::fs::write(path, out).unwrap();
    println!("cargo:rerun-if-changed=build.rs");
}
