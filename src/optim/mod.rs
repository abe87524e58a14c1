//! Optimizers behind the [`Objective`] contract: L-BFGS, scaled conjugate gradient and Adam.
//!
//! All three minimize a cost J(θ) over a flat parameter vector θ, updated in place:
//!
//! - [`lbfgs()`]: limited-memory BFGS with a strong-Wolfe line search, as UFLDL's `minFunc`
//!   (Schmidt 2005; Nocedal & Wright, *Numerical Optimization*, 2nd ed., 2006, Alg. 7.4/7.5);
//! - [`scg()`]: Møller's scaled conjugate gradient (Neural Networks 6, 1993), as MATLAB's
//!   `trainscg`;
//! - [`adam()`]: Adam on shuffled mini-batches (Kingma & Ba, ICLR 2015).
//!
//! Stopping rules shared by L-BFGS and SCG, checked after every (successful) iteration:
//! ‖∇J‖∞ ≤ `grad_tol` (minFunc's `optTol`) gives [`StopReason::GradientTolerance`];
//! |J_k − J_{k−1}| ≤ `rel_tol`·max(1, |J_k|) (a relative form of minFunc's `progTol`) gives
//! [`StopReason::NoProgress`]. Adam checks the same two rules on its epoch means.
//!
//! [`minimize_resumable`] is the same run with its state exposed: a hook sees a [`Snapshot`]
//! (θ and the optimizer's [`OptimState`]) after every iteration that does not stop it, and a
//! run can start from such a state; [`state`] has the details and the exactness tests.
//!
//! When the cost or the gradient becomes NaN/±∞ at a point the optimizer would have to accept,
//! θ is restored to the last finite point and [`Error::NonFinite`] is returned (with an empty
//! `stage`, which the caller names with [`Error::in_stage`]).

pub mod adam;
pub mod lbfgs;
pub mod scg;
pub mod state;

pub use adam::{adam, adam_resumable, AdamState};
pub use lbfgs::{
    lbfgs, lbfgs_resumable, wolfe_line_search, LbfgsState, LineSearch, LineSearchWork, WolfeParams,
};
pub use scg::{scg, scg_resumable, ScgState};
pub use state::{OptimState, Snapshot, StateParts, StateRef};

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::objective::{BatchObjective, Objective};
use crate::real::Real;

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

/// Runs the optimizer `cfg.kind` on `obj` from `theta` (updated in place).
///
/// `rng` is used by Adam only (mini-batch shuffling); `monitor` is called once per iteration.
pub fn minimize<F, O, R>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    rng: &mut R,
    monitor: &mut dyn FnMut(&Progress),
) -> Result<OptimReport>
where
    F: Real,
    O: BatchObjective<F> + ?Sized,
    R: rand::Rng + ?Sized,
{
    match cfg.kind {
        OptimizerKind::Lbfgs => lbfgs(cfg, obj, theta, monitor),
        OptimizerKind::Scg => scg(cfg, obj, theta, monitor),
        OptimizerKind::Adam => adam(cfg, obj, theta, rng, monitor),
    }
}

/// [`minimize`] that continues from `resume` (a state exported by an earlier run's
/// `snapshot`, with `theta` and `rng` restored to what they were then) when given, and calls
/// `snapshot` with θ, the optimizer's state and the RNG after every iteration that does not
/// stop the run. An error returned by `snapshot` ends the run with that error.
///
/// With `resume = None` and a `snapshot` that returns `Ok`, the result is [`minimize`]'s, bit
/// for bit; a run resumed from the state after iteration k ends where the uninterrupted run
/// ends, bit for bit.
pub fn minimize_resumable<F, O, R>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    rng: &mut R,
    resume: Option<OptimState<F>>,
    monitor: &mut dyn FnMut(&Progress),
    snapshot: &mut dyn FnMut(Snapshot<'_, F>, &R) -> Result<()>,
) -> Result<OptimReport>
where
    F: Real,
    O: BatchObjective<F> + ?Sized,
    R: rand::Rng + ?Sized,
{
    use state::wrong_kind;
    let found = resume.as_ref().map(|s| s.as_ref().kind());
    match (cfg.kind, resume) {
        (OptimizerKind::Lbfgs, None) => {
            lbfgs_resumable(cfg, obj, theta, None, monitor, &mut |s| snapshot(s, rng))
        }
        (OptimizerKind::Lbfgs, Some(OptimState::Lbfgs(st))) => {
            lbfgs_resumable(cfg, obj, theta, Some(st), monitor, &mut |s| {
                snapshot(s, rng)
            })
        }
        (OptimizerKind::Scg, None) => {
            scg_resumable(cfg, obj, theta, None, monitor, &mut |s| snapshot(s, rng))
        }
        (OptimizerKind::Scg, Some(OptimState::Scg(st))) => {
            scg_resumable(cfg, obj, theta, Some(st), monitor, &mut |s| {
                snapshot(s, rng)
            })
        }
        (OptimizerKind::Adam, None) => {
            adam_resumable(cfg, obj, theta, rng, None, monitor, snapshot)
        }
        (OptimizerKind::Adam, Some(OptimState::Adam(st))) => {
            adam_resumable(cfg, obj, theta, rng, Some(st), monitor, snapshot)
        }
        (kind, Some(_)) => Err(wrong_kind(kind, found.unwrap_or(kind))),
    }
}

// ---------------------------------------------------------------------------------------
// Helpers shared by the three optimizers.

/// Checks the config and that θ has the objective's length.
fn check_setup<F: Real, O: Objective<F> + ?Sized>(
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
fn start<F: Real, O: Objective<F> + ?Sized>(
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
fn inf_norm<F: Real>(v: &[F]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.as_f64().abs()))
}

/// ‖v‖₁ in f64.
fn l1_norm<F: Real>(v: &[F]) -> f64 {
    v.iter().map(|x| x.as_f64().abs()).sum()
}

/// True when the cost and every gradient entry are finite.
fn finite_eval<F: Real>(cost: f64, grad: &[F]) -> bool {
    cost.is_finite() && grad.iter().all(|g| g.is_finite())
}

/// out ← x + t·d, in parallel chunks (each element on its own: the same bits for any thread
/// count).
fn axpy_into<F: Real>(out: &mut [F], x: &[F], t: f64, d: &[F]) {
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
fn no_progress(f_old: f64, f_new: f64, rel_tol: f64) -> bool {
    (f_old - f_new).abs() <= rel_tol * f_new.abs().max(1.0)
}

/// The error returned when J or ∇J becomes non-finite.
fn non_finite(iteration: usize) -> Error {
    Error::NonFinite {
        stage: String::new(),
        iteration,
    }
}

#[cfg(test)]
pub(crate) mod testfns {
    //! Test objectives shared by the optimizer tests.

    use crate::objective::{BatchObjective, Objective};
    use crate::real::Real;

    /// Chained Rosenbrock: Σᵢ 100(x_{i+1} − xᵢ²)² + (1 − xᵢ)², minimum 0 at (1, …, 1)
    /// (the "extended" form of Rosenbrock's 1960 function; n = 2 is the classic one).
    pub struct Rosenbrock {
        pub n: usize,
        pub calls: usize,
    }

    impl Rosenbrock {
        pub fn new(n: usize) -> Self {
            Rosenbrock { n, calls: 0 }
        }
    }

    impl<F: Real> Objective<F> for Rosenbrock {
        fn num_params(&self) -> usize {
            self.n
        }
        fn cost_grad(&mut self, x: &[F], g: &mut [F]) -> F {
            self.calls += 1;
            let x: Vec<f64> = x.iter().map(|v| v.as_f64()).collect();
            let mut gd = vec![0.0; self.n];
            let mut f = 0.0;
            for i in 0..self.n - 1 {
                let a = x[i + 1] - x[i] * x[i];
                let b = 1.0 - x[i];
                f += 100.0 * a * a + b * b;
                gd[i] += -400.0 * x[i] * a - 2.0 * b;
                gd[i + 1] += 200.0 * a;
            }
            for (gi, v) in g.iter_mut().zip(gd) {
                *gi = F::lit(v);
            }
            F::lit(f)
        }
    }

    impl<F: Real> BatchObjective<F> for Rosenbrock {
        fn num_examples(&self) -> usize {
            1
        }
        fn cost_grad_batch(&mut self, x: &[F], g: &mut [F], _rows: &[usize]) -> F {
            self.cost_grad(x, g)
        }
    }

    /// ½θᵀAθ − bᵀθ with A = QDQᵀ SPD, eigenvalues spread geometrically over [1, cond];
    /// Q is a product of Householder reflections from a fixed formula, so the solution A⁻¹b
    /// is known exactly as Q D⁻¹ Qᵀ b.
    pub struct Quadratic {
        pub a: Vec<f64>,
        pub b: Vec<f64>,
        pub solution: Vec<f64>,
        pub n: usize,
    }

    impl Quadratic {
        pub fn new(n: usize, cond: f64) -> Self {
            let eig: Vec<f64> = (0..n)
                .map(|i| cond.powf(i as f64 / (n - 1) as f64))
                .collect();
            // Q = H1·H2 with Householder vectors from two fixed sine patterns.
            let mut q = vec![0.0; n * n];
            for i in 0..n {
                q[i * n + i] = 1.0;
            }
            for k in 1..=2 {
                let v: Vec<f64> = (0..n).map(|i| ((i + 1) as f64 * k as f64).sin()).collect();
                let vv: f64 = v.iter().map(|x| x * x).sum();
                // q ← q (I − 2vvᵀ/vᵀv)
                for r in 0..n {
                    let qv: f64 = (0..n).map(|c| q[r * n + c] * v[c]).sum();
                    for c in 0..n {
                        q[r * n + c] -= 2.0 * qv * v[c] / vv;
                    }
                }
            }
            let mut a = vec![0.0; n * n];
            for r in 0..n {
                for c in 0..n {
                    a[r * n + c] = (0..n).map(|k| q[r * n + k] * eig[k] * q[c * n + k]).sum();
                }
            }
            let b: Vec<f64> = (0..n).map(|i| 1.0 + 0.5 * (i as f64).cos()).collect();
            let qtb: Vec<f64> = (0..n)
                .map(|k| (0..n).map(|r| q[r * n + k] * b[r]).sum::<f64>() / eig[k])
                .collect();
            let solution = (0..n)
                .map(|r| (0..n).map(|k| q[r * n + k] * qtb[k]).sum())
                .collect();
            Quadratic { a, b, solution, n }
        }
    }

    impl<F: Real> Objective<F> for Quadratic {
        fn num_params(&self) -> usize {
            self.n
        }
        fn cost_grad(&mut self, x: &[F], g: &mut [F]) -> F {
            let n = self.n;
            let mut f = 0.0;
            for r in 0..n {
                let ax: f64 = (0..n).map(|c| self.a[r * n + c] * x[c].as_f64()).sum();
                f += 0.5 * x[r].as_f64() * ax - self.b[r] * x[r].as_f64();
                g[r] = F::lit(ax - self.b[r]);
            }
            F::lit(f)
        }
    }

    impl<F: Real> BatchObjective<F> for Quadratic {
        fn num_examples(&self) -> usize {
            1
        }
        fn cost_grad_batch(&mut self, x: &[F], g: &mut [F], _rows: &[usize]) -> F {
            self.cost_grad(x, g)
        }
    }

    pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn kind_names_round_trip() {
        for k in [
            OptimizerKind::Lbfgs,
            OptimizerKind::Scg,
            OptimizerKind::Adam,
        ] {
            assert_eq!(k.to_string().parse::<OptimizerKind>().unwrap(), k);
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{k}\""));
        }
        assert!("sgd".parse::<OptimizerKind>().is_err());
        assert_eq!(
            serde_json::to_string(&StopReason::LineSearchFailed).unwrap(),
            "\"line_search_failed\""
        );
    }

    #[test]
    fn config_defaults_serde_and_validation() {
        let cfg = OptimizerConfig::default();
        cfg.validate().unwrap();
        let back: OptimizerConfig =
            serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
        let partial: OptimizerConfig =
            serde_json::from_str(r#"{"kind":"adam","adam":{"batch_size":8}}"#).unwrap();
        assert_eq!(partial.kind, OptimizerKind::Adam);
        assert_eq!(partial.adam.batch_size, 8);
        assert_eq!(partial.adam.beta2, 0.999);
        assert!(serde_json::from_str::<OptimizerConfig>(r#"{"bogus":1}"#).is_err());
        let mut bad = cfg.clone();
        bad.lbfgs_history = 0;
        assert!(matches!(bad.validate(), Err(Error::InvalidParameter(_))));
        let mut bad = cfg.clone();
        bad.adam.beta1 = 1.0;
        assert!(bad.validate().is_err());
        let mut bad = cfg;
        bad.grad_tol = f64::NAN;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn minimize_dispatches_and_checks_shape() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut obj = testfns::Quadratic::new(5, 10.0);
        let mut theta = vec![0.0f64; 4];
        let cfg = OptimizerConfig::default();
        let err = minimize(&cfg, &mut obj, &mut theta, &mut rng, &mut |_| {});
        assert!(matches!(err, Err(Error::Shape(_))));
        for kind in [OptimizerKind::Lbfgs, OptimizerKind::Scg] {
            let cfg = OptimizerConfig {
                kind,
                ..OptimizerConfig::default()
            };
            let mut theta = vec![0.0f64; 5];
            let mut calls = 0;
            let rep = minimize(&cfg, &mut obj, &mut theta, &mut rng, &mut |_| calls += 1).unwrap();
            assert_eq!(calls, rep.iterations);
            assert_eq!(rep.history.len(), rep.iterations);
            assert!(rep.final_cost < rep.initial_cost);
        }
    }
}
