//! Classical multidimensional scaling (Torgerson): the proto-symbol space of Figure 7.

use nalgebra::{DMatrix, SymmetricEigen};

/// Coordinates in `dims` dimensions whose Euclidean distances best match the symmetric `n x n` `dist`.
pub fn classical_mds(dist: &[f64], n: usize, dims: usize) -> Vec<Vec<f64>> {
    if n == 0 {
        return Vec::new();
    }
    let d2 = DMatrix::from_fn(n, n, |i, j| dist[i * n + j] * dist[i * n + j]);
    let j = DMatrix::<f64>::identity(n, n) - DMatrix::from_element(n, n, 1.0 / n as f64);
    let b = -0.5 * &j * d2 * &j;
    let eig = SymmetricEigen::new(b);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]));
    (0..n)
        .map(|i| {
            (0..dims)
                .map(|k| match order.get(k) {
                    Some(&e) => eig.eigenvectors[(i, e)] * eig.eigenvalues[e].max(0.0).sqrt(),
                    None => 0.0,
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_planar_distances() {
        let pts = [[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [1.0, 1.0]];
        let n = pts.len();
        let d = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let dist: Vec<f64> = (0..n * n).map(|k| d(pts[k / n], pts[k % n])).collect();
        let x = classical_mds(&dist, n, 2);
        for a in 0..n {
            for b in 0..n {
                let got = d([x[a][0], x[a][1]], [x[b][0], x[b][1]]);
                assert!((got - dist[a * n + b]).abs() < 1e-9);
            }
        }
    }
}
