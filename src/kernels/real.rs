//! The floating-point type of the engine.
//!
//! Everything numeric is generic over [`Real`], implemented for `f32` (training, speed) and
//! `f64` (gradient checks). Reductions that decide convergence (norms, dot products of
//! optimizer vectors) are accumulated in `f64` whatever `Real` is.

#[cfg(target_arch = "x86_64")]
use crate::kernels::dispatch::KernelPath;
use ndarray::NdFloat;
use rayon::prelude::*;

/// A float the engine can compute in: `f32` or `f64`.
pub trait Real: NdFloat + std::iter::Sum + Default + Send + Sync + 'static {
    /// The safetensors dtype tag of this type (`"F32"` or `"F64"`).
    const DTYPE: &'static str;
    /// Converts an `f64` literal or hyper-parameter into this type.
    fn lit(x: f64) -> Self;
    /// Widens (or keeps) this value as an `f64`.
    fn as_f64(self) -> f64;
    /// The logistic sigmoid σ(z) = 1 / (1 + e^(−z)).
    fn sigmoid(self) -> Self {
        Self::one() / (Self::one() + (-self).exp())
    }
    /// `row[i] ← σ(row[i] + bias[i])`, the hidden layers' pass after each matrix product.
    fn sigmoid_bias(row: &mut [Self], bias: &[Self]) {
        for (x, &b) in row.iter_mut().zip(bias) {
            *x = (*x + b).sigmoid();
        }
    }
}

/// `f32` computes σ with the vectorized [`crate::kernels::vmath`] exponential.
impl Real for f32 {
    const DTYPE: &'static str = "F32";
    fn lit(x: f64) -> Self {
        x as f32
    }
    fn as_f64(self) -> f64 {
        self as f64
    }
    fn sigmoid(self) -> Self {
        crate::kernels::vmath::sigmoid_f32(self)
    }
    fn sigmoid_bias(row: &mut [Self], bias: &[Self]) {
        crate::kernels::vmath::sigmoid_bias(row, bias)
    }
}

impl Real for f64 {
    const DTYPE: &'static str = "F64";
    fn lit(x: f64) -> Self {
        x
    }
    fn as_f64(self) -> f64 {
        self
    }
}

/// Elements per chunk of the reductions below: chunks are reduced in parallel, each in the
/// same order whatever the thread count, and their sums added in chunk order.
pub(crate) const CHUNK: usize = 1 << 15;

/// Σ aᵢ·bᵢ accumulated in `f64`, deterministic for any thread count.
///
/// Each chunk is summed in 8 interleaved lanes (element i goes to lane i mod 8) combined
/// pairwise at the end, so the loop has no serial dependency and vectorizes; the AVX-512 and
/// AVX2 entry points (chosen at run time, [`crate::kernels::dispatch`]) run the same
/// operations, so they give the same bits.
pub fn dot_f64<F: Real>(a: &[F], b: &[F]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    if a.len() <= CHUNK {
        return dot_chunk(a, b);
    }
    let partials: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| dot_chunk(x, y))
        .collect();
    combine_chunks(&partials)
}

/// Σ aᵢ·bᵢ of one chunk (at most [`CHUNK`] elements), in [`dot_f64`]'s lanes.
pub(crate) fn dot_chunk<F: Real>(a: &[F], b: &[F]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    match crate::kernels::dispatch::selected() {
        // SAFETY: the selected path is one the CPU runs.
        KernelPath::Avx512 => return unsafe { dot_lanes_avx512(a, b) },
        KernelPath::Avx2 => return unsafe { dot_lanes_avx2(a, b) },
        KernelPath::Scalar => {}
    }
    dot_lanes(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dot_lanes_avx512<F: Real>(a: &[F], b: &[F]) -> f64 {
    dot_lanes(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dot_lanes_avx2<F: Real>(a: &[F], b: &[F]) -> f64 {
    dot_lanes(a, b)
}

#[inline(always)]
fn dot_lanes<F: Real>(a: &[F], b: &[F]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (xa, xb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = xa
        .remainder()
        .iter()
        .zip(xb.remainder())
        .map(|(x, y)| x.as_f64() * y.as_f64())
        .sum();
    for (x, y) in xa.zip(xb) {
        for l in 0..8 {
            acc[l] += x[l].as_f64() * y[l].as_f64();
        }
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

/// Adds the per-chunk partial sums of a reduction as [`dot_f64`] does: a single chunk is
/// returned as is, several are added in chunk order.
pub(crate) fn combine_chunks(partials: &[f64]) -> f64 {
    match partials {
        [] => 0.0,
        [one] => *one,
        _ => partials.iter().sum(),
    }
}

/// v ← (v + α·w)·c, then returns Σ uᵢ·vᵢ over the updated v, accumulated in `f64`.
///
/// One sweep over memory instead of two or three: each element is updated and multiplied in
/// the same loop, in [`dot_f64`]'s chunks and lanes, so the result has the same bits as the
/// update followed by `dot_f64(u, v)` (c = 1 and c = −1 are exact).
pub fn axpy_scale_dot<F: Real>(v: &mut [F], alpha: f64, w: &[F], scale: f64, u: &[F]) -> f64 {
    let (alpha, scale) = (F::lit(alpha), F::lit(scale));
    update_dot(v, w, u, move |vi, wi| (vi + alpha * wi) * scale)
}

/// v ← w, then returns Σ uᵢ·vᵢ (the bits of `dot_f64(u, w)`), in one sweep.
pub fn copy_dot<F: Real>(v: &mut [F], w: &[F], u: &[F]) -> f64 {
    update_dot(v, w, u, |_, wi| wi)
}

/// vᵢ ← f(vᵢ, wᵢ) and Σ uᵢ·vᵢ (updated v) over [`dot_f64`]'s chunks, in parallel.
fn update_dot<F: Real>(v: &mut [F], w: &[F], u: &[F], f: impl Fn(F, F) -> F + Sync) -> f64 {
    debug_assert!(v.len() == w.len() && v.len() == u.len());
    let partials: Vec<f64> = v
        .par_chunks_mut(CHUNK)
        .zip(w.par_chunks(CHUNK).zip(u.par_chunks(CHUNK)))
        .map(|(v, (w, u))| update_dot_chunk(v, w, u, &f))
        .collect();
    combine_chunks(&partials)
}

fn update_dot_chunk<F: Real>(v: &mut [F], w: &[F], u: &[F], f: &impl Fn(F, F) -> F) -> f64 {
    #[cfg(target_arch = "x86_64")]
    match crate::kernels::dispatch::selected() {
        // SAFETY: the selected path is one the CPU runs.
        KernelPath::Avx512 => return unsafe { update_dot_lanes_avx512(v, w, u, f) },
        KernelPath::Avx2 => return unsafe { update_dot_lanes_avx2(v, w, u, f) },
        KernelPath::Scalar => {}
    }
    update_dot_lanes(v, w, u, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_dot_lanes_avx2<F: Real>(
    v: &mut [F],
    w: &[F],
    u: &[F],
    f: &impl Fn(F, F) -> F,
) -> f64 {
    update_dot_lanes(v, w, u, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_dot_lanes_avx512<F: Real>(
    v: &mut [F],
    w: &[F],
    u: &[F],
    f: &impl Fn(F, F) -> F,
) -> f64 {
    update_dot_lanes(v, w, u, f)
}

/// [`dot_lanes`] of u and the updated v, updating each element just before its product.
#[inline(always)]
fn update_dot_lanes<F: Real>(v: &mut [F], w: &[F], u: &[F], f: &impl Fn(F, F) -> F) -> f64 {
    let mut acc = [0.0f64; 8];
    let body = v.len() / 8 * 8;
    let (v_body, v_tail) = v.split_at_mut(body);
    for ((v, w), u) in v_body
        .chunks_exact_mut(8)
        .zip(w.chunks_exact(8))
        .zip(u.chunks_exact(8))
    {
        for l in 0..8 {
            v[l] = f(v[l], w[l]);
            acc[l] += u[l].as_f64() * v[l].as_f64();
        }
    }
    for (vi, &wi) in v_tail.iter_mut().zip(&w[body..]) {
        *vi = f(*vi, wi);
    }
    let tail: f64 = u[body..]
        .iter()
        .zip(v_tail.iter())
        .map(|(x, y)| x.as_f64() * y.as_f64())
        .sum();
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

/// ‖a‖₂ accumulated in `f64`.
pub fn norm_f64<F: Real>(a: &[F]) -> f64 {
    dot_f64(a, a).sqrt()
}

/// v ← v + α·w, in parallel chunks (each element on its own: the same result for any thread
/// count).
pub fn axpy<F: Real>(v: &mut [F], alpha: f64, w: &[F]) {
    debug_assert_eq!(v.len(), w.len());
    let alpha = F::lit(alpha);
    v.par_chunks_mut(CHUNK)
        .zip(w.par_chunks(CHUNK))
        .for_each(|(v, w)| v.iter_mut().zip(w).for_each(|(vi, &wi)| *vi += alpha * wi));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_a_plain_f64_sum_and_is_chunk_independent() {
        let n = 3 * CHUNK + 13;
        let a: Vec<f32> = (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5)
            .collect();
        let b: Vec<f32> = (0..n)
            .map(|i| ((i * 104_729) % 997) as f32 * 1e-3 - 0.4)
            .collect();
        let plain: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
        let d = dot_f64(&a, &b);
        assert!(
            (d - plain).abs() <= 1e-9 * plain.abs().max(1.0),
            "{d} vs {plain}"
        );
        // Bit-identical on a 1-thread and a 2-thread pool, and equal to the portable lanes.
        let on = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| dot_f64(&a, &b))
        };
        assert_eq!(on(1).to_bits(), on(2).to_bits());
        assert_eq!(
            dot_chunk(&a[..1001], &b[..1001]).to_bits(),
            dot_lanes(&a[..1001], &b[..1001]).to_bits()
        );
        assert_eq!(dot_f64::<f32>(&[], &[]), 0.0);
    }

    #[test]
    fn axpy_adds_a_multiple() {
        let n = CHUNK + 5;
        let mut v: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let w = vec![2.0f64; n];
        axpy(&mut v, -0.5, &w);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f64 - 1.0));
    }
}
