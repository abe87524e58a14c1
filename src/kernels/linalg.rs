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

/// Lanes of the thin products' dot products (a multiple of every SIMD width).
const LANES: usize = 16;

/// Columns of A per work item of [`thin_atb`].
const THIN_BLOCK: usize = 512;

/// The largest row count of B (or column count of D) the thin products are for.
pub const THIN_MAX: usize = 64;

/// Σ aᵢ·bᵢ in [`LANES`] interleaved lanes (element i to lane i mod 16), the lanes added as a
/// pairwise tree, then the tail in order: the same IEEE operations whatever the instruction
/// set (no FMA), so the same bits on every machine.
#[inline(always)]
fn dot_lanes<F: Real>(a: &[F], b: &[F]) -> F {
    let mut acc = [F::zero(); LANES];
    let body = a.len() / LANES * LANES;
    for (x, y) in a[..body]
        .chunks_exact(LANES)
        .zip(b[..body].chunks_exact(LANES))
    {
        for l in 0..LANES {
            acc[l] = acc[l] + x[l] * y[l];
        }
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] = acc[l] + acc[l + width];
        }
    }
    a[body..]
        .iter()
        .zip(&b[body..])
        .fold(acc[0], |s, (&x, &y)| s + x * y)
}

/// C = A·Bᵀ for a B of few rows (a linear head's weights): A (n, d), B (k, d), C (n, k);
/// each element one [`dot_lanes`] of two rows, the rows of C in parallel. One pass over A,
/// where the packed GEMM would copy it first. Needs A and B in standard layout (else it
/// is [`gemm`]).
pub fn thin_abt<F: Real>(a: ArrayView2<F>, b: ArrayView2<F>, c: &mut Array2<F>) {
    ensure_shape(c, (a.nrows(), b.nrows()));
    let (Some(_), Some(bs)) = (a.as_slice(), b.as_slice()) else {
        gemm(F::one(), a, b.t(), F::zero(), &mut c.view_mut());
        return;
    };
    let d = a.ncols();
    c.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(a.axis_iter(Axis(0)))
        .for_each(|(mut crow, arow)| {
            let arow = arow.to_slice().expect("a standard row");
            for (cv, brow) in crow.iter_mut().zip(bs.chunks_exact(d.max(1))) {
                *cv = dot_lanes(arow, brow);
            }
        });
}

/// G ← β·G + Dᵀ·A for a D of few columns (a head's output deltas): D (n, k), A (n, d),
/// G (k, d). Each element is Σᵢ dᵢc·aᵢⱼ over i in increasing order (no FMA), the columns
/// of A in blocks of [`THIN_BLOCK`] in parallel: one pass over A, the same bits for any
/// thread count and instruction set. Needs D and A in standard layout (else [`gemm`]).
pub fn thin_atb<F: Real>(dlt: ArrayView2<F>, a: ArrayView2<F>, beta: F, g: &mut ArrayViewMut2<F>) {
    let (Some(ds), Some(_)) = (dlt.as_slice(), a.as_slice()) else {
        gemm(F::one(), dlt.t(), a, beta, g);
        return;
    };
    let (k, d) = (dlt.ncols(), a.ncols());
    assert_eq!(g.dim(), (k, d), "thin_atb: G must be (k, d)");
    let blocks: Vec<(usize, Vec<F>)> = (0..d.div_ceil(THIN_BLOCK))
        .into_par_iter()
        .map(|blk| {
            let cols = blk * THIN_BLOCK..((blk + 1) * THIN_BLOCK).min(d);
            let w = cols.len();
            let mut acc = vec![F::zero(); k * w];
            for (arow, drow) in a.rows().into_iter().zip(ds.chunks_exact(k.max(1))) {
                let arow = &arow.to_slice().expect("a standard row")[cols.clone()];
                for (c, &dc) in drow.iter().enumerate() {
                    for (s, &x) in acc[c * w..(c + 1) * w].iter_mut().zip(arow) {
                        *s = *s + dc * x;
                    }
                }
            }
            (cols.start, acc)
        })
        .collect();
    for (start, acc) in blocks {
        let w = acc.len() / k.max(1);
        for c in 0..k {
            let mut grow = g.slice_mut(ndarray::s![c, start..start + w]);
            for (gv, &s) in grow.iter_mut().zip(&acc[c * w..(c + 1) * w]) {
                *gv = beta * *gv + s;
            }
        }
    }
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
    fn thin_products_match_gemm_and_do_not_depend_on_threads() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let (n, d, k) = (77, 1100, 10);
        let a = Array2::from_shape_simple_fn((n, d), || rng.random_range(-1.0f64..1.0));
        let b = Array2::from_shape_simple_fn((k, d), || rng.random_range(-1.0f64..1.0));
        let mut c = Array2::zeros((0, 0));
        thin_abt(a.view(), b.view(), &mut c);
        let want = a.dot(&b.t());
        assert!(c
            .iter()
            .zip(want.iter())
            .all(|(x, y)| (x - y).abs() < 1e-10));
        let dl = Array2::from_shape_simple_fn((n, k), || rng.random_range(-1.0f64..1.0));
        let mut g = Array2::from_elem((k, d), 0.5);
        thin_atb(dl.view(), a.view(), 2.0, &mut g.view_mut());
        let want = dl.t().dot(&a) + 1.0;
        assert!(g
            .iter()
            .zip(want.iter())
            .all(|(x, y)| (x - y).abs() < 1e-10));
        // f32, one thread against the pool's.
        let (a32, b32, d32) = (
            a.mapv(|v| v as f32),
            b.mapv(|v| v as f32),
            dl.mapv(|v| v as f32),
        );
        let run = || {
            let mut c = Array2::zeros((0, 0));
            thin_abt(a32.view(), b32.view(), &mut c);
            let mut g = Array2::zeros((k, d));
            thin_atb(d32.view(), a32.view(), 0.0, &mut g.view_mut());
            (c, g)
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        assert_eq!(one.install(run), run());
    }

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
