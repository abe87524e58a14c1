//! Scaled conjugate gradient (Møller, "A scaled conjugate gradient algorithm for fast
//! supervised learning", *Neural Networks* 6(4), 525–533, 1993), as MATLAB's `trainscg`
//! with its defaults σ = 5e-5, λ₁ = 5e-7.
//!
//! SCG replaces the line search of conjugate gradient by a Levenberg–Marquardt-scaled
//! quadratic model along the direction p. With r = −∇J(w) and N = number of parameters:
//!
//! ```text
//! 1. p₁ = r₁ = −∇J(w₁), λ̄₁ = 0, success = true
//! 2. if success: σₖ = σ/|pₖ|,  sₖ = (∇J(wₖ + σₖpₖ) − ∇J(wₖ))/σₖ,  δₖ = pₖᵀsₖ   (≈ pᵀHp)
//! 3. δₖ ← δₖ + (λₖ − λ̄ₖ)|pₖ|²                                          (scale)
//! 4. if δₖ ≤ 0: λ̄ₖ = 2(λₖ − δₖ/|pₖ|²), δₖ = −δₖ + λₖ|pₖ|², λₖ = λ̄ₖ   (make H + λI p.d.)
//! 5. μₖ = pₖᵀrₖ,  αₖ = μₖ/δₖ
//! 6. Δₖ = 2δₖ(J(wₖ) − J(wₖ + αₖpₖ))/μₖ²                       (model/actual reduction)
//! 7. if Δₖ ≥ 0: wₖ₊₁ = wₖ + αₖpₖ, rₖ₊₁ = −∇J(wₖ₊₁), λ̄ₖ = 0, success = true;
//!      pₖ₊₁ = rₖ₊₁ if k mod N = 0 (restart), else rₖ₊₁ + βₖpₖ with
//!      βₖ = (|rₖ₊₁|² − rₖ₊₁ᵀrₖ)/μₖ;   if Δₖ ≥ 0.75: λₖ = λₖ/4
//!    else: λ̄ₖ = λₖ, success = false
//! 8. if Δₖ < 0.25: λₖ = λₖ + δₖ(1 − Δₖ)/|pₖ|²
//! 9. if rₖ₊₁ ≠ 0 (here: ‖∇J‖∞ > grad_tol): k ← k + 1, go to 2
//! ```
//!
//! The λ/4 reduction and the step-8 increase follow the paper's steps 7–8; the code was not
//! compared line by line with `trainscg`'s source, whose constants may differ.
//!
//! Each successful iteration costs two evaluations (the gradient at wₖ + σₖpₖ for the
//! Hessian-vector estimate, and J, ∇J at the trial point); a rejected one costs one. Every
//! pass through steps 2–8 is one iteration, as `trainscg` counts epochs.
//!
//! Safeguards beyond the paper: if p stops being a descent direction (μ ≤ 0, possible with
//! rounding) it is reset to r; a trial point with non-finite J or ∇J counts as a rejected step
//! with Δ = 0 in step 8 (λ grows), and after [`MAX_NON_FINITE`] such trials in a row the run
//! stops with [`crate::Error::NonFinite`] at the last accepted point; λ above [`MAX_LAMBDA`]
//! means the steps have shrunk to nothing ([`StopReason::NoProgress`]).

use serde::{Deserialize, Serialize};

use super::common::{
    axpy_into, check_resume, check_setup, finite_eval, inf_norm, no_progress, non_finite, to_json,
};
use super::config::{OptimReport, OptimizerConfig, Progress, StopReason};
use crate::error::Result;
use crate::kernels::real::{dot_f64, Real};
use crate::network::objective::Objective;

/// σ of the finite-difference Hessian-vector estimate (`trainscg`'s default).
pub const SIGMA: f64 = 5e-5;
/// Initial scale λ₁ (`trainscg`'s default).
pub const LAMBDA_INIT: f64 = 5e-7;
/// Consecutive non-finite trial points tolerated before giving up.
pub const MAX_NON_FINITE: usize = 30;
/// λ beyond which the step αp is negligible and the run is declared stuck.
pub const MAX_LAMBDA: f64 = 1e100;

/// Everything SCG carries between iterations (see [`super::state`]), with its two scratch
/// buffers (the trial point and its gradient, rebuilt on import).
#[derive(Clone, Debug)]
pub struct ScgState<F> {
    report: OptimReport,
    /// ∇J(w).
    g: Vec<F>,
    /// Search direction p.
    p: Vec<F>,
    /// Trial point and its gradient (scratch).
    x: Vec<F>,
    gx: Vec<F>,
    f: f64,
    lambda: f64,
    lambda_bar: f64,
    delta: f64,
    success: bool,
    /// Non-finite trial points in a row.
    bad_trials: usize,
}

/// Equal persistent state: the scratch buffers do not count.
impl<F: PartialEq> PartialEq for ScgState<F> {
    fn eq(&self, o: &Self) -> bool {
        (self.report == o.report && self.g == o.g && self.p == o.p)
            && (self.f, self.lambda, self.lambda_bar, self.delta)
                == (o.f, o.lambda, o.lambda_bar, o.delta)
            && (self.success, self.bad_trials) == (o.success, o.bad_trials)
    }
}

/// The JSON scalars of an [`ScgState`]; the arrays are `g` and `p`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ScgScalars {
    report: OptimReport,
    f: f64,
    lambda: f64,
    lambda_bar: f64,
    delta: f64,
    success: bool,
    bad_trials: usize,
}

impl<F: Real> ScgState<F> {
    /// The report so far.
    pub fn report(&self) -> &OptimReport {
        &self.report
    }

    pub(super) fn parts(&self) -> (serde_json::Value, Vec<(String, &[F])>) {
        let scalars = ScgScalars {
            report: self.report.clone(),
            f: self.f,
            lambda: self.lambda,
            lambda_bar: self.lambda_bar,
            delta: self.delta,
            success: self.success,
            bad_trials: self.bad_trials,
        };
        let arrays = vec![
            ("g".to_string(), &self.g[..]),
            ("p".to_string(), &self.p[..]),
        ];
        (to_json(&scalars), arrays)
    }

    pub(super) fn from_parts(
        sc: ScgScalars,
        array: &mut dyn FnMut(&str) -> Result<Vec<F>>,
    ) -> Result<Self> {
        let (g, p) = (array("g")?, array("p")?);
        Ok(ScgState {
            report: sc.report,
            x: vec![F::zero(); g.len()],
            gx: vec![F::zero(); g.len()],
            g,
            p,
            f: sc.f,
            lambda: sc.lambda,
            lambda_bar: sc.lambda_bar,
            delta: sc.delta,
            success: sc.success,
            bad_trials: sc.bad_trials,
        })
    }

    /// Step 1 at θ₀: J, ∇J, p = −∇J; `Err(report)` when θ₀ already meets `grad_tol`.
    fn fresh<O: Objective<F> + ?Sized>(
        cfg: &OptimizerConfig,
        obj: &mut O,
        theta: &[F],
    ) -> Result<std::result::Result<Self, OptimReport>> {
        check_setup(cfg, obj, theta)?;
        let n = theta.len();
        let mut g = vec![F::zero(); n];
        let f = obj.cost_grad(theta, &mut g).as_f64();
        if !finite_eval(f, &g) {
            return Err(non_finite(0));
        }
        let mut report = OptimReport {
            iterations: 0,
            evaluations: 1,
            initial_cost: f,
            final_cost: f,
            stop: StopReason::MaxIterations,
            history: Vec::with_capacity(cfg.max_iterations.min(1 << 16)),
        };
        if inf_norm(&g) <= cfg.grad_tol {
            report.stop = StopReason::GradientTolerance;
            return Ok(Err(report));
        }
        let p = g.iter().map(|&v| -v).collect();
        Ok(Ok(ScgState {
            report,
            g,
            p,
            x: vec![F::zero(); n],
            gx: vec![F::zero(); n],
            f,
            lambda: LAMBDA_INIT,
            lambda_bar: 0.0,
            delta: 0.0,
            success: true,
            bad_trials: 0,
        }))
    }

    /// Step 2: δ = pᵀ(∇J(w + σₖp) − ∇J(w))/σₖ. Returns false if that gradient is non-finite.
    fn curvature<O: Objective<F> + ?Sized>(&mut self, obj: &mut O, w: &[F], p_norm: f64) -> bool {
        let sigma_k = SIGMA / p_norm;
        axpy_into(&mut self.x, w, sigma_k, &self.p);
        obj.cost_grad(&self.x, &mut self.gx);
        if !self.gx.iter().all(|v| v.is_finite()) {
            return false;
        }
        let ps: f64 = self
            .p
            .iter()
            .zip(self.gx.iter().zip(&self.g))
            .map(|(p, (a, b))| p.as_f64() * (a.as_f64() - b.as_f64()))
            .sum();
        self.delta = ps / sigma_k;
        true
    }

    /// Steps 3–4: scale δ by λ and force it positive. Returns δ.
    fn scale(&mut self, p2: f64) -> f64 {
        self.delta += (self.lambda - self.lambda_bar) * p2;
        if self.delta <= 0.0 {
            self.lambda_bar = 2.0 * (self.lambda - self.delta / p2);
            self.delta = -self.delta + self.lambda * p2;
            self.lambda = self.lambda_bar;
        }
        self.delta
    }

    /// Step 7 (accepted): w ← trial, new direction by Polak–Ribière-like β or restart.
    fn accept(&mut self, w: &mut [F], f_new: f64, mu: f64, restart: bool) {
        w.copy_from_slice(&self.x);
        std::mem::swap(&mut self.g, &mut self.gx); // gx now holds the old gradient
        self.f = f_new;
        // With r = −∇J: |r₊|² − r₊ᵀr = g₊ᵀg₊ − g₊ᵀg.
        let beta = (dot_f64(&self.g, &self.g) - dot_f64(&self.g, &self.gx)) / mu;
        let beta = F::lit(if restart { 0.0 } else { beta });
        for (p, &g) in self.p.iter_mut().zip(&self.g) {
            *p = beta * *p - g;
        }
        if dot_f64(&self.p, &self.g) >= 0.0 {
            // Not a descent direction (rounding): restart along r.
            for (p, &g) in self.p.iter_mut().zip(&self.g) {
                *p = -g;
            }
        }
        self.lambda_bar = 0.0;
        self.success = true;
    }
}

/// Minimizes `obj` from `theta` (updated in place) by Møller's scaled conjugate gradient;
/// see the module docs for the steps and the safeguards.
pub fn scg<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    monitor: &mut dyn FnMut(&Progress),
) -> Result<OptimReport> {
    scg_resumable(cfg, obj, theta, None, monitor, &mut |_, _| Ok(()))
}

/// Where [`scg_resumable`] hands θ and its state after every iteration that does not stop
/// the run.
pub type ScgHook<'a, F> = &'a mut dyn FnMut(&[F], &ScgState<F>) -> Result<()>;

/// [`scg`] that starts from `resume` (exported after some iteration, with `theta` as it was
/// then) when given, and hands θ and its state to `snapshot` after every iteration that does
/// not stop the run; an error from `snapshot` ends the run with that error.
pub fn scg_resumable<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    resume: Option<ScgState<F>>,
    monitor: &mut dyn FnMut(&Progress),
    snapshot: ScgHook<'_, F>,
) -> Result<OptimReport> {
    let n = theta.len();
    let mut st = match resume {
        Some(st) => {
            check_setup(cfg, obj, theta)?;
            let lengths = [("g", st.g.len()), ("p", st.p.len())];
            check_resume("SCG", n, &lengths, st.report.iterations, cfg.max_iterations)?;
            st
        }
        None => match ScgState::fresh(cfg, obj, theta)? {
            Ok(st) => st,
            Err(done) => return Ok(done),
        },
    };

    for k in st.report.iterations + 1..=cfg.max_iterations {
        let p2 = dot_f64(&st.p, &st.p);
        if st.success {
            st.report.evaluations += 1;
            if !st.curvature(obj, theta, p2.sqrt()) {
                return Err(non_finite(k));
            }
        }
        let delta = st.scale(p2);
        let mu = -dot_f64(&st.p, &st.g);
        let alpha = mu / delta;
        axpy_into(&mut st.x, theta, alpha, &st.p);
        let f_new = obj.cost_grad(&st.x, &mut st.gx).as_f64();
        st.report.evaluations += 1;

        let finite = finite_eval(f_new, &st.gx);
        let big_delta = if finite {
            2.0 * delta * (st.f - f_new) / (mu * mu)
        } else {
            f64::NEG_INFINITY
        };
        let f_old = st.f;
        if big_delta >= 0.0 {
            st.bad_trials = 0;
            st.accept(theta, f_new, mu, k % n == 0);
            if big_delta >= 0.75 {
                st.lambda *= 0.25;
            }
        } else {
            st.lambda_bar = st.lambda;
            st.success = false;
            if !finite {
                st.bad_trials += 1;
                if st.bad_trials >= MAX_NON_FINITE {
                    return Err(non_finite(k));
                }
            }
        }
        if big_delta < 0.25 {
            // A non-finite trial raises λ as Δ = 0 would (the paper's rule needs finite Δ).
            st.lambda += delta * (1.0 - big_delta.max(0.0)) / p2;
        }

        st.report.iterations = k;
        st.report.history.push(st.f);
        let grad_norm = inf_norm(&st.g);
        monitor(&Progress {
            iteration: k,
            max_iterations: cfg.max_iterations,
            evaluations: st.report.evaluations,
            cost: st.f,
            grad_norm,
        });
        if st.success && grad_norm <= cfg.grad_tol {
            st.report.stop = StopReason::GradientTolerance;
            break;
        }
        if st.success && no_progress(f_old, st.f, cfg.rel_tol) {
            st.report.stop = StopReason::NoProgress;
            break;
        }
        if st.lambda.is_nan() || st.lambda > MAX_LAMBDA {
            st.report.stop = StopReason::NoProgress;
            break;
        }
        snapshot(theta, &st)?;
    }
    st.report.final_cost = st.f;
    Ok(st.report)
}

#[cfg(test)]
mod tests {
    use super::super::testfns::{max_abs_diff, Quadratic, Rosenbrock};
    use super::*;
    use crate::error::Error;

    fn tight(max_iterations: usize) -> OptimizerConfig {
        OptimizerConfig {
            max_iterations,
            grad_tol: 1e-10,
            rel_tol: 0.0,
            ..OptimizerConfig::default()
        }
    }

    fn run<O: Objective<f64>>(cfg: &OptimizerConfig, obj: &mut O, x: &mut [f64]) -> OptimReport {
        scg(cfg, obj, x, &mut |_| {}).unwrap()
    }

    #[test]
    fn rosenbrock_2d_converges() {
        let mut x = vec![-1.2, 1.0];
        let rep = run(&tight(2000), &mut Rosenbrock::new(2), &mut x);
        // The minimum of Rosenbrock's function is (1, 1).
        assert!(max_abs_diff(&x, &[1.0, 1.0]) < 1e-5, "{x:?} {rep:?}");
        assert!(rep.final_cost < rep.initial_cost);
    }

    #[test]
    fn rosenbrock_10d_converges() {
        let mut x = vec![-1.2; 10];
        for (i, v) in x.iter_mut().enumerate() {
            if i % 2 == 1 {
                *v = 1.0;
            }
        }
        let mut obj = Rosenbrock::new(10);
        let rep = run(&tight(2000), &mut obj, &mut x);
        assert!(max_abs_diff(&x, &[1.0; 10]) < 1e-5, "{x:?} {rep:?}");
        assert_eq!(rep.evaluations, obj.calls, "evaluations are counted");
    }

    #[test]
    fn quadratic_reaches_solution() {
        let mut q = Quadratic::new(20, 100.0);
        let mut x = vec![0.0; 20];
        let rep = run(&tight(2000), &mut q, &mut x);
        assert!(max_abs_diff(&x, &q.solution) < 1e-6, "{rep:?}");
    }

    #[test]
    fn max_iterations_and_gradient_tolerance() {
        let mut x = vec![-1.2, 1.0];
        let mut calls = 0;
        let rep = scg(&tight(9), &mut Rosenbrock::new(2), &mut x, &mut |_| {
            calls += 1
        })
        .unwrap();
        assert_eq!((rep.iterations, calls), (9, 9));
        assert_eq!(rep.stop, StopReason::MaxIterations);

        // Well-conditioned (cond 2) quadratic: SCG is CG with a model step, exact on a quadratic
        // in ≤ n = 5 steps up to the λ scaling; 50 iterations is slack for rejected steps.
        let mut x = vec![0.0; 5];
        let rep = run(
            &OptimizerConfig::default(),
            &mut Quadratic::new(5, 2.0),
            &mut x,
        );
        assert_eq!(rep.stop, StopReason::GradientTolerance);
        assert!(rep.iterations < 50, "{rep:?}");
    }

    #[test]
    fn nan_objective_returns_non_finite() {
        struct NanAfter(Rosenbrock, usize);
        impl Objective<f64> for NanAfter {
            fn num_params(&self) -> usize {
                2
            }
            fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
                let f = self.0.cost_grad(x, g);
                if self.0.calls > self.1 {
                    g.fill(f64::NAN);
                    f64::NAN
                } else {
                    f
                }
            }
        }
        let mut x = vec![-1.2, 1.0];
        let err = scg(
            &tight(500),
            &mut NanAfter(Rosenbrock::new(2), 7),
            &mut x,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(matches!(err, Error::NonFinite { .. }));
        let mut g = [0.0; 2];
        // J(-1.2, 1) = 100·0.44² + 2.2² = 24.2: θ is an accepted, finite, better point.
        assert!(Rosenbrock::new(2).cost_grad(&x, &mut g) <= 24.2);
    }
}
