//! Full-covariance Gaussian emissions, kept in the factored form that scoring needs.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::{HmmError, ShapeMismatch};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// A multivariate normal density with full covariance.
///
/// Besides the mean and covariance it keeps the lower Cholesky factor `L` of the covariance (for sampling) and
/// `U = L⁻¹`, the Cholesky factor of the precision (`Σ⁻¹ = Uᵀ U`), so that a log-density costs one triangular
/// product: `log N(x) = log_norm − ½‖U(x − μ)‖²`. The firmware receives exactly `U` and `log_norm`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GaussianParams", into = "GaussianParams")]
pub struct Gaussian {
    mean: Vec<f64>,
    cov: Vec<f64>,
    chol_cov: Vec<f64>,
    prec_chol: Vec<f64>,
    log_norm: f64,
}

/// The stored form of a [`Gaussian`]: its factors are recomputed (and checked) on load.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GaussianParams {
    mean: Vec<f64>,
    cov: Vec<f64>,
}

impl TryFrom<GaussianParams> for Gaussian {
    type Error = HmmError;
    fn try_from(p: GaussianParams) -> Result<Self, HmmError> {
        let d = p.mean.len();
        if d == 0 || p.cov.len() != d * d {
            return Err(HmmError::Shape(ShapeMismatch::CovarianceEntries {
                dim: d,
                got: p.cov.len(),
            }));
        }
        Gaussian::new(p.mean, DMatrix::from_row_slice(d, d, &p.cov))
    }
}

impl From<Gaussian> for GaussianParams {
    fn from(g: Gaussian) -> Self {
        GaussianParams {
            mean: g.mean,
            cov: g.cov,
        }
    }
}

impl Gaussian {
    /// Builds the density, factoring the covariance. Fails (rather than produce NaN later) when the covariance
    /// is not symmetric positive definite or holds non-finite values.
    pub fn new(mean: Vec<f64>, cov: DMatrix<f64>) -> Result<Self, HmmError> {
        let d = mean.len();
        if cov.nrows() != d || cov.ncols() != d {
            return Err(HmmError::Shape(ShapeMismatch::Covariance {
                rows: cov.nrows(),
                cols: cov.ncols(),
                dim: d,
            }));
        }
        if mean.iter().chain(cov.iter()).any(|v| !v.is_finite()) {
            return Err(HmmError::NotFinite("Gaussian mean or covariance"));
        }
        let sym = (&cov + cov.transpose()) * 0.5;
        let not_pd = || HmmError::NotPositiveDefinite {
            dim: d,
            covariance: row_major(&sym),
        };
        let chol = sym.clone().cholesky().ok_or_else(not_pd)?;
        let l = chol.l();
        let u = l
            .clone()
            .solve_lower_triangular(&DMatrix::identity(d, d))
            .ok_or_else(not_pd)?;
        let log_det_u: f64 = (0..d).map(|i| u[(i, i)].ln()).sum();
        let log_norm = -0.5 * d as f64 * LN_2PI + log_det_u;
        if !log_norm.is_finite() {
            return Err(not_pd());
        }
        Ok(Gaussian {
            mean,
            cov: row_major(&sym),
            chol_cov: row_major(&l),
            prec_chol: row_major(&u),
            log_norm,
        })
    }

    /// The dimension of the observations.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The mean vector.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The covariance as a matrix.
    pub fn cov(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.dim(), self.dim(), &self.cov)
    }

    /// The lower-triangular Cholesky factor of the precision, row-major `d x d`.
    pub fn prec_chol(&self) -> &[f64] {
        &self.prec_chol
    }

    /// `−½ d ln 2π + ln det U`, the log-density at the mean.
    pub fn log_norm(&self) -> f64 {
        self.log_norm
    }

    /// The log-density at `x` (of length `dim`).
    #[inline(always)]
    pub fn log_density(&self, x: &[f64]) -> f64 {
        if self.mean.len() == 2 {
            // The common case (2-D displacements), unrolled and inlined: it is much of the scoring time.
            let (a, b) = (x[0] - self.mean[0], x[1] - self.mean[1]);
            let u = &self.prec_chol[..4];
            let (u0, u1) = (u[0] * a, u[2] * a + u[3] * b);
            return floor_log(self.log_norm - 0.5 * (u0 * u0 + u1 * u1));
        }
        self.log_density_any(x)
    }

    #[inline(never)]
    fn log_density_any(&self, x: &[f64]) -> f64 {
        let d = self.mean.len();
        let mut q = 0.0;
        for i in 0..d {
            let row = &self.prec_chol[i * d..i * d + i + 1];
            let mut s = 0.0;
            for (k, u) in row.iter().enumerate() {
                s += u * (x[k] - self.mean[k]);
            }
            q += s * s;
        }
        floor_log(self.log_norm - 0.5 * q)
    }

    /// Writes `μ + L z` into `out`, where `z` is a standard normal draw of length `dim`.
    pub fn transform_standard(&self, z: &[f64], out: &mut [f64]) {
        let d = self.mean.len();
        for i in 0..d {
            let mut s = self.mean[i];
            for k in 0..=i {
                s += self.chol_cov[i * d + k] * z[k];
            }
            out[i] = s;
        }
    }

    /// The mean as a column vector.
    pub fn mean_vector(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.mean)
    }
}

/// At least −1e300, so that an absurdly distant (but finite) frame still gives a finite score. A plain
/// comparison: `f64::max`'s NaN handling was a fifth of the forward pass's time.
#[inline(always)]
fn floor_log(v: f64) -> f64 {
    if v < -1e300 {
        -1e300
    } else {
        v
    }
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.len());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            v.push(m[(i, j)]);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_density_matches_closed_form_in_2d() {
        let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.6, 0.6, 1.0]);
        let g = Gaussian::new(vec![1.0, -1.0], cov.clone()).unwrap();
        let x = DVector::from_column_slice(&[0.3, 0.2]);
        let diff = &x - g.mean_vector();
        let inv = cov.clone().try_inverse().unwrap();
        let q = (diff.transpose() * inv * &diff)[(0, 0)];
        let want = -LN_2PI - 0.5 * cov.determinant().ln() - 0.5 * q;
        assert!((g.log_density(x.as_slice()) - want).abs() < 1e-12);
    }

    #[test]
    fn singular_covariance_is_an_error_not_a_nan() {
        let cov = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        assert!(matches!(
            Gaussian::new(vec![0.0, 0.0], cov),
            Err(HmmError::NotPositiveDefinite { dim: 2, .. })
        ));
    }
}
