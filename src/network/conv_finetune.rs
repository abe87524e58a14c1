//! Fine-tuning through convolutional features (issue #25; UFLDL's "Fine-tuning Stacked AEs"
//! carried one layer further down, as in Raina et al., "Self-taught Learning", ICML 2007):
//! the patch filters of [`super::conv`] trained with the network above them by
//! back-propagation through the pooling.
//!
//! With x̂ the contrast-normalized patches of an image (P positions of d = p²c values), the
//! encoder's W (K × d) and b in whitened space, and ŵₖ = Wₖ/‖Wₖ‖ for the soft threshold:
//!
//! ```text
//! r = W_e·W_zca·(x̂ − μ) + b_e                       (W_e, b_e = W, b; or ŵ, 0)
//! a = σ(r),  or  [max(0, r − α), max(0, −r − α)]      (the M maps: K, or 2K split)
//! p_c = Σ / mean / max of a over the positions of cell c
//! s = (p − m) / σ_p                                  (the task's standardization, fixed)
//! J = J_net(s; θ_net) + (λ_f/2)‖W − W₀‖²             (J_net: [`super::stack`]'s cost)
//! ```
//!
//! Backward: δs = ∂J_net/∂s (the network's input delta), δp = δs / σ_p, δa = δp spread over
//! its cell (1, 1/|c|, or all to the cell's first maximum), δr = δa ⊙ a(1 − a) or
//! δa₊[r > α] − δa₋[−r > α]; with G = Σ δrᵀx̂ and g_b = Σ δr over every position of every
//! image, ∂J/∂W_e = (G − g_b μᵀ) W_zcaᵀ and ∂J/∂b_e = g_b; through the normalization,
//! ∂J/∂Wₖ = (gₖ − (gₖ·ŵₖ) ŵₖ) / ‖Wₖ‖ (and b is unused).
//!
//! θ = [W, b, θ_net]. The images go through in chunks of a fixed number, whose partial sums
//! are added in order: the same bits whatever the thread count. The maps are recomputed in
//! the backward pass rather than kept (K maps of every position of every image would not fit).

use crate::error::{Error, Result};
use crate::kernels::linalg::{ensure_shape, gemm};
use crate::kernels::real::Real;
use crate::network::conv::{cells, ConvGeometry, ConvParts, Encoder, Pooling};
use crate::network::objective::{BatchObjective, Objective};
use crate::network::params::Layout;
use crate::network::stack::{finetune_layout, FinetuneDecay, FinetuneObjective};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, ArrayViewMut2, Axis};
use rayon::prelude::*;

/// Images per chunk of the parallel passes (fixed, so that the order of the sums is).
const CHUNK_IMAGES: usize = 4;

/// The cost J(W, b, θ_net) of a network on convolutional features, the filters included.
pub struct ConvFinetuneObjective<'a, F: Real> {
    geometry: ConvGeometry,
    /// x̂ of every position of every image, image after image.  (n·P, d)
    patches: ArrayView2<'a, F>,
    labels: &'a [usize],
    zca_mean: Array1<F>,
    zca: Array2<F>,
    feature_mean: Array1<F>,
    feature_std: Array1<F>,
    /// W₀, the filters fine-tuning starts from (and is decayed towards).
    filters_start: Array2<F>,
    network_sizes: Vec<usize>,
    decay: FinetuneDecay,
    filter_decay: f64,
    layout: Layout,
    /// The pooling cell of every position, and the positions of every cell.
    cell_of: Vec<usize>,
    cell_size: Vec<usize>,
}

/// The encoder of one θ, folded with the whitening: W_fᵀ = (W_e·W_zca)ᵀ, b_f = b_e − W_f·μ,
/// and ‖Wₖ‖ (soft threshold).
struct Folded<F> {
    folded_t: Array2<F>,
    folded_bias: Array1<F>,
    encoder_weights: Array2<F>,
    norms: Array1<F>,
}

impl<'a, F: Real> ConvFinetuneObjective<'a, F> {
    /// J on the contrast-normalized `patches` of `labels.len()` images of `geometry` (see
    /// [`normalized_patches`]), for the whitening and standardization of `parts` and a
    /// network of layer sizes `network_sizes` (its input: the pooled features).
    pub fn new(
        geometry: &ConvGeometry,
        parts: &ConvParts,
        patches: ArrayView2<'a, F>,
        labels: &'a [usize],
        network_sizes: &[usize],
        decay: FinetuneDecay,
        filter_decay: f64,
    ) -> Result<Self> {
        let (mh, mw) = geometry.map_size();
        let (k, d) = parts.weights.dim();
        let maps = k * geometry.maps_per_filter();
        let pooled = maps * geometry.grid * geometry.grid;
        if patches.dim() != (labels.len() * mh * mw, d) || geometry.patch_len() != d {
            return Err(Error::Shape(format!(
                "{} × {} patches do not fit {} images of {mh}×{mw} positions of {d} values",
                patches.nrows(),
                patches.ncols(),
                labels.len()
            )));
        }
        if network_sizes.first() != Some(&pooled) || parts.feature_std.len() != pooled {
            return Err(Error::Shape(format!(
                "a network on {:?} inputs after {pooled} pooled features",
                network_sizes.first()
            )));
        }
        if !(filter_decay.is_finite() && filter_decay >= 0.0) {
            return Err(Error::InvalidParameter(format!(
                "the filters' weight decay must be finite and ≥ 0, got {filter_decay}"
            )));
        }
        let mut layout = Layout::new();
        layout.push("conv.w", k, d);
        layout.push("conv.b", 1, k);
        for block in finetune_layout(network_sizes).blocks() {
            layout.push(block.name.clone(), block.rows, block.cols);
        }
        let (cell_of, cell_size) = position_cells(geometry);
        let cast1 = |a: &Array1<f32>| a.mapv(|v| F::lit(v as f64));
        Ok(Self {
            geometry: geometry.clone(),
            patches,
            labels,
            zca_mean: cast1(&parts.zca_mean),
            zca: parts.zca.mapv(|v| F::lit(v as f64)),
            feature_mean: cast1(&parts.feature_mean),
            feature_std: cast1(&parts.feature_std),
            filters_start: parts.weights.mapv(|v| F::lit(v as f64)),
            network_sizes: network_sizes.to_vec(),
            decay,
            filter_decay,
            layout,
            cell_of,
            cell_size,
        })
    }

    /// θ's blocks: conv.w, conv.b, then the network's (as [`finetune_layout`]).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    fn n_filters(&self) -> usize {
        self.filters_start.nrows()
    }

    fn positions(&self) -> usize {
        let (mh, mw) = self.geometry.map_size();
        mh * mw
    }

    fn n_maps(&self) -> usize {
        self.n_filters() * self.geometry.maps_per_filter()
    }

    /// The patches of image `i`.  (P, d)
    fn image(&self, i: usize) -> ArrayView2<'a, F> {
        let p = self.positions();
        self.patches.slice_move(ndarray::s![i * p..(i + 1) * p, ..])
    }

    /// W_e, b_e of θ's conv part, folded with the whitening.
    fn fold(&self, w: ArrayView2<F>, b: ArrayView1<F>) -> Folded<F> {
        let k = w.nrows();
        let mut we = w.to_owned();
        let mut be = b.to_owned();
        let mut norms = Array1::from_elem(k, F::one());
        if self.geometry.encoder == Encoder::SoftThreshold {
            for (mut row, n) in we.rows_mut().into_iter().zip(norms.iter_mut()) {
                let norm = row.dot(&row).sqrt();
                *n = norm;
                if norm > F::zero() {
                    row.mapv_inplace(|v| v / norm);
                }
            }
            be.fill(F::zero());
        }
        let mut folded = Array2::zeros(we.dim());
        gemm(
            F::one(),
            we.view(),
            self.zca.view(),
            F::zero(),
            &mut folded.view_mut(),
        );
        let folded_bias = &be - &folded.dot(&self.zca_mean);
        Folded {
            folded_t: folded.t().as_standard_layout().into_owned(),
            folded_bias,
            encoder_weights: we,
            norms,
        }
    }

    /// r = x̂·W_fᵀ + b_f of one image's patches into `r`.  (P, K)
    fn responses(&self, x: ArrayView2<F>, f: &Folded<F>, r: &mut Array2<F>) {
        ensure_shape(r, (x.nrows(), self.n_filters()));
        gemm(F::one(), x, f.folded_t.view(), F::zero(), &mut r.view_mut());
        *r += &f.folded_bias;
    }

    /// The maps of one position's responses, map by map: `visit(map, value)`.
    #[inline(always)]
    fn encode(&self, r: &[F], mut visit: impl FnMut(usize, F)) {
        let g = &self.geometry;
        let (k, alpha) = (r.len(), F::lit(g.threshold));
        match g.encoder {
            Encoder::Sigmoid => r
                .iter()
                .enumerate()
                .for_each(|(j, &v)| visit(j, v.sigmoid())),
            Encoder::SoftThreshold => {
                for (j, &v) in r.iter().enumerate() {
                    visit(j, (v - alpha).max(F::zero()));
                }
                if g.split {
                    for (j, &v) in r.iter().enumerate() {
                        visit(k + j, (-v - alpha).max(F::zero()));
                    }
                }
            }
        }
    }

    /// The pooled maps of one image's responses into `out` (M·g²; cell by cell).
    fn pool(&self, r: &Array2<F>, out: &mut [F]) {
        let m = self.n_maps();
        let max = self.geometry.pooling == Pooling::Max;
        out.fill(if max { F::neg_infinity() } else { F::zero() });
        for (pos, row) in slices(r).enumerate() {
            let cell = &mut out[self.cell_of[pos] * m..][..m];
            match max {
                true => self.encode(row, |j, v| cell[j] = cell[j].max(v)),
                false => self.encode(row, |j, v| cell[j] += v),
            }
        }
        if self.geometry.pooling == Pooling::Mean {
            for (c, cell) in out.chunks_exact_mut(m).enumerate() {
                let count = F::lit(self.cell_size[c] as f64);
                cell.iter_mut().for_each(|v| *v /= count);
            }
        }
    }

    /// The standardized features s of the images `images`.  (|images|, M·g²)
    fn features(&self, images: &[usize], f: &Folded<F>) -> Array2<F> {
        let width = self.feature_std.len();
        let mut s = Array2::zeros((images.len(), width));
        s.axis_chunks_iter_mut(Axis(0), CHUNK_IMAGES)
            .into_par_iter()
            .zip(images.par_chunks(CHUNK_IMAGES))
            .for_each_init(
                || Array2::zeros((0, 0)),
                |r, (mut rows, chunk)| {
                    for (mut row, &i) in rows.rows_mut().into_iter().zip(chunk) {
                        self.responses(self.image(i), f, r);
                        let out = row.as_slice_mut().expect("rows of a standard matrix");
                        self.pool(r, out);
                    }
                },
            );
        for mut row in s.rows_mut() {
            for ((v, &m), &sd) in row
                .iter_mut()
                .zip(&self.feature_mean)
                .zip(&self.feature_std)
            {
                *v = if sd > F::zero() {
                    (*v - m) / sd
                } else {
                    F::zero()
                };
            }
        }
        s
    }

    /// ∂map/∂r of map `map` at the response v (σ'(v), or the soft threshold's ±1 / 0).
    #[inline(always)]
    fn slope(&self, map: usize, v: F) -> F {
        let g = &self.geometry;
        let alpha = F::lit(g.threshold);
        match g.encoder {
            Encoder::Sigmoid => {
                let a = v.sigmoid();
                a * (F::one() - a)
            }
            Encoder::SoftThreshold if map < self.n_filters() => match v - alpha > F::zero() {
                true => F::one(),
                false => F::zero(),
            },
            Encoder::SoftThreshold => match -v - alpha > F::zero() {
                true => -F::one(),
                false => F::zero(),
            },
        }
    }

    /// δr of one image (P, K) from its responses and its pooled features' δp (M·g²): δp
    /// spread over each cell (1, 1/|c|, or to the cell's first maximum), through the encoder.
    fn response_delta(&self, r: &Array2<F>, dp: &[F], dr: &mut Array2<F>) {
        let (m, k) = (self.n_maps(), self.n_filters());
        ensure_shape(dr, r.dim());
        dr.fill(F::zero());
        if self.geometry.pooling == Pooling::Max {
            return self.max_delta(r, dp, dr);
        }
        let mean = self.geometry.pooling == Pooling::Mean;
        for (pos, (row, drow)) in slices(r).zip(slices_mut(dr)).enumerate() {
            let c = self.cell_of[pos];
            let cell = &dp[c * m..(c + 1) * m];
            let scale = match mean {
                true => F::one() / F::lit(self.cell_size[c] as f64),
                false => F::one(),
            };
            let (pos_maps, neg_maps) = cell.split_at(k);
            for ((d, &v), &dv) in drow.iter_mut().zip(row).zip(pos_maps) {
                *d = dv * scale * self.slope(0, v);
            }
            for ((d, &v), &dv) in drow.iter_mut().zip(row).zip(neg_maps) {
                *d += dv * scale * self.slope(k, v);
            }
        }
    }

    /// [`Self::response_delta`] for max pooling: each cell's δp to its first maximum.
    fn max_delta(&self, r: &Array2<F>, dp: &[F], dr: &mut Array2<F>) {
        let (m, k) = (self.n_maps(), self.n_filters());
        let mut best = vec![(F::neg_infinity(), usize::MAX); dp.len()];
        for (pos, row) in slices(r).enumerate() {
            let cell = &mut best[self.cell_of[pos] * m..][..m];
            self.encode(row, |j, v| {
                if cell[j].1 == usize::MAX || v > cell[j].0 {
                    cell[j] = (v, pos);
                }
            });
        }
        for (idx, &(_, pos)) in best.iter().enumerate() {
            let (map, j) = (idx % m, idx % m % k);
            let v = r[[pos, j]];
            dr[[pos, j]] += dp[idx] * self.slope(map, v);
        }
    }

    /// G = Σ δrᵀx̂ (K, d) and g_b = Σ δr (K) over the images, from their δp.
    fn filter_sums(
        &self,
        images: &[usize],
        f: &Folded<F>,
        dp: ArrayView2<F>,
    ) -> (Array2<F>, Array1<F>) {
        let (k, d) = self.filters_start.dim();
        let partials: Vec<(Array2<F>, Array1<F>)> = images
            .par_chunks(CHUNK_IMAGES)
            .zip(dp.axis_chunks_iter(Axis(0), CHUNK_IMAGES).into_par_iter())
            .map_init(
                || (Array2::zeros((0, 0)), Array2::zeros((0, 0))),
                |(r, dr), (chunk, dps)| {
                    let (mut g, mut gb) = (Array2::zeros((k, d)), Array1::zeros(k));
                    for (&i, dpi) in chunk.iter().zip(dps.rows()) {
                        let x = self.image(i);
                        self.responses(x, f, r);
                        let dpi = dpi.as_slice().expect("rows of a standard matrix");
                        self.response_delta(r, dpi, dr);
                        gemm(F::one(), dr.t(), x, F::one(), &mut g.view_mut());
                        gb += &dr.sum_axis(Axis(0));
                    }
                    (g, gb)
                },
            )
            .collect();
        let mut sums = (Array2::zeros((k, d)), Array1::zeros(k));
        for (g, gb) in partials {
            sums.0 += &g;
            sums.1 += &gb;
        }
        sums
    }

    /// ∂J/∂W and ∂J/∂b of θ's conv part into `gw`, `gb`, from G and g_b.
    fn filter_gradient(
        &self,
        (g, g_bias): (Array2<F>, Array1<F>),
        f: &Folded<F>,
        mut gw: ArrayViewMut2<F>,
        mut gb: ArrayViewMut2<F>,
    ) {
        let centred = &g - &outer(&g_bias, &self.zca_mean);
        gemm(F::one(), centred.view(), self.zca.t(), F::zero(), &mut gw);
        if self.geometry.encoder == Encoder::SoftThreshold {
            let rows = gw.rows_mut().into_iter().zip(f.encoder_weights.rows());
            for ((mut gk, wk), &norm) in rows.zip(&f.norms) {
                if norm > F::zero() {
                    let along = gk.dot(&wk);
                    gk.zip_mut_with(&wk, |v, &u| *v = (*v - along * u) / norm);
                } else {
                    gk.fill(F::zero());
                }
            }
            gb.fill(F::zero());
        } else {
            gb.row_mut(0).assign(&g_bias);
        }
    }

    /// J and ∇J on the images `images`.
    fn run(&self, images: &[usize], theta: &[F], grad: &mut [F]) -> F {
        let th = self.layout.split(theta);
        let f = self.fold(th[0], th[1].row(0));
        let s = self.features(images, &f);
        let labels: Vec<usize> = images.iter().map(|&i| self.labels[i]).collect();
        let conv_len = self.layout.blocks()[2].offset;
        let (gconv, gnet) = grad.split_at_mut(conv_len);
        let mut net = FinetuneObjective::new(s.view(), &labels, &self.network_sizes, self.decay)
            .expect("the network's sizes were checked in new")
            .with_input_delta();
        let j_net = net.cost_grad(&theta[conv_len..], gnet);
        let mut dp = net.input_delta().expect("asked for").to_owned();
        for mut row in dp.rows_mut() {
            row.zip_mut_with(&self.feature_std, |d, &sd| {
                *d = if sd > F::zero() { *d / sd } else { F::zero() }
            });
        }
        let sums = self.filter_sums(images, &f, dp.view());
        let (k, d) = self.filters_start.dim();
        let (gw, gb) = gconv.split_at_mut(k * d);
        let gw = ArrayViewMut2::from_shape((k, d), gw).expect("(K, d)");
        let gb = ArrayViewMut2::from_shape((1, k), gb).expect("(1, K)");
        self.filter_gradient(sums, &f, gw, gb);
        j_net + self.decay_filters(th[0], gconv)
    }

    /// (λ_f/2)‖W − W₀‖², with λ_f(W − W₀) added to the gradient's conv.w.
    fn decay_filters(&self, w: ArrayView2<F>, gconv: &mut [F]) -> F {
        if self.filter_decay == 0.0 {
            return F::zero();
        }
        let lambda = F::lit(self.filter_decay);
        let mut squares = 0.0f64;
        let diffs = w.iter().zip(&self.filters_start).zip(gconv.iter_mut());
        for ((&v, &v0), g) in diffs {
            let diff = v - v0;
            squares += diff.as_f64() * diff.as_f64();
            *g += lambda * diff;
        }
        F::lit(0.5 * self.filter_decay * squares)
    }
}

/// The rows of a standard-layout matrix as slices.
fn slices<F: Real>(a: &Array2<F>) -> std::slice::ChunksExact<'_, F> {
    let cols = a.ncols().max(1);
    a.as_slice().expect("a standard matrix").chunks_exact(cols)
}

/// [`slices`], mutable.
fn slices_mut<F: Real>(a: &mut Array2<F>) -> std::slice::ChunksExactMut<'_, F> {
    let cols = a.ncols().max(1);
    a.as_slice_mut()
        .expect("a standard matrix")
        .chunks_exact_mut(cols)
}

/// u vᵀ.
fn outer<F: Real>(u: &Array1<F>, v: &Array1<F>) -> Array2<F> {
    Array2::from_shape_fn((u.len(), v.len()), |(i, j)| u[i] * v[j])
}

/// The pooling cell of every map position (row-major), and every cell's number of positions.
fn position_cells(g: &ConvGeometry) -> (Vec<usize>, Vec<usize>) {
    let (mh, mw) = g.map_size();
    let mut cell_of = vec![0; mh * mw];
    let mut cell_size = vec![0; g.grid * g.grid];
    for (cy, ys) in cells(mh, g.grid).enumerate() {
        for (cx, xs) in cells(mw, g.grid).enumerate() {
            let c = cy * g.grid + cx;
            cell_size[c] = ys.len() * xs.len();
            for y in ys.clone() {
                cell_of[y * mw..][xs.clone()].fill(c);
            }
        }
    }
    (cell_of, cell_size)
}

/// The contrast-normalized patches x̂ of every image (rows of `images`), image after image,
/// each image's positions in row-major order (see [`super::conv::normalize_contrast`]).
/// (n·P, p²c)
pub fn normalized_patches<F: Real>(images: ArrayView2<f32>, g: &ConvGeometry) -> Array2<F> {
    let (mh, mw) = g.map_size();
    let p = mh * mw;
    let mut out = Array2::zeros((images.nrows() * p, g.patch_len()));
    out.axis_chunks_iter_mut(Axis(0), p)
        .into_par_iter()
        .zip(images.axis_iter(Axis(0)).into_par_iter())
        .for_each(|(mut rows, image)| {
            let mut patches = super::conv::im2col(image, g);
            super::conv::normalize_contrast(&mut patches, g.contrast_epsilon);
            rows.zip_mut_with(&patches, |o, &v| *o = F::lit(v as f64));
        });
    out
}

impl<F: Real> Objective<F> for ConvFinetuneObjective<'_, F> {
    fn num_params(&self) -> usize {
        self.layout.len()
    }
    fn cost_grad(&mut self, theta: &[F], grad: &mut [F]) -> F {
        let all: Vec<usize> = (0..self.labels.len()).collect();
        self.run(&all, theta, grad)
    }
}

impl<F: Real> BatchObjective<F> for ConvFinetuneObjective<'_, F> {
    fn num_examples(&self) -> usize {
        self.labels.len()
    }
    fn cost_grad_batch(&mut self, theta: &[F], grad: &mut [F], rows: &[usize]) -> F {
        self.run(rows, theta, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::conv::ConvFeatures;
    use crate::network::gradcheck::check_gradient;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn geometry(pooling: Pooling, encoder: Encoder, split: bool) -> ConvGeometry {
        let soft = encoder == Encoder::SoftThreshold;
        ConvGeometry {
            image_height: 7,
            image_width: 6,
            channels: 2,
            patch_size: 3,
            stride: 2,
            grid: 2,
            pooling,
            contrast_epsilon: 0.01,
            encoder,
            threshold: if soft { 0.1 } else { 0.0 },
            split,
        }
    }

    fn random(rng: &mut ChaCha8Rng, dim: (usize, usize), scale: f64) -> Array2<f32> {
        Array2::from_shape_fn(dim, |_| {
            (rng.random::<f64>() * 2.0 - 1.0) as f32 * scale as f32
        })
    }

    /// Parts of K = 3 filters with a non-symmetric whitening and a random standardization.
    fn parts(g: &ConvGeometry, rng: &mut ChaCha8Rng) -> ConvParts {
        let (d, k) = (g.patch_len(), 3);
        let pooled = k * g.maps_per_filter() * g.grid * g.grid;
        let std = Array1::from_shape_fn(pooled, |_| 0.5 + rng.random::<f32>());
        ConvParts {
            zca_mean: random(rng, (1, d), 0.2).row(0).to_owned(),
            zca: random(rng, (d, d), 0.4),
            weights: random(rng, (k, d), 0.5),
            bias: random(rng, (1, k), 0.5).row(0).to_owned(),
            feature_mean: random(rng, (1, pooled), 0.3).row(0).to_owned(),
            feature_std: std,
        }
    }

    struct Case {
        geometry: ConvGeometry,
        parts: ConvParts,
        images: Array2<f32>,
        labels: Vec<usize>,
    }

    fn case(pooling: Pooling, encoder: Encoder, split: bool) -> Case {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let geometry = geometry(pooling, encoder, split);
        let parts = parts(&geometry, &mut rng);
        let images = Array2::from_shape_fn((5, geometry.input_len()), |_| rng.random::<f32>());
        Case {
            geometry,
            parts,
            images,
            labels: vec![0, 1, 2, 1, 0],
        }
    }

    fn theta(c: &Case, layout: &Layout, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let conv = c.parts.weights.len() + c.parts.bias.len();
        let mut t: Vec<f64> = c
            .parts
            .weights
            .iter()
            .chain(&c.parts.bias)
            .map(|&v| v as f64)
            .collect();
        t.extend((conv..layout.len()).map(|_| rng.random::<f64>() - 0.5));
        t
    }

    fn check(c: &Case, hidden: &[usize], decay: FinetuneDecay, filter_decay: f64) {
        let patches = normalized_patches::<f64>(c.images.view(), &c.geometry);
        let pooled = c.parts.feature_std.len();
        let sizes: Vec<usize> = std::iter::once(pooled)
            .chain(hidden.iter().copied())
            .chain([3])
            .collect();
        let mut o = ConvFinetuneObjective::new(
            &c.geometry,
            &c.parts,
            patches.view(),
            &c.labels,
            &sizes,
            decay,
            filter_decay,
        )
        .unwrap();
        let mut t = theta(c, o.layout(), 3);
        // Move the filters off W₀ so that the decay term has a gradient.
        t.iter_mut()
            .take(c.parts.weights.len())
            .for_each(|v| *v *= 1.1);
        let r = check_gradient(&mut o, &t, 1e-5);
        assert!(
            r.relative_error < 1e-6,
            "{:?} {:?} split {}: relative error {:e} (max abs {:e})",
            c.geometry.pooling,
            c.geometry.encoder,
            c.geometry.split,
            r.relative_error,
            r.max_abs_error
        );
        let conv = c.parts.weights.len();
        assert!(
            r.analytic[..conv].iter().any(|v| v.abs() > 1e-6),
            "filters get a gradient"
        );
    }

    const DECAY: FinetuneDecay = FinetuneDecay {
        softmax: 1e-2,
        encoders: 3e-3,
    };

    #[test]
    fn gradient_check_sigmoid_mean_pooling() {
        check(
            &case(Pooling::Mean, Encoder::Sigmoid, false),
            &[],
            DECAY,
            0.0,
        );
    }

    #[test]
    fn gradient_check_soft_threshold_split_sum_pooling() {
        check(
            &case(Pooling::Sum, Encoder::SoftThreshold, true),
            &[],
            DECAY,
            0.0,
        );
    }

    #[test]
    fn gradient_check_soft_threshold_max_pooling() {
        check(
            &case(Pooling::Max, Encoder::SoftThreshold, false),
            &[],
            DECAY,
            0.0,
        );
    }

    #[test]
    fn gradient_check_through_a_hidden_layer() {
        check(
            &case(Pooling::Mean, Encoder::Sigmoid, false),
            &[4],
            DECAY,
            0.0,
        );
        check(
            &case(Pooling::Sum, Encoder::SoftThreshold, true),
            &[4],
            DECAY,
            0.0,
        );
    }

    /// Term by term: the cross-entropy alone, then with the filters' decay alone.
    #[test]
    fn gradient_check_term_by_term() {
        let none = FinetuneDecay {
            softmax: 0.0,
            encoders: 0.0,
        };
        check(
            &case(Pooling::Mean, Encoder::Sigmoid, false),
            &[4],
            none,
            0.0,
        );
        check(
            &case(Pooling::Sum, Encoder::SoftThreshold, true),
            &[],
            none,
            0.0,
        );
        check(
            &case(Pooling::Mean, Encoder::Sigmoid, false),
            &[],
            none,
            0.5,
        );
        check(
            &case(Pooling::Sum, Encoder::SoftThreshold, true),
            &[],
            DECAY,
            0.5,
        );
    }

    /// The objective's features are the transform's (up to f32 rounding), so that the
    /// fine-tuned filters mean what they meant to the model.
    #[test]
    fn features_are_those_of_the_transform() {
        for (pooling, encoder, split) in [
            (Pooling::Mean, Encoder::Sigmoid, false),
            (Pooling::Sum, Encoder::SoftThreshold, true),
            (Pooling::Max, Encoder::SoftThreshold, false),
        ] {
            let c = case(pooling, encoder, split);
            let conv = ConvFeatures::new(c.geometry.clone(), c.parts.clone()).unwrap();
            let expected = conv.transform(c.images.view());
            let patches = normalized_patches::<f64>(c.images.view(), &c.geometry);
            let sizes = [c.parts.feature_std.len(), 3];
            let o = ConvFinetuneObjective::new(
                &c.geometry,
                &c.parts,
                patches.view(),
                &c.labels,
                &sizes,
                DECAY,
                0.0,
            )
            .unwrap();
            let w = c.parts.weights.mapv(f64::from);
            let b = c.parts.bias.mapv(f64::from);
            let f = o.fold(w.view(), b.view());
            let got = o.features(&[0, 1, 2, 3, 4], &f);
            for (g, e) in got.iter().zip(&expected) {
                assert!(
                    (g - *e as f64).abs() < 1e-4,
                    "{pooling:?} {encoder:?}: {g} vs {e}"
                );
            }
        }
    }

    #[test]
    fn same_bits_whatever_the_thread_count() {
        let c = case(Pooling::Sum, Encoder::SoftThreshold, true);
        let mut images = c.images.clone();
        for _ in 0..3 {
            images.append(Axis(0), c.images.view()).unwrap();
        }
        let labels: Vec<usize> = c
            .labels
            .iter()
            .cycle()
            .take(images.nrows())
            .copied()
            .collect();
        let patches = normalized_patches::<f32>(images.view(), &c.geometry);
        let sizes = [c.parts.feature_std.len(), 3];
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut o = ConvFinetuneObjective::new(
                    &c.geometry,
                    &c.parts,
                    patches.view(),
                    &labels,
                    &sizes,
                    DECAY,
                    0.1,
                )
                .unwrap();
                let t: Vec<f32> = theta(&c, o.layout(), 5).iter().map(|&v| v as f32).collect();
                let mut g = vec![0.0f32; t.len()];
                let j = o.cost_grad(&t, &mut g);
                (
                    j.to_bits(),
                    g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                )
            })
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn mismatched_shapes_are_refused() {
        let c = case(Pooling::Mean, Encoder::Sigmoid, false);
        let patches = normalized_patches::<f64>(c.images.view(), &c.geometry);
        let pooled = c.parts.feature_std.len();
        let new = |sizes: &[usize], labels: &[usize], decay: f64| {
            ConvFinetuneObjective::new(
                &c.geometry,
                &c.parts,
                patches.view(),
                labels,
                sizes,
                DECAY,
                decay,
            )
            .map(|_| ())
        };
        assert!(new(&[pooled + 1, 3], &c.labels, 0.0).is_err());
        assert!(new(&[pooled, 3], &c.labels[..4], 0.0).is_err());
        assert!(new(&[pooled, 3], &c.labels, -1.0).is_err());
        assert!(new(&[pooled, 3], &c.labels, 0.0).is_ok());
    }
}
