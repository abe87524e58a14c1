//! Calibrated class probabilities by per-class temperature scaling ("vector scaling": C. Guo,
//! G. Pleiss, Y. Sun, K. Q. Weinberger, *On Calibration of Modern Neural Networks*, ICML 2017,
//! section 4.2; J. Platt, *Probabilistic Outputs for Support Vector Machines*, 1999, fits the
//! same kind of map for one class), fitted on examples the network was not trained on.
//!
//! The softmax head gives logits `z = W·a + b` (a: the last hidden features). Calibration
//! replaces them by `z'_c = e^{t_c}·z_c + β_c` (`1 / e^{t_c}` is class c's temperature, kept
//! positive so that each class' ranking of the blocks is unchanged) and fits `t, β` by
//! minimizing the mean negative log-likelihood of the calibration examples,
//!
//! `J(t, β) = −(1/N) Σ_n log softmax(z'_n)_{y_n} + (λ/2)(‖t‖² + ‖β‖²)`,
//!
//! with `∂J/∂t_c = (1/N) Σ_n δ_nc·e^{t_c}·z_nc + λ t_c`, `∂J/∂β_c = (1/N) Σ_n δ_nc + λ β_c`,
//! `δ_n = softmax(z'_n) − onehot(y_n)`. The map is folded into the head
//! (`W_c ← e^{t_c}·W_c`, `b_c ← e^{t_c}·b_c + β_c`), so a calibrated network is an ordinary
//! network: every search, bench and saved model uses the calibrated probabilities, and one
//! threshold means about the same precision for every class (on examples like the
//! calibration ones).

use crate::error::{Error, Result};
use crate::network::objective::Objective;
use crate::network::softmax::Softmax;
use crate::network::stack::StackedNetwork;
use crate::optim::{lbfgs, OptimizerConfig};
use ndarray::{Array2, ArrayView2};
use serde::Serialize;

/// The fitted map and how well it fits.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// `e^{t_c}`, the factor of each class' logit (1 / its temperature).
    pub scale: Vec<f64>,
    /// `β_c`, the bias added to each class' logit.
    pub bias: Vec<f64>,
    /// Examples it was fitted on.
    pub examples: usize,
    /// Mean negative log-likelihood of those examples before and after.
    pub nll_before: f64,
    pub nll_after: f64,
    /// Expected calibration error (15 equal-width bins of the top probability) before and
    /// after, on the same examples.
    pub ece_before: f64,
    pub ece_after: f64,
}

/// `J(t, β)` of the [module docs](self) over fixed logits.
pub struct VectorScaling<'a> {
    /// (N, C)
    logits: ArrayView2<'a, f64>,
    labels: &'a [usize],
    /// λ
    l2: f64,
}

impl<'a> VectorScaling<'a> {
    pub fn new(logits: ArrayView2<'a, f64>, labels: &'a [usize], l2: f64) -> Result<Self> {
        if logits.nrows() != labels.len() || logits.nrows() == 0 {
            return Err(Error::Shape(format!(
                "calibration: {} rows of logits, {} labels (at least one needed)",
                logits.nrows(),
                labels.len()
            )));
        }
        if let Some(&l) = labels.iter().find(|&&l| l >= logits.ncols()) {
            return Err(Error::Shape(format!(
                "calibration: label {l} of {} classes",
                logits.ncols()
            )));
        }
        Ok(Self { logits, labels, l2 })
    }

    fn classes(&self) -> usize {
        self.logits.ncols()
    }
}

impl Objective<f64> for VectorScaling<'_> {
    fn num_params(&self) -> usize {
        2 * self.classes()
    }

    fn cost_grad(&mut self, theta: &[f64], grad: &mut [f64]) -> f64 {
        let c = self.classes();
        let (t, beta) = theta.split_at(c);
        let scale: Vec<f64> = t.iter().map(|v| v.exp()).collect();
        grad.iter_mut().for_each(|g| *g = 0.0);
        let n = self.labels.len() as f64;
        let mut cost = 0.0;
        let mut z = vec![0.0; c];
        for (row, &y) in self.logits.rows().into_iter().zip(self.labels) {
            for k in 0..c {
                z[k] = scale[k] * row[k] + beta[k];
            }
            let max = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = z.iter().map(|v| (v - max).exp()).sum();
            cost -= z[y] - max - sum.ln();
            for k in 0..c {
                let delta = (z[k] - max).exp() / sum - f64::from(u8::from(k == y));
                grad[k] += delta * scale[k] * row[k] / n;
                grad[c + k] += delta / n;
            }
        }
        let norm: f64 = theta.iter().map(|v| v * v).sum();
        for (g, v) in grad.iter_mut().zip(theta) {
            *g += self.l2 * v;
        }
        cost / n + 0.5 * self.l2 * norm
    }
}

/// The head's logits `W·a + b` for the network's inputs `x`.  (N, C)
pub fn logits(network: &StackedNetwork<f32>, x: ArrayView2<f32>) -> Array2<f64> {
    let a = network.features(x); // (N, h_L)
    let head = &network.softmax;
    let mut z = a.dot(&head.w.t()); // (N, C)
    z += &head.b;
    z.mapv(f64::from)
}

/// Fits the map on `(x, labels)` (network inputs the network was not trained on) with
/// weight λ = `l2` and folds it into `network`'s head.
pub fn calibrate(
    network: &mut StackedNetwork<f32>,
    x: ArrayView2<f32>,
    labels: &[usize],
    l2: f64,
    optimizer: &OptimizerConfig,
) -> Result<Calibration> {
    let z = logits(network, x);
    let mut objective = VectorScaling::new(z.view(), labels, l2)?;
    let c = z.ncols();
    let mut theta = vec![0.0f64; 2 * c];
    lbfgs(optimizer, &mut objective, &mut theta, &mut |_| {})?;
    let scale: Vec<f64> = theta[..c].iter().map(|v| v.exp()).collect();
    let bias = theta[c..].to_vec();
    let before = (mean_nll(z.view(), labels), ece(z.view(), labels));
    fold_into_head(&mut network.softmax, &scale, &bias);
    let after_z = logits(network, x);
    Ok(Calibration {
        scale,
        bias,
        examples: labels.len(),
        nll_before: before.0,
        nll_after: mean_nll(after_z.view(), labels),
        ece_before: before.1,
        ece_after: ece(after_z.view(), labels),
    })
}

/// `W_c ← scale_c·W_c`, `b_c ← scale_c·b_c + bias_c`.
pub fn fold_into_head(head: &mut Softmax<f32>, scale: &[f64], bias: &[f64]) {
    for (c, mut w) in head.w.rows_mut().into_iter().enumerate() {
        w.mapv_inplace(|v| (f64::from(v) * scale[c]) as f32);
        head.b[c] = (f64::from(head.b[c]) * scale[c] + bias[c]) as f32;
    }
}

/// Softmax probabilities of rows of logits.  (N, C)
fn probabilities(z: ArrayView2<f64>) -> Array2<f64> {
    let mut p = z.to_owned();
    for mut row in p.rows_mut() {
        let max = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        row.mapv_inplace(|v| (v - max).exp());
        let sum = row.sum();
        row /= sum;
    }
    p
}

/// −(1/N) Σ log p_{y_n}.
pub fn mean_nll(z: ArrayView2<f64>, labels: &[usize]) -> f64 {
    let p = probabilities(z);
    let total: f64 = (p.rows().into_iter().zip(labels))
        .map(|(r, &y)| -r[y].max(1e-300).ln())
        .sum();
    total / labels.len().max(1) as f64
}

/// Expected calibration error: Σ_bins (n_b / N)·|accuracy_b − mean top probability_b| over 15
/// equal-width bins of the top probability (Guo et al., eq. 3).
pub fn ece(z: ArrayView2<f64>, labels: &[usize]) -> f64 {
    const BINS: usize = 15;
    let p = probabilities(z);
    let (mut count, mut correct, mut confidence) = ([0usize; BINS], [0.0; BINS], [0.0; BINS]);
    for (r, &y) in p.rows().into_iter().zip(labels) {
        let (best, top) =
            r.iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |a, (i, &v)| if v > a.1 { (i, v) } else { a },
            );
        let bin = ((top * BINS as f64) as usize).min(BINS - 1);
        count[bin] += 1;
        correct[bin] += f64::from(u8::from(best == y));
        confidence[bin] += top;
    }
    let n = labels.len().max(1) as f64;
    (0..BINS)
        .filter(|&b| count[b] > 0)
        .map(|b| (correct[b] - confidence[b]).abs() / n)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::gradcheck::check_gradient;
    use ndarray::{Array1, Array2};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_gradient_matches_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let z = Array2::from_shape_fn((30, 4), |_| rng.random_range(-3.0..3.0));
        let labels: Vec<usize> = (0..30).map(|i| i % 4).collect();
        let mut o = VectorScaling::new(z.view(), &labels, 0.1).unwrap();
        let theta: Vec<f64> = (0..8).map(|_| rng.random_range(-0.5..0.5)).collect();
        let check = check_gradient(&mut o, &theta, 1e-5);
        assert!(check.relative_error < 1e-7, "{check:?}");
    }

    #[test]
    fn over_confident_logits_are_cooled_and_the_ranking_kept() {
        // Two classes; the true class has logit margin m ~ U(-1, 3) scaled 5×, so the
        // network is over-confident: the map must shrink the scale (temperature > 1).
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 2000;
        let (mut z, mut labels) = (Array2::zeros((n, 2)), vec![]);
        for i in 0..n {
            let y = i % 2;
            let m: f64 = rng.random_range(-1.0..3.0);
            z[[i, y]] = 5.0 * m;
            labels.push(y);
        }
        let head_w = Array2::from_shape_vec((2, 2), vec![1.0f32, 0.0, 0.0, 1.0]).unwrap();
        let head = Softmax {
            w: head_w,
            b: Array1::zeros(2),
        };
        let mut net = StackedNetwork::new(vec![], head).unwrap();
        let x = z.mapv(|v| v as f32);
        let cfg = OptimizerConfig {
            max_iterations: 100,
            ..OptimizerConfig::default()
        };
        let before = net.predict(x.view());
        let c = calibrate(&mut net, x.view(), &labels, 1e-4, &cfg).unwrap();
        assert!(c.scale.iter().all(|&s| s < 0.9), "{c:?}");
        assert!(
            c.nll_after < c.nll_before && c.ece_after < c.ece_before,
            "{c:?}"
        );
        // Positive scales and small biases: the classes' rankings of the rows are kept.
        let p = net.predict_proba(x.view());
        let z_after = logits(&net, x.view());
        for i in 1..n {
            let d0 = (z[[i, 0]] - z[[i - 1, 0]]) * (z_after[[i, 0]] - z_after[[i - 1, 0]]);
            assert!(d0 >= -1e-9);
        }
        assert!(p.iter().all(|v| v.is_finite()));
        assert_eq!(before.len(), n);
        // Bad input is an error, not a panic.
        assert!(VectorScaling::new(z.view(), &labels[..3], 0.0).is_err());
    }
}
