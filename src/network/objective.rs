//! The one contract between models and optimizers (UFLDL's `[cost, grad] = f(theta)`).
//!
//! A model exposes its parameters as one flat vector θ; an [`Objective`] returns J(θ) and
//! writes ∂J/∂θ into a buffer of the same layout. The sparse auto-encoder, the softmax head and
//! the fine-tuning stack implement it; L-BFGS, scaled conjugate gradient and Adam consume it.

use crate::kernels::real::Real;

/// A differentiable cost J(θ).
pub trait Objective<F: Real> {
    /// Length of θ.
    fn num_params(&self) -> usize;
    /// Returns J(θ) and writes ∇J(θ) into `grad` (`grad.len() == theta.len()`).
    fn cost_grad(&mut self, theta: &[F], grad: &mut [F]) -> F;
}

/// An objective that is a mean over examples, so that it can be evaluated on a mini-batch
/// (for Adam). `cost_grad` is the full-batch case.
pub trait BatchObjective<F: Real>: Objective<F> {
    /// Number of examples N.
    fn num_examples(&self) -> usize;
    /// J and ∇J computed on the examples `rows` only (indices into 0..N).
    fn cost_grad_batch(&mut self, theta: &[F], grad: &mut [F], rows: &[usize]) -> F;
}
