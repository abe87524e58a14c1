//! Learning convolutional features (UFLDL's "linear decoders" and "convolution and pooling"
//! exercises; Coates, Lee & Ng, AISTATS 2011): random p×p×c patches of the training images,
//! contrast-normalized, ZCA-whitened, and a sparse auto-encoder with a linear (`purelin`)
//! decoder trained on them; its K encoder units become the filters of
//! [`crate::network::conv::ConvFeatures`], whose pooled outputs are then standardized with
//! the training images' statistics.
//!
//! ZCA whitening with ε (Bell & Sejnowski 1997; UFLDL "Whitening"): with Σ = U·diag(λ)·Uᵀ the
//! covariance of the normalized patches, W_zca = U·diag(1/√(λ + ε))·Uᵀ, so that the whitened
//! patches W_zca·(x − μ) have covariance U·diag(λ/(λ + ε))·Uᵀ: the identity on the directions
//! whose variance is well above ε, shrunk on those below it.

use super::dictionary::{random_patches, spherical_kmeans, Dictionary, KMEANS_BLOCK};
use super::report::StageReport;
use super::train::{train_autoencoder, TrainObserver};
use crate::error::{Error, Result};
use crate::kernels::eigen::symmetric_eigen;
use crate::network::activation::Transfer;
use crate::network::autoencoder::SparseAeParams;
use crate::network::conv::{
    is_false, is_zero, normalize_contrast, standardize, ConvFeatures, ConvGeometry, ConvParts,
    Encoder, Pooling,
};
use crate::optim::OptimizerConfig;
use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The k-means' default iterations (Coates & Ng's OMP-1 code runs 10).
pub const DICTIONARY_ITERATIONS: usize = 10;

fn is_default_dictionary_iterations(n: &usize) -> bool {
    *n == DICTIONARY_ITERATIONS
}

/// Which front end turns an image into the network's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FeatureKind {
    /// The thesis': the image's pixels, as they are.
    #[default]
    Dense,
    /// Convolutional features learned on whitened patches, pooled and standardized.
    Conv,
}

impl std::str::FromStr for FeatureKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "dense" => Ok(Self::Dense),
            "conv" => Ok(Self::Conv),
            _ => Err(format!("unknown feature kind '{s}' (dense or conv)")),
        }
    }
}

/// How the features are learned (the `[features]` table of an experiment file; with
/// `kind = "dense"`, the default, the other fields are ignored).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeaturesConfig {
    pub kind: FeatureKind,
    /// p: patches are p × p × channels.
    pub patch_size: usize,
    /// s: the step between two positions of the feature maps.
    pub stride: usize,
    /// K: the number of features (the patch auto-encoder's hidden units).
    pub features: usize,
    /// g: the maps are pooled over g × g cells.
    pub grid: usize,
    pub pooling: Pooling,
    /// ε of the ZCA whitening.
    pub zca_epsilon: f64,
    /// ε_c of the per-patch contrast normalization (inputs in [0, 1]).
    pub contrast_epsilon: f64,
    /// The encoder applied to the learned filters: the auto-encoder's sigmoid (the default)
    /// or the soft threshold max(0, ŵ·x̃ − α) (see [`crate::network::conv`]).
    #[serde(skip_serializing_if = "Encoder::is_sigmoid")]
    pub encoder: Encoder,
    /// α of the soft threshold.
    #[serde(skip_serializing_if = "is_zero")]
    pub threshold: f64,
    /// The soft threshold's polarity split (2K maps).
    #[serde(skip_serializing_if = "is_false")]
    pub split: bool,
    /// Where the K filters come from: the sparse auto-encoder (the default), spherical
    /// k-means (OMP-1) or random patches, all on the whitened patches
    /// ([`super::dictionary`]).
    #[serde(skip_serializing_if = "Dictionary::is_sparse_ae")]
    pub dictionary: Dictionary,
    /// The k-means' iterations (at most: it stops when no assignment changes).
    #[serde(skip_serializing_if = "is_default_dictionary_iterations")]
    pub dictionary_iterations: usize,
    /// Random patches the dictionary learns from.
    pub patches: usize,
    /// The patch auto-encoder: ρ, β, λ (its decoder is always `purelin`).
    pub sparsity_target: f64,
    pub sparsity_weight: f64,
    pub weight_decay: f64,
    /// Its optimizer.
    pub optimizer: OptimizerConfig,
    /// A features directory (`bidirnet features --out`) to borrow the learned patch features
    /// from instead of learning them (self-taught learning, [`super::self_taught`]): only the
    /// standardization is fitted on the task's images, and the other fields are the
    /// directory's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub from: Option<std::path::PathBuf>,
    /// With `from`: the task's pooling grid g instead of the directory's (the pooling is not
    /// learned, so it is the task's to choose).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pool_grid: Option<usize>,
}

impl Default for FeaturesConfig {
    /// UFLDL's linear-decoder exercise: 8×8 patches, 400 features, ρ = 0.035, β = 5,
    /// λ = 3e-3, ε = 0.1, 100 000 patches; here stride 1, 2×2 mean pooling and 20 000
    /// patches (what an image-folder run can afford on two cores).
    fn default() -> Self {
        Self {
            kind: FeatureKind::Dense,
            patch_size: 8,
            stride: 1,
            features: 400,
            grid: 2,
            pooling: Pooling::Mean,
            zca_epsilon: 0.1,
            contrast_epsilon: 0.01,
            encoder: Encoder::Sigmoid,
            threshold: 0.0,
            split: false,
            dictionary: Dictionary::SparseAe,
            dictionary_iterations: DICTIONARY_ITERATIONS,
            patches: 20_000,
            sparsity_target: 0.035,
            sparsity_weight: 5.0,
            weight_decay: 3e-3,
            optimizer: OptimizerConfig::default(),
            from: None,
            pool_grid: None,
        }
    }
}

impl FeaturesConfig {
    /// The thesis' front end (for `skip_serializing_if`: a dense config is not written).
    pub fn is_dense(&self) -> bool {
        self.kind == FeatureKind::Dense
    }

    /// The `--quick` variant: at most 32 features learned from 2000 patches in 25 iterations;
    /// borrowed features (`from`) are the directory's, whatever the mode.
    pub fn quick(mut self) -> Self {
        if self.from.is_some() {
            return self;
        }
        self.features = self.features.min(32);
        self.patches = self.patches.min(2000);
        self.optimizer.max_iterations = self.optimizer.max_iterations.min(25);
        self
    }

    /// Checks every field; the message names the one that is wrong.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(format!("features.{m}")));
        if self.patch_size == 0 || self.stride == 0 || self.grid == 0 {
            return bad("patch_size, stride and grid must be at least 1".into());
        }
        if self.features == 0 {
            return bad("features must be at least 1".into());
        }
        if self.from.is_some() && self.kind != FeatureKind::Conv {
            return bad("from (borrowed features) needs kind = \"conv\"".into());
        }
        match self.pool_grid {
            Some(_) if self.from.is_none() => {
                return bad("pool_grid is for borrowed features (from); set grid instead".into())
            }
            Some(0) => return bad("pool_grid must be at least 1".into()),
            _ => {}
        }
        if self.dictionary_iterations == 0 {
            return bad("dictionary_iterations must be at least 1".into());
        }
        if !self.dictionary.is_sparse_ae() && self.patches < self.features {
            return bad(format!(
                "patches ({}) must be at least features ({}) for the {} dictionary",
                self.patches,
                self.features,
                self.dictionary.name()
            ));
        }
        if self.patches < 2 {
            return bad(format!("patches must be at least 2, got {}", self.patches));
        }
        for (name, v) in [
            ("zca_epsilon", self.zca_epsilon),
            ("contrast_epsilon", self.contrast_epsilon),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        // The filters are the patch auto-encoder's random start until it iterates.
        let learns = self.kind == FeatureKind::Conv && self.from.is_none();
        if learns && self.dictionary.is_sparse_ae() && self.optimizer.max_iterations == 0 {
            return bad(
                "optimizer.max_iterations must be at least 1: 0 leaves the patch \
                 auto-encoder's random filters"
                    .into(),
            );
        }
        if let Some(bound) = self.threshold_bound() {
            if self.threshold >= bound {
                return bad(format!(
                    "threshold = {} zeroes every feature: a whitened patch answers a \
                     unit-norm filter with less than 2·p·√(3/zca_epsilon) = {bound:.3}",
                    self.threshold
                ));
            }
        }
        self.patch_params().validate()?;
        self.optimizer.validate()
    }

    /// The soft threshold α at and above which every feature is zero, for a positive
    /// ε = `zca_epsilon`: a contrast-normalized patch x has |x| ≤ √d (d = p²c, its variance
    /// made 1), so
    /// |x − μ| ≤ 2√d; the whitening's norm is at most 1/√ε (eigenvalues 1/√(λ + ε)); so
    /// |ŵ·x̃| ≤ 2√(d/ε) ≤ 2·p·√(3/ε) for at most 3 channels. `None` without the soft threshold
    /// or with ε = 0.
    pub fn threshold_bound(&self) -> Option<f64> {
        (self.encoder == Encoder::SoftThreshold && self.zca_epsilon > 0.0)
            .then(|| 2.0 * self.patch_size as f64 * (3.0 / self.zca_epsilon).sqrt())
    }

    /// An upper estimate of the bytes learning and applying the features to `images` images
    /// of geometry `g` needs (f32): the sampled patches three times (raw, whitened, the
    /// auto-encoder's activations), the d × d whitening matrices, the auto-encoder's θ with
    /// its optimizer history, one im2col buffer (positions × p²c) and K maps per thread, and
    /// the pooled features of every image (d = p²c, K = `features`).
    pub fn memory_bytes(&self, images: usize, g: &ConvGeometry) -> u64 {
        let d = g.patch_len() as u64;
        let k = self.features as u64;
        let (mh, mw) = g.map_size();
        let positions = (mh as u64).saturating_mul(mw as u64);
        let patches = match self.dictionary {
            // Raw, whitened and the auto-encoder's activations.
            Dictionary::SparseAe => (self.patches as u64)
                .saturating_mul(d.saturating_add(k))
                .saturating_mul(3),
            // Raw and whitened f32, the whitening's two f64 copies, one block of S.
            _ => (self.patches as u64)
                .saturating_mul(d)
                .saturating_mul(6)
                .saturating_add(k.saturating_mul(KMEANS_BLOCK as u64 + 4 * d)),
        };
        let zca = d.saturating_mul(d).saturating_mul(4);
        let history = 2 * self.optimizer.lbfgs_history as u64 + 6;
        let theta = k
            .saturating_mul(d)
            .saturating_mul(2)
            .saturating_mul(history);
        let threads = rayon::current_num_threads() as u64;
        let maps = k.saturating_mul(g.maps_per_filter() as u64);
        let per_image = positions
            .saturating_mul(d.saturating_add(k))
            .saturating_add(maps.saturating_mul(2 * (g.grid * g.grid) as u64))
            .saturating_mul(threads);
        let pooled = (images as u64).saturating_mul(maps.saturating_mul((g.grid * g.grid) as u64));
        [patches, zca, theta, per_image, pooled]
            .into_iter()
            .fold(0u64, u64::saturating_add)
            .saturating_mul(4)
    }

    /// The patch auto-encoder's hyper-parameters.
    pub fn patch_params(&self) -> SparseAeParams {
        SparseAeParams {
            hidden_size: self.features,
            sparsity_target: self.sparsity_target,
            sparsity_weight: self.sparsity_weight,
            weight_decay: self.weight_decay,
            decoder: Transfer::Purelin,
        }
    }

    /// The transform's geometry for images of `height` × `width` × `channels` (pooled over
    /// `pool_grid` when it is set).
    pub fn geometry(&self, height: usize, width: usize, channels: usize) -> Result<ConvGeometry> {
        let g = ConvGeometry {
            image_height: height,
            image_width: width,
            channels,
            patch_size: self.patch_size,
            stride: self.stride,
            grid: self.pool_grid.unwrap_or(self.grid),
            pooling: self.pooling,
            contrast_epsilon: self.contrast_epsilon,
            encoder: self.encoder,
            threshold: self.threshold,
            split: self.split,
        };
        g.check()
            .map_err(|m| Error::InvalidParameter(format!("features: {m}")))?;
        Ok(g)
    }
}

/// `count` random p×p×c patches of the images (rows, channels last), each from a random
/// image at a random position.  (count, p²c)
pub fn sample_patches(
    images: ArrayView2<f32>,
    g: &ConvGeometry,
    count: usize,
    rng: &mut impl Rng,
) -> Array2<f32> {
    let (p, c, w) = (g.patch_size, g.channels, g.image_width);
    let mut out = Array2::zeros((count, g.patch_len()));
    for mut row in out.rows_mut() {
        let img = images.row(rng.random_range(0..images.nrows()));
        let y0 = rng.random_range(0..=g.image_height - p);
        let x0 = rng.random_range(0..=w - p);
        for dy in 0..p {
            let start = ((y0 + dy) * w + x0) * c;
            row.slice_mut(ndarray::s![dy * p * c..(dy + 1) * p * c])
                .assign(&img.slice(ndarray::s![start..start + p * c]));
        }
    }
    out
}

/// ZCA whitening of the rows of `x`: their mean μ and W_zca = U·diag(1/√(λ + ε))·Uᵀ.
pub fn zca(x: ArrayView2<f32>, epsilon: f64) -> Result<(Array1<f32>, Array2<f32>)> {
    let n = x.nrows() as f64;
    let x64 = x.mapv(f64::from);
    let mean = x64
        .mean_axis(Axis(0))
        .ok_or_else(|| Error::Shape("no patches".into()))?;
    let centred = &x64 - &mean;
    let cov = centred.t().dot(&centred) / n;
    let e = symmetric_eigen(cov.view())
        .ok_or_else(|| Error::InvalidParameter("the patch covariance is not finite".into()))?;
    let scale = e.values.mapv(|l| 1.0 / (l.max(0.0) + epsilon).sqrt());
    let w = (&e.vectors * &scale).dot(&e.vectors.t());
    if w.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter(format!(
            "features.zca_epsilon = {epsilon} leaves the whitening singular; use a positive ε"
        )));
    }
    Ok((mean.mapv(|v| v as f32), w.mapv(|v| v as f32)))
}

/// What [`learn_conv_features`] learned, with the training images already transformed.
#[derive(Debug)]
pub struct LearnedFeatures {
    pub features: ConvFeatures,
    /// The patch auto-encoder's stage report (none for borrowed features).
    pub report: Option<StageReport>,
    /// `features.transform(images)`, computed once while fitting the statistics.  (n, K·g²)
    pub train_features: Array2<f32>,
    /// Wall-clock time of encoding the training images.
    pub encoding_seconds: f64,
}

/// Learns the features on `images` ((n, h·w·c), values in [0, 1]) and the statistics that
/// standardize them.
pub fn learn_conv_features(
    images: ArrayView2<f32>,
    (height, width, channels): (usize, usize, usize),
    cfg: &FeaturesConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<LearnedFeatures> {
    let learned = learn_patches(images, (height, width, channels), cfg, rng, observer)?;
    let mut fitted = fit_standardization(images, learned.geometry, learned.parts, observer)?;
    fitted.report = Some(learned.report);
    Ok(fitted)
}

/// What [`learn_patches`] learned: the whitening and the patch encoder (no statistics yet).
#[derive(Debug)]
pub struct LearnedPatches {
    /// The transform's geometry for the images learned from.
    pub geometry: ConvGeometry,
    /// μ, W_zca, W and b; `feature_mean` and `feature_std` empty.
    pub parts: ConvParts,
    /// The patch auto-encoder's stage report.
    pub report: StageReport,
}

/// The unsupervised half of [`learn_conv_features`]: random patches of `images`,
/// contrast-normalized and ZCA-whitened, and the sparse auto-encoder trained on them.
pub fn learn_patches(
    images: ArrayView2<f32>,
    (height, width, channels): (usize, usize, usize),
    cfg: &FeaturesConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<LearnedPatches> {
    cfg.validate()?;
    let g = cfg.geometry(height, width, channels)?;
    if images.ncols() != g.input_len() || images.nrows() == 0 {
        return Err(Error::Shape(format!(
            "{} images of {} values, expected at least one of {height}×{width}×{channels}",
            images.nrows(),
            images.ncols()
        )));
    }
    crate::io::check_memory(
        "the convolutional features",
        cfg.memory_bytes(images.nrows(), &g),
    )?;
    let mut patches = sample_patches(images, &g, cfg.patches, rng);
    normalize_contrast(&mut patches, cfg.contrast_epsilon);
    let (zca_mean, zca_matrix) = zca(patches.view(), cfg.zca_epsilon)?;
    let white = (&patches - &zca_mean).dot(&zca_matrix.t());
    drop(patches);
    let (weights, bias, report) = learn_dictionary(white.view(), cfg, rng, observer)?;
    let parts = ConvParts {
        zca_mean,
        zca: zca_matrix,
        weights,
        bias,
        feature_mean: Array1::zeros(0),
        feature_std: Array1::zeros(0),
    };
    Ok(LearnedPatches {
        geometry: g,
        parts,
        report,
    })
}

/// The K filters W (K, p²c) and biases b (K) that `cfg.dictionary` learns on the whitened
/// patches `white` (N, p²c): the sparse auto-encoder's encoder, or a k-means or random-patch
/// dictionary D with b = 0 (the soft threshold ignores b and scales W to unit norm anyway;
/// D's rows already are). Random patches learn nothing: their report has no iterations.
fn learn_dictionary(
    white: ArrayView2<f32>,
    cfg: &FeaturesConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(Array2<f32>, Array1<f32>, StageReport)> {
    let k = cfg.features;
    let (d, report) = match cfg.dictionary {
        Dictionary::SparseAe => {
            let (ae, report) = train_autoencoder(
                white,
                &cfg.patch_params(),
                &cfg.optimizer,
                "patch features",
                rng,
                observer,
            )?;
            return Ok((ae.w1, ae.b1, report));
        }
        Dictionary::Kmeans => spherical_kmeans(white, k, cfg.dictionary_iterations, rng, observer)?,
        Dictionary::RandomPatches => {
            let clock = std::time::Instant::now();
            let d = random_patches(white, k, rng)?;
            let report = StageReport {
                stage: "patch features".into(),
                optimizer: "random patches".into(),
                optimization: crate::optim::OptimReport {
                    iterations: 0,
                    evaluations: 0,
                    initial_cost: 0.0,
                    final_cost: 0.0,
                    stop: crate::optim::StopReason::MaxIterations,
                    history: Vec::new(),
                },
                seconds: clock.elapsed().as_secs_f64(),
            };
            (d, report)
        }
    };
    Ok((d, Array1::zeros(k), report))
}

/// The transform of `parts` (their statistics ignored) on geometry `g`, with the mean and σ
/// of each pooled feature over `images` ((n, h·w·c) of `g`'s size), and `images`
/// transformed (no stage report: the caller's, if any).
pub fn fit_standardization(
    images: ArrayView2<f32>,
    g: ConvGeometry,
    mut parts: ConvParts,
    observer: &mut dyn TrainObserver,
) -> Result<LearnedFeatures> {
    if images.ncols() != g.input_len() || images.nrows() == 0 {
        return Err(Error::Shape(format!(
            "{} images of {} values, expected at least one of {}×{}×{}",
            images.nrows(),
            images.ncols(),
            g.image_height,
            g.image_width,
            g.channels
        )));
    }
    let pooled_len = parts.weights.nrows() * g.maps_per_filter() * g.grid * g.grid;
    parts.feature_mean = Array1::zeros(pooled_len);
    parts.feature_std = Array1::ones(pooled_len);
    let unscaled = ConvFeatures::new(g.clone(), parts).map_err(Error::InvalidParameter)?;
    let clock = std::time::Instant::now();
    let mut pooled = pooled_with_progress(&unscaled, images, "encoding training images", observer)?;
    let encoding_seconds = clock.elapsed().as_secs_f64();
    let (mean, std) = column_mean_std(pooled.view());
    standardize(&mut pooled, &mean, &std);
    let mut parts = unscaled.parts;
    parts.feature_mean = mean;
    parts.feature_std = std;
    let conv = ConvFeatures::new(g, parts).map_err(Error::InvalidParameter)?;
    Ok(LearnedFeatures {
        features: conv,
        report: None,
        train_features: pooled,
        encoding_seconds,
    })
}

/// Images encoded between two progress reports.
const ENCODE_CHUNK: usize = 1024;

/// [`ConvFeatures::pooled`] with progress: the images in chunks of [`ENCODE_CHUNK`] (each
/// chunk in parallel), reported to `observer` as the items of `stage`.
pub fn pooled_with_progress(
    conv: &ConvFeatures,
    images: ArrayView2<f32>,
    stage: &str,
    observer: &mut dyn TrainObserver,
) -> Result<Array2<f32>> {
    let (n, len) = (images.nrows(), conv.output_len());
    let what = format!("the {stage}' features");
    let zeros = crate::io::try_zeroed(&what, n.saturating_mul(len))?;
    let mut out = Array2::from_shape_vec((n, len), zeros)
        .map_err(|e| Error::Shape(format!("{what}: {e}")))?;
    observer.items(stage, 0, n);
    for start in (0..n).step_by(ENCODE_CHUNK) {
        let rows = start..(start + ENCODE_CHUNK).min(n);
        let end = rows.end;
        conv.pooled_into(
            images.slice(ndarray::s![rows.clone(), ..]),
            out.slice_mut(ndarray::s![rows, ..]),
        );
        observer.items(stage, end, n);
    }
    Ok(out)
}

/// [`ConvFeatures::transform`] with the progress of [`pooled_with_progress`].
pub fn transform_with_progress(
    conv: &ConvFeatures,
    images: ArrayView2<f32>,
    stage: &str,
    observer: &mut dyn TrainObserver,
) -> Result<Array2<f32>> {
    let mut f = pooled_with_progress(conv, images, stage, observer)?;
    standardize(&mut f, &conv.parts.feature_mean, &conv.parts.feature_std);
    Ok(f)
}

/// The mean and (population) standard deviation of every column, in f64: each column's sum
/// over the rows in order, then its squared deviations likewise (no f64 copy of `x`; columns
/// in parallel blocks, so the bits do not depend on the thread count).
pub fn column_mean_std(x: ArrayView2<f32>) -> (Array1<f32>, Array1<f32>) {
    let n = x.nrows().max(1) as f64;
    let block = 256;
    let blocks: Vec<(Vec<f32>, Vec<f32>)> = (0..x.ncols().div_ceil(block))
        .into_par_iter()
        .map(|b| {
            let cols = b * block..((b + 1) * block).min(x.ncols());
            let part = x.slice(ndarray::s![.., cols]);
            let mut sum = vec![0.0f64; part.ncols()];
            for row in part.rows() {
                sum.iter_mut().zip(row).for_each(|(s, &v)| *s += v as f64);
            }
            let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
            let mut dev = vec![0.0f64; part.ncols()];
            for row in part.rows() {
                for ((d, &v), m) in dev.iter_mut().zip(row).zip(&mean) {
                    let c = v as f64 - m;
                    *d += c * c;
                }
            }
            let std = dev.iter().map(|d| (d / n).sqrt() as f32).collect();
            (mean.iter().map(|&m| m as f32).collect(), std)
        })
        .collect();
    let (mean, std): (Vec<Vec<f32>>, Vec<Vec<f32>>) = blocks.into_iter().unzip();
    (Array1::from(mean.concat()), Array1::from(std.concat()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::train::Silent;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Correlated patches: a few latent factors mixed into 16 values, plus a little noise.
    fn correlated(n: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
        let mix = Array2::from_shape_fn((3, 16), |(i, j)| ((i * 5 + j * 3) % 7) as f32 / 7.0 - 0.4);
        let z = Array2::from_shape_simple_fn((n, 3), || rng.random_range(-1.0f32..1.0));
        let noise = Array2::from_shape_simple_fn((n, 16), || rng.random_range(-0.3f32..0.3));
        z.dot(&mix) + noise + 0.5
    }

    #[test]
    fn whitened_patches_have_identity_covariance_up_to_epsilon() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x = correlated(4000, &mut rng);
        let eps = 1e-3;
        let (mean, w) = zca(x.view(), eps).unwrap();
        let white = (&x - &mean).mapv(f64::from).dot(&w.t().mapv(f64::from));
        let cov = white.t().dot(&white) / x.nrows() as f64;
        // Each eigenvalue λ of Σ becomes λ / (λ + ε): within ε / λ_min of 1. The smallest
        // variance here is the noise's, 0.3² / 3 = 0.03, so ε / λ_min ≈ 0.033.
        for i in 0..16 {
            for j in 0..16 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (cov[[i, j]] - want).abs() < 0.05,
                    "cov[{i},{j}] = {}",
                    cov[[i, j]]
                );
            }
        }
        // ZCA is symmetric: the whitening that stays closest to the input.
        assert!((&w - &w.t()).iter().all(|v| v.abs() < 1e-4));
    }

    #[test]
    fn learned_features_transform_training_images_to_standardized_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let images =
            Array2::from_shape_simple_fn((12, 10 * 12 * 3), || rng.random_range(0.0f32..1.0));
        let cfg = FeaturesConfig {
            kind: FeatureKind::Conv,
            patch_size: 4,
            stride: 2,
            features: 6,
            patches: 300,
            optimizer: OptimizerConfig {
                max_iterations: 20,
                ..OptimizerConfig::default()
            },
            ..FeaturesConfig::default()
        };
        let learned =
            learn_conv_features(images.view(), (10, 12, 3), &cfg, &mut rng, &mut Silent).unwrap();
        assert_eq!(learned.report.unwrap().stage, "patch features");
        let f = learned.features.transform(images.view());
        assert_eq!(f, learned.train_features);
        assert_eq!(f.dim(), (12, 6 * 2 * 2));
        for col in f.columns() {
            assert!(col.mean().unwrap().abs() < 1e-4);
        }
        let bad = FeaturesConfig {
            patches: 1,
            ..cfg.clone()
        };
        let err = learn_conv_features(images.view(), (10, 12, 3), &bad, &mut rng, &mut Silent);
        assert!(err.unwrap_err().to_string().contains("features.patches"));
        let wide = FeaturesConfig {
            patch_size: 11,
            ..cfg
        };
        let err = learn_conv_features(images.view(), (10, 12, 3), &wide, &mut rng, &mut Silent);
        assert!(err.unwrap_err().to_string().contains("exceeds"));
    }
    #[test]
    fn kmeans_and_random_dictionaries_feed_the_same_soft_threshold_encoder() {
        // Images the size of one patch: one position, one pooling cell, so each pooled
        // value is the encoder on that patch, max(0, ±d·x̃ − α) with x̃ = W_zca(x̂ − μ).
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let images =
            Array2::from_shape_simple_fn((40, 4 * 4 * 3), || rng.random_range(0.0f32..1.0));
        for dictionary in [Dictionary::Kmeans, Dictionary::RandomPatches] {
            let cfg = FeaturesConfig {
                kind: FeatureKind::Conv,
                patch_size: 4,
                features: 5,
                grid: 1,
                pooling: Pooling::Sum,
                encoder: Encoder::SoftThreshold,
                threshold: 0.25,
                split: true,
                patches: 200,
                dictionary,
                ..FeaturesConfig::default()
            };
            let learned =
                learn_conv_features(images.view(), (4, 4, 3), &cfg, &mut rng, &mut Silent).unwrap();
            let parts = &learned.features.parts;
            assert_eq!(parts.bias, Array1::<f32>::zeros(5));
            for row in parts.weights.rows() {
                assert!(
                    (row.dot(&row) - 1.0).abs() < 1e-5,
                    "{dictionary:?}: unit atoms"
                );
            }
            let pooled = learned.features.pooled(images.view());
            let mut x = images.clone();
            normalize_contrast(&mut x, cfg.contrast_epsilon);
            let white = (&x - &parts.zca_mean).dot(&parts.zca.t());
            let s = white.dot(&parts.weights.t()); // (40, K)
            for i in 0..40 {
                for k in 0..5 {
                    let want = [(s[[i, k]] - 0.25).max(0.0), (-s[[i, k]] - 0.25).max(0.0)];
                    let got = [pooled[[i, k]], pooled[[i, 5 + k]]];
                    for (g, w) in got.iter().zip(want) {
                        assert!((g - w).abs() < 1e-4, "{dictionary:?} [{i},{k}]: {g} vs {w}");
                    }
                }
            }
        }
        // The default (the sparse auto-encoder) writes neither new key, so the configs
        // recorded in earlier models and features directories are unchanged.
        let json = serde_json::to_string(&FeaturesConfig::default()).unwrap();
        assert!(!json.contains("dictionary"), "{json}");
        let km: FeaturesConfig =
            toml::from_str("dictionary = \"kmeans\"\ndictionary_iterations = 3").unwrap();
        assert_eq!(
            (km.dictionary, km.dictionary_iterations),
            (Dictionary::Kmeans, 3)
        );
        assert!(toml::from_str::<FeaturesConfig>("dictionary = \"omp\"").is_err());
    }
}
