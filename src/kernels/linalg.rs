//! The dense kernels the models are built from: GEMM and deterministic reductions.
//!
//! Every reduction over examples (column sums, sums of squares) is split into fixed chunks of
//! rows whose partial sums are combined in order, so the result is bit-identical whatever the
//! number of threads (the chunking does not depend on it). f32 GEMM goes through
//! [`crate::kernels::gemm`] (packed, parallel over blocks of C, never over k), f64 through
//! ndarray's `general_mat_mul`, whose threaded path also splits the output, not the inner
//! dimension; both are therefore deterministic too.

use crate::kernels::precision::Precision;
use crate::kernels::real::Real;
use ndarray::{linalg::general_mat_mul, Array1, Array2, ArrayView2, ArrayViewMut2, Axis};
use rayon::prelude::*;

/// Rows per chunk of a deterministic reduction.
pub(crate) const CHUNK_ROWS: usize = 64;

/// C ← α·A·B + β·C.   A: (m, k), B: (k, n), C: (m, n).
pub fn gemm<F: Real>(
    alpha: F,
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    beta: F,
    c: &mut ArrayViewMut2<F>,
) {
    // f32 goes to the packed GEMM (AVX-512, AVX2 or portable kernels, same bits); f64 to
    // ndarray's `general_mat_mul`.
    if std::any::TypeId::of::<F>() == std::any::TypeId::of::<f32>() {
        // SAFETY: F *is* f32 here, so these casts are between identical types.
        unsafe {
            let a32 = std::mem::transmute_copy::<ArrayView2<F>, ArrayView2<f32>>(&a);
            let b32 = std::mem::transmute_copy::<ArrayView2<F>, ArrayView2<f32>>(&b);
            let c32 = &mut *(c as *mut ArrayViewMut2<F> as *mut ArrayViewMut2<f32>);
            crate::kernels::gemm::sgemm(alpha.as_f64() as f32, a32, b32, beta.as_f64() as f32, c32);
        }
        return;
    }
    general_mat_mul(alpha, &a, &b, beta, c);
}

/// C ← α·A·B + β·C in the given precision, for f32 views of any strides. A: (m, k),
/// B: (k, n), C: (m, n); β = 0 does not read C. `F32` is exactly
/// [`crate::kernels::gemm::sgemm`]; `Bf16` and `Bf16x3` run on AMX where available (see
/// [`crate::kernels::amx::amx_available`]) and otherwise compute the same rounded products
/// with the f32 GEMM. Every precision gives the same bits for any thread count.
pub fn gemm_in(
    precision: Precision,
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    match precision {
        Precision::F32 => crate::kernels::gemm::sgemm(alpha, a, b, beta, c),
        p => crate::kernels::amx::gemm_bf16(p, alpha, a, b, beta, c),
    }
}

/// C ← α·A·B + β·C for the models' costs, in `precision` when F is f32 ([`gemm_in`] on AMX)
/// and exactly as [`gemm`] otherwise: f64 (the tests' reference type) ignores the precision,
/// and so does a machine without AMX, which runs f32 and says so once on stderr
/// ([`runs_in`]). `Precision::F32` is [`gemm`], bit for bit.
pub fn gemm_at<F: Real>(
    precision: Precision,
    alpha: F,
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    beta: F,
    c: &mut ArrayViewMut2<F>,
) {
    let is_f32 = std::any::TypeId::of::<F>() == std::any::TypeId::of::<f32>();
    if !is_f32 || runs_in(precision) == Precision::F32 {
        return gemm(alpha, a, b, beta, c);
    }
    // SAFETY: F *is* f32 here, so these casts are between identical types.
    unsafe {
        let a32 = std::mem::transmute_copy::<ArrayView2<F>, ArrayView2<f32>>(&a);
        let b32 = std::mem::transmute_copy::<ArrayView2<F>, ArrayView2<f32>>(&b);
        let c32 = &mut *(c as *mut ArrayViewMut2<F> as *mut ArrayViewMut2<f32>);
        gemm_in(
            precision,
            alpha.as_f64() as f32,
            a32,
            b32,
            beta.as_f64() as f32,
            c32,
        );
    }
}

/// The precision the f32 products of [`gemm_at`] run in: `precision` itself where AMX runs
/// (see [`crate::kernels::amx::amx_available`]), f32 otherwise, said once on stderr.
pub fn runs_in(precision: Precision) -> Precision {
    if precision == Precision::F32 || crate::kernels::amx::amx_available() {
        return precision;
    }
    static SAID: std::sync::Once = std::sync::Once::new();
    SAID.call_once(|| {
        eprintln!(
            "bidirnet: precision {precision} needs AMX, which this machine lacks; running f32"
        )
    });
    Precision::F32
}

/// Σᵢ A[i, :] (a vector of column sums), deterministic.
pub fn column_sums<F: Real>(a: ArrayView2<F>) -> Array1<F> {
    let mut sums = Array1::zeros(a.ncols());
    add_column_sums(&mut sums, a);
    sums
}

/// sums ← sums + Σᵢ A[i, :], adding the partial sums of chunks of `CHUNK_ROWS` rows in order:
/// calls on consecutive row blocks (each a multiple of `CHUNK_ROWS` rows but the last) give
/// the bits of one [`column_sums`] over all the rows.
pub fn add_column_sums<F: Real>(sums: &mut Array1<F>, a: ArrayView2<F>) {
    let partials: Vec<Array1<F>> = a
        .axis_chunks_iter(Axis(0), CHUNK_ROWS)
        .into_par_iter()
        .map(|chunk| chunk.sum_axis(Axis(0)))
        .collect();
    for p in partials {
        *sums += &p;
    }
}

/// Σ x² over all elements, accumulated in f64, deterministic.
pub fn sum_squares_f64<F: Real>(a: ArrayView2<F>) -> f64 {
    let partials: Vec<f64> = a
        .axis_chunks_iter(Axis(0), CHUNK_ROWS)
        .into_par_iter()
        .map(|chunk| chunk.iter().map(|x| x.as_f64() * x.as_f64()).sum())
        .collect();
    partials.into_iter().sum()
}

/// Copies the rows `rows` of `x` into `out` (resized to (rows.len(), x.ncols())).
pub fn gather_rows<F: Real>(x: ArrayView2<F>, rows: &[usize], out: &mut Array2<F>) {
    if out.dim() != (rows.len(), x.ncols()) {
        *out = Array2::zeros((rows.len(), x.ncols()));
    }
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(rows.par_iter())
        .for_each(|(mut dst, &r)| dst.assign(&x.row(r)));
}

/// Makes sure `buf` has shape `dim` (reallocating only when it differs).
pub fn ensure_shape<F: Real>(buf: &mut Array2<F>, dim: (usize, usize)) {
    if buf.dim() != dim {
        *buf = Array2::zeros(dim);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn column_sums_match_sum_axis() {
        let a = Array2::from_shape_fn((200, 3), |(i, j)| (i * 3 + j) as f64);
        assert_eq!(column_sums(a.view()), a.sum_axis(Axis(0)));
        assert_eq!(
            sum_squares_f64(array![[1.0f32, 2.0], [3.0, 4.0]].view()),
            30.0
        );
    }

    #[test]
    fn gemm_routes_f32_and_f64() {
        // f32 through the packed GEMM, f64 through ndarray: both against a plain product.
        let a = Array2::from_shape_fn((20, 30), |(i, j)| {
            ((i * 31 + j * 17) % 13) as f64 / 13.0 - 0.5
        });
        let b = Array2::from_shape_fn((30, 10), |(i, j)| {
            ((i * 7 + j * 29) % 11) as f64 / 11.0 - 0.5
        });
        let want = a.dot(&b);
        let mut c32 = Array2::<f32>::from_elem((20, 10), f32::NAN);
        let (a32, b32) = (a.mapv(|x| x as f32), b.mapv(|x| x as f32));
        gemm(1.0f32, a32.view(), b32.view(), 0.0, &mut c32.view_mut());
        assert!(c32
            .iter()
            .zip(&want)
            .all(|(x, y)| (f64::from(*x) - y).abs() < 1e-5));
        let mut c64 = Array2::<f64>::zeros((20, 10));
        gemm(1.0f64, a.view(), b.view(), 0.0, &mut c64.view_mut());
        assert!(c64.iter().zip(&want).all(|(x, y)| (x - y).abs() < 1e-12));
    }
}
