//! Symmetric eigendecomposition by cyclic Jacobi rotations, for the CMA-ES
//! covariance matrix.
//!
//! It is not a general linear-algebra routine: it assumes a small (n ≲ 200),
//! symmetric, row-major matrix and trades speed for being exact to round-off,
//! dependency-free and bit-for-bit deterministic (a resumed run must sample
//! the same candidates as an uninterrupted one).

/// Eigenvalues (ascending) and eigenvectors (column `k` of the row-major
/// `n × n` result is the eigenvector of eigenvalue `k`) of the symmetric
/// row-major matrix `a`.
pub fn symmetric_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    debug_assert_eq!(a.len(), n * n);
    let mut m = a.to_vec();
    // Symmetrise: the covariance update is symmetric only up to round-off.
    for i in 0..n {
        for j in 0..i {
            let s = 0.5 * (m[i * n + j] + m[j * n + i]);
            m[i * n + j] = s;
            m[j * n + i] = s;
        }
    }
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..100 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..n {
            diag += m[i * n + i] * m[i * n + i];
            for j in (i + 1)..n {
                off += m[i * n + j] * m[i * n + j];
            }
        }
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in (p + 1)..n {
                let apq = m[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let app = m[p * n + p];
                let aqq = m[q * n + q];
                // Skip rotations that cannot change the diagonal in f64.
                if apq.abs() < 1e-300
                    || (apq.abs() * 1e18 < app.abs() && apq.abs() * 1e18 < aqq.abs())
                {
                    m[p * n + q] = 0.0;
                    m[q * n + p] = 0.0;
                    continue;
                }
                let theta = (aqq - app) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let mkp = m[k * n + p];
                    let mkq = m[k * n + q];
                    m[k * n + p] = c * mkp - s * mkq;
                    m[k * n + q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let mpk = m[p * n + k];
                    let mqk = m[q * n + k];
                    m[p * n + k] = c * mpk - s * mqk;
                    m[q * n + k] = s * mpk + c * mqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| m[a * n + a].total_cmp(&m[b * n + b]));
    let vals: Vec<f64> = order.iter().map(|&k| m[k * n + k]).collect();
    let mut vecs = vec![0.0; n * n];
    for (col, &k) in order.iter().enumerate() {
        for r in 0..n {
            vecs[r * n + col] = v[r * n + k];
        }
    }
    (vals, vecs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconstructs_a_random_spd_matrix() {
        let n = 12;
        // A = Gᵀ G + I with a deterministic pseudo-random G.
        let g: Vec<f64> = (0..n * n)
            .map(|k| ((k as f64 * 0.7548776662).fract() - 0.5) * 2.0)
            .collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let mut s = if i == j { 1.0 } else { 0.0 };
                for k in 0..n {
                    s += g[k * n + i] * g[k * n + j];
                }
                a[i * n + j] = s;
            }
        }
        let (d, b) = symmetric_eigen(&a, n);
        for w in d.windows(2) {
            assert!(w[0] <= w[1]);
        }
        for i in 0..n {
            for j in 0..n {
                let r: f64 = (0..n).map(|k| b[i * n + k] * d[k] * b[j * n + k]).sum();
                assert!((r - a[i * n + j]).abs() < 1e-12 * (1.0 + a[i * n + j].abs()));
                let o: f64 = (0..n).map(|k| b[k * n + i] * b[k * n + j]).sum();
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((o - e).abs() < 1e-12);
            }
        }
        // Trace is the sum of the eigenvalues.
        let tr: f64 = (0..n).map(|i| a[i * n + i]).sum();
        assert!((tr - d.iter().sum::<f64>()).abs() < 1e-11 * tr);
    }

    #[test]
    fn diagonal_matrix_is_its_own_decomposition() {
        let a = vec![3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0];
        let (d, _) = symmetric_eigen(&a, 3);
        assert_eq!(d, vec![1.0, 2.0, 3.0]);
    }
}
