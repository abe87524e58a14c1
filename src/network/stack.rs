//! The stacked network: encoders of sparse auto-encoders under a softmax head (MATLAB's
//! `stack`), and the fine-tuning cost that back-propagates the softmax loss through every
//! encoder (UFLDL's `stackedAECost`).
//!
//! With encoders (W⁽ˡ⁾, b⁽ˡ⁾), l = 1..L, and a softmax head (W, b):
//!
//! ```text
//! a⁽⁰⁾ = X,  a⁽ˡ⁾ = σ(a⁽ˡ⁻¹⁾ W⁽ˡ⁾ᵀ + b⁽ˡ⁾)            (N, hₗ)
//! J = −(1/N) Σᵢ log softmax(a⁽ᴸ⁾ᵢ Wᵀ + b)_yᵢ + (λ/2)(‖W‖² + Σₗ ‖W⁽ˡ⁾‖²)
//! δ⁽ᴸ⁺¹⁾ = (P − Y)/N;  δ⁽ᴸ⁾ = δ⁽ᴸ⁺¹⁾W ⊙ a⁽ᴸ⁾(1 − a⁽ᴸ⁾);  δ⁽ˡ⁾ = δ⁽ˡ⁺¹⁾W⁽ˡ⁺¹⁾ ⊙ a⁽ˡ⁾(1 − a⁽ˡ⁾)
//! ∂J/∂W⁽ˡ⁾ = δ⁽ˡ⁾ᵀ a⁽ˡ⁻¹⁾ + λW⁽ˡ⁾,  ∂J/∂b⁽ˡ⁾ = Σᵢ δ⁽ˡ⁾ᵢ
//! ```
//!
//! One λ decays every weight matrix during fine-tuning (UFLDL decays only the softmax weights;
//! set the encoders' part to zero with `encoder_weight_decay = 0`). Biases are not decayed.
//! θ = [W⁽¹⁾, b⁽¹⁾, …, W⁽ᴸ⁾, b⁽ᴸ⁾, W, b]. The decoders of the auto-encoders are kept in the
//! network (for reconstruction and figures) but take no part in fine-tuning.
//!
//! The matrix products of J and ∇J run in the objective's
//! [`crate::kernels::precision::Precision`] (`f32` by default); the rest stays f32.

use crate::error::{Error, Result};
use crate::kernels::linalg::{column_sums, ensure_shape, gather_rows, gemm_at};
use crate::kernels::precision::Precision;
use crate::kernels::real::Real;
use crate::network::activation::bias_transfer;
use crate::network::activation::Transfer;
use crate::network::autoencoder::{affine_transfer, SparseAutoencoder};
use crate::network::objective::{BatchObjective, Objective};
use crate::network::params::{sum_squares, Layout};
use crate::network::softmax::{check_labels, cross_entropy_delta, Softmax};
use ndarray::{Array2, ArrayView2, Axis, Zip};
use rayon::prelude::*;

/// Encoders + softmax head.
#[derive(Clone, Debug, PartialEq)]
pub struct StackedNetwork<F: Real> {
    /// The auto-encoders, input side first (their decoders are kept but unused by `predict`).
    pub autoencoders: Vec<SparseAutoencoder<F>>,
    /// The classifier on the last features.
    pub softmax: Softmax<F>,
}

impl<F: Real> StackedNetwork<F> {
    /// Checks that consecutive layer sizes agree.
    pub fn new(autoencoders: Vec<SparseAutoencoder<F>>, softmax: Softmax<F>) -> Result<Self> {
        let mut width = match autoencoders.first() {
            Some(ae) => ae.visible_size(),
            None => softmax.num_features(),
        };
        for (l, ae) in autoencoders.iter().enumerate() {
            if ae.visible_size() != width {
                return Err(Error::Shape(format!(
                    "auto-encoder {} expects {} inputs, the layer below gives {width}",
                    l + 1,
                    ae.visible_size()
                )));
            }
            width = ae.hidden_size();
        }
        if softmax.num_features() != width {
            return Err(Error::Shape(format!(
                "softmax expects {} features, the last encoder gives {width}",
                softmax.num_features()
            )));
        }
        Ok(Self {
            autoencoders,
            softmax,
        })
    }
    /// Input size v.
    pub fn input_size(&self) -> usize {
        self.autoencoders
            .first()
            .map_or(self.softmax.num_features(), |ae| ae.visible_size())
    }
    /// Number of classes k.
    pub fn num_classes(&self) -> usize {
        self.softmax.num_classes()
    }
    /// Layer sizes [v, h₁, …, h_L, k].
    pub fn layer_sizes(&self) -> Vec<usize> {
        let mut s = vec![self.input_size()];
        s.extend(self.autoencoders.iter().map(|ae| ae.hidden_size()));
        s.push(self.num_classes());
        s
    }
    /// The last hidden features a⁽ᴸ⁾, (N, h_L).
    pub fn features(&self, x: ArrayView2<F>) -> Array2<F> {
        let Some((first, rest)) = self.autoencoders.split_first() else {
            return x.to_owned();
        };
        let mut a = first.encode(x);
        for ae in rest {
            a = ae.encode(a.view());
        }
        a
    }
    /// Class probabilities, (N, k).
    pub fn predict_proba(&self, x: ArrayView2<F>) -> Array2<F> {
        self.softmax.probabilities(self.features(x).view())
    }
    /// The most probable class of each row (lowest index on ties).
    pub fn predict(&self, x: ArrayView2<F>) -> Vec<usize> {
        argmax_rows(self.predict_proba(x).view())
    }
    /// The fine-tuning layout (encoders then softmax).
    pub fn finetune_layout(&self) -> Layout {
        finetune_layout(&self.layer_sizes())
    }
    /// θ for fine-tuning: [W⁽¹⁾, b⁽¹⁾, …, W, b].
    pub fn to_finetune_theta(&self) -> Vec<F> {
        let mut t = Vec::with_capacity(self.finetune_layout().len());
        for ae in &self.autoencoders {
            t.extend(ae.w1.iter().chain(ae.b1.iter()).copied());
        }
        t.extend(self.softmax.to_theta());
        t
    }
    /// Writes fine-tuned θ back into the encoders and the head (decoders untouched).
    pub fn set_finetune_theta(&mut self, theta: &[F]) {
        let layout = self.finetune_layout();
        let v = layout.split(theta);
        for (l, ae) in self.autoencoders.iter_mut().enumerate() {
            ae.w1.assign(&v[2 * l]);
            ae.b1.assign(&v[2 * l + 1].row(0));
        }
        let l = self.autoencoders.len();
        self.softmax.w.assign(&v[2 * l]);
        self.softmax.b.assign(&v[2 * l + 1].row(0));
    }
}

/// Index of the largest entry of each row (first on ties).
pub fn argmax_rows<F: Real>(p: ArrayView2<F>) -> Vec<usize> {
    p.axis_iter(Axis(0))
        .map(|row| {
            row.iter()
                .enumerate()
                .fold((0, F::neg_infinity()), |(bi, bv), (i, &v)| {
                    if v > bv {
                        (i, v)
                    } else {
                        (bi, bv)
                    }
                })
                .0
        })
        .collect()
}

/// θ layout for sizes [v, h₁, …, h_L, k].
pub fn finetune_layout(sizes: &[usize]) -> Layout {
    let mut l = Layout::new();
    for (i, pair) in sizes.windows(2).enumerate() {
        let is_head = i + 2 == sizes.len();
        let name = if is_head {
            "softmax".to_string()
        } else {
            format!("encoder{}", i + 1)
        };
        l.push(format!("{name}.w"), pair[1], pair[0]);
        l.push(format!("{name}.b"), 1, pair[1]);
    }
    l
}

/// Weight decay of fine-tuning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FinetuneDecay {
    /// λ on the softmax weights.
    pub softmax: f64,
    /// λ on the encoder weights.
    pub encoders: f64,
}

/// The fine-tuning cost of a stack on labelled data, as an [`Objective`].
pub struct FinetuneObjective<'a, F: Real> {
    x: ArrayView2<'a, F>,
    labels: &'a [usize],
    sizes: Vec<usize>,
    decay: FinetuneDecay,
    layout: Layout,
    acts: Vec<Array2<F>>,   // a⁽¹⁾ … a⁽ᴸ⁾, then the logits / δ of the head
    deltas: Vec<Array2<F>>, // δ⁽¹⁾ … δ⁽ᴸ⁾
    batch: (Array2<F>, Vec<usize>),
    precision: Precision,
    /// ∂J/∂X of the last evaluation, when asked for (see [`Self::with_input_delta`]).
    input_delta: Option<Array2<F>>,
}

impl<'a, F: Real> FinetuneObjective<'a, F> {
    /// J for layer sizes [v, h₁, …, k] on `x` (N, v) and `labels`.
    pub fn new(
        x: ArrayView2<'a, F>,
        labels: &'a [usize],
        sizes: &[usize],
        decay: FinetuneDecay,
    ) -> Result<Self> {
        if sizes.len() < 2 || sizes.contains(&0) || sizes[0] != x.ncols() {
            return Err(Error::Shape(format!(
                "layer sizes {sizes:?} do not fit inputs of size {}",
                x.ncols()
            )));
        }
        check_labels(x.nrows(), labels, *sizes.last().unwrap())?;
        for v in [decay.softmax, decay.encoders] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "weight decay must be ≥ 0, got {v}"
                )));
            }
        }
        Ok(Self {
            layout: finetune_layout(sizes),
            x,
            labels,
            sizes: sizes.to_vec(),
            decay,
            acts: Vec::new(),
            deltas: Vec::new(),
            batch: (Array2::zeros((0, 0)), Vec::new()),
            precision: Precision::F32,
            input_delta: None,
        })
    }

    /// The same objective, also computing ∂J/∂X = δ⁽¹⁾ W⁽¹⁾ (N, v) at every evaluation (for
    /// a front end trained through the network: [`crate::network::conv_finetune`]).
    pub fn with_input_delta(mut self) -> Self {
        self.input_delta = Some(Array2::zeros((0, 0)));
        self
    }

    /// ∂J/∂X of the last evaluation (with [`Self::with_input_delta`]).  (N, v)
    pub fn input_delta(&self) -> Option<ArrayView2<'_, F>> {
        self.input_delta.as_ref().map(|d| d.view())
    }

    /// The same objective with its matrix products in `precision` (f32 views only; see
    /// [`gemm_at`]).
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.precision = precision;
        self
    }

    fn run(&mut self, x: ArrayView2<F>, labels: &[usize], theta: &[F], grad: &mut [F]) -> F {
        let (n, depth) = (x.nrows(), self.sizes.len() - 1); // depth = L + 1 affine layers
        let th = self.layout.split(theta);
        self.acts.resize_with(depth, || Array2::zeros((0, 0)));
        self.deltas.resize_with(depth - 1, || Array2::zeros((0, 0)));
        // Forward: acts[l] = σ(acts[l−1] W⁽ˡ⁾ᵀ + b⁽ˡ⁾)   (N, h_l); acts[L] = logits (N, k)
        for l in 0..depth {
            ensure_shape(&mut self.acts[l], (n, self.sizes[l + 1]));
            let (below, here) = self.acts.split_at_mut(l);
            let input = if l == 0 { x } else { below[l - 1].view() };
            gemm_at(
                self.precision,
                F::one(),
                input,
                th[2 * l].t(),
                F::zero(),
                &mut here[0].view_mut(),
            );
            let f = if l + 1 == depth {
                Transfer::Purelin
            } else {
                Transfer::Logsig
            };
            bias_transfer(here[0].view_mut(), th[2 * l + 1].row(0), f);
        }
        let nll = cross_entropy_delta(&mut self.acts[depth - 1], labels); // logits → δ of the head
        let encoders: Vec<usize> = (0..depth - 1).map(|l| 2 * l).collect();
        let cost = nll / n as f64
            + 0.5 * self.decay.softmax * sum_squares(&th, &[2 * (depth - 1)])
            + 0.5 * self.decay.encoders * sum_squares(&th, &encoders);
        self.backward(x, &th, grad);
        F::lit(cost)
    }

    /// Back-propagates the head's δ (in acts[L]) through every layer into `grad`.
    fn backward(&mut self, x: ArrayView2<F>, th: &[ArrayView2<F>], grad: &mut [F]) {
        let depth = self.sizes.len() - 1;
        let mut g = self.layout.split_mut(grad);
        for l in (0..depth).rev() {
            let lambda = F::lit(if l + 1 == depth {
                self.decay.softmax
            } else {
                self.decay.encoders
            });
            let delta = if l + 1 == depth {
                &self.acts[l]
            } else {
                &self.deltas[l]
            };
            let input = if l == 0 { x } else { self.acts[l - 1].view() };
            // ∂J/∂W⁽ˡ⁾ = δᵀ a⁽ˡ⁻¹⁾ + λW⁽ˡ⁾;  ∂J/∂b⁽ˡ⁾ = Σᵢ δᵢ
            g[2 * l].assign(&th[2 * l]);
            gemm_at(
                self.precision,
                F::one(),
                delta.t(),
                input,
                lambda,
                &mut g[2 * l],
            );
            g[2 * l + 1].row_mut(0).assign(&column_sums(delta.view()));
            if l == 0 {
                if let Some(mut dx) = self.input_delta.take() {
                    ensure_shape(&mut dx, x.dim());
                    let p = self.precision;
                    gemm_at(
                        p,
                        F::one(),
                        delta.view(),
                        th[0],
                        F::zero(),
                        &mut dx.view_mut(),
                    );
                    self.input_delta = Some(dx);
                }
            }
            if l > 0 {
                // δ⁽ˡ⁻¹⁾ = δ W⁽ˡ⁾ ⊙ a⁽ˡ⁻¹⁾(1 − a⁽ˡ⁻¹⁾)   (N, h_{l−1})
                let mut below = std::mem::take(&mut self.deltas[l - 1]);
                ensure_shape(&mut below, self.acts[l - 1].dim());
                let delta = if l + 1 == depth {
                    &self.acts[l]
                } else {
                    &self.deltas[l]
                };
                gemm_at(
                    self.precision,
                    F::one(),
                    delta.view(),
                    th[2 * l],
                    F::zero(),
                    &mut below.view_mut(),
                );
                times_sigmoid_derivative(&mut below, self.acts[l - 1].view());
                self.deltas[l - 1] = below;
            }
        }
    }
}

/// d ← d ⊙ a(1 − a).
fn times_sigmoid_derivative<F: Real>(d: &mut Array2<F>, a: ArrayView2<F>) {
    d.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(a.axis_iter(Axis(0)).into_par_iter())
        .for_each(|(mut d, a)| {
            Zip::from(&mut d)
                .and(&a)
                .for_each(|d, &a| *d = *d * a * (F::one() - a))
        });
}

impl<F: Real> Objective<F> for FinetuneObjective<'_, F> {
    fn num_params(&self) -> usize {
        self.layout.len()
    }
    fn cost_grad(&mut self, theta: &[F], grad: &mut [F]) -> F {
        let (x, labels) = (self.x, self.labels);
        self.run(x, labels, theta, grad)
    }
}

impl<F: Real> BatchObjective<F> for FinetuneObjective<'_, F> {
    fn num_examples(&self) -> usize {
        self.x.nrows()
    }
    fn cost_grad_batch(&mut self, theta: &[F], grad: &mut [F], rows: &[usize]) -> F {
        let (mut bx, mut by) = std::mem::take(&mut self.batch);
        gather_rows(self.x, rows, &mut bx);
        by.clear();
        by.extend(rows.iter().map(|&r| self.labels[r]));
        let j = self.run(bx.view(), &by, theta, grad);
        self.batch = (bx, by);
        j
    }
}

/// The softmax probabilities of a network given as a fine-tuning θ (used by tests and tools).
pub fn predict_proba_theta<F: Real>(sizes: &[usize], theta: &[F], x: ArrayView2<F>) -> Array2<F> {
    let th = finetune_layout(sizes).split(theta);
    let depth = sizes.len() - 1;
    let mut a = x.to_owned();
    for l in 0..depth - 1 {
        a = affine_transfer(a.view(), th[2 * l], th[2 * l + 1].row(0), Transfer::Logsig);
    }
    let mut z = affine_transfer(
        a.view(),
        th[2 * (depth - 1)],
        th[2 * depth - 1].row(0),
        Transfer::Purelin,
    );
    crate::network::softmax::softmax_rows(&mut z);
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::gradcheck::check_gradient;
    use crate::network::objective::Objective;
    use crate::network::softmax::SoftmaxObjective;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_net(sizes: &[usize], rng: &mut ChaCha8Rng) -> StackedNetwork<f64> {
        let aes = sizes[..sizes.len() - 1]
            .windows(2)
            .map(|p| SparseAutoencoder::init(p[0], p[1], Transfer::Logsig, rng))
            .collect();
        let mut sm = Softmax::init(sizes[sizes.len() - 2], *sizes.last().unwrap(), rng);
        sm.w.mapv_inplace(|_| rng.random_range(-0.5..0.5));
        StackedNetwork::new(aes, sm).unwrap()
    }

    #[test]
    fn finetune_gradient_check() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let sizes = [7, 5, 4, 3];
        let net = random_net(&sizes, &mut rng);
        let x = Array2::from_shape_simple_fn((9, 7), || rng.random_range(0.0..1.0));
        let labels: Vec<usize> = (0..9).map(|i| i % 3).collect();
        let mut theta = net.to_finetune_theta();
        theta
            .iter_mut()
            .for_each(|t| *t += rng.random_range(-0.1..0.1)); // non-zero biases
        for decay in [
            FinetuneDecay {
                softmax: 0.0,
                encoders: 0.0,
            },
            FinetuneDecay {
                softmax: 1e-2,
                encoders: 3e-3,
            },
        ] {
            let mut obj = FinetuneObjective::new(x.view(), &labels, &sizes, decay).unwrap();
            let e = check_gradient(&mut obj, &theta, 1e-5).relative_error;
            assert!(e < 1e-6, "{decay:?}: {e}");
        }
    }

    #[test]
    fn head_only_stack_equals_softmax_cost() {
        // With no encoders the fine-tuning cost is exactly the softmax cost.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let x = Array2::from_shape_simple_fn((5, 4), || rng.random_range(0.0..1.0));
        let labels = [0, 1, 2, 1, 0];
        let theta: Vec<f64> = (0..15).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut g1, mut g2) = (vec![0.0; 15], vec![0.0; 15]);
        let d = FinetuneDecay {
            softmax: 0.1,
            encoders: 0.0,
        };
        let j1 = FinetuneObjective::new(x.view(), &labels, &[4, 3], d)
            .unwrap()
            .cost_grad(&theta, &mut g1);
        let j2 = SoftmaxObjective::new(x.view(), &labels, 3, 0.1)
            .unwrap()
            .cost_grad(&theta, &mut g2);
        assert!((j1 - j2).abs() < 1e-14);
        assert!(g1.iter().zip(&g2).all(|(a, b)| (a - b).abs() < 1e-14));
    }

    #[test]
    fn theta_round_trip_and_prediction_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let sizes = [6, 4, 3, 2];
        let mut net = random_net(&sizes, &mut rng);
        let x = Array2::from_shape_simple_fn((8, 6), || rng.random_range(0.0..1.0));
        let theta = net.to_finetune_theta();
        let p1 = net.predict_proba(x.view());
        let p2 = predict_proba_theta(&sizes, &theta, x.view());
        assert!(p1.iter().zip(p2.iter()).all(|(a, b)| (a - b).abs() < 1e-14));
        let decoders: Vec<_> = net.autoencoders.iter().map(|a| a.w2.clone()).collect();
        net.set_finetune_theta(&theta.iter().map(|t| t * 2.0).collect::<Vec<_>>());
        assert_eq!(
            net.softmax.w,
            p_scaled(
                &random_net(&sizes, &mut ChaCha8Rng::seed_from_u64(4))
                    .softmax
                    .w
            )
        );
        // Decoders are not part of fine-tuning.
        assert!(net
            .autoencoders
            .iter()
            .zip(&decoders)
            .all(|(a, d)| a.w2 == *d));
    }

    fn p_scaled(w: &Array2<f64>) -> Array2<f64> {
        w * 2.0
    }

    #[test]
    fn mismatched_layers_are_rejected() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let ae = SparseAutoencoder::<f64>::init(5, 3, Transfer::Logsig, &mut rng);
        assert!(StackedNetwork::new(vec![ae], Softmax::init(4, 2, &mut rng)).is_err());
        assert_eq!(
            argmax_rows(ndarray::array![[0.1, 0.7, 0.7], [0.9, 0.0, 0.1]].view()),
            vec![1, 0]
        );
    }
}
