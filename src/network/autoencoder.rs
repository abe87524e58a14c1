//! The sparse auto-encoder (UFLDL's `sparseAutoencoderCost`, MATLAB's `trainAutoencoder`).
//!
//! For N examples xᵢ (rows of X, size v), a hidden layer of h `logsig` units and a decoder
//! f ∈ {`logsig`, `purelin`}:
//!
//! ```text
//! a2 = σ(X W1ᵀ + b1)                     (N, h)    W1: (h, v)
//! x̂  = f(a2 W2ᵀ + b2)                    (N, v)    W2: (v, h)
//! ρ̂ⱼ = (1/N) Σᵢ a2[i, j]
//! J  = (1/N) Σᵢ ½‖x̂ᵢ − xᵢ‖²  +  (λ/2)(‖W1‖² + ‖W2‖²)  +  β Σⱼ KL(ρ ‖ ρ̂ⱼ)
//! KL(ρ ‖ ρ̂) = ρ log(ρ/ρ̂) + (1 − ρ) log((1 − ρ)/(1 − ρ̂))
//! ```
//!
//! Biases are not decayed. θ = [W1, W2, b1, b2] (row-major), as in UFLDL. Initial weights are
//! uniform in ±r, r = √6 / √(v + h + 1), biases 0 (UFLDL's `initializeParameters`).
//!
//! **Relation to MATLAB's `msesparse`.** MATLAB documents its cost as
//! E = (1/N) Σₙ Σₖ (x̂ₖₙ − xₖₙ)² + λ·Ω_weights + β·Ω_sparsity with Ω_weights = ½ Σ w² and
//! Ω_sparsity = Σⱼ KL(ρ ‖ ρ̂ⱼ): the regularizers are the same as here, the error term is
//! twice ours (no ½), so MATLAB's λ and β weigh half as much against the reconstruction as
//! ours do. We keep UFLDL's convention because its gradient checks and published
//! hyper-parameters (ρ = 0.1, λ = 3e-3, β = 3) are the ones users reproduce; `sparsity_target`
//! is MATLAB's `SparsityProportion`, `sparsity_weight` its `SparsityRegularization` and
//! `weight_decay` its `L2WeightRegularization`.
//!
//! The five matrix products of J and ∇J run in the objective's
//! [`crate::kernels::precision::Precision`] (`f32` by default; `bf16` and `bf16x3` on AMX);
//! the element-wise work, the sums and θ stay f32.
//!
//! Reference: A. Ng, *Sparse autoencoder*, CS294A lecture notes (2011), sections 2.2–3.

use crate::error::{Error, Result};
use crate::kernels::linalg::{
    add_column_sums, column_sums, ensure_shape, gather_rows, gemm, gemm_at, CHUNK_ROWS,
};
use crate::kernels::precision::Precision;
use crate::kernels::real::Real;
use crate::network::activation::bias_transfer;
use crate::network::activation::Transfer;
use crate::network::objective::{BatchObjective, Objective};
use crate::network::params::{sum_squares, Layout};
use ndarray::{s, Array1, Array2, ArrayView1, ArrayView2, ArrayViewMut2, Axis, Zip};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of one sparse auto-encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SparseAeParams {
    /// Number of hidden units h.
    pub hidden_size: usize,
    /// ρ, the target mean activation of a hidden unit (MATLAB `SparsityProportion`).
    pub sparsity_target: f64,
    /// β, the weight of the KL sparsity penalty (MATLAB `SparsityRegularization`).
    pub sparsity_weight: f64,
    /// λ, the L2 weight decay (MATLAB `L2WeightRegularization`).
    pub weight_decay: f64,
    /// The decoder's transfer function (MATLAB `DecoderTransferFunction`).
    #[serde(default)]
    pub decoder: Transfer,
}

impl Default for SparseAeParams {
    /// The thesis' setting (section 4.2): h = 300, ρ = 0.25, λ = 0.003, β = 1.
    fn default() -> Self {
        Self {
            hidden_size: 300,
            sparsity_target: 0.25,
            sparsity_weight: 1.0,
            weight_decay: 0.003,
            decoder: Transfer::Logsig,
        }
    }
}

impl SparseAeParams {
    /// Checks ranges once: h > 0, ρ ∈ (0, 1), β ≥ 0, λ ≥ 0, all finite.
    pub fn validate(&self) -> Result<()> {
        if self.hidden_size == 0 {
            return Err(Error::InvalidParameter(
                "hidden size must be at least 1".into(),
            ));
        }
        let rho = self.sparsity_target;
        if !(rho > 0.0 && rho < 1.0) {
            return Err(Error::InvalidParameter(format!(
                "sparsity proportion ρ must lie in (0, 1), got {rho}"
            )));
        }
        for (name, v) in [
            ("sparsity regularization β", self.sparsity_weight),
            ("L2 weight regularization λ", self.weight_decay),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "{name} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// A trained (or initialized) sparse auto-encoder.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseAutoencoder<F: Real> {
    /// Encoder weights W1, (hidden, visible).
    pub w1: Array2<F>,
    /// Encoder bias b1, (hidden).
    pub b1: Array1<F>,
    /// Decoder weights W2, (visible, hidden).
    pub w2: Array2<F>,
    /// Decoder bias b2, (visible).
    pub b2: Array1<F>,
    /// Decoder transfer function.
    pub decoder: Transfer,
}

/// θ = [W1, W2, b1, b2] for v visible and h hidden units.
pub fn ae_layout(visible: usize, hidden: usize) -> Layout {
    let mut l = Layout::new();
    l.push("w1", hidden, visible);
    l.push("w2", visible, hidden);
    l.push("b1", 1, hidden);
    l.push("b2", 1, visible);
    l
}

impl<F: Real> SparseAutoencoder<F> {
    /// UFLDL initialization: W uniform in ±√6/√(v + h + 1), biases 0.
    pub fn init(visible: usize, hidden: usize, decoder: Transfer, rng: &mut impl Rng) -> Self {
        let r = (6.0 / (visible + hidden + 1) as f64).sqrt();
        let mut uniform =
            |shape| Array2::from_shape_simple_fn(shape, || F::lit(rng.random_range(-r..r)));
        let w1 = uniform((hidden, visible));
        let w2 = uniform((visible, hidden));
        Self {
            w1,
            b1: Array1::zeros(hidden),
            w2,
            b2: Array1::zeros(visible),
            decoder,
        }
    }
    /// Number of visible units v.
    pub fn visible_size(&self) -> usize {
        self.w1.ncols()
    }
    /// Number of hidden units h.
    pub fn hidden_size(&self) -> usize {
        self.w1.nrows()
    }
    /// θ = [W1, W2, b1, b2].
    pub fn to_theta(&self) -> Vec<F> {
        let mut t = Vec::with_capacity(ae_layout(self.visible_size(), self.hidden_size()).len());
        for part in [self.w1.view(), self.w2.view()] {
            t.extend(part.iter().copied());
        }
        t.extend(self.b1.iter().copied());
        t.extend(self.b2.iter().copied());
        t
    }
    /// Rebuilds the model from θ (the layout of [`ae_layout`]).
    pub fn from_theta(theta: &[F], visible: usize, hidden: usize, decoder: Transfer) -> Self {
        let v = ae_layout(visible, hidden).split(theta);
        Self {
            w1: v[0].to_owned(),
            w2: v[1].to_owned(),
            b1: v[2].row(0).to_owned(),
            b2: v[3].row(0).to_owned(),
            decoder,
        }
    }
    /// Hidden features a2 = σ(X W1ᵀ + b1), (N, h) — MATLAB's `encode`.
    pub fn encode(&self, x: ArrayView2<F>) -> Array2<F> {
        affine_transfer(x, self.w1.view(), self.b1.view(), Transfer::Logsig)
    }
    /// x̂ = f(H W2ᵀ + b2), (N, v) — MATLAB's `decode`.
    pub fn decode(&self, h: ArrayView2<F>) -> Array2<F> {
        affine_transfer(h, self.w2.view(), self.b2.view(), self.decoder)
    }
    /// decode(encode(X)) — MATLAB's `predict` on an Autoencoder.
    pub fn reconstruct(&self, x: ArrayView2<F>) -> Array2<F> {
        self.decode(self.encode(x).view())
    }
}

/// f(X Wᵀ + b): X (N, in), W (out, in), b (out) → (N, out).
pub fn affine_transfer<F: Real>(
    x: ArrayView2<F>,
    w: ArrayView2<F>,
    b: ArrayView1<F>,
    f: Transfer,
) -> Array2<F> {
    let mut out = Array2::zeros((x.nrows(), w.nrows()));
    gemm(F::one(), x, w.t(), F::zero(), &mut out.view_mut());
    bias_transfer(out.view_mut(), b, f);
    out
}

/// Rows per block of the decoder and the backward pass, whose (N, v) buffers become
/// (`BLOCK_ROWS`, v): 76 MB → 19 MB for the detector's 18.5k × 1024 inputs. A multiple of the
/// GEMM's k block ([`crate::kernels::gemm::KC`]) and of the column sums' chunk, so that the weight
/// gradients and bias sums accumulated block by block add the same partial sums in the same
/// order as one pass over all N rows: the result is bit-identical to unblocked evaluation
/// (in f32, on every GEMM path).
pub const BLOCK_ROWS: usize = 12 * crate::kernels::gemm::KC;
const _: () = assert!(
    BLOCK_ROWS.is_multiple_of(crate::kernels::gemm::KC) && BLOCK_ROWS.is_multiple_of(CHUNK_ROWS)
);

/// The sparse auto-encoder cost J(θ) on a data set, as an [`Objective`].
pub struct SparseAeObjective<'a, F: Real> {
    x: ArrayView2<'a, F>,
    params: SparseAeParams,
    layout: Layout,
    block_rows: usize,
    precision: Precision,
    buffers: AeBuffers<F>,
}

/// Work buffers reused across evaluations (B = min(N, block rows)).
#[derive(Default)]
struct AeBuffers<F: Real> {
    a2: Array2<F>,      // (N, h) hidden activations
    delta3: Array2<F>,  // (B, v) output pre-activations, then output deltas, of one block
    delta2: Array2<F>,  // (B, h) hidden deltas of one block
    batch_x: Array2<F>, // (batch, v) the current mini-batch
}

impl<'a, F: Real> SparseAeObjective<'a, F> {
    /// J on the rows of `x` (N, v), with validated `params`.
    pub fn new(x: ArrayView2<'a, F>, params: &SparseAeParams) -> Result<Self> {
        params.validate()?;
        if x.nrows() == 0 {
            return Err(Error::Shape(
                "the auto-encoder needs at least one example".into(),
            ));
        }
        Ok(Self {
            layout: ae_layout(x.ncols(), params.hidden_size),
            x,
            params: params.clone(),
            block_rows: BLOCK_ROWS,
            precision: Precision::F32,
            buffers: AeBuffers {
                a2: Array2::zeros((0, 0)),
                delta3: Array2::zeros((0, 0)),
                delta2: Array2::zeros((0, 0)),
                batch_x: Array2::zeros((0, 0)),
            },
        })
    }

    /// The same objective with its matrix products in `precision` (f32 views only; see
    /// [`gemm_at`]).
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.precision = precision;
        self
    }

    /// The same objective with blocks of `rows` rows (tests: a multiple of
    /// [`crate::kernels::gemm::KC`] keeps the bits, `usize::MAX` means one block).
    #[cfg(test)]
    fn with_block_rows(mut self, rows: usize) -> Self {
        self.block_rows = rows;
        self
    }
}

impl<F: Real> Objective<F> for SparseAeObjective<'_, F> {
    fn num_params(&self) -> usize {
        self.layout.len()
    }
    fn cost_grad(&mut self, theta: &[F], grad: &mut [F]) -> F {
        let x = self.x;
        ae_cost_grad(
            x,
            (&self.params, self.precision),
            &self.layout,
            self.block_rows,
            &mut self.buffers,
            theta,
            grad,
        )
    }
}

impl<F: Real> BatchObjective<F> for SparseAeObjective<'_, F> {
    fn num_examples(&self) -> usize {
        self.x.nrows()
    }
    fn cost_grad_batch(&mut self, theta: &[F], grad: &mut [F], rows: &[usize]) -> F {
        let mut batch = std::mem::take(&mut self.buffers.batch_x);
        gather_rows(self.x, rows, &mut batch);
        let j = ae_cost_grad(
            batch.view(),
            (&self.params, self.precision),
            &self.layout,
            self.block_rows,
            &mut self.buffers,
            theta,
            grad,
        );
        self.buffers.batch_x = batch;
        j
    }
}

/// J(θ) and ∇J on the examples `x`; see the module header for the formulas.
///
/// a2 and ρ̂ need every row first; the decoder and the backward pass then run on blocks of
/// `block_rows` rows, accumulating the gradients (see [`BLOCK_ROWS`]).
fn ae_cost_grad<F: Real>(
    x: ArrayView2<F>,
    (p, precision): (&SparseAeParams, Precision),
    layout: &Layout,
    block_rows: usize,
    buf: &mut AeBuffers<F>,
    theta: &[F],
    grad: &mut [F],
) -> F {
    let (n, h) = (x.nrows(), p.hidden_size);
    let th = layout.split(theta);
    let (w1, w2, b1) = (th[0], th[1], th[2].row(0));
    let rows = n.min(block_rows);
    ensure_shape(&mut buf.a2, (n, h));
    ensure_shape(&mut buf.delta3, (rows, x.ncols()));
    ensure_shape(&mut buf.delta2, (rows, h));

    // Forward. a2 = σ(X W1ᵀ + b1)   (N, h)
    gemm_at(
        precision,
        F::one(),
        x,
        w1.t(),
        F::zero(),
        &mut buf.a2.view_mut(),
    );
    bias_transfer(buf.a2.view_mut(), b1, Transfer::Logsig);
    let rho_hat = column_sums(buf.a2.view()).mapv(|s| s.as_f64() / n as f64); // (h)
    let (kl, sparsity_delta) = sparsity_terms(&rho_hat, p.sparsity_target, p.sparsity_weight, n);
    let decay = 0.5 * p.weight_decay * sum_squares(&th, &[0, 1]);

    // The gradients accumulate over the blocks: ∂J/∂W = λW + Σ_blocks (…), ∂J/∂b = Σ (…).
    let mut g = layout.split_mut(grad);
    g[0].assign(&w1);
    g[1].assign(&w2);
    let mut sums = BlockSums {
        row_squared_errors: Vec::with_capacity(n),
        delta3: Array1::zeros(x.ncols()),
        delta2: Array1::zeros(h),
    };
    for start in (0..n).step_by(rows) {
        let end = (start + rows).min(n);
        let block = Block {
            x: x.slice(s![start..end, ..]),
            a2: buf.a2.slice(s![start..end, ..]),
            first: start == 0,
            inv_n: F::lit(1.0 / n as f64),
            precision,
        };
        let delta3 = buf.delta3.slice_mut(s![..end - start, ..]);
        let delta2 = buf.delta2.slice_mut(s![..end - start, ..]);
        block_backward(
            &block,
            p,
            &th,
            sparsity_delta.view(),
            delta3,
            delta2,
            &mut g,
            &mut sums,
        );
    }
    g[2].row_mut(0).assign(&sums.delta2);
    g[3].row_mut(0).assign(&sums.delta3);
    let squared_error: f64 = sums.row_squared_errors.iter().sum();
    F::lit(0.5 * squared_error / n as f64 + decay + kl)
}

/// One block of rows of the decoder and the backward pass.
struct Block<'a, F> {
    x: ArrayView2<'a, F>,  // (B, v)
    a2: ArrayView2<'a, F>, // (B, h)
    /// The first block, whose weight-gradient GEMMs add to λW (the later ones to the sum).
    first: bool,
    /// 1/N.
    inv_n: F,
    /// The arithmetic of the block's matrix products.
    precision: Precision,
}

/// What the blocks add up: Σᵢ (x̂ᵢ − xᵢ)² row by row (summed in row order at the end), Σᵢ δ3ᵢ
/// and Σᵢ δ2ᵢ.
struct BlockSums<F> {
    row_squared_errors: Vec<f64>,
    delta3: Array1<F>,
    delta2: Array1<F>,
}

/// x̂, δ3 and δ2 of one block; adds its share of ∂J/∂W2, ∂J/∂W1 (into `g`) and of the sums.
#[allow(clippy::too_many_arguments)]
fn block_backward<F: Real>(
    block: &Block<F>,
    p: &SparseAeParams,
    th: &[ArrayView2<F>],
    sparsity_delta: ArrayView1<F>,
    mut delta3: ArrayViewMut2<F>,
    mut delta2: ArrayViewMut2<F>,
    g: &mut [ArrayViewMut2<F>],
    sums: &mut BlockSums<F>,
) {
    let (w2, b2) = (th[1], th[3].row(0));
    let beta = if block.first {
        F::lit(p.weight_decay)
    } else {
        F::one()
    };
    // x̂ = f(a2 W2ᵀ + b2)   (B, v), kept in delta3 until it becomes δ3.
    let pr = block.precision;
    gemm_at(pr, F::one(), block.a2, w2.t(), F::zero(), &mut delta3);
    bias_transfer(delta3.view_mut(), b2, p.decoder);
    // Loss term and δ3 = (x̂ − x) ⊙ f'(x̂) / N, fused in one sweep.
    reconstruction_delta(
        delta3.view_mut(),
        block.x,
        p.decoder,
        block.inv_n,
        &mut sums.row_squared_errors,
    );
    // ∂J/∂W2 = δ3ᵀ a2 + λW2   (v, h);  ∂J/∂b2 = Σᵢ δ3
    gemm_at(pr, F::one(), delta3.t(), block.a2, beta, &mut g[1]);
    add_column_sums(&mut sums.delta3, delta3.view());
    // δ2 = (δ3 W2 + s) ⊙ a2(1 − a2), sⱼ = β(−ρ/ρ̂ⱼ + (1 − ρ)/(1 − ρ̂ⱼ))/N   (B, h)
    gemm_at(pr, F::one(), delta3.view(), w2, F::zero(), &mut delta2);
    hidden_delta(delta2.view_mut(), block.a2, sparsity_delta);
    // ∂J/∂W1 = δ2ᵀ X + λW1   (h, v);  ∂J/∂b1 = Σᵢ δ2
    gemm_at(pr, F::one(), delta2.t(), block.x, beta, &mut g[0]);
    add_column_sums(&mut sums.delta2, delta2.view());
}

/// Turns x̂ (in `out`) into δ3 = (x̂ − x) ⊙ f'(x̂) · scale; appends Σⱼ (x̂ − x)² of each row,
/// in f64, to `row_sums`.
fn reconstruction_delta<F: Real>(
    mut out: ArrayViewMut2<F>,
    x: ArrayView2<F>,
    decoder: Transfer,
    scale: F,
    row_sums: &mut Vec<f64>,
) {
    let sums: Vec<f64> = out
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(x.axis_iter(Axis(0)).into_par_iter())
        .map(|(mut row, xrow)| {
            let mut sq = 0.0f64;
            Zip::from(&mut row).and(&xrow).for_each(|o, &xi| {
                let r = *o - xi;
                sq += r.as_f64() * r.as_f64();
                *o = r * decoder.derivative_from_output(*o) * scale;
            });
            sq
        })
        .collect();
    row_sums.extend(sums);
}

/// β Σⱼ KL(ρ ‖ ρ̂ⱼ) and the per-unit delta term β(−ρ/ρ̂ⱼ + (1 − ρ)/(1 − ρ̂ⱼ))/N.
///
/// ρ̂ is clamped to [1e-12, 1 − 1e-12] so that a dead or saturated unit gives a large but
/// finite penalty (f32 activations can round to exactly 0 or 1).
fn sparsity_terms<F: Real>(
    rho_hat: &Array1<f64>,
    rho: f64,
    beta: f64,
    n: usize,
) -> (f64, Array1<F>) {
    if beta == 0.0 {
        return (0.0, Array1::zeros(rho_hat.len()));
    }
    let clamp = |r: f64| r.clamp(1e-12, 1.0 - 1e-12);
    let kl = rho_hat
        .iter()
        .map(|&r| {
            let r = clamp(r);
            rho * (rho / r).ln() + (1.0 - rho) * ((1.0 - rho) / (1.0 - r)).ln()
        })
        .sum::<f64>();
    let delta = rho_hat.mapv(|r| {
        let r = clamp(r);
        F::lit(beta * (-rho / r + (1.0 - rho) / (1.0 - r)) / n as f64)
    });
    (beta * kl, delta)
}

/// δ2 ← (δ2 + s) ⊙ a2(1 − a2), row by row.
fn hidden_delta<F: Real>(mut delta2: ArrayViewMut2<F>, a2: ArrayView2<F>, s: ArrayView1<F>) {
    delta2
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(a2.axis_iter(Axis(0)).into_par_iter())
        .for_each(|(mut d, a)| {
            Zip::from(&mut d)
                .and(&a)
                .and(&s)
                .for_each(|d, &a, &s| *d = (*d + s) * a * (F::one() - a));
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::activation::sigmoid;
    use crate::network::gradcheck::check_gradient;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The activation of one unit for one input, σ(w·x + b), written out for reference.
    fn unit_activation(w: ndarray::ArrayView1<f64>, x: ndarray::ArrayView1<f64>, b: f64) -> f64 {
        sigmoid(w.dot(&x) + b)
    }

    fn tiny_data(n: usize, v: usize, rng: &mut ChaCha8Rng) -> Array2<f64> {
        Array2::from_shape_simple_fn((n, v), || rng.random_range(0.0..1.0))
    }

    /// Checks ∇J against central differences for one hyper-parameter setting.
    fn check(params: SparseAeParams) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x = tiny_data(10, 8, &mut rng);
        let ae = SparseAutoencoder::<f64>::init(8, params.hidden_size, params.decoder, &mut rng);
        let mut theta = ae.to_theta();
        // Non-zero biases so that their gradients are exercised too.
        let n = theta.len();
        for t in &mut theta[n - 8 - params.hidden_size..] {
            *t = rng.random_range(-0.5..0.5);
        }
        let mut obj = SparseAeObjective::new(x.view(), &params).unwrap();
        check_gradient(&mut obj, &theta, 1e-5).relative_error
    }

    fn base(decoder: Transfer) -> SparseAeParams {
        SparseAeParams {
            hidden_size: 5,
            sparsity_target: 0.1,
            sparsity_weight: 0.0,
            weight_decay: 0.0,
            decoder,
        }
    }

    #[test]
    fn gradient_reconstruction_only() {
        for decoder in [Transfer::Logsig, Transfer::Purelin] {
            let e = check(base(decoder));
            assert!(e < 1e-6, "{decoder:?}: {e}");
        }
    }

    #[test]
    fn gradient_with_weight_decay() {
        let e = check(SparseAeParams {
            weight_decay: 3e-3,
            ..base(Transfer::Logsig)
        });
        assert!(e < 1e-6, "{e}");
    }

    #[test]
    fn gradient_with_sparsity() {
        for decoder in [Transfer::Logsig, Transfer::Purelin] {
            let e = check(SparseAeParams {
                weight_decay: 3e-3,
                sparsity_weight: 3.0,
                ..base(decoder)
            });
            assert!(e < 1e-6, "{decoder:?}: {e}");
        }
    }

    #[test]
    fn cost_matches_a_direct_evaluation() {
        // J computed here term by term with plain loops, against the vectorized cost.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x = tiny_data(4, 3, &mut rng);
        let p = SparseAeParams {
            hidden_size: 2,
            sparsity_target: 0.2,
            sparsity_weight: 2.0,
            weight_decay: 0.1,
            decoder: Transfer::Logsig,
        };
        let ae = SparseAutoencoder::<f64>::init(3, 2, Transfer::Logsig, &mut rng);
        let mut acts = vec![vec![0.0; 2]; 4];
        let mut recon = 0.0;
        for (i, a) in acts.iter_mut().enumerate() {
            for (j, aj) in a.iter_mut().enumerate() {
                *aj = unit_activation(ae.w1.row(j), x.row(i), ae.b1[j]);
            }
            for k in 0..3 {
                let z: f64 = (0..2).map(|j| ae.w2[[k, j]] * a[j]).sum::<f64>() + ae.b2[k];
                recon += 0.5 * (sigmoid(z) - x[[i, k]]).powi(2);
            }
        }
        let decay = 0.05 * (ae.w1.iter().chain(ae.w2.iter()).map(|w| w * w).sum::<f64>());
        let kl: f64 = (0..2)
            .map(|j| {
                let r = acts.iter().map(|a| a[j]).sum::<f64>() / 4.0;
                0.2 * (0.2 / r).ln() + 0.8 * (0.8 / (1.0 - r)).ln()
            })
            .sum();
        let expected = recon / 4.0 + decay + 2.0 * kl;
        let theta = ae.to_theta();
        let mut g = vec![0.0; theta.len()];
        let j = SparseAeObjective::new(x.view(), &p)
            .unwrap()
            .cost_grad(&theta, &mut g);
        assert!((j - expected).abs() < 1e-12, "{j} vs {expected}");
    }

    #[test]
    fn row_blocks_give_the_bits_of_one_pass() {
        // 2.5 blocks of KC rows in f32: the GEMMs' k blocks and the column sums' chunks line
        // up with the row blocks, so the cost and every gradient entry keep their bits.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (n, v) = (5 * crate::kernels::gemm::KC / 2, 20);
        let x = Array2::from_shape_simple_fn((n, v), || rng.random_range(0.0f32..1.0));
        let p = SparseAeParams {
            hidden_size: 7,
            ..Default::default()
        };
        let theta = SparseAutoencoder::<f32>::init(v, 7, Transfer::Logsig, &mut rng).to_theta();
        let run = |rows: usize| {
            let mut obj = SparseAeObjective::new(x.view(), &p)
                .unwrap()
                .with_block_rows(rows);
            let mut g = vec![0.0f32; theta.len()];
            (obj.cost_grad(&theta, &mut g), g)
        };
        let (j1, g1) = run(usize::MAX);
        let (j2, g2) = run(crate::kernels::gemm::KC);
        // Every f32 GEMM path blocks k at KC (no matrixmultiply fallback any more).
        assert_eq!(j1.to_bits(), j2.to_bits());
        assert!(g1.iter().zip(&g2).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn gradient_with_uneven_row_blocks() {
        // Blocks of 4 rows on 10 examples (4 + 4 + 2): the accumulation over blocks is exact
        // mathematics, checked against central differences.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x = tiny_data(10, 8, &mut rng);
        let p = SparseAeParams {
            weight_decay: 3e-3,
            sparsity_weight: 3.0,
            ..base(Transfer::Logsig)
        };
        let theta = SparseAutoencoder::<f64>::init(8, 5, p.decoder, &mut rng).to_theta();
        let mut obj = SparseAeObjective::new(x.view(), &p)
            .unwrap()
            .with_block_rows(4);
        let e = check_gradient(&mut obj, &theta, 1e-5).relative_error;
        assert!(e < 1e-6, "{e}");
    }

    #[test]
    fn minibatch_of_all_rows_equals_full_batch() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x = tiny_data(6, 4, &mut rng);
        let p = SparseAeParams {
            hidden_size: 3,
            ..Default::default()
        };
        let theta = SparseAutoencoder::<f64>::init(4, 3, Transfer::Logsig, &mut rng).to_theta();
        let mut obj = SparseAeObjective::new(x.view(), &p).unwrap();
        let (mut g1, mut g2) = (vec![0.0; theta.len()], vec![0.0; theta.len()]);
        let j1 = obj.cost_grad(&theta, &mut g1);
        let j2 = obj.cost_grad_batch(&theta, &mut g2, &[0, 1, 2, 3, 4, 5]);
        assert_eq!(j1, j2);
        assert_eq!(g1, g2);
    }

    #[test]
    fn init_range_and_theta_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let ae = SparseAutoencoder::<f32>::init(20, 10, Transfer::Purelin, &mut rng);
        // r = √6/√(20 + 10 + 1) ≈ 0.4399 (UFLDL's initializeParameters).
        let r = (6.0f32 / 31.0).sqrt();
        assert!(ae.w1.iter().chain(ae.w2.iter()).all(|w| w.abs() <= r));
        assert!(ae.b1.iter().all(|&b| b == 0.0));
        let back = SparseAutoencoder::from_theta(&ae.to_theta(), 20, 10, Transfer::Purelin);
        assert_eq!(back, ae);
    }

    #[test]
    fn invalid_parameters_are_rejected() {
        let bad = [
            SparseAeParams {
                sparsity_target: 0.0,
                ..Default::default()
            },
            SparseAeParams {
                sparsity_target: 1.0,
                ..Default::default()
            },
            SparseAeParams {
                weight_decay: -1.0,
                ..Default::default()
            },
            SparseAeParams {
                sparsity_weight: f64::NAN,
                ..Default::default()
            },
            SparseAeParams {
                hidden_size: 0,
                ..Default::default()
            },
        ];
        for p in bad {
            assert!(
                matches!(p.validate(), Err(Error::InvalidParameter(_))),
                "{p:?}"
            );
        }
    }
}
