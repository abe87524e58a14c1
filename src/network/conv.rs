//! Convolutional features from a sparse auto-encoder learned on image patches (UFLDL's
//! `cnnConvolve` / `cnnPool`; Coates, Lee & Ng, "An Analysis of Single-Layer Networks in
//! Unsupervised Feature Learning", AISTATS 2011).
//!
//! For every p×p×c patch x of an image (stride s; channels last, row-major):
//! 1. contrast normalization: x̂ = (x − m·1) / √(v + ε_c), m and v the patch's mean and
//!    variance;
//! 2. ZCA whitening: x̃ = W_zca·(x̂ − μ), with μ the mean training patch;
//! 3. the encoder, one of
//!    - the auto-encoder's own (the thesis'): fₖ = σ(Wₖ·x̃ + bₖ), k = 1..K;
//!    - the soft threshold (Coates & Ng, "The Importance of Encoding Versus Training with
//!      Sparse Coding and Vector Quantization", ICML 2011) on the same filters, each scaled to
//!      unit norm (ŵₖ = Wₖ/‖Wₖ‖, no bias): fₖ = max(0, ŵₖ·x̃ − α); with the polarity split,
//!      2K maps [max(0, ŵₖ·x̃ − α), max(0, −ŵₖ·x̃ − α)].
//!
//! Whitening folds into the encoder: W_f = W·W_zca, b_f = b − W_f·μ, so fₖ = σ(W_f,ₖ·x̂ + b_f,ₖ);
//! and since x̂ = (x − m·1)/σₓ, W_f·x̂ = (W_f·x − m·(W_f·1)) / σₓ. The K maps at every position
//! are therefore one matrix product, (positions × p²c) · (p²c × K), over the raw patches,
//! plus one rank-one correction and a scaling per position.
//!
//! The maps are pooled (sum, mean or max) over a g×g grid of nearly equal cells, and the K·g²
//! pooled values are standardized with the training set's mean and standard deviation.
//! Pooled features are laid out cell by cell (row of cells, column of cells, feature).

use crate::kernels::linalg::gemm;
use crate::kernels::vmath::sigmoid_bias;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, ArrayViewMut2, Axis};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How a cell of the feature maps is summarized.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Pooling {
    /// The mean over the cell (UFLDL's `cnnPool`).
    #[default]
    Mean,
    /// The maximum over the cell.
    Max,
    /// The sum over the cell (Coates et al.'s quadrant pooling).
    Sum,
}

/// What each position's filter responses become (see the module header).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Encoder {
    /// The auto-encoder's encoder, σ(W·x̃ + b).
    #[default]
    Sigmoid,
    /// max(0, ŵ·x̃ − α) on the unit-norm filters.
    SoftThreshold,
}

impl Encoder {
    /// The default (for `skip_serializing_if`).
    pub fn is_sigmoid(&self) -> bool {
        *self == Encoder::Sigmoid
    }
}

impl std::str::FromStr for Encoder {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sigmoid" => Ok(Self::Sigmoid),
            "soft_threshold" => Ok(Self::SoftThreshold),
            _ => Err(format!("unknown encoder '{s}' (sigmoid or soft_threshold)")),
        }
    }
}

/// For `skip_serializing_if` (also of `training::features`).
pub(crate) fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// For `skip_serializing_if` (also of `training::features`).
pub(crate) fn is_false(v: &bool) -> bool {
    !*v
}

/// The geometry of the transform.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvGeometry {
    /// Image height and width (pixels) and channels (1 gray, 3 RGB).
    pub image_height: usize,
    pub image_width: usize,
    pub channels: usize,
    /// p: patches are p × p × c.
    pub patch_size: usize,
    /// s: the step between two patch positions.
    pub stride: usize,
    /// g: the maps are pooled over g × g cells.
    pub grid: usize,
    pub pooling: Pooling,
    /// ε_c of the contrast normalization.
    pub contrast_epsilon: f64,
    /// The encoder (absent in the models of earlier versions: the sigmoid).
    #[serde(default, skip_serializing_if = "Encoder::is_sigmoid")]
    pub encoder: Encoder,
    /// α of the soft threshold.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub threshold: f64,
    /// The soft threshold's polarity split: 2K maps instead of K.
    #[serde(default, skip_serializing_if = "is_false")]
    pub split: bool,
}

impl ConvGeometry {
    /// Sigmoid maps of p×p patches at stride s of `(height, width, channels)` images,
    /// mean-pooled over g×g cells, with ε_c = 0.01 (the `[features]` default): the
    /// localizer's kind of front end.
    pub fn mean_pooled(
        (image_height, image_width, channels): (usize, usize, usize),
        patch_size: usize,
        stride: usize,
        grid: usize,
    ) -> Self {
        Self {
            image_height,
            image_width,
            channels,
            patch_size,
            stride,
            grid,
            pooling: Pooling::Mean,
            contrast_epsilon: 0.01,
            encoder: Encoder::Sigmoid,
            threshold: 0.0,
            split: false,
        }
    }

    /// p²c, the length of a patch.
    pub fn patch_len(&self) -> usize {
        self.patch_size * self.patch_size * self.channels
    }
    /// Maps per filter: 2 with the polarity split, else 1.
    pub fn maps_per_filter(&self) -> usize {
        if self.split {
            2
        } else {
            1
        }
    }
    /// Positions of the maps along (y, x).
    pub fn map_size(&self) -> (usize, usize) {
        let steps = |n: usize| (n - self.patch_size) / self.stride + 1;
        (steps(self.image_height), steps(self.image_width))
    }
    /// Values of an input row: h·w·c.
    pub fn input_len(&self) -> usize {
        self.image_height * self.image_width * self.channels
    }
    /// A one-line description of what is wrong, if anything.
    pub fn check(&self) -> Result<(), String> {
        let (h, w, p) = (self.image_height, self.image_width, self.patch_size);
        if self.channels == 0 || p == 0 || self.stride == 0 || self.grid == 0 {
            return Err("channels, patch_size, stride and grid must be at least 1".into());
        }
        if p > h.min(w) {
            return Err(format!("patch_size {p} exceeds the {h}×{w} image"));
        }
        let (mh, mw) = self.map_size();
        if self.grid > mh.min(mw) {
            return Err(format!(
                "a {0}×{0} pooling grid needs maps of at least that size, got {mh}×{mw}",
                self.grid
            ));
        }
        if !(self.contrast_epsilon.is_finite() && self.contrast_epsilon >= 0.0) {
            return Err("contrast_epsilon must be finite and >= 0".into());
        }
        if !(self.threshold.is_finite() && self.threshold >= 0.0) {
            return Err(format!(
                "threshold must be finite and >= 0, got {}",
                self.threshold
            ));
        }
        if self.encoder == Encoder::Sigmoid && (self.split || self.threshold != 0.0) {
            return Err("threshold and split are for the soft_threshold encoder".into());
        }
        Ok(())
    }
}

/// The learned parts of the transform, as stored in a model.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvParts {
    /// μ (p²c): the mean contrast-normalized training patch.
    pub zca_mean: Array1<f32>,
    /// W_zca (p²c × p²c).
    pub zca: Array2<f32>,
    /// W (K × p²c) and b (K): the patch auto-encoder's encoder.
    pub weights: Array2<f32>,
    pub bias: Array1<f32>,
    /// Mean and standard deviation of each pooled feature on the training set (K·g²).
    pub feature_mean: Array1<f32>,
    pub feature_std: Array1<f32>,
}

/// The convolutional feature transform, with whitening folded into the encoder. Two are
/// equal when their geometry and learned parts are (the folded copies follow from those).
#[derive(Clone, Debug)]
pub struct ConvFeatures {
    pub geometry: ConvGeometry,
    pub parts: ConvParts,
    /// W_fᵀ (p²c × K), b_f (K) and r = W_f·1 (K).
    folded_t: Array2<f32>,
    folded_bias: Array1<f32>,
    ones_response: Array1<f32>,
}

impl PartialEq for ConvFeatures {
    fn eq(&self, other: &Self) -> bool {
        self.geometry == other.geometry && self.parts == other.parts
    }
}

impl ConvFeatures {
    /// Checks the shapes and folds the whitening into the encoder.
    pub fn new(geometry: ConvGeometry, parts: ConvParts) -> Result<Self, String> {
        geometry.check()?;
        let d = geometry.patch_len();
        let k = parts.weights.nrows();
        let pooled = k * geometry.maps_per_filter() * geometry.grid * geometry.grid;
        let shapes_ok = parts.zca_mean.len() == d
            && parts.zca.dim() == (d, d)
            && parts.weights.ncols() == d
            && parts.bias.len() == k
            && parts.feature_mean.len() == pooled
            && parts.feature_std.len() == pooled;
        if !shapes_ok || k == 0 {
            return Err(format!(
                "the parts do not fit {k} features of {d}-value patches on a {0}×{0} grid",
                geometry.grid
            ));
        }
        let (w64, b64) = encoder_weights(&geometry, &parts);
        let folded = w64.dot(&parts.zca.mapv(f64::from)); // (K, d)
        let mu = parts.zca_mean.mapv(f64::from);
        let folded_bias = Array1::from_iter((0..k).map(|j| b64[j] - folded.row(j).dot(&mu)));
        let ones_response = folded.sum_axis(Axis(1));
        Ok(Self {
            folded_t: folded.t().mapv(|v| v as f32),
            folded_bias: folded_bias.mapv(|v| v as f32),
            ones_response: ones_response.mapv(|v| v as f32),
            geometry,
            parts,
        })
    }

    /// The filters in raw-patch space, W_f = W·W_zca.  (K, p²c)
    pub fn filters(&self) -> Array2<f32> {
        self.folded_t.t().to_owned()
    }

    /// K, the number of learned filters.
    pub fn n_filters(&self) -> usize {
        self.parts.weights.nrows()
    }

    /// The maps of an image: K, or 2K with the polarity split.
    pub fn n_maps(&self) -> usize {
        self.n_filters() * self.geometry.maps_per_filter()
    }

    /// (maps)·g², the length of an output row.
    pub fn output_len(&self) -> usize {
        self.n_maps() * self.geometry.grid * self.geometry.grid
    }

    /// The pooled, unstandardized features of every image (one row each).  (n, K·g²)
    pub fn pooled(&self, images: ArrayView2<f32>) -> Array2<f32> {
        let mut out = Array2::zeros((images.nrows(), self.output_len()));
        self.pooled_into(images, out.view_mut());
        out
    }

    /// [`Self::pooled`] into the rows of `out`, which the caller allocated.  (n, K·g²)
    pub fn pooled_into(&self, images: ArrayView2<f32>, mut out: ArrayViewMut2<f32>) {
        assert_eq!(
            out.dim(),
            (images.nrows(), self.output_len()),
            "pooled_into: shape"
        );
        out.axis_iter_mut(Axis(0))
            .into_par_iter()
            .zip(images.axis_iter(Axis(0)))
            .for_each_init(Scratch::default, |scratch, (mut o, img)| {
                let o = o
                    .as_slice_mut()
                    .expect("rows of a standard matrix are contiguous");
                self.pool_image(img, o, scratch);
            });
    }

    /// The standardized features of every image: (pooled − mean) / std.  (n, K·g²)
    pub fn transform(&self, images: ArrayView2<f32>) -> Array2<f32> {
        let mut f = self.pooled(images);
        standardize(&mut f, &self.parts.feature_mean, &self.parts.feature_std);
        f
    }

    /// The feature maps of one image, position by position.  (positions, maps)
    pub fn maps(&self, image: ArrayView1<f32>) -> Array2<f32> {
        let positions = self.geometry.map_size();
        let patches = im2col_rows(image, &self.geometry, 0..positions.0);
        let mut z = Array2::zeros((patches.nrows(), self.n_filters()));
        self.responses(patches.view(), z.view_mut());
        let mut maps = Array2::zeros((z.nrows(), self.n_maps()));
        for (mut zrow, mut mrow) in z.rows_mut().into_iter().zip(maps.rows_mut()) {
            let zrow = zrow.as_slice_mut().expect("contiguous");
            self.encode(zrow, mrow.as_slice_mut().expect("contiguous"));
        }
        maps
    }

    /// The feature maps of one image, a band of map rows at a time: `visit(y0, maps)` gets
    /// the maps of the rows from `y0` on (positions, maps), in increasing `y0`. The values of
    /// [`Self::maps`], without the patches, responses and maps of the whole image held at
    /// once.
    pub fn for_each_map_band(
        &self,
        image: ArrayView1<f32>,
        visit: impl FnMut(usize, ArrayView2<f32>),
    ) {
        let (mh, mw) = self.geometry.map_size();
        let per_position = self.geometry.patch_len() + self.n_filters() + self.n_maps();
        self.map_bands(image, map_band_rows(mw, per_position, mh), visit);
    }

    /// [`Self::for_each_map_band`] in bands of `rows` map rows.
    fn map_bands(
        &self,
        image: ArrayView1<f32>,
        rows: usize,
        mut visit: impl FnMut(usize, ArrayView2<f32>),
    ) {
        let (mh, _) = self.geometry.map_size();
        let (mut scratch, mut maps) = (Scratch::default(), Vec::new());
        for y0 in (0..mh).step_by(rows.max(1)) {
            let ys = y0..(y0 + rows).min(mh);
            let Scratch { patches, z } = &mut scratch;
            let patches = im2col_rows_into(image, &self.geometry, ys, patches);
            let mut z = matrix_in(z, patches.nrows(), self.n_filters());
            self.responses(patches, z.view_mut());
            let mut band = matrix_in(&mut maps, z.nrows(), self.n_maps());
            for (mut zrow, mut mrow) in z.rows_mut().into_iter().zip(band.rows_mut()) {
                let zrow = zrow.as_slice_mut().expect("contiguous");
                self.encode(zrow, mrow.as_slice_mut().expect("contiguous"));
            }
            visit(y0, band.view());
        }
    }

    /// W_f·x̂ of every patch (one a row) into `z`: the raw product, its rank-one correction
    /// and the scaling.  (patches, K)
    fn responses(&self, patches: ArrayView2<f32>, mut z: ArrayViewMut2<f32>) {
        let g = &self.geometry;
        gemm(1.0, patches, self.folded_t.view(), 0.0, &mut z);
        let r = self.ones_response.as_slice().expect("contiguous");
        let stats = contrasts(patches, g.contrast_epsilon);
        for (mut zrow, &(m, scale)) in z.rows_mut().into_iter().zip(&stats) {
            let zrow = zrow
                .as_slice_mut()
                .expect("rows of a standard matrix are contiguous");
            correct_response(zrow, r, m as f32, scale as f32);
        }
    }

    /// The encoder on one position's responses z (K) into its maps (K or 2K): σ(z + b_f), or
    /// the soft threshold of z + b_f. `z` is used as scratch.
    fn encode(&self, z: &mut [f32], maps: &mut [f32]) {
        let g = &self.geometry;
        let b = self.folded_bias.as_slice().expect("contiguous");
        match g.encoder {
            Encoder::Sigmoid => {
                sigmoid_bias(z, b);
                maps.copy_from_slice(z);
            }
            Encoder::SoftThreshold => soft_threshold(z, b, g.threshold as f32, maps),
        }
    }

    /// Sum, mean or max of each map over each of the g×g cells, into `out` (maps·g²),
    /// without keeping the maps: the positions are encoded a few map rows at a time and
    /// added to their cell, each cell's positions in increasing (y, x) order, in f64.
    fn pool_image(&self, image: ArrayView1<f32>, out: &mut [f32], scratch: &mut Scratch) {
        let g = &self.geometry;
        let (mh, mw) = g.map_size();
        let maps = self.n_maps();
        let start = if g.pooling == Pooling::Max {
            f64::NEG_INFINITY
        } else {
            0.0
        };
        let mut acc = vec![start; out.len()];
        let cell_of = |n: usize| -> Vec<usize> {
            let mut of = vec![0; n];
            for (c, r) in cells(n, g.grid).enumerate() {
                of[r].fill(c);
            }
            of
        };
        let (cell_y, cell_x) = (cell_of(mh), cell_of(mw));
        let rows = band_rows(mw, self.n_filters(), mh);
        let mut encoded = vec![0.0f32; maps];
        for y0 in (0..mh).step_by(rows) {
            let ys = y0..(y0 + rows).min(mh);
            let Scratch { patches, z } = &mut *scratch;
            let patches = im2col_rows_into(image, g, ys.clone(), patches);
            let mut z = matrix_in(z, patches.nrows(), self.n_filters());
            self.responses(patches, z.view_mut());
            for (i, mut zrow) in z.rows_mut().into_iter().enumerate() {
                let (y, x) = (y0 + i / mw, i % mw);
                self.encode(zrow.as_slice_mut().expect("contiguous"), &mut encoded);
                let cell = (cell_y[y] * g.grid + cell_x[x]) * maps;
                let a = &mut acc[cell..cell + maps];
                if g.pooling == Pooling::Max {
                    a.iter_mut()
                        .zip(&encoded)
                        .for_each(|(a, &v)| *a = a.max(v as f64));
                } else {
                    a.iter_mut()
                        .zip(&encoded)
                        .for_each(|(a, &v)| *a += v as f64);
                }
            }
        }
        for (cy, ys) in cells(mh, g.grid).enumerate() {
            for (cx, xs) in cells(mw, g.grid).enumerate() {
                let count = (ys.len() * xs.len()) as f64;
                let cell = (cy * g.grid + cx) * maps;
                for (o, &a) in out[cell..cell + maps]
                    .iter_mut()
                    .zip(&acc[cell..cell + maps])
                {
                    *o = if g.pooling == Pooling::Mean {
                        (a / count) as f32
                    } else {
                        a as f32
                    };
                }
            }
        }
    }
}

/// The encoder's weights and bias in whitened space, in f64: the auto-encoder's for the
/// sigmoid; its rows scaled to unit norm, with no bias, for the soft threshold.
fn encoder_weights(g: &ConvGeometry, parts: &ConvParts) -> (Array2<f64>, Array1<f64>) {
    let mut w = parts.weights.mapv(f64::from);
    match g.encoder {
        Encoder::Sigmoid => (w, parts.bias.mapv(f64::from)),
        Encoder::SoftThreshold => {
            for mut row in w.rows_mut() {
                let norm = row.dot(&row).sqrt();
                if norm > 0.0 {
                    row /= norm;
                }
            }
            (w, Array1::zeros(parts.bias.len()))
        }
    }
}

/// The soft threshold of one position's responses z + b into `maps`: max(0, z + b − α),
/// followed with the split (`maps` twice as long) by max(0, −(z + b) − α).
fn soft_threshold(z: &[f32], bias: &[f32], alpha: f32, maps: &mut [f32]) {
    let k = z.len();
    let (pos, neg) = maps.split_at_mut(k);
    for ((o, &v), &b) in pos.iter_mut().zip(z).zip(bias) {
        *o = (v + b - alpha).max(0.0);
    }
    for ((o, &v), &b) in neg.iter_mut().zip(z).zip(bias) {
        *o = (-(v + b) - alpha).max(0.0);
    }
}

/// The g nearly equal ranges that split 0..n (the first n mod g one longer).
pub fn cells(n: usize, g: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    (0..g).map(move |i| (i * n / g)..((i + 1) * n / g))
}

/// The patch's mean m and 1 / √(v + ε_c), in f64.
fn contrast(patch: ArrayView1<f32>, d: f64, epsilon: f64) -> (f64, f64) {
    let (s, s2) = patch.iter().fold((0.0f64, 0.0f64), |(s, s2), &v| {
        (s + v as f64, s2 + (v as f64) * (v as f64))
    });
    contrast_of_sums(s, s2, d, epsilon)
}

/// m and 1 / √(v + ε_c) from Σx and Σx² over d values.
fn contrast_of_sums(s: f64, s2: f64, d: f64, epsilon: f64) -> (f64, f64) {
    let m = s / d;
    let var = (s2 / d - m * m).max(0.0);
    (m, 1.0 / (var + epsilon).sqrt())
}

/// [`contrast`] of every row of `patches`, four rows at a time: four independent f64 chains
/// instead of one (the fold is latency-bound), each row's in the order of [`contrast`], so
/// the same bits.
fn contrasts(patches: ArrayView2<f32>, epsilon: f64) -> Vec<(f64, f64)> {
    let d = patches.ncols();
    let Some(all) = patches.as_slice() else {
        let rows = patches.rows().into_iter();
        return rows.map(|r| contrast(r, d as f64, epsilon)).collect();
    };
    let mut out = Vec::with_capacity(patches.nrows());
    let mut quads = all.chunks_exact(4 * d);
    for quad in quads.by_ref() {
        let (r0, rest) = quad.split_at(d);
        let (r1, rest) = rest.split_at(d);
        let (r2, r3) = rest.split_at(d);
        let (mut s, mut s2) = ([0.0f64; 4], [0.0f64; 4]);
        for (((&a, &b), &c), &e) in r0.iter().zip(r1).zip(r2).zip(r3) {
            for (i, v) in [a, b, c, e].into_iter().enumerate() {
                let v = v as f64;
                s[i] += v;
                s2[i] += v * v;
            }
        }
        out.extend((0..4).map(|i| contrast_of_sums(s[i], s2[i], d as f64, epsilon)));
    }
    let tail = quads.remainder().chunks_exact(d);
    out.extend(tail.map(|r| contrast(ArrayView1::from(r), d as f64, epsilon)));
    out
}

/// z ← (z − m·r)·scale: a position's responses corrected for its patch's contrast
/// normalization (two roundings a term, no FMA, on every path).
fn correct_response(z: &mut [f32], r: &[f32], m: f32, scale: f32) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::dispatch::selected() != crate::kernels::dispatch::KernelPath::Scalar {
        // SAFETY: the AVX2 and AVX-512 paths run on CPUs with AVX2.
        return unsafe { correct_response_avx2(z, r, m, scale) };
    }
    correct_response_portable(z, r, m, scale)
}

/// The portable loop, compiled for AVX2 (8 lanes; the same operations, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn correct_response_avx2(z: &mut [f32], r: &[f32], m: f32, scale: f32) {
    correct_response_portable(z, r, m, scale)
}

#[inline(always)]
fn correct_response_portable(z: &mut [f32], r: &[f32], m: f32, scale: f32) {
    for (zk, &rk) in z.iter_mut().zip(r) {
        *zk = (*zk - m * rk) * scale;
    }
}

/// Contrast normalization of patches in place: each row x ← (x − m) / √(v + ε_c).
pub fn normalize_contrast(patches: &mut Array2<f32>, epsilon: f64) {
    let d = patches.ncols() as f64;
    for mut row in patches.rows_mut() {
        let (m, scale) = contrast(row.view(), d, epsilon);
        row.mapv_inplace(|v| ((v as f64 - m) * scale) as f32);
    }
}

/// Every patch of an image (stride s) as the rows of a matrix, each in (y, x, channel) order.
/// (positions, p²c)
pub fn im2col(image: ArrayView1<f32>, g: &ConvGeometry) -> Array2<f32> {
    im2col_rows(image, g, 0..g.map_size().0)
}

/// The patches of the map rows `ys` (all their positions), as [`im2col`].  (|ys|·mw, p²c)
fn im2col_rows(
    image: ArrayView1<f32>,
    g: &ConvGeometry,
    ys: std::ops::Range<usize>,
) -> Array2<f32> {
    let mut out = Vec::new();
    im2col_rows_into(image, g, ys, &mut out).to_owned()
}

/// [`im2col_rows`] into a reused buffer (grown, never shrunk).
fn im2col_rows_into<'a>(
    image: ArrayView1<f32>,
    g: &ConvGeometry,
    ys: std::ops::Range<usize>,
    buf: &'a mut Vec<f32>,
) -> ArrayView2<'a, f32> {
    let (_, mw) = g.map_size();
    let (p, c, w) = (g.patch_size, g.channels, g.image_width);
    let (len, line) = (g.patch_len(), p * c);
    let image = image
        .as_slice()
        .map_or_else(|| image.to_vec().into(), std::borrow::Cow::from);
    let positions = ys.len() * mw;
    if buf.len() < positions * len {
        buf.resize(positions * len, 0.0);
    }
    let out = &mut buf[..positions * len];
    // Plain slices: an ndarray slice per patch line costs more than copying its p·c values.
    for (pos, row) in out.chunks_exact_mut(len).enumerate() {
        let (y0, x0) = ((ys.start + pos / mw) * g.stride, (pos % mw) * g.stride);
        for (dy, dst) in row.chunks_exact_mut(line).enumerate() {
            let start = ((y0 + dy) * w + x0) * c;
            dst.copy_from_slice(&image[start..start + line]);
        }
    }
    ArrayView2::from_shape((positions, len), out).expect("im2col: (positions, p²c)")
}

/// Map rows per band of [`ConvFeatures::pool_image`]: the band's responses (rows·mw × K f32)
/// stay within 8 MiB, so a small image is one GEMM call (small-m calls cost the GEMM's set-up
/// many times).
pub fn band_rows(mw: usize, filters: usize, mh: usize) -> usize {
    ((1 << 21) / (mw * filters).max(1)).clamp(1, mh)
}

/// Map rows per band of [`ConvFeatures::for_each_map_band`] (a large scene's maps, band by
/// band): the band's patches, responses and maps (`per_position` f32 a position) stay within
/// 2 MiB, near the cache, and one band's buffers serve the next. Bands of 8 MiB of
/// responses, as [`band_rows`], cost a pyramid search of a 640×480 colour photo a third of
/// its time in the first touches of fresh pages and in copies to memory (issue #33).
pub fn map_band_rows(mw: usize, per_position: usize, mh: usize) -> usize {
    ((1 << 19) / (mw * per_position).max(1)).clamp(1, mh)
}

/// One worker's reused buffers for [`ConvFeatures::pool_image`]: the patches of a chunk of
/// map rows and their responses (every element is written before it is read).
#[derive(Default)]
struct Scratch {
    patches: Vec<f32>,
    z: Vec<f32>,
}

/// A (rows, cols) view of the start of `buf`, grown to fit.
fn matrix_in(buf: &mut Vec<f32>, rows: usize, cols: usize) -> ArrayViewMut2<'_, f32> {
    if buf.len() < rows * cols {
        buf.resize(rows * cols, 0.0);
    }
    ArrayViewMut2::from_shape((rows, cols), &mut buf[..rows * cols]).expect("(rows, cols)")
}

/// x ← (x − mean) / std, column by column (a zero std leaves the column at 0).
pub fn standardize(x: &mut Array2<f32>, mean: &Array1<f32>, std: &Array1<f32>) {
    for mut row in x.rows_mut() {
        row.iter_mut()
            .zip(mean.iter().zip(std))
            .for_each(|(v, (&m, &s))| *v = standardized(*v, m, s));
    }
}

/// [`standardize`] of one row.
pub fn standardize_row(row: &mut [f32], mean: ArrayView1<f32>, std: ArrayView1<f32>) {
    row.iter_mut()
        .zip(mean.iter().zip(std))
        .for_each(|(v, (&m, &s))| *v = standardized(*v, m, s));
}

/// (v − m) / s, or 0 where s = 0.
fn standardized(v: f32, m: f32, s: f32) -> f32 {
    if s > 0.0 {
        (v - m) / s
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry(pooling: Pooling) -> ConvGeometry {
        ConvGeometry {
            pooling,
            ..ConvGeometry::mean_pooled((9, 7, 2), 3, 2, 2)
        }
    }

    fn parts(g: &ConvGeometry, k: usize) -> ConvParts {
        let d = g.patch_len();
        let f = |i: usize, j: usize, m: usize| (((i * 31 + j * 17 + m) % 23) as f32 - 11.0) / 23.0;
        ConvParts {
            zca_mean: Array1::from_shape_fn(d, |i| f(i, 0, 1) * 0.1),
            zca: Array2::from_shape_fn(
                (d, d),
                |(i, j)| if i == j { 1.0 } else { f(i, j, 2) * 0.2 },
            ),
            weights: Array2::from_shape_fn((k, d), |(i, j)| f(i, j, 3)),
            bias: Array1::from_shape_fn(k, |i| f(i, 0, 4)),
            feature_mean: Array1::zeros(k * g.grid * g.grid),
            feature_std: Array1::ones(k * g.grid * g.grid),
        }
    }

    /// The definition, step by step and unfolded, for one image.
    fn reference(g: &ConvGeometry, p: &ConvParts, image: &[f32]) -> Vec<f32> {
        let (mh, mw) = g.map_size();
        let k = p.weights.nrows();
        let mut maps = Array2::<f32>::zeros((mh * mw, k * g.maps_per_filter()));
        for my in 0..mh {
            for mx in 0..mw {
                let mut x = Vec::new();
                for dy in 0..g.patch_size {
                    for dx in 0..g.patch_size {
                        for ch in 0..g.channels {
                            let (y, xx) = (my * g.stride + dy, mx * g.stride + dx);
                            x.push(image[(y * g.image_width + xx) * g.channels + ch] as f64);
                        }
                    }
                }
                let d = x.len() as f64;
                let m = x.iter().sum::<f64>() / d;
                let v = x.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / d;
                let xhat: Vec<f64> = x
                    .iter()
                    .map(|a| (a - m) / (v + g.contrast_epsilon).sqrt())
                    .collect();
                let white: Vec<f64> = (0..x.len())
                    .map(|i| {
                        (0..x.len())
                            .map(|j| p.zca[[i, j]] as f64 * (xhat[j] - p.zca_mean[j] as f64))
                            .sum()
                    })
                    .collect();
                for j in 0..k {
                    let w = p.weights.row(j).mapv(f64::from);
                    let wx: f64 = (0..x.len()).map(|i| w[i] * white[i]).sum();
                    let pos = my * mw + mx;
                    if g.encoder == Encoder::Sigmoid {
                        let z = wx + p.bias[j] as f64;
                        maps[[pos, j]] = (1.0 / (1.0 + (-z).exp())) as f32;
                        continue;
                    }
                    let z = wx / w.dot(&w).sqrt();
                    maps[[pos, j]] = (z - g.threshold).max(0.0) as f32;
                    if g.split {
                        maps[[pos, k + j]] = (-z - g.threshold).max(0.0) as f32;
                    }
                }
            }
        }
        let mut out = Vec::new();
        for ys in cells(mh, g.grid) {
            for xs in cells(mw, g.grid) {
                for j in 0..k * g.maps_per_filter() {
                    let vals: Vec<f32> = ys
                        .clone()
                        .flat_map(|y| xs.clone().map(move |x| (y, x)))
                        .map(|(y, x)| maps[[y * mw + x, j]])
                        .collect();
                    out.push(match g.pooling {
                        Pooling::Sum => vals.iter().sum::<f32>(),
                        Pooling::Mean => vals.iter().sum::<f32>() / vals.len() as f32,
                        Pooling::Max => vals.iter().cloned().fold(f32::MIN, f32::max),
                    });
                }
            }
        }
        out
    }

    #[test]
    fn the_folded_transform_matches_the_definition() {
        let soft = |split| ConvGeometry {
            encoder: Encoder::SoftThreshold,
            threshold: 0.25,
            split,
            ..geometry(Pooling::Sum)
        };
        let geometries = [
            geometry(Pooling::Mean),
            geometry(Pooling::Max),
            geometry(Pooling::Sum),
            soft(false),
            soft(true),
        ];
        for g in geometries {
            let pooling = g.pooling;
            let mut p = parts(&g, 5);
            let pooled = 5 * g.maps_per_filter() * g.grid * g.grid;
            p.feature_mean = Array1::zeros(pooled);
            p.feature_std = Array1::ones(pooled);
            let conv = ConvFeatures::new(g.clone(), p.clone()).unwrap();
            let images = Array2::from_shape_fn((3, g.input_len()), |(i, j)| {
                ((i * 7 + j * 13) % 29) as f32 / 29.0
            });
            let got = conv.pooled(images.view());
            for (i, img) in images.rows().into_iter().enumerate() {
                let want = reference(&g, &p, img.as_slice().unwrap());
                assert_eq!(got.row(i).len(), want.len());
                for (a, b) in got.row(i).iter().zip(&want) {
                    // Sums of 8 positions: 8× the tolerance of one.
                    assert!(
                        (a - b).abs() < 2e-4,
                        "{pooling:?} {:?}: {a} vs {b}",
                        g.encoder
                    );
                }
            }
        }
    }

    #[test]
    fn map_bands_hold_the_bits_of_the_whole_images_maps() {
        for split in [false, true] {
            let g = ConvGeometry {
                image_height: 23,
                image_width: 11,
                stride: 1,
                encoder: if split {
                    Encoder::SoftThreshold
                } else {
                    Encoder::Sigmoid
                },
                threshold: if split { 0.25 } else { 0.0 },
                split,
                ..geometry(Pooling::Sum)
            };
            let mut p = parts(&g, 5);
            let pooled = 5 * g.maps_per_filter() * g.grid * g.grid;
            p.feature_mean = Array1::zeros(pooled);
            p.feature_std = Array1::ones(pooled);
            let conv = ConvFeatures::new(g.clone(), p).unwrap();
            let image = Array1::from_shape_fn(g.input_len(), |j| ((j * 13) % 29) as f32 / 29.0);
            let whole = conv.maps(image.view());
            let (mh, mw) = g.map_size();
            // Bands of 1, 4 (the last one short) and all 21 map rows.
            for rows in [1, 4, mh] {
                let mut got = vec![];
                conv.map_bands(image.view(), rows, |y0, band| {
                    assert_eq!(y0 * mw, got.len() / conv.n_maps());
                    assert!(band.nrows() <= rows * mw);
                    got.extend(band.iter().copied());
                });
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&got),
                    bits(whole.as_slice().unwrap()),
                    "bands of {rows}"
                );
            }
        }
    }

    #[test]
    fn cells_split_evenly_and_bad_geometry_is_refused() {
        let c: Vec<_> = cells(7, 3).collect();
        assert_eq!(c, vec![0..2, 2..4, 4..7]);
        let mut g = geometry(Pooling::Mean);
        g.patch_size = 8;
        assert!(g.check().unwrap_err().contains("exceeds"));
        let g = geometry(Pooling::Mean);
        let mut p = parts(&g, 4);
        p.bias = Array1::zeros(3);
        assert!(ConvFeatures::new(g, p).is_err());
    }

    #[test]
    fn contrast_normalized_patches_have_zero_mean_and_unit_variance() {
        let mut x = Array2::from_shape_fn((4, 12), |(i, j)| (i * j) as f32 + 0.5 * j as f32);
        normalize_contrast(&mut x, 0.0);
        for row in x.rows() {
            let m = row.mean().unwrap();
            let v = row.mapv(|a| (a - m) * (a - m)).mean().unwrap();
            assert!(m.abs() < 1e-5 && (v - 1.0).abs() < 1e-4, "{m} {v}");
        }
    }
}
