//! The softmax head (UFLDL's `softmaxCost`, MATLAB's `trainSoftmaxLayer`).
//!
//! For N feature rows aᵢ (size d) and labels yᵢ ∈ 0..k:
//!
//! ```text
//! Z = A Wᵀ + b                     (N, k)   W: (k, d)
//! pᵢ = softmax(zᵢ),  log pᵢc = zᵢc − mᵢ − log Σ_c' exp(zᵢc' − mᵢ),  mᵢ = max_c zᵢc
//! J = −(1/N) Σᵢ log pᵢ,yᵢ + (λ/2)‖W‖²
//! ∂J/∂Z = (P − Y)/N,  ∂J/∂W = (P − Y)ᵀA/N + λW,  ∂J/∂b = Σᵢ (pᵢ − yᵢ)/N
//! ```
//!
//! Subtracting the row maximum (log-sum-exp) keeps exp from overflowing. The bias is not
//! decayed. θ = [W, b].
//!
//! The same linear head can instead be trained as one-vs-all L2-SVMs (the squared hinge loss;
//! Coates, Lee & Ng 2011 train their classifier so), with tᵢc = +1 for c = yᵢ, −1 otherwise:
//!
//! ```text
//! J = (1/N) Σᵢ Σ_c max(0, 1 − tᵢc zᵢc)² + (λ/2)‖W‖²,   ∂J/∂zᵢc = −2 tᵢc max(0, 1 − tᵢc zᵢc)/N
//! ```
//!
//! The class predicted is argmax_c zᵢc either way, so the head is kept and used as a
//! [`Softmax`] (its "probabilities" are then the softmax of SVM scores, uncalibrated).

use crate::error::{Error, Result};
use crate::kernels::linalg::{column_sums, ensure_shape, gather_rows, gemm};
use crate::kernels::real::Real;
use crate::network::activation::Transfer;
use crate::network::autoencoder::affine_transfer;
use crate::network::objective::{BatchObjective, Objective};
use crate::network::params::{sum_squares, Layout};
use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand::Rng;
use rayon::prelude::*;

/// A softmax classifier: class probabilities from features.
#[derive(Clone, Debug, PartialEq)]
pub struct Softmax<F: Real> {
    /// Weights W, (classes, features).
    pub w: Array2<F>,
    /// Bias b, (classes).
    pub b: Array1<F>,
}

/// θ = [W, b] for d features and k classes.
pub fn softmax_layout(features: usize, classes: usize) -> Layout {
    let mut l = Layout::new();
    l.push("w", classes, features);
    l.push("b", 1, classes);
    l
}

impl<F: Real> Softmax<F> {
    /// Small random weights (UFLDL: 0.005·N(0,1); here uniform ±0.005·√3, same variance), bias 0.
    pub fn init(features: usize, classes: usize, rng: &mut impl Rng) -> Self {
        let r = 0.005 * 3f64.sqrt();
        Self {
            w: Array2::from_shape_simple_fn((classes, features), || {
                F::lit(rng.random_range(-r..r))
            }),
            b: Array1::zeros(classes),
        }
    }
    /// Number of classes k.
    pub fn num_classes(&self) -> usize {
        self.w.nrows()
    }
    /// Number of input features d.
    pub fn num_features(&self) -> usize {
        self.w.ncols()
    }
    /// θ = [W, b].
    pub fn to_theta(&self) -> Vec<F> {
        self.w.iter().chain(self.b.iter()).copied().collect()
    }
    /// Rebuilds the head from θ.
    pub fn from_theta(theta: &[F], features: usize, classes: usize) -> Self {
        let v = softmax_layout(features, classes).split(theta);
        Self {
            w: v[0].to_owned(),
            b: v[1].row(0).to_owned(),
        }
    }
    /// Class probabilities P, (N, k).
    pub fn probabilities(&self, a: ArrayView2<F>) -> Array2<F> {
        let mut z = affine_transfer(a, self.w.view(), self.b.view(), Transfer::Purelin);
        softmax_rows(&mut z);
        z
    }
}

/// Replaces each row z by softmax(z) = exp(z − max z) / Σ exp(z − max z); returns nothing.
pub fn softmax_rows<F: Real>(z: &mut Array2<F>) {
    z.axis_iter_mut(Axis(0))
        .into_par_iter()
        .for_each(|mut row| {
            let m = row.fold(F::neg_infinity(), |m, &v| m.max(v));
            row.mapv_inplace(|v| (v - m).exp());
            let s = row.sum();
            row.mapv_inplace(|v| v / s);
        });
}

/// Turns Z (in place) into ∂J/∂Z = (P − Y)/N and returns −Σᵢ log pᵢ,yᵢ in f64.
pub fn cross_entropy_delta<F: Real>(z: &mut Array2<F>, labels: &[usize]) -> f64 {
    let inv_n = F::lit(1.0 / z.nrows() as f64);
    z.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(labels.par_iter())
        .map(|(mut row, &y)| {
            let m = row.fold(F::neg_infinity(), |m, &v| m.max(v));
            let log_sum = row
                .iter()
                .map(|&v| (v - m).as_f64().exp())
                .sum::<f64>()
                .ln();
            let nll = log_sum - (row[y] - m).as_f64();
            let log_sum_f = F::lit(log_sum);
            row.mapv_inplace(|v| (v - m - log_sum_f).exp() * inv_n);
            row[y] -= inv_n;
            nll
        })
        .collect::<Vec<f64>>()
        .into_iter()
        .sum()
}

/// The loss a linear head is trained with (see the module header).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadLoss {
    /// The softmax's cross-entropy (UFLDL's `softmaxCost`).
    #[default]
    CrossEntropy,
    /// One-vs-all squared hinge (L2-SVM).
    SquaredHinge,
}

impl HeadLoss {
    /// The default (for `skip_serializing_if`).
    pub fn is_cross_entropy(&self) -> bool {
        *self == HeadLoss::CrossEntropy
    }
}

/// Turns Z (in place) into ∂J/∂Z of the squared hinge and returns N times its mean loss,
/// Σᵢ Σ_c max(0, 1 − tᵢc zᵢc)², in f64.
pub fn squared_hinge_delta<F: Real>(z: &mut Array2<F>, labels: &[usize]) -> f64 {
    let inv_n = 1.0 / z.nrows() as f64;
    z.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(labels.par_iter())
        .map(|(mut row, &y)| {
            let mut loss = 0.0f64;
            for (c, v) in row.iter_mut().enumerate() {
                let t = if c == y { 1.0 } else { -1.0 };
                let margin = (1.0 - t * v.as_f64()).max(0.0);
                loss += margin * margin;
                *v = F::lit(-2.0 * t * margin * inv_n);
            }
            loss
        })
        .collect::<Vec<f64>>()
        .into_iter()
        .sum()
}

/// The softmax cost on fixed features, as an [`Objective`].
pub struct SoftmaxObjective<'a, F: Real> {
    features: ArrayView2<'a, F>,
    labels: &'a [usize],
    weight_decay: f64,
    loss: HeadLoss,
    layout: Layout,
    z: Array2<F>,
    batch: (Array2<F>, Vec<usize>),
}

impl<'a, F: Real> SoftmaxObjective<'a, F> {
    /// J on `features` (N, d) with `labels` in 0..classes and weight decay λ ≥ 0.
    pub fn new(
        features: ArrayView2<'a, F>,
        labels: &'a [usize],
        classes: usize,
        weight_decay: f64,
    ) -> Result<Self> {
        check_labels(features.nrows(), labels, classes)?;
        if !(weight_decay.is_finite() && weight_decay >= 0.0) {
            return Err(Error::InvalidParameter(format!(
                "softmax weight decay must be finite and ≥ 0, got {weight_decay}"
            )));
        }
        Ok(Self {
            layout: softmax_layout(features.ncols(), classes),
            features,
            labels,
            weight_decay,
            loss: HeadLoss::CrossEntropy,
            z: Array2::zeros((0, 0)),
            batch: (Array2::zeros((0, 0)), Vec::new()),
        })
    }

    /// The same head trained with `loss` instead of the cross-entropy.
    pub fn with_loss(mut self, loss: HeadLoss) -> Self {
        self.loss = loss;
        self
    }
}

/// Labels must be as many as the rows, and each below `classes`.
pub fn check_labels(rows: usize, labels: &[usize], classes: usize) -> Result<()> {
    if labels.len() != rows || rows == 0 {
        return Err(Error::Shape(format!(
            "{} labels for {rows} examples",
            labels.len()
        )));
    }
    match labels.iter().find(|&&y| y >= classes) {
        Some(y) => Err(Error::Shape(format!(
            "label {y} is out of range for {classes} classes"
        ))),
        None => Ok(()),
    }
}

#[allow(clippy::too_many_arguments)]
fn softmax_cost_grad<F: Real>(
    a: ArrayView2<F>,
    labels: &[usize],
    (lambda, loss): (f64, HeadLoss),
    layout: &Layout,
    z: &mut Array2<F>,
    theta: &[F],
    grad: &mut [F],
) -> F {
    let th = layout.split(theta);
    let (w, b) = (th[0], th[1].row(0));
    ensure_shape(z, (a.nrows(), w.nrows()));
    // Z = A Wᵀ + b   (N, k)
    gemm(F::one(), a, w.t(), F::zero(), &mut z.view_mut());
    z.axis_iter_mut(Axis(0)).for_each(|mut row| row += &b);
    let nll = match loss {
        HeadLoss::CrossEntropy => cross_entropy_delta(z, labels),
        HeadLoss::SquaredHinge => squared_hinge_delta(z, labels),
    };
    let cost = nll / a.nrows() as f64 + 0.5 * lambda * sum_squares(&th, &[0]);
    let mut g = layout.split_mut(grad);
    // ∂J/∂W = δᵀA + λW   (k, d);  ∂J/∂b = Σᵢ δᵢ
    g[0].assign(&w);
    gemm(F::one(), z.t(), a, F::lit(lambda), &mut g[0]);
    g[1].row_mut(0).assign(&column_sums(z.view()));
    F::lit(cost)
}

impl<F: Real> Objective<F> for SoftmaxObjective<'_, F> {
    fn num_params(&self) -> usize {
        self.layout.len()
    }
    fn cost_grad(&mut self, theta: &[F], grad: &mut [F]) -> F {
        softmax_cost_grad(
            self.features,
            self.labels,
            (self.weight_decay, self.loss),
            &self.layout,
            &mut self.z,
            theta,
            grad,
        )
    }
}

impl<F: Real> BatchObjective<F> for SoftmaxObjective<'_, F> {
    fn num_examples(&self) -> usize {
        self.features.nrows()
    }
    fn cost_grad_batch(&mut self, theta: &[F], grad: &mut [F], rows: &[usize]) -> F {
        let (mut bx, mut by) = std::mem::take(&mut self.batch);
        gather_rows(self.features, rows, &mut bx);
        by.clear();
        by.extend(rows.iter().map(|&r| self.labels[r]));
        let j = softmax_cost_grad(
            bx.view(),
            &by,
            (self.weight_decay, self.loss),
            &self.layout,
            &mut self.z,
            theta,
            grad,
        );
        self.batch = (bx, by);
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::gradcheck::check_gradient;
    use ndarray::array;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gradient_check_with_and_without_decay() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let a = Array2::from_shape_simple_fn((12, 6), || rng.random_range(0.0..1.0));
        let labels: Vec<usize> = (0..12).map(|i| i % 4).collect();
        let mut theta = Softmax::<f64>::init(6, 4, &mut rng).to_theta();
        theta
            .iter_mut()
            .for_each(|t| *t += rng.random_range(-0.5..0.5));
        for lambda in [0.0, 1e-2] {
            let mut obj = SoftmaxObjective::new(a.view(), &labels, 4, lambda).unwrap();
            let e = check_gradient(&mut obj, &theta, 1e-5).relative_error;
            assert!(e < 1e-6, "λ = {lambda}: {e}");
        }
    }

    #[test]
    fn squared_hinge_gradient_check_with_and_without_decay() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let a = Array2::from_shape_simple_fn((12, 6), || rng.random_range(-1.0..1.0));
        let labels: Vec<usize> = (0..12).map(|i| i % 4).collect();
        // Weights large enough that some margins are met (terms at 0) and others not.
        let theta: Vec<f64> = (0..softmax_layout(6, 4).len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        for lambda in [0.0, 1e-2] {
            let mut obj = SoftmaxObjective::new(a.view(), &labels, 4, lambda)
                .unwrap()
                .with_loss(HeadLoss::SquaredHinge);
            let e = check_gradient(&mut obj, &theta, 1e-5).relative_error;
            assert!(e < 1e-6, "λ = {lambda}: {e}");
        }
        // W = 0, b = 0: every margin is 1, so J = k (one unit loss per class).
        let zero = vec![0.0; theta.len()];
        let mut g = vec![0.0; theta.len()];
        let mut obj = SoftmaxObjective::new(a.view(), &labels, 4, 0.0)
            .unwrap()
            .with_loss(HeadLoss::SquaredHinge);
        assert!((obj.cost_grad(&zero, &mut g) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn cost_of_uniform_prediction_is_log_k() {
        // W = 0, b = 0 ⇒ pᵢc = 1/k ⇒ J = log k (here k = 3).
        let a = array![[1.0f64, 2.0], [3.0, 4.0]];
        let labels = [0, 2];
        let theta = vec![0.0; softmax_layout(2, 3).len()];
        let mut g = vec![0.0; theta.len()];
        let j = SoftmaxObjective::new(a.view(), &labels, 3, 0.0)
            .unwrap()
            .cost_grad(&theta, &mut g);
        assert!((j - 3f64.ln()).abs() < 1e-15);
    }

    #[test]
    fn huge_logits_stay_finite() {
        // Without log-sum-exp, exp(1000) overflows to inf and J becomes NaN.
        let a = array![[1000.0f32]];
        let head = Softmax {
            w: array![[1.0f32], [-1.0]],
            b: array![0.0f32, 0.0],
        };
        let p = head.probabilities(a.view());
        assert_eq!(p[[0, 0]], 1.0);
        let labels = [1];
        let mut g = vec![0.0f32; 4];
        let j = SoftmaxObjective::new(a.view(), &labels, 2, 0.0)
            .unwrap()
            .cost_grad(&head.to_theta(), &mut g);
        // −log p₁ = 2000 (the logit gap).
        assert!((j - 2000.0).abs() < 1e-2 && g.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn labels_are_validated() {
        let a = array![[1.0f64], [2.0]];
        assert!(SoftmaxObjective::new(a.view(), &[0], 2, 0.0).is_err());
        assert!(SoftmaxObjective::new(a.view(), &[0, 2], 2, 0.0).is_err());
    }
}
