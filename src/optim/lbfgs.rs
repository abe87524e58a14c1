//! Limited-memory BFGS with a strong-Wolfe line search, after UFLDL's `minFunc`.
//!
//! **Direction.** With the last m pairs sᵢ = θᵢ₊₁ − θᵢ, yᵢ = ∇Jᵢ₊₁ − ∇Jᵢ and ρᵢ = 1/(yᵢᵀsᵢ),
//! d = −H∇J is computed by the two-loop recursion (Nocedal & Wright, *Numerical
//! Optimization*, 2nd ed., 2006, Algorithm 7.4):
//!
//! ```text
//! q ← ∇J;  for i = newest…oldest:  αᵢ = ρᵢ sᵢᵀq,  q ← q − αᵢ yᵢ
//! r ← γ q,  γ = sᵀy / yᵀy (newest pair; eq. 7.20)
//! for i = oldest…newest:  β = ρᵢ yᵢᵀr,  r ← r + sᵢ(αᵢ − β);   d = −r
//! ```
//!
//! A pair is stored only when sᵀy > 1e-10 (minFunc's test), which keeps H positive
//! definite. Without history (first iteration, or after a non-descent direction reset the
//! memory) d = −∇J and the first trial step is t = min(1, 1/‖∇J‖₁), as minFunc does; otherwise
//! t = 1.
//!
//! **Line search.** The step t must satisfy the strong Wolfe conditions
//!
//! ```text
//! J(θ + t d) ≤ J(θ) + c₁ t ∇Jᵀd          (sufficient decrease, c₁ = 1e-4)
//! |∇J(θ + t d)ᵀd| ≤ c₂ |∇Jᵀd|             (curvature, c₂ = 0.9)
//! ```
//!
//! found by bracketing and zooming (Nocedal & Wright Algorithms 3.5 and 3.6) with the
//! minimizer of the cubic through two points' values and slopes (their eq. 3.59), safeguarded
//! by bisection. A trial that returns a non-finite cost or gradient is treated as "too far"
//! (it becomes the upper end of the bracket and the next trial bisects). After `max_evals`
//! (25) trials the search gives up and returns the best point seen.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::common::{
    axpy_into, check_resume, check_setup, finite_eval, inf_norm, l1_norm, no_progress, non_finite,
    start, to_json,
};
use super::config::{OptimReport, OptimizerConfig, Progress, StopReason};
use crate::error::{Error, Result};
#[cfg(test)]
use crate::kernels::real::axpy;
use crate::kernels::real::{
    axpy_scale_dot, combine_chunks, copy_dot, dot_chunk, dot_f64, Real, CHUNK,
};
use crate::network::objective::Objective;
use rayon::prelude::*;

/// minFunc's curvature threshold: pairs with sᵀy at or below it are not stored.
const MIN_CURVATURE: f64 = 1e-10;

/// Constants of the strong Wolfe line search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WolfeParams {
    /// Sufficient-decrease constant c₁.
    pub c1: f64,
    /// Curvature constant c₂ (c₁ < c₂ < 1).
    pub c2: f64,
    /// Objective evaluations allowed in one search.
    pub max_evals: usize,
}

impl Default for WolfeParams {
    /// c₁ = 1e-4, c₂ = 0.9 (Nocedal & Wright §3.1, minFunc's defaults), 25 evaluations.
    fn default() -> Self {
        WolfeParams {
            c1: 1e-4,
            c2: 0.9,
            max_evals: 25,
        }
    }
}

/// Scratch buffers of the line search, allocated once per optimizer run.
pub struct LineSearchWork<F> {
    x: Vec<F>,
    g: Vec<F>,
    g_best: Vec<F>,
}

impl<F: Real> LineSearchWork<F> {
    /// Buffers for n parameters.
    pub fn new(n: usize) -> Self {
        LineSearchWork {
            x: vec![F::zero(); n],
            g: vec![F::zero(); n],
            g_best: vec![F::zero(); n],
        }
    }
    /// ∇J at the returned step θ + t·d (meaningful when `t > 0`).
    pub fn grad(&self) -> &[F] {
        &self.g_best
    }
    /// Swaps `g` with [`LineSearchWork::grad`] (which then holds nothing meaningful: every
    /// search that returns `t > 0` rewrites it).
    fn swap_grad(&mut self, g: &mut Vec<F>) {
        std::mem::swap(&mut self.g_best, g);
    }
}

/// The outcome of one line search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSearch {
    /// The step; 0 when no trial improved on J(θ).
    pub t: f64,
    /// J(θ + t·d).
    pub f: f64,
    /// ∇J(θ + t·d)ᵀd.
    pub gtd: f64,
    /// Objective evaluations used.
    pub evals: usize,
    /// Whether the step satisfies both strong Wolfe conditions.
    pub wolfe: bool,
    /// Whether any trial had a finite cost and gradient.
    pub any_finite: bool,
}

/// A trial step with its cost and directional derivative (f = +∞ when non-finite).
#[derive(Debug, Clone, Copy)]
struct Trial {
    t: f64,
    f: f64,
    gtd: f64,
}

/// The state of one search: the fixed inputs, the counters and the best point so far.
struct Search<'a, F, O: ?Sized> {
    obj: &'a mut O,
    x0: &'a [F],
    d: &'a [F],
    f0: f64,
    gtd0: f64,
    p: WolfeParams,
    ws: &'a mut LineSearchWork<F>,
    evals: usize,
    best: Trial,
    /// Whether `ws.g_best` holds the gradient of the last trial (it was the best so far).
    best_is_last: bool,
    any_finite: bool,
}

impl<F: Real, O: Objective<F> + ?Sized> Search<'_, F, O> {
    /// Evaluates J and ∇Jᵀd at θ + t·d; records the best finite point and its gradient.
    fn eval(&mut self, t: f64) -> Trial {
        axpy_into(&mut self.ws.x, self.x0, t, self.d);
        let f = self.obj.cost_grad(&self.ws.x, &mut self.ws.g).as_f64();
        self.evals += 1;
        self.best_is_last = false;
        if !finite_eval(f, &self.ws.g) {
            return Trial {
                t,
                f: f64::INFINITY,
                gtd: f64::NAN,
            };
        }
        self.any_finite = true;
        let trial = Trial {
            t,
            f,
            gtd: dot_f64(&self.ws.g, self.d),
        };
        if trial.f < self.best.f {
            self.best = trial;
            self.ws.g_best.copy_from_slice(&self.ws.g);
            self.best_is_last = true;
        }
        trial
    }

    fn armijo(&self, c: Trial) -> bool {
        c.f <= self.f0 + self.p.c1 * c.t * self.gtd0
    }

    fn curvature(&self, c: Trial) -> bool {
        c.gtd.abs() <= -self.p.c2 * self.gtd0
    }

    fn out_of_evals(&self) -> bool {
        self.evals >= self.p.max_evals
    }

    /// Returns `c` as the accepted step (its gradient is the last one evaluated).
    fn accept(&mut self, c: Trial) -> LineSearch {
        if !self.best_is_last {
            self.ws.g_best.copy_from_slice(&self.ws.g);
        }
        LineSearch {
            t: c.t,
            f: c.f,
            gtd: c.gtd,
            evals: self.evals,
            wolfe: true,
            any_finite: true,
        }
    }

    /// Gives up with the best point seen (t = 0 if nothing beat J(θ)).
    fn give_up(&self) -> LineSearch {
        LineSearch {
            t: self.best.t,
            f: self.best.f,
            gtd: self.best.gtd,
            evals: self.evals,
            wolfe: false,
            any_finite: self.any_finite,
        }
    }

    /// Nocedal & Wright Algorithm 3.5: grow t until a bracket of a Wolfe point is found.
    fn bracket(&mut self, t_init: f64) -> LineSearch {
        let mut prev = Trial {
            t: 0.0,
            f: self.f0,
            gtd: self.gtd0,
        };
        let mut t = t_init;
        loop {
            if self.out_of_evals() {
                return self.give_up();
            }
            let cur = self.eval(t);
            if !cur.f.is_finite() || !self.armijo(cur) || (self.evals > 1 && cur.f >= prev.f) {
                return self.zoom(prev, cur);
            }
            if self.curvature(cur) {
                return self.accept(cur);
            }
            if cur.gtd >= 0.0 {
                return self.zoom(cur, prev);
            }
            // Still descending: extrapolate, between a small and a 10× larger step (minFunc).
            let lo = t + 0.01 * (t - prev.t);
            let hi = 10.0 * t;
            t = cubic_min(prev, cur).map_or(hi, |c| c.clamp(lo, hi));
            prev = cur;
        }
    }

    /// Nocedal & Wright Algorithm 3.6: shrink [lo, hi] (lo: lowest Armijo point) to a Wolfe
    /// point.
    fn zoom(&mut self, mut lo: Trial, mut hi: Trial) -> LineSearch {
        loop {
            if self.out_of_evals() {
                return self.give_up();
            }
            let (a, b) = (lo.t.min(hi.t), lo.t.max(hi.t));
            // The bracket has collapsed to rounding level: no further trial is informative.
            if b - a <= 1e-14 * b {
                return self.give_up();
            }
            let t = zoom_trial(lo, hi, a, b);
            let cur = self.eval(t);
            if !cur.f.is_finite() || !self.armijo(cur) || cur.f >= lo.f {
                hi = cur;
                continue;
            }
            if self.curvature(cur) {
                return self.accept(cur);
            }
            if cur.gtd * (hi.t - lo.t) >= 0.0 {
                hi = lo;
            }
            lo = cur;
        }
    }
}

/// The next trial inside [a, b]: the cubic's minimizer when it lies well inside, else the
/// midpoint (the 10 % margins guarantee the bracket shrinks every trial).
fn zoom_trial(lo: Trial, hi: Trial, a: f64, b: f64) -> f64 {
    let mid = 0.5 * (a + b);
    if !hi.f.is_finite() {
        return mid;
    }
    let margin = 0.1 * (b - a);
    match cubic_min(lo, hi) {
        Some(t) if t >= a + margin && t <= b - margin => t,
        _ => mid,
    }
}

/// Minimizer of the cubic interpolating (t, f, f′) at two points (Nocedal & Wright eq. 3.59);
/// `None` when the cubic has no real local minimizer.
fn cubic_min(p: Trial, q: Trial) -> Option<f64> {
    let d1 = p.gtd + q.gtd - 3.0 * (p.f - q.f) / (p.t - q.t);
    let disc = d1 * d1 - p.gtd * q.gtd;
    if disc < 0.0 {
        return None;
    }
    let d2 = (q.t - p.t).signum() * disc.sqrt();
    let t = q.t - (q.t - p.t) * (q.gtd + d2 - d1) / (q.gtd - p.gtd + 2.0 * d2);
    t.is_finite().then_some(t)
}

/// Finds t > 0 satisfying the strong Wolfe conditions along the descent direction `d` from
/// `x` (where J = `f0` and ∇Jᵀd = `gtd0` < 0), starting from the trial `t_init`.
///
/// On return, `ws.grad()` holds ∇J(x + t·d) when `t > 0`. If no Wolfe point is found within
/// `p.max_evals` evaluations, the lowest point seen is returned with `wolfe == false`.
#[allow(clippy::too_many_arguments)]
pub fn wolfe_line_search<F: Real, O: Objective<F> + ?Sized>(
    obj: &mut O,
    x: &[F],
    f0: f64,
    gtd0: f64,
    d: &[F],
    t_init: f64,
    p: &WolfeParams,
    ws: &mut LineSearchWork<F>,
) -> LineSearch {
    let mut search = Search {
        obj,
        x0: x,
        d,
        f0,
        gtd0,
        p: *p,
        ws,
        evals: 0,
        best: Trial {
            t: 0.0,
            f: f0,
            gtd: gtd0,
        },
        best_is_last: false,
        any_finite: false,
    };
    search.bracket(t_init)
}

/// The last m curvature pairs, oldest first; buffers are recycled once m pairs exist.
#[derive(Clone, Debug)]
struct History<F> {
    pairs: VecDeque<(Vec<F>, Vec<F>, f64)>,
    m: usize,
    /// sᵀy / yᵀy of the newest pair (the initial Hessian scaling γ).
    gamma: f64,
    /// Per-pair αᵢ of the two-loop recursion.
    alpha: Vec<f64>,
    /// Buffers of pairs dropped by [`History::clear`], reused before allocating new ones.
    spare: Vec<(Vec<F>, Vec<F>, f64)>,
}

/// Equal pairs and γ: the scratch (α, spare buffers, m of an imported state) does not count.
impl<F: PartialEq> PartialEq for History<F> {
    fn eq(&self, other: &Self) -> bool {
        self.pairs == other.pairs && self.gamma == other.gamma
    }
}

impl<F: Real> History<F> {
    fn new(m: usize) -> Self {
        History {
            pairs: VecDeque::with_capacity(m),
            m,
            gamma: 1.0,
            alpha: vec![0.0; m],
            spare: Vec::new(),
        }
    }

    /// Forgets every pair (keeping their buffers for reuse).
    fn clear(&mut self) {
        self.spare.extend(self.pairs.drain(..));
        self.gamma = 1.0;
    }

    /// Stores (s, y) if sᵀy > [`MIN_CURVATURE`] by swapping them with a recycled pair; `sy`
    /// and `yy` are sᵀy and yᵀy.
    fn push(&mut self, s: &mut Vec<F>, y: &mut Vec<F>, sy: f64, yy: f64) {
        if sy <= MIN_CURVATURE {
            return;
        }
        self.gamma = sy / yy;
        let mut pair = if self.pairs.len() == self.m {
            self.pairs.pop_front().expect("history is full")
        } else {
            self.spare
                .pop()
                .unwrap_or_else(|| (vec![F::zero(); s.len()], vec![F::zero(); s.len()], 0.0))
        };
        std::mem::swap(&mut pair.0, s);
        std::mem::swap(&mut pair.1, y);
        pair.2 = 1.0 / sy;
        self.pairs.push_back(pair);
    }

    /// Writes d = −H·g by the two-loop recursion and returns gᵀd; needs at least one pair.
    ///
    /// Each AXPY of the recursion is fused with the dot product that follows it (the next
    /// pair's sᵀq or yᵀr, or gᵀd at the end), and the scalings by γ and −1 with the AXPYs
    /// before them: 2m + 1 sweeps over memory instead of 4m + 4, with the same bits as
    /// [`History::direction_reference`].
    fn direction(&mut self, g: &[F], d: &mut [F]) -> f64 {
        let m = self.pairs.len();
        // q ← g;  αᵢ = ρᵢ sᵢᵀq,  q ← q − αᵢ yᵢ  (newest first); r ← γ q after the last.
        let mut s_q = copy_dot(d, g, &self.pairs[m - 1].0);
        let mut y_r = 0.0;
        for i in (0..m).rev() {
            let (_, y, rho) = &self.pairs[i];
            let a = rho * s_q;
            self.alpha[i] = a;
            if i > 0 {
                s_q = axpy_scale_dot(d, -a, y, 1.0, &self.pairs[i - 1].0);
            } else {
                y_r = axpy_scale_dot(d, -a, y, self.gamma, y);
            }
        }
        // β = ρᵢ yᵢᵀr,  r ← r + sᵢ(αᵢ − β)  (oldest first); d = −r after the last.
        for i in 0..m - 1 {
            let (s, _, rho) = &self.pairs[i];
            let c = self.alpha[i] - rho * y_r;
            y_r = axpy_scale_dot(d, c, s, 1.0, &self.pairs[i + 1].1);
        }
        let (s, _, rho) = &self.pairs[m - 1];
        axpy_scale_dot(d, self.alpha[m - 1] - rho * y_r, s, -1.0, g)
    }

    /// The two-loop recursion written out, one BLAS-1 pass at a time (for tests).
    #[cfg(test)]
    fn direction_reference(&mut self, g: &[F], d: &mut [F]) -> f64 {
        d.copy_from_slice(g);
        for (i, (s, y, rho)) in self.pairs.iter().enumerate().rev() {
            let a = rho * dot_f64(s, d);
            self.alpha[i] = a;
            axpy(d, -a, y);
        }
        let gamma = F::lit(self.gamma);
        d.iter_mut().for_each(|v| *v *= gamma);
        for (i, (s, y, rho)) in self.pairs.iter().enumerate() {
            let b = rho * dot_f64(y, d);
            axpy(d, self.alpha[i] - b, s);
        }
        d.iter_mut().for_each(|v| *v = -*v);
        dot_f64(g, d)
    }
}

/// Everything L-BFGS carries between iterations (see [`super::state`]): J and ∇J at θ, the
/// curvature pairs and the report so far.
#[derive(Clone, Debug, PartialEq)]
pub struct LbfgsState<F> {
    report: OptimReport,
    f: f64,
    g: Vec<F>,
    hist: History<F>,
}

/// The JSON scalars of an [`LbfgsState`]; the arrays are `g`, `s.{i}`, `y.{i}` (oldest first).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LbfgsScalars {
    report: OptimReport,
    /// J(θ).
    f: f64,
    /// γ of the newest pair.
    gamma: f64,
    /// ρᵢ = 1/(sᵢᵀyᵢ) of each pair, oldest first.
    rho: Vec<f64>,
}

impl<F: Real> LbfgsState<F> {
    /// The report so far.
    pub fn report(&self) -> &OptimReport {
        &self.report
    }

    pub(super) fn parts(&self) -> (serde_json::Value, Vec<(String, &[F])>) {
        let scalars = LbfgsScalars {
            report: self.report.clone(),
            f: self.f,
            gamma: self.hist.gamma,
            rho: self.hist.pairs.iter().map(|p| p.2).collect(),
        };
        let mut arrays = vec![("g".to_string(), &self.g[..])];
        for (i, (s, y, _)) in self.hist.pairs.iter().enumerate() {
            arrays.push((format!("s.{i}"), &s[..]));
            arrays.push((format!("y.{i}"), &y[..]));
        }
        (to_json(&scalars), arrays)
    }

    pub(super) fn from_parts(
        sc: LbfgsScalars,
        array: &mut dyn FnMut(&str) -> Result<Vec<F>>,
    ) -> Result<Self> {
        let mut pairs = VecDeque::new();
        for (i, &rho) in sc.rho.iter().enumerate() {
            pairs.push_back((array(&format!("s.{i}"))?, array(&format!("y.{i}"))?, rho));
        }
        let hist = History {
            m: pairs.len(), // set to cfg.lbfgs_history when resumed
            alpha: Vec::new(),
            pairs,
            gamma: sc.gamma,
            spare: Vec::new(),
        };
        Ok(LbfgsState {
            report: sc.report,
            f: sc.f,
            g: array("g")?,
            hist,
        })
    }

    /// The state after the first evaluation, or `None` when θ₀ already meets `grad_tol`.
    fn fresh<O: Objective<F> + ?Sized>(
        cfg: &OptimizerConfig,
        obj: &mut O,
        theta: &[F],
    ) -> Result<std::result::Result<Self, OptimReport>> {
        let (g, mut report) = start(cfg, obj, theta)?;
        if inf_norm(&g) <= cfg.grad_tol {
            report.stop = StopReason::GradientTolerance;
            return Ok(Err(report));
        }
        Ok(Ok(LbfgsState {
            f: report.initial_cost,
            report,
            g,
            hist: History::new(cfg.lbfgs_history),
        }))
    }

    /// Checks a resumed state against the run and sizes its scratch buffers.
    fn resumed(mut self, cfg: &OptimizerConfig, n: usize) -> Result<Self> {
        let mut lengths = vec![("g", self.g.len())];
        for (s, y, _) in &self.hist.pairs {
            lengths.extend([("s", s.len()), ("y", y.len())]);
        }
        check_resume(
            "L-BFGS",
            n,
            &lengths,
            self.report.iterations,
            cfg.max_iterations,
        )?;
        if self.hist.pairs.len() > cfg.lbfgs_history {
            return Err(Error::InvalidParameter(format!(
                "L-BFGS state holds {} pairs but lbfgs_history = {}",
                self.hist.pairs.len(),
                cfg.lbfgs_history
            )));
        }
        self.hist.m = cfg.lbfgs_history;
        self.hist.alpha = vec![0.0; cfg.lbfgs_history];
        Ok(self)
    }
}

/// s = t·d, y = ∇J_new − ∇J, θ ← θ + s (bit-identical to the evaluated trial); returns sᵀy
/// and yᵀy (the bits of [`dot_f64`]), all in one sweep.
fn take_step<F: Real>(
    theta: &mut [F],
    t: f64,
    d: &[F],
    g_new: &[F],
    g: &[F],
    s: &mut [F],
    y: &mut [F],
) -> (f64, f64) {
    let t = F::lit(t);
    let (sy, yy): (Vec<f64>, Vec<f64>) = theta
        .par_chunks_mut(CHUNK)
        .zip(s.par_chunks_mut(CHUNK).zip(y.par_chunks_mut(CHUNK)))
        .zip(
            d.par_chunks(CHUNK)
                .zip(g_new.par_chunks(CHUNK).zip(g.par_chunks(CHUNK))),
        )
        .map(|((theta, (s, y)), (d, (g_new, g)))| {
            for i in 0..theta.len() {
                s[i] = t * d[i];
                theta[i] += t * d[i];
                y[i] = g_new[i] - g[i];
            }
            (dot_chunk(s, y), dot_chunk(y, y))
        })
        .unzip();
    (combine_chunks(&sy), combine_chunks(&yy))
}

/// ∇Jᵀd < 0 (false for NaN).
fn is_descent(gtd: f64) -> bool {
    gtd < 0.0
}

/// d ← −g; returns minFunc's first trial step min(1, 1/‖g‖₁).
fn steepest_descent<F: Real>(g: &[F], d: &mut [F]) -> f64 {
    for (di, &gi) in d.iter_mut().zip(g) {
        *di = -gi;
    }
    (1.0 / l1_norm(g)).min(1.0)
}

/// Minimizes `obj` from `theta` (updated in place) by L-BFGS; see the module docs.
///
/// Stops on `cfg.max_iterations`, `cfg.grad_tol`, `cfg.rel_tol`, or a failed line search
/// (keeping the best point it saw). Non-finite J or ∇J at the start, or at every trial of a
/// line search, restores the last finite θ and returns [`crate::Error::NonFinite`].
pub fn lbfgs<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    monitor: &mut dyn FnMut(&Progress),
) -> Result<OptimReport> {
    lbfgs_resumable(cfg, obj, theta, None, monitor, &mut |_, _| Ok(()))
}

/// Where [`lbfgs_resumable`] hands θ and its state after every iteration that does not stop
/// the run.
pub type LbfgsHook<'a, F> = &'a mut dyn FnMut(&[F], &LbfgsState<F>) -> Result<()>;

/// [`lbfgs`] that starts from `resume` (a state exported after some iteration, with `theta`
/// as it was then) when given, and hands θ and its state to `snapshot` after every iteration
/// that does not stop the run; an error from `snapshot` ends the run with that error.
pub fn lbfgs_resumable<F: Real, O: Objective<F> + ?Sized>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    resume: Option<LbfgsState<F>>,
    monitor: &mut dyn FnMut(&Progress),
    snapshot: LbfgsHook<'_, F>,
) -> Result<OptimReport> {
    let n = theta.len();
    let mut st = match resume {
        Some(st) => {
            check_setup(cfg, obj, theta)?;
            st.resumed(cfg, n)?
        }
        None => match LbfgsState::fresh(cfg, obj, theta)? {
            Ok(st) => st,
            Err(done) => return Ok(done),
        },
    };
    let params = WolfeParams::default();
    let mut ws = LineSearchWork::new(n);
    let mut d = vec![F::zero(); n];
    let (mut s, mut y) = (vec![F::zero(); n], vec![F::zero(); n]);

    for iter in st.report.iterations + 1..=cfg.max_iterations {
        let (mut t0, mut gtd) = if st.hist.pairs.is_empty() {
            let t0 = steepest_descent(&st.g, &mut d);
            (t0, dot_f64(&st.g, &d))
        } else {
            (1.0, st.hist.direction(&st.g, &mut d))
        };
        if !is_descent(gtd) && !st.hist.pairs.is_empty() {
            // H lost positive definiteness to rounding: forget it and restart.
            st.hist.clear();
            t0 = steepest_descent(&st.g, &mut d);
            gtd = dot_f64(&st.g, &d);
        }
        if !is_descent(gtd) {
            st.report.stop = StopReason::NoProgress;
            break;
        }

        let ls = wolfe_line_search(obj, theta, st.f, gtd, &d, t0, &params, &mut ws);
        st.report.evaluations += ls.evals;
        if ls.t == 0.0 {
            if !ls.any_finite {
                return Err(non_finite(iter));
            }
            st.report.stop = StopReason::LineSearchFailed;
            break;
        }

        let (sy, yy) = take_step(theta, ls.t, &d, ws.grad(), &st.g, &mut s, &mut y);
        ws.swap_grad(&mut st.g);
        st.hist.push(&mut s, &mut y, sy, yy);
        let f_old = st.f;
        st.f = ls.f;
        st.report.iterations = iter;
        st.report.history.push(st.f);
        let grad_norm = inf_norm(&st.g);
        monitor(&Progress {
            iteration: iter,
            max_iterations: cfg.max_iterations,
            evaluations: st.report.evaluations,
            cost: st.f,
            grad_norm,
        });
        if !ls.wolfe {
            st.report.stop = StopReason::LineSearchFailed;
            break;
        }
        if grad_norm <= cfg.grad_tol {
            st.report.stop = StopReason::GradientTolerance;
            break;
        }
        if no_progress(f_old, st.f, cfg.rel_tol) {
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

    /// Tight tolerances so that the position, not the cost change, decides convergence.
    fn tight(max_iterations: usize) -> OptimizerConfig {
        OptimizerConfig {
            max_iterations,
            grad_tol: 1e-10,
            rel_tol: 0.0,
            lbfgs_history: 10,
            ..OptimizerConfig::default()
        }
    }

    fn run<O: Objective<f64>>(cfg: &OptimizerConfig, obj: &mut O, x: &mut [f64]) -> OptimReport {
        lbfgs(cfg, obj, x, &mut |_| {}).unwrap()
    }

    #[test]
    fn rosenbrock_2d_converges() {
        let mut x = vec![-1.2, 1.0];
        let rep = run(&tight(500), &mut Rosenbrock::new(2), &mut x);
        // The minimum of Rosenbrock's function is (1, 1) with J = 0.
        assert!(max_abs_diff(&x, &[1.0, 1.0]) < 1e-5, "{x:?} {rep:?}");
        // J ≈ ½eᵀHe with ‖e‖ < 1e-5 and ‖H‖ ≈ 1002 at (1, 1) allows J up to ~1e-7; runs reach
        // ~1e-20 here, so 1e-10 is a loose check that this is a real minimum.
        assert!(rep.final_cost < 1e-10);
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
        let rep = run(&tight(500), &mut obj, &mut x);
        assert!(max_abs_diff(&x, &[1.0; 10]) < 1e-5, "{x:?} {rep:?}");
        assert_eq!(rep.evaluations, obj.calls, "evaluations are counted");
    }

    #[test]
    fn quadratic_reaches_solution() {
        let mut q = Quadratic::new(20, 100.0);
        let mut x = vec![0.0; 20];
        let rep = run(&tight(500), &mut q, &mut x);
        assert!(max_abs_diff(&x, &q.solution) < 1e-6, "{rep:?}");
    }

    #[test]
    fn quadratic_f32_converges() {
        let mut q = Quadratic::new(20, 100.0);
        let mut x = vec![0.0f32; 20];
        let cfg = OptimizerConfig {
            grad_tol: 1e-4,
            ..tight(500)
        };
        let rep = lbfgs(&cfg, &mut q, &mut x, &mut |_| {}).unwrap();
        let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
        // 1e-3 is the brief's f32 target: with ~7 significant digits ∇J is resolved to ~1e-5,
        // i.e. the position to about 1e-5·‖A⁻¹‖ = 1e-5 (smallest eigenvalue 1).
        assert!(max_abs_diff(&x64, &q.solution) < 1e-3, "{rep:?}");
    }

    #[test]
    fn line_search_satisfies_strong_wolfe() {
        let params = WolfeParams::default();
        // From (-1.2, 1) along −∇J on Rosenbrock, from steps too short (1e-6), moderate
        // (1e-3) and too long (1) so that extrapolation and zoom are both exercised.
        for t_init in [1e-6, 1e-3, 1.0] {
            let mut obj = Rosenbrock::new(2);
            let x = [-1.2f64, 1.0];
            let mut g = [0.0; 2];
            let f0 = obj.cost_grad(&x, &mut g);
            let d = [-g[0], -g[1]];
            let gtd0 = dot_f64(&g, &d);
            let mut ws = LineSearchWork::new(2);
            let ls = wolfe_line_search(&mut obj, &x, f0, gtd0, &d, t_init, &params, &mut ws);
            assert!(ls.wolfe && ls.t > 0.0, "{ls:?}");
            // Re-evaluate independently and check both conditions explicitly.
            let xt = [x[0] + ls.t * d[0], x[1] + ls.t * d[1]];
            let mut gt = [0.0; 2];
            let ft = obj.cost_grad(&xt, &mut gt);
            assert_eq!(ft, ls.f);
            assert_eq!(gt, ws.grad());
            assert!(ft <= f0 + params.c1 * ls.t * gtd0, "sufficient decrease");
            assert!(
                dot_f64(&gt, &d).abs() <= params.c2 * gtd0.abs(),
                "curvature"
            );
            assert!(ls.evals <= params.max_evals);
        }
    }

    /// n deterministic values in [−0.504, 0.504], a different sequence for each `seed`.
    fn wave(n: usize, seed: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (((i * 7919 + seed * 104_729) % 1009) as f32 - 504.0) * 1e-3)
            .collect()
    }

    /// A full history of `m` curvature pairs of length `n`.
    fn history(n: usize, m: usize) -> History<f32> {
        let mut hist = History::new(m);
        for k in 0..m {
            let (mut s, mut y) = (wave(n, 2 * k), wave(n, 2 * k + 1));
            // y = s + a perturbation keeps sᵀy > 0, so every pair is stored.
            y.iter_mut()
                .zip(&s)
                .for_each(|(yi, &si)| *yi = si + 0.1 * *yi);
            let (sy, yy) = (dot_f64(&s, &y), dot_f64(&y, &y));
            hist.push(&mut s, &mut y, sy, yy);
        }
        assert_eq!(hist.pairs.len(), m);
        hist
    }

    #[test]
    fn fused_two_loop_recursion_matches_the_reference_bit_for_bit() {
        // n spans several reduction chunks plus a tail; 4 pairs, f32 as in training.
        let n = 3 * CHUNK + 13;
        let hist = history(n, 4);
        let g = wave(n, 99);
        let mut d_ref = vec![0.0f32; n];
        let gtd_ref = hist.clone().direction_reference(&g, &mut d_ref);
        let on = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut d = vec![0.0f32; n];
            let gtd = pool.install(|| hist.clone().direction(&g, &mut d));
            (gtd, d)
        };
        for threads in [1, 2, 3] {
            let (gtd, d) = on(threads);
            assert_eq!(gtd.to_bits(), gtd_ref.to_bits(), "{threads} threads");
            assert!(d
                .iter()
                .zip(&d_ref)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    /// Times the fused recursion against the reference on the office auto-encoder's size
    /// (n = 1.5 M, m = 10): `cargo test --release two_loop_timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn two_loop_timing() {
        let n = 1_502_800;
        let mut hist = history(n, 10);
        let (g, mut d) = (wave(n, 99), vec![0.0f32; n]);
        let (mut fused, mut reference) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let t = std::time::Instant::now();
            std::hint::black_box(hist.direction_reference(&g, &mut d));
            reference.push(t.elapsed().as_secs_f64() * 1e3);
            let t = std::time::Instant::now();
            std::hint::black_box(hist.direction(&g, &mut d));
            fused.push(t.elapsed().as_secs_f64() * 1e3);
        }
        for v in [&mut fused, &mut reference] {
            v.sort_by(f64::total_cmp);
        }
        println!(
            "two-loop recursion, n = {n}, m = 10: reference min {:.1} / median {:.1} ms, \
             fused min {:.1} / median {:.1} ms",
            reference[0], reference[15], fused[0], fused[15]
        );
    }

    #[test]
    fn max_iterations_is_respected() {
        let mut x = vec![-1.2, 1.0];
        let mut seen = Vec::new();
        let rep = lbfgs(&tight(7), &mut Rosenbrock::new(2), &mut x, &mut |p| {
            seen.push(p.iteration)
        })
        .unwrap();
        assert_eq!(rep.iterations, 7);
        assert_eq!(rep.stop, StopReason::MaxIterations);
        assert_eq!(seen, (1..=7).collect::<Vec<_>>());
        assert_eq!(rep.history.len(), 7);
    }

    #[test]
    fn gradient_tolerance_stops_early() {
        // A well-conditioned quadratic (cond 2) is solved to ‖∇J‖∞ ≤ 1e-5 in a few steps: on a
        // quadratic with exact line searches L-BFGS matches CG, which needs ≤ n = 5; 20 is slack
        // for the inexact (Wolfe) searches.
        let mut q = Quadratic::new(5, 2.0);
        let mut x = vec![0.0; 5];
        let rep = run(&OptimizerConfig::default(), &mut q, &mut x);
        assert_eq!(rep.stop, StopReason::GradientTolerance);
        assert!(rep.iterations < 20, "{rep:?}");
    }

    /// Rosenbrock that returns NaN from the `nan_after`-th call on.
    struct NanAfter {
        inner: Rosenbrock,
        nan_after: usize,
    }

    impl Objective<f64> for NanAfter {
        fn num_params(&self) -> usize {
            2
        }
        fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
            let f = self.inner.cost_grad(x, g);
            if self.inner.calls > self.nan_after {
                g.fill(f64::NAN);
                return f64::NAN;
            }
            f
        }
    }

    #[test]
    fn nan_objective_returns_non_finite_and_keeps_finite_theta() {
        let mut obj = NanAfter {
            inner: Rosenbrock::new(2),
            nan_after: 6,
        };
        let mut x = vec![-1.2, 1.0];
        let err = lbfgs(&tight(100), &mut obj, &mut x, &mut |_| {}).unwrap_err();
        assert!(matches!(err, Error::NonFinite { iteration, .. } if iteration >= 1));
        assert!(x.iter().all(|v| v.is_finite()));
        // θ is a point that was evaluated (finitely) and accepted: its cost is below
        // J(θ₀) = J(-1.2, 1) = 100·0.44² + 2.2² = 24.2.
        let mut g = [0.0; 2];
        assert!(Rosenbrock::new(2).cost_grad(&x, &mut g) < 24.2);

        let mut obj = NanAfter {
            inner: Rosenbrock::new(2),
            nan_after: 0,
        };
        let mut x = vec![-1.2, 1.0];
        let err = lbfgs(&tight(100), &mut obj, &mut x, &mut |_| {}).unwrap_err();
        assert!(matches!(err, Error::NonFinite { iteration: 0, .. }));
        assert_eq!(x, vec![-1.2, 1.0]);
    }

    #[test]
    fn nan_region_is_shrunk_away_from() {
        // J is NaN for θ₀ > 2; the first steps from (-1.2, 1) overshoot there and must shrink.
        struct Fenced(Rosenbrock);
        impl Objective<f64> for Fenced {
            fn num_params(&self) -> usize {
                2
            }
            fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
                let f = self.0.cost_grad(x, g);
                if x[0] > 2.0 {
                    f64::NAN
                } else {
                    f
                }
            }
        }
        let mut x = vec![-1.2, 1.0];
        run(&tight(500), &mut Fenced(Rosenbrock::new(2)), &mut x);
        assert!(max_abs_diff(&x, &[1.0, 1.0]) < 1e-5, "{x:?}");
    }
}
