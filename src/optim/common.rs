//! Helpers shared by the three optimizers: the set-up checks, the first evaluation, norms,
//! the stopping rule on progress, the non-finite error, and the checks and serialization of
//! resumed states.

use serde::Serialize;

use super::config::{OptimReport, OptimizerConfig, StopReason};
use crate::error::{Error, Result};
use crate::kernels::real::Real;
use crate::network::objective::Objective;

/// Checks the config and that θ has the objective's length.
pub(super) fn check_setup<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &O,
    theta: &[F],
) -> Result<()> {
    cfg.validate()?;
    if obj.num_params() != theta.len() {
        return Err(Error::Shape(format!(
            "theta has {} entries but the objective has {} parameters",
            theta.len(),
            obj.num_params()
        )));
    }
    Ok(())
}

/// Checks the setup, evaluates J and ∇J at the starting θ and opens the report: the common
/// start of L-BFGS and Adam. Returns the gradient buffer (holding ∇J(θ₀)) and the report.
pub(super) fn start<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &[F],
) -> Result<(Vec<F>, OptimReport)> {
    check_setup(cfg, obj, theta)?;
    let mut g = vec![F::zero(); theta.len()];
    let initial_cost = obj.cost_grad(theta, &mut g).as_f64();
    if !finite_eval(initial_cost, &g) {
        return Err(non_finite(0));
    }
    let report = OptimReport {
        iterations: 0,
        evaluations: 1,
        initial_cost,
        final_cost: initial_cost,
        stop: StopReason::MaxIterations,
        history: Vec::with_capacity(cfg.max_iterations.min(1 << 16)),
    };
    Ok((g, report))
}

/// ‖v‖∞ in f64.
pub(super) fn inf_norm<F: Real>(v: &[F]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.as_f64().abs()))
}

/// ‖v‖₁ in f64.
pub(super) fn l1_norm<F: Real>(v: &[F]) -> f64 {
    v.iter().map(|x| x.as_f64().abs()).sum()
}

/// True when the cost and every gradient entry are finite.
pub(super) fn finite_eval<F: Real>(cost: f64, grad: &[F]) -> bool {
    cost.is_finite() && grad.iter().all(|g| g.is_finite())
}

/// out ← x + t·d, in parallel chunks (each element on its own: the same bits for any thread
/// count).
pub(super) fn axpy_into<F: Real>(out: &mut [F], x: &[F], t: f64, d: &[F]) {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 15;
    let t = F::lit(t);
    out.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK).zip(d.par_chunks(CHUNK)))
        .for_each(|(out, (x, d))| {
            for ((o, &xi), &di) in out.iter_mut().zip(x).zip(d) {
                *o = xi + t * di;
            }
        });
}

/// The `rel_tol` rule: the cost changed by at most `rel_tol`·max(1, |J|).
pub(super) fn no_progress(f_old: f64, f_new: f64, rel_tol: f64) -> bool {
    (f_old - f_new).abs() <= rel_tol * f_new.abs().max(1.0)
}

/// The error returned when J or ∇J becomes non-finite.
pub(super) fn non_finite(iteration: usize) -> Error {
    Error::NonFinite {
        stage: String::new(),
        iteration,
    }
}

/// Serializes a value the optimizers' scalars derive from (a helper for the three states).
pub(super) fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    // Plain structs of numbers, vectors and enums: serialization cannot fail.
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// Fails unless a resumed state fits the run it is imported into.
pub(super) fn check_resume(
    what: &str,
    n: usize,
    lengths: &[(&str, usize)],
    iterations: usize,
    max_iterations: usize,
) -> Result<()> {
    for (name, len) in lengths {
        if *len != n {
            return Err(Error::Shape(format!(
                "{what} state: {name} has {len} entries but θ has {n}"
            )));
        }
    }
    if iterations > max_iterations {
        return Err(Error::InvalidParameter(format!(
            "{what} state is at iteration {iterations}, beyond max_iterations = {max_iterations}"
        )));
    }
    Ok(())
}
