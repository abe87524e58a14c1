//! Adam (Kingma & Ba, "Adam: A method for stochastic optimization", ICLR 2015, Algorithm 1)
//! on shuffled mini-batches.
//!
//! Each epoch draws a permutation of the N examples with the caller's RNG (Fisher–Yates) and
//! walks it in mini-batches of `batch_size` (the last one may be shorter). For the mini-batch
//! gradient gₜ, t = 1, 2, … counted over the whole run:
//!
//! ```text
//! mₜ = β₁mₜ₋₁ + (1 − β₁)gₜ          vₜ = β₂vₜ₋₁ + (1 − β₂)gₜ²
//! m̂ₜ = mₜ/(1 − β₁ᵗ)                 v̂ₜ = vₜ/(1 − β₂ᵗ)          (bias correction)
//! θₜ = θₜ₋₁ − α m̂ₜ/(√v̂ₜ + ε)
//! ```
//!
//! `initial_cost` and `final_cost` are full-batch J (two extra evaluations per run, so that
//! reports compare with the full-batch optimizers); the history and the monitor get each
//! epoch's mean mini-batch cost. The stopping rules apply to epoch means: the mean of the
//! mini-batch ‖g‖∞ against `grad_tol`, the change of the mean cost against `rel_tol`.

use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::common::{
    check_resume, check_setup, finite_eval, inf_norm, no_progress, non_finite, start, to_json,
};
use super::config::{AdamConfig, OptimReport, OptimizerConfig, Progress, StopReason};
use crate::error::{Error, Result};
use crate::kernels::real::Real;
use crate::network::objective::BatchObjective;

/// Moment estimates and step counter of one run.
#[derive(Clone, Debug, PartialEq)]
struct Moments<F> {
    m: Vec<F>,
    v: Vec<F>,
    t: u64,
}

impl<F: Real> Moments<F> {
    /// One Adam update of θ with the gradient g.
    fn step(&mut self, c: &AdamConfig, theta: &mut [F], g: &[F]) {
        self.t += 1;
        let t = self.t as f64;
        let (b1, b2) = (F::lit(c.beta1), F::lit(c.beta2));
        let (one_b1, one_b2) = (F::lit(1.0 - c.beta1), F::lit(1.0 - c.beta2));
        // Bias corrections in f64: β₂ᵗ is close to 1 for many steps and needs the precision.
        let inv_bc1 = F::lit(1.0 / (1.0 - c.beta1.powf(t)));
        let inv_bc2 = F::lit(1.0 / (1.0 - c.beta2.powf(t)));
        let (lr, eps) = (F::lit(c.learning_rate), F::lit(c.epsilon));
        for (((th, m), v), &gi) in theta.iter_mut().zip(&mut self.m).zip(&mut self.v).zip(g) {
            *m = b1 * *m + one_b1 * gi;
            *v = b2 * *v + one_b2 * gi * gi;
            let m_hat = *m * inv_bc1;
            let v_hat = *v * inv_bc2;
            *th -= lr * m_hat / (v_hat.sqrt() + eps);
        }
    }
}

/// Everything Adam carries between epochs (see [`super::state`]); the shuffling RNG is the
/// caller's and travels separately.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState<F> {
    report: OptimReport,
    moments: Moments<F>,
    /// The last θ whose evaluation was finite (restored on a non-finite mini-batch).
    last_good: Vec<F>,
    /// The permutation of the examples; each epoch shuffles the previous one.
    order: Vec<usize>,
    /// Mean mini-batch cost of the previous epoch (NaN before the first).
    prev_mean: f64,
}

/// The JSON scalars of an [`AdamState`]; the arrays are `m`, `v` and `last_good`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct AdamScalars {
    report: OptimReport,
    /// Steps taken t.
    t: u64,
    order: Vec<usize>,
    /// `None` before the first epoch (JSON has no NaN).
    prev_mean: Option<f64>,
}

impl<F: Real> AdamState<F> {
    /// The report so far.
    pub fn report(&self) -> &OptimReport {
        &self.report
    }

    pub(super) fn parts(&self) -> (serde_json::Value, Vec<(String, &[F])>) {
        let scalars = AdamScalars {
            report: self.report.clone(),
            t: self.moments.t,
            order: self.order.clone(),
            prev_mean: (!self.prev_mean.is_nan()).then_some(self.prev_mean),
        };
        let arrays = vec![
            ("m".to_string(), &self.moments.m[..]),
            ("v".to_string(), &self.moments.v[..]),
            ("last_good".to_string(), &self.last_good[..]),
        ];
        (to_json(&scalars), arrays)
    }

    pub(super) fn from_parts(
        sc: AdamScalars,
        array: &mut dyn FnMut(&str) -> Result<Vec<F>>,
    ) -> Result<Self> {
        Ok(AdamState {
            report: sc.report,
            moments: Moments {
                m: array("m")?,
                v: array("v")?,
                t: sc.t,
            },
            last_good: array("last_good")?,
            order: sc.order,
            prev_mean: sc.prev_mean.unwrap_or(f64::NAN),
        })
    }

    /// Checks a resumed state against the run: sizes, and `order` a permutation of 0..N.
    fn check(&self, cfg: &OptimizerConfig, n: usize, n_examples: usize) -> Result<()> {
        let lengths = [
            ("m", self.moments.m.len()),
            ("v", self.moments.v.len()),
            ("last_good", self.last_good.len()),
        ];
        check_resume(
            "Adam",
            n,
            &lengths,
            self.report.iterations,
            cfg.max_iterations,
        )?;
        let mut seen = vec![false; n_examples];
        for &i in &self.order {
            if i >= n_examples || std::mem::replace(&mut seen[i], true) {
                return Err(Error::Shape(format!(
                    "Adam state: the example order is not a permutation of 0..{n_examples}"
                )));
            }
        }
        if self.order.len() != n_examples {
            return Err(Error::Shape(format!(
                "Adam state orders {} examples but the objective has {n_examples}",
                self.order.len()
            )));
        }
        Ok(())
    }
}

/// Minimizes `obj` from `theta` (updated in place) by Adam; `cfg.max_iterations` epochs.
///
/// A non-finite mini-batch cost or gradient restores θ to the last point whose evaluation was
/// finite and returns [`Error::NonFinite`] with the epoch number.
pub fn adam<F, O, R>(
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
    adam_resumable(cfg, obj, theta, rng, None, monitor, &mut |_, _, _| Ok(()))
}

/// Where [`adam_resumable`] hands θ and its state (and the RNG) after every iteration that does not stop
/// the run.
pub type AdamHook<'a, F, R> = &'a mut dyn FnMut(&[F], &AdamState<F>, &R) -> Result<()>;

/// [`adam`] that starts from `resume` (exported after some epoch, with `theta` and `rng` as
/// they were then) when given, and hands θ, its state and the RNG to `snapshot` after every
/// epoch that does not stop the run; an error from `snapshot` ends the run with that error.
pub fn adam_resumable<F, O, R>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    rng: &mut R,
    resume: Option<AdamState<F>>,
    monitor: &mut dyn FnMut(&Progress),
    snapshot: AdamHook<'_, F, R>,
) -> Result<OptimReport>
where
    F: Real,
    O: BatchObjective<F> + ?Sized,
    R: rand::Rng + ?Sized,
{
    let n_examples = obj.num_examples();
    if n_examples == 0 {
        return Err(Error::InvalidParameter(
            "adam needs at least one example".to_string(),
        ));
    }
    let n = theta.len();
    let (mut g, mut st) = match resume {
        Some(st) => {
            check_setup(cfg, obj, theta)?;
            st.check(cfg, n, n_examples)?;
            (vec![F::zero(); n], st)
        }
        None => {
            let (g, report) = start(cfg, obj, theta)?;
            let st = AdamState {
                report,
                moments: Moments {
                    m: vec![F::zero(); n],
                    v: vec![F::zero(); n],
                    t: 0,
                },
                last_good: theta.to_vec(),
                order: (0..n_examples).collect(),
                prev_mean: f64::NAN,
            };
            (g, st)
        }
    };

    for epoch in st.report.iterations + 1..=cfg.max_iterations {
        st.order.shuffle(rng);
        let (mut cost_sum, mut gnorm_sum, mut batches) = (0.0, 0.0, 0usize);
        for rows in st.order.chunks(cfg.adam.batch_size) {
            let c = obj.cost_grad_batch(theta, &mut g, rows).as_f64();
            st.report.evaluations += 1;
            if !finite_eval(c, &g) {
                theta.copy_from_slice(&st.last_good);
                return Err(non_finite(epoch));
            }
            st.last_good.copy_from_slice(theta);
            st.moments.step(&cfg.adam, theta, &g);
            cost_sum += c;
            gnorm_sum += inf_norm(&g);
            batches += 1;
        }
        let mean = cost_sum / batches as f64;
        let grad_norm = gnorm_sum / batches as f64;
        st.report.iterations = epoch;
        st.report.history.push(mean);
        monitor(&Progress {
            iteration: epoch,
            max_iterations: cfg.max_iterations,
            evaluations: st.report.evaluations,
            cost: mean,
            grad_norm,
        });
        if grad_norm <= cfg.grad_tol {
            st.report.stop = StopReason::GradientTolerance;
            break;
        }
        if no_progress(st.prev_mean, mean, cfg.rel_tol) {
            st.report.stop = StopReason::NoProgress;
            break;
        }
        st.prev_mean = mean;
        snapshot(theta, &st, rng)?;
    }

    let mut report = st.report;
    report.final_cost = obj.cost_grad(theta, &mut g).as_f64();
    report.evaluations += 1;
    if !finite_eval(report.final_cost, &g) {
        theta.copy_from_slice(&st.last_good);
        return Err(non_finite(report.iterations));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::super::testfns::{max_abs_diff, Rosenbrock};
    use super::*;
    use crate::network::objective::Objective;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Least squares J(θ) = (1/2|rows|) Σ_{i∈rows} (aᵢᵀθ − bᵢ)², a mean over examples (rows
    /// of A), with b = A·θ* for a known θ*, so the minimum is θ* with J = 0.
    struct LeastSquares {
        a: Vec<f64>,
        b: Vec<f64>,
        d: usize,
        theta_star: Vec<f64>,
    }

    impl LeastSquares {
        fn new(rows: usize, d: usize) -> Self {
            // Features uniform in [-1, 1) from a fixed seed: well conditioned, reproducible.
            let mut rng = ChaCha8Rng::seed_from_u64(12345);
            let a: Vec<f64> = (0..rows * d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let theta_star: Vec<f64> = (0..d).map(|j| 0.5 - (j as f64) / d as f64).collect();
            let b = (0..rows)
                .map(|i| (0..d).map(|j| a[i * d + j] * theta_star[j]).sum())
                .collect();
            LeastSquares {
                a,
                b,
                d,
                theta_star,
            }
        }
    }

    impl Objective<f64> for LeastSquares {
        fn num_params(&self) -> usize {
            self.d
        }
        fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
            let all: Vec<usize> = (0..self.b.len()).collect();
            self.cost_grad_batch(x, g, &all)
        }
    }

    impl BatchObjective<f64> for LeastSquares {
        fn num_examples(&self) -> usize {
            self.b.len()
        }
        fn cost_grad_batch(&mut self, x: &[f64], g: &mut [f64], rows: &[usize]) -> f64 {
            g.fill(0.0);
            let d = self.d;
            let mut f = 0.0;
            for &i in rows {
                let row = &self.a[i * d..(i + 1) * d];
                let r: f64 = row.iter().zip(x).map(|(a, x)| a * x).sum::<f64>() - self.b[i];
                f += 0.5 * r * r;
                for (gj, aj) in g.iter_mut().zip(row) {
                    *gj += r * aj;
                }
            }
            let inv = 1.0 / rows.len() as f64;
            g.iter_mut().for_each(|v| *v *= inv);
            f * inv
        }
    }

    fn cfg(epochs: usize, lr: f64, batch_size: usize) -> OptimizerConfig {
        OptimizerConfig {
            kind: super::super::config::OptimizerKind::Adam,
            max_iterations: epochs,
            grad_tol: 0.0,
            rel_tol: 0.0,
            adam: AdamConfig {
                learning_rate: lr,
                batch_size,
                ..AdamConfig::default()
            },
            ..OptimizerConfig::default()
        }
    }

    #[test]
    fn rosenbrock_cost_drops_100x() {
        // One "example" per epoch: 3000 full-gradient Adam steps with α = 0.02.
        let mut x = vec![-1.2, 1.0];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let rep = adam(
            &cfg(3000, 0.02, 1),
            &mut Rosenbrock::new(2),
            &mut x,
            &mut rng,
            &mut |_| {},
        )
        .unwrap();
        // The 100× reduction is the brief's criterion (Adam does not converge precisely).
        assert!(
            rep.final_cost * 100.0 < rep.initial_cost,
            "{x:?} {}",
            rep.final_cost
        );
        assert_eq!(
            (rep.iterations, rep.stop),
            (3000, StopReason::MaxIterations)
        );
    }

    #[test]
    fn least_squares_minibatches_get_close() {
        let mut ls = LeastSquares::new(200, 5);
        let mut x = vec![0.0; 5];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut epochs = 0;
        let rep = adam(&cfg(300, 0.01, 16), &mut ls, &mut x, &mut rng, &mut |_| {
            epochs += 1
        })
        .unwrap();
        // b = Aθ* exactly, so Adam may settle on bit-identical epoch means (NoProgress with
        // rel_tol = 0) before the 300-epoch limit.
        assert_eq!(rep.iterations, epochs);
        // 13 batches (12 of 16, one of 8) per epoch, plus the two full-batch evaluations.
        assert_eq!(rep.evaluations, rep.iterations * 13 + 2);
        // Tolerances chosen for this test: "close" = 1e-2 in θ and 1e-4 of the initial cost.
        assert!(max_abs_diff(&x, &ls.theta_star) < 1e-2, "{x:?}");
        assert!(rep.final_cost < 1e-4 * rep.initial_cost);
    }

    #[test]
    fn same_seed_is_bit_identical() {
        let run = |seed| {
            let mut ls = LeastSquares::new(50, 4);
            let mut x = vec![0.1; 4];
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            adam(&cfg(20, 0.01, 8), &mut ls, &mut x, &mut rng, &mut |_| {}).unwrap();
            x
        };
        let (a, b) = (run(42), run(42));
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert_ne!(a, run(43), "a different seed shuffles differently");
    }

    #[test]
    fn nan_batch_restores_last_finite_theta() {
        struct NanAfter(LeastSquares, usize);
        impl Objective<f64> for NanAfter {
            fn num_params(&self) -> usize {
                self.0.d
            }
            fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
                self.0.cost_grad(x, g)
            }
        }
        impl BatchObjective<f64> for NanAfter {
            fn num_examples(&self) -> usize {
                self.0.b.len()
            }
            fn cost_grad_batch(&mut self, x: &[f64], g: &mut [f64], rows: &[usize]) -> f64 {
                self.1 -= 1;
                if self.1 == 0 {
                    return f64::NAN;
                }
                self.0.cost_grad_batch(x, g, rows)
            }
        }
        // 40 rows in batches of 10 = 4 batches per epoch; the 10th batch (epoch 3) is NaN.
        let mut obj = NanAfter(LeastSquares::new(40, 3), 10);
        let mut x = vec![0.0; 3];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let err = adam(&cfg(10, 0.01, 10), &mut obj, &mut x, &mut rng, &mut |_| {}).unwrap_err();
        assert!(matches!(err, Error::NonFinite { iteration: 3, .. }));
        assert!(x.iter().all(|v| v.is_finite()));
    }
}
