//! One-vs-all L2-loss linear SVMs solved by dual coordinate descent (Hsieh, Chang, Lin,
//! Keerthi & Sundararajan, "A Dual Coordinate Descent Method for Large-scale Linear SVM",
//! ICML 2008, Algorithm 1 with the L2 loss; liblinear's `-s 1` solver, without shrinking).
//!
//! The head's squared-hinge cost ([`super::softmax`]), class by class, with the bias as one
//! more feature x̄ = [x, 1] decayed with the weights (liblinear's `-B 1`), tᵢ = ±1:
//!
//! ```text
//! J_c(w̄) = (1/N) Σᵢ max(0, 1 − tᵢ w̄·x̄ᵢ)² + (λ/2)‖w̄‖²  =  λ·P(w̄),
//! P(w̄)   = ½‖w̄‖² + C Σᵢ max(0, 1 − tᵢ w̄·x̄ᵢ)²,            C = 1/(λN)
//! D(α)   = ½‖Σᵢ αᵢ tᵢ x̄ᵢ‖² + Σᵢ αᵢ²/(4C) − Σᵢ αᵢ,  α ≥ 0;  w̄(α) = Σᵢ αᵢ tᵢ x̄ᵢ,
//! ```
//!
//! and min P = −min D. One coordinate step on αᵢ, with Q̄ᵢᵢ = ‖x̄ᵢ‖² + 1/(2C):
//!
//! ```text
//! G = tᵢ w̄·x̄ᵢ − 1 + αᵢ/(2C);   PG = min(G, 0) if αᵢ = 0, else G
//! αᵢ ← max(αᵢ − G/Q̄ᵢᵢ, 0);     w̄ ← w̄ + Δαᵢ tᵢ x̄ᵢ
//! ```
//!
//! Each epoch visits the examples in a fresh permutation drawn from the RNG passed in, the
//! same for every class; a class stops once an epoch's max |PG| is at most `grad_tol`, or
//! once the epoch lowered D by at most `rel_tol`·max(1, |D|) (what [`DualCdStop`] says).
//! Each pass reads an example once for a block of classes (one dot product and one update
//! per class), the blocks run in parallel, and every class' arithmetic is its own, in the
//! permutation's order: the bits do not depend on the thread count. w̄ and α are kept in
//! f64 (the features may be f32).

use crate::error::{Error, Result};
use crate::kernels::dispatch::KernelPath;
use crate::kernels::real::Real;
use crate::network::objective::{BatchObjective, Objective};
use crate::network::softmax::check_labels;
use ndarray::{Array1, Array2, ArrayView2};
use rand::seq::SliceRandom;
use rand::Rng;
use rayon::prelude::*;

/// The primal P(w̄)·λ = J_c of one class (the module header), θ = [w (d), b], on f64
/// features: what the dual solver minimizes, for gradient checks and direct solves.
pub struct SvmPrimal<'a> {
    /// (N, d)
    pub features: ArrayView2<'a, f64>,
    /// tᵢ = ±1.
    pub targets: &'a [f64],
    /// λ.
    pub weight_decay: f64,
    /// The loss term alone (λ = 0 also drops the L2 term: for checks term by term).
    pub with_loss: bool,
}

impl Objective<f64> for SvmPrimal<'_> {
    fn num_params(&self) -> usize {
        self.features.ncols() + 1
    }
    fn cost_grad(&mut self, theta: &[f64], grad: &mut [f64]) -> f64 {
        let all: Vec<usize> = (0..self.features.nrows()).collect();
        self.cost_grad_batch(theta, grad, &all)
    }
}

impl BatchObjective<f64> for SvmPrimal<'_> {
    fn num_examples(&self) -> usize {
        self.features.nrows()
    }
    fn cost_grad_batch(&mut self, theta: &[f64], grad: &mut [f64], rows: &[usize]) -> f64 {
        let (d, n) = (self.features.ncols(), rows.len() as f64);
        let (w, b) = (&theta[..d], theta[d]);
        // ∂/∂θ of (λ/2)‖θ‖² is λθ.
        let mut cost = 0.5 * self.weight_decay * theta.iter().map(|v| v * v).sum::<f64>();
        grad.iter_mut()
            .zip(theta)
            .for_each(|(g, t)| *g = self.weight_decay * t);
        if !self.with_loss {
            return cost;
        }
        // (1/N) Σ ξᵢ², ξᵢ = max(0, 1 − tᵢ(w·xᵢ + b));  ∂/∂θ = −(2/N) Σ ξᵢ tᵢ x̄ᵢ.
        for &i in rows {
            let (x, t) = (self.features.row(i), self.targets[i]);
            let z = x.iter().zip(w).map(|(a, b)| a * b).sum::<f64>() + b;
            let xi = (1.0 - t * z).max(0.0);
            cost += xi * xi / n;
            let s = -2.0 * xi * t / n;
            grad[..d].iter_mut().zip(x).for_each(|(g, a)| *g += s * a);
            grad[d] += s;
        }
        cost
    }
}

/// What [`dual_cd`] solved: every class' w̄ and α, and how it went.
#[derive(Clone, Debug, PartialEq)]
pub struct DualCdSolution {
    /// Row c: w̄_c = [w_c, b_c].  (classes, d + 1)
    pub w: Array2<f64>,
    /// Row c: α of class c.  (classes, N)
    pub alpha: Array2<f64>,
    /// The epochs each class ran.
    pub epochs: Vec<usize>,
    /// After each epoch: Σ_c λ·(−D_c(α_c)), a lower bound of min Σ_c J_c that rises to it.
    pub dual_bound: Vec<f64>,
    /// After each epoch: the largest max |PG| of the classes still running.
    pub max_projected_gradient: Vec<f64>,
}

/// When [`dual_cd`] stops: after `max_epochs` epochs, or, class by class, once an epoch's
/// max |PG| ≤ `grad_tol` (liblinear's ε, 0.1 there, on the range of PG) or its decrease of
/// D ≤ `rel_tol`·max(1, |D|).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DualCdStop {
    pub max_epochs: usize,
    pub grad_tol: f64,
    pub rel_tol: f64,
}

/// The state of one class.
struct ClassState {
    target_class: usize,
    w: Vec<f64>,
    alpha: Vec<f64>,
    running: bool,
    epochs: usize,
    max_pg: f64,
    /// D(α) after the last epoch.
    dual: f64,
}

/// Solves the one-vs-all L2-SVMs of `labels` (classes 0..`classes`) on `features` (N, d)
/// with weight decay λ > 0, until `stop`. `each_epoch(epoch, bound, max |PG|)` returns
/// `false` to stop (an interrupt).
pub fn dual_cd<F: Real>(
    features: ArrayView2<F>,
    labels: &[usize],
    classes: usize,
    weight_decay: f64,
    stop: DualCdStop,
    rng: &mut impl Rng,
    each_epoch: &mut dyn FnMut(usize, f64, f64) -> bool,
) -> Result<DualCdSolution> {
    check_labels(features.nrows(), labels, classes)?;
    if !(weight_decay.is_finite() && weight_decay > 0.0) {
        return Err(Error::InvalidParameter(format!(
            "the dual solver needs a softmax weight decay λ > 0, got {weight_decay}"
        )));
    }
    if !features.is_standard_layout() {
        return Err(Error::Shape("dual_cd needs row-major features".into()));
    }
    let (n, d) = features.dim();
    let c = 1.0 / (weight_decay * n as f64);
    let diag = 1.0 / (2.0 * c);
    // Q̄ᵢᵢ = ‖xᵢ‖² + 1 (the bias feature) + 1/(2C)
    let q: Vec<f64> = features
        .rows()
        .into_iter()
        .map(|x| {
            let x = x.as_slice().expect("row-major");
            x.iter().map(|v| v.as_f64() * v.as_f64()).sum::<f64>() + 1.0 + diag
        })
        .collect();
    let mut states: Vec<ClassState> = (0..classes)
        .map(|k| ClassState {
            target_class: k,
            w: vec![0.0; d + 1],
            alpha: vec![0.0; n],
            running: true,
            epochs: 0,
            max_pg: 0.0,
            dual: 0.0,
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    let block = classes.div_ceil(rayon::current_num_threads().max(1)).max(1);
    let (mut bound, mut max_pgs) = (Vec::new(), Vec::new());
    for epoch in 1..=stop.max_epochs {
        order.shuffle(rng);
        states.par_chunks_mut(block).for_each(|chunk| {
            for s in chunk.iter_mut().filter(|s| s.running) {
                s.max_pg = 0.0;
            }
            for &i in &order {
                let x = features.row(i);
                let x = x.as_slice().expect("row-major");
                for s in chunk.iter_mut().filter(|s| s.running) {
                    let t = if labels[i] == s.target_class {
                        1.0
                    } else {
                        -1.0
                    };
                    let (w, bias) = s.w.split_at_mut(d);
                    let a = s.alpha[i];
                    let g = t * (dot_mixed(x, w) + bias[0]) - 1.0 + a * diag;
                    let pg = if a == 0.0 { g.min(0.0) } else { g };
                    s.max_pg = s.max_pg.max(pg.abs());
                    if pg != 0.0 {
                        let new = (a - g / q[i]).max(0.0);
                        let step = (new - a) * t;
                        s.alpha[i] = new;
                        axpy_mixed(w, step, x);
                        bias[0] += step;
                    }
                }
            }
            for s in chunk.iter_mut().filter(|s| s.running) {
                let dual = dual_objective(&s.w, &s.alpha, c);
                let decrease = s.dual - dual;
                s.epochs = epoch;
                s.running = s.max_pg > stop.grad_tol
                    && (epoch == 1 || decrease > stop.rel_tol * dual.abs().max(1.0));
                s.dual = dual;
            }
        });
        let b: f64 = states.iter().map(|s| -weight_decay * s.dual).sum();
        let pg = states
            .iter()
            .filter(|s| s.epochs == epoch)
            .map(|s| s.max_pg)
            .fold(0.0, f64::max);
        bound.push(b);
        max_pgs.push(pg);
        if !each_epoch(epoch, b, pg) || states.iter().all(|s| !s.running) {
            break;
        }
    }
    let mut w = Array2::zeros((classes, d + 1));
    let mut alpha = Array2::zeros((classes, n));
    for (k, s) in states.iter().enumerate() {
        w.row_mut(k).assign(&Array1::from(s.w.clone()));
        alpha.row_mut(k).assign(&Array1::from(s.alpha.clone()));
    }
    Ok(DualCdSolution {
        w,
        alpha,
        epochs: states.iter().map(|s| s.epochs).collect(),
        dual_bound: bound,
        max_projected_gradient: max_pgs,
    })
}

/// D(α) = ½‖w̄‖² + Σ αᵢ²/(4C) − Σ αᵢ, with w̄ = w̄(α) as the solver keeps it.
pub fn dual_objective(w: &[f64], alpha: &[f64], c: f64) -> f64 {
    0.5 * w.iter().map(|v| v * v).sum::<f64>()
        + alpha.iter().map(|a| a * a).sum::<f64>() / (4.0 * c)
        - alpha.iter().sum::<f64>()
}

/// Σ xᵢ·wᵢ in f64 (x in F), in 8 interleaved lanes combined pairwise, on the selected kernel
/// path (the same operations on each, so the same bits).
fn dot_mixed<F: Real>(x: &[F], w: &[f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    match crate::kernels::dispatch::selected() {
        // SAFETY: the selected path is one the CPU runs.
        KernelPath::Avx512 | KernelPath::Avx2 => return unsafe { dot_mixed_avx2(x, w) },
        KernelPath::Scalar => {}
    }
    dot_mixed_lanes(x, w)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dot_mixed_avx2<F: Real>(x: &[F], w: &[f64]) -> f64 {
    dot_mixed_lanes(x, w)
}

#[inline(always)]
fn dot_mixed_lanes<F: Real>(x: &[F], w: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (xa, wa) = (x.chunks_exact(8), w.chunks_exact(8));
    let tail: f64 = xa
        .remainder()
        .iter()
        .zip(wa.remainder())
        .map(|(a, b)| a.as_f64() * b)
        .sum();
    for (a, b) in xa.zip(wa) {
        for l in 0..8 {
            acc[l] += a[l].as_f64() * b[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

/// w ← w + s·x (x in F), element by element (no reduction: the same bits on every path).
fn axpy_mixed<F: Real>(w: &mut [f64], s: f64, x: &[F]) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::dispatch::selected() != KernelPath::Scalar {
        // SAFETY: the selected path is one the CPU runs (AVX2 or wider).
        return unsafe { axpy_mixed_avx2(w, s, x) };
    }
    axpy_mixed_plain(w, s, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn axpy_mixed_avx2<F: Real>(w: &mut [f64], s: f64, x: &[F]) {
    axpy_mixed_plain(w, s, x)
}

#[inline(always)]
fn axpy_mixed_plain<F: Real>(w: &mut [f64], s: f64, x: &[F]) {
    w.iter_mut().zip(x).for_each(|(w, &x)| *w += s * x.as_f64());
}
