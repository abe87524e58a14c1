//! The floating-point type of the engine.
//!
//! Everything numeric is generic over [`Real`], implemented for `f32` (training, speed) and
//! `f64` (gradient checks). Reductions that decide convergence (norms, dot products of
//! optimizer vectors) are accumulated in `f64` whatever `Real` is.

use ndarray::NdFloat;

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

/// Σ aᵢ·bᵢ accumulated in `f64`.
pub fn dot_f64<F: Real>(a: &[F], b: &[F]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x.as_f64() * y.as_f64()).sum()
}

/// ‖a‖₂ accumulated in `f64`.
pub fn norm_f64<F: Real>(a: &[F]) -> f64 {
    dot_f64(a, a).sqrt()
}
