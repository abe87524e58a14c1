//! The floating-point type of the engine.
//!
//! Everything numeric is generic over [`Real`], implemented for `f32` (training, speed) and
//! `f64` (gradient checks). Reductions that decide convergence (norms, dot products of
//! optimizer vectors) are accumulated in `f64` whatever `Real` is.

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

/// `f32` computes σ with the vectorized [`crate::vmath`] exponential.
impl Real for f32 {
    const DTYPE: &'static str = "F32";
    fn lit(x: f64) -> Self {
        x as f32
    }
    fn as_f64(self) -> f64 {
        self as f64
    }
    fn sigmoid(self) -> Self {
        crate::vmath::sigmoid_f32(self)
    }
    fn sigmoid_bias(row: &mut [Self], bias: &[Self]) {
        crate::vmath::sigmoid_bias(row, bias)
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
const CHUNK: usize = 1 << 15;

/// Σ aᵢ·bᵢ accumulated in `f64`, deterministic for any thread count.
///
/// Each chunk is summed in 8 interleaved lanes (element i goes to lane i mod 8) combined
/// pairwise at the end, so the loop has no serial dependency and vectorizes; the AVX-512 entry
/// point (chosen at run time) runs the same operations, so it gives the same bits.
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
    partials.iter().sum()
}

fn dot_chunk<F: Real>(a: &[F], b: &[F]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if crate::gemm::avx512_available() {
        // SAFETY: the CPU has AVX-512F (checked above).
        return unsafe { dot_lanes_avx512(a, b) };
    }
    dot_lanes(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dot_lanes_avx512<F: Real>(a: &[F], b: &[F]) -> f64 {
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
