//! What the optimizers are configured with and what they report: which optimizer, when to
//! stop it, the progress a monitor sees and the summary of a run. The bottom of the optimizer
//! layer: every optimizer and the state types build on it.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which optimizer [`minimize`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    /// Limited-memory BFGS (full batch).
    Lbfgs,
    /// Scaled conjugate gradient (full batch).
    Scg,
    /// Adam on mini-batches.
    Adam,
}

impl OptimizerKind {
    /// The lowercase name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            OptimizerKind::Lbfgs => "lbfgs",
            OptimizerKind::Scg => "scg",
            OptimizerKind::Adam => "adam",
        }
    }
}

impl fmt::Display for OptimizerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for OptimizerKind {
    type Err = Error;
    /// Accepts `lbfgs`, `scg`, `adam` (case-insensitive; `l-bfgs` too).
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "lbfgs" | "l-bfgs" => Ok(OptimizerKind::Lbfgs),
            "scg" => Ok(OptimizerKind::Scg),
            "adam" => Ok(OptimizerKind::Adam),
            other => Err(Error::InvalidParameter(format!(
                "unknown optimizer {other:?} (expected lbfgs, scg or adam)"
            ))),
        }
    }
}

/// Hyper-parameters of Adam (defaults: Kingma & Ba 2015, Algorithm 1; batch size 64).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Step size α.
    pub learning_rate: f64,
    /// Decay of the first-moment estimate β₁.
    pub beta1: f64,
    /// Decay of the second-moment estimate β₂.
    pub beta2: f64,
    /// ε added to √v̂ in the denominator.
    pub epsilon: f64,
    /// Examples per mini-batch (the last batch of an epoch may be shorter).
    pub batch_size: usize,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            batch_size: 64,
        }
    }
}

/// Which optimizer to run and when to stop it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    /// The algorithm.
    pub kind: OptimizerKind,
    /// L-BFGS / SCG: iterations; Adam: epochs. Default 400 (UFLDL's `options.maxIter`).
    pub max_iterations: usize,
    /// Stop when ‖∇J‖∞ ≤ `grad_tol` (minFunc's `optTol`, default 1e-5).
    pub grad_tol: f64,
    /// Stop when |ΔJ| ≤ `rel_tol`·max(1, |J|) between iterations (default 1e-9, minFunc's
    /// `progTol` value).
    pub rel_tol: f64,
    /// L-BFGS history m. Default 10 (scipy's `maxcor`, within Nocedal & Wright's 3–20):
    /// the history costs 2·m·n floats, and minFunc's `Corr` = 100 would take ≈ 1.2 GB in f32
    /// for the 1.5M parameters of a 2500→300 auto-encoder.
    pub lbfgs_history: usize,
    /// Adam's hyper-parameters (ignored by the other two).
    pub adam: AdamConfig,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerConfig {
            kind: OptimizerKind::Lbfgs,
            max_iterations: 400,
            grad_tol: 1e-5,
            rel_tol: 1e-9,
            lbfgs_history: 10,
            adam: AdamConfig::default(),
        }
    }
}

impl OptimizerConfig {
    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::InvalidParameter(msg));
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !nonneg(self.grad_tol) {
            return bad(format!(
                "grad_tol must be finite and >= 0, got {}",
                self.grad_tol
            ));
        }
        if !nonneg(self.rel_tol) {
            return bad(format!(
                "rel_tol must be finite and >= 0, got {}",
                self.rel_tol
            ));
        }
        if self.lbfgs_history == 0 {
            return bad("lbfgs_history must be >= 1".to_string());
        }
        let a = &self.adam;
        if !(a.learning_rate.is_finite() && a.learning_rate > 0.0) {
            return bad(format!(
                "adam.learning_rate must be finite and > 0, got {}",
                a.learning_rate
            ));
        }
        if !(0.0..1.0).contains(&a.beta1) {
            return bad(format!("adam.beta1 must be in [0, 1), got {}", a.beta1));
        }
        if !(0.0..1.0).contains(&a.beta2) {
            return bad(format!("adam.beta2 must be in [0, 1), got {}", a.beta2));
        }
        if !(a.epsilon.is_finite() && a.epsilon > 0.0) {
            return bad(format!(
                "adam.epsilon must be finite and > 0, got {}",
                a.epsilon
            ));
        }
        if a.batch_size == 0 {
            return bad("adam.batch_size must be >= 1".to_string());
        }
        Ok(())
    }
}

/// What the monitor sees after each iteration (Adam: after each epoch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Iterations (epochs) done so far, 1-based.
    pub iteration: usize,
    /// The configured limit, for progress bars.
    pub max_iterations: usize,
    /// Objective evaluations so far (each `cost_grad` or `cost_grad_batch` call).
    pub evaluations: usize,
    /// J after the iteration (Adam: mean mini-batch cost of the epoch).
    pub cost: f64,
    /// ‖∇J‖∞ after the iteration (Adam: mean over the epoch's mini-batches).
    pub grad_norm: f64,
}

/// Why an optimizer stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// `max_iterations` reached.
    MaxIterations,
    /// ‖∇J‖∞ ≤ `grad_tol`.
    GradientTolerance,
    /// The cost (or the step) stopped changing.
    NoProgress,
    /// The line search found no acceptable step; the best point seen is kept.
    LineSearchFailed,
}

/// The summary of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimReport {
    /// Iterations (epochs) done.
    pub iterations: usize,
    /// Objective evaluations done.
    pub evaluations: usize,
    /// J(θ₀).
    pub initial_cost: f64,
    /// J at the returned θ.
    pub final_cost: f64,
    /// Why it stopped.
    pub stop: StopReason,
    /// Cost after each iteration (Adam: each epoch's mean mini-batch cost).
    pub history: Vec<f64>,
}
