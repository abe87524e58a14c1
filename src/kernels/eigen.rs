//! Eigen-decomposition of a symmetric matrix, A = U·diag(λ)·Uᵀ, by the cyclic Jacobi method
//! (Golub & Van Loan, *Matrix Computations*, 4th ed., 2013, §8.5.3): sweeps of plane
//! rotations that zero each off-diagonal entry in turn until the off-diagonal mass is below
//! a tolerance. Quadratically convergent; for the covariance matrices of image patches
//! (d ≤ a few hundred) it takes under ten sweeps. Serial and in f64, so the result does not
//! depend on the thread count.

use ndarray::{Array1, Array2, ArrayView2};

/// The eigenvalues (ascending) and the eigenvectors (the columns of `vectors`, in the same
/// order) of the symmetric matrix `a`.
#[derive(Clone, Debug)]
pub struct SymmetricEigen {
    /// λ₁ ≤ … ≤ λ_d.
    pub values: Array1<f64>,
    /// (d, d): column j is the unit eigenvector of λⱼ.
    pub vectors: Array2<f64>,
}

/// Decomposes the symmetric `a` (only its upper triangle is read). `None` when `a` is not
/// square or holds a non-finite value.
pub fn symmetric_eigen(a: ArrayView2<f64>) -> Option<SymmetricEigen> {
    let n = a.nrows();
    if a.ncols() != n || a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut m = Array2::from_shape_fn((n, n), |(i, j)| if i <= j { a[[i, j]] } else { a[[j, i]] });
    let mut v = Array2::eye(n);
    let scale = m
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| m[[i, j]] * m[[i, j]])
            .sum();
        if off.sqrt() <= 1e-15 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                rotate(&mut m, &mut v, p, q);
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| m[[i, i]].total_cmp(&m[[j, j]]));
    let values = Array1::from_iter(order.iter().map(|&i| m[[i, i]]));
    let vectors = Array2::from_shape_fn((n, n), |(r, c)| v[[r, order[c]]]);
    Some(SymmetricEigen { values, vectors })
}

/// One Jacobi rotation in the (p, q) plane that zeroes m[p, q]; V accumulates the rotations.
fn rotate(m: &mut Array2<f64>, v: &mut Array2<f64>, p: usize, q: usize) {
    let apq = m[[p, q]];
    if apq == 0.0 {
        return;
    }
    // θ = (a_qq − a_pp) / (2 a_pq); t = tan φ, the smaller root of t² + 2θt − 1 = 0
    // (θ = 0 gives t = 1: signum(+0) is 1).
    let theta = (m[[q, q]] - m[[p, p]]) / (2.0 * apq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    let n = m.nrows();
    for k in 0..n {
        let (mkp, mkq) = (m[[k, p]], m[[k, q]]);
        m[[k, p]] = c * mkp - s * mkq;
        m[[k, q]] = s * mkp + c * mkq;
    }
    for k in 0..n {
        let (mpk, mqk) = (m[[p, k]], m[[q, k]]);
        m[[p, k]] = c * mpk - s * mqk;
        m[[q, k]] = s * mpk + c * mqk;
    }
    for k in 0..n {
        let (vkp, vkq) = (v[[k, p]], v[[k, q]]);
        v[[k, p]] = c * vkp - s * vkq;
        v[[k, q]] = s * vkp + c * vkq;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn a_two_by_two_has_the_textbook_eigenpairs() {
        // [[2, 1], [1, 2]]: λ = 1 with (1, −1)/√2, λ = 3 with (1, 1)/√2.
        let e = symmetric_eigen(array![[2.0, 1.0], [1.0, 2.0]].view()).unwrap();
        assert!((e.values[0] - 1.0).abs() < 1e-14 && (e.values[1] - 3.0).abs() < 1e-14);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((e.vectors[[0, 1]].abs() - h).abs() < 1e-14);
        assert!((e.vectors[[0, 0]] + e.vectors[[1, 0]]).abs() < 1e-14);
    }

    #[test]
    fn a_random_symmetric_matrix_is_rebuilt_from_its_decomposition() {
        let n = 40;
        let b = Array2::from_shape_fn((n, n), |(i, j)| ((i * 37 + j * 11) % 17) as f64 - 8.0);
        let a = b.t().dot(&b); // symmetric positive semi-definite
        let e = symmetric_eigen(a.view()).unwrap();
        let rebuilt = e
            .vectors
            .dot(&Array2::from_diag(&e.values))
            .dot(&e.vectors.t());
        let err = (&rebuilt - &a).iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            err < 1e-9 * a.iter().fold(0.0f64, |m, x| m.max(x.abs())),
            "{err}"
        );
        let orth = e.vectors.t().dot(&e.vectors) - Array2::<f64>::eye(n);
        assert!(orth.iter().all(|x| x.abs() < 1e-12));
        assert!(e.values.windows(2).into_iter().all(|w| w[0] <= w[1]));
        assert!(symmetric_eigen(array![[1.0, f64::NAN], [0.0, 1.0]].view()).is_none());
    }
}
