//! Fine-tuning through the features (issue #25): a network trained on convolutional
//! features, then its filters and every layer above them trained together by
//! back-propagation through the pooling ([`crate::network::conv_finetune`], the cost and its
//! gradient), with the fine-tuning optimizer of the network's [`TrainConfig`].
//!
//! The standardization of the pooled features (fitted before) is kept as it is, so the
//! network's input keeps its meaning; λ_f (`finetune_filter_decay`) keeps the filters near
//! those they started from (Li et al., "Explicit Inductive Bias for Transfer Learning with
//! Convolutional Networks", ICML 2018: L2-SP).

use super::checkpoint::Opaque;
use super::train::{stage, Checkpointing, StageReport, TrainConfig, TrainObserver};
use crate::error::{Error, Result};
use crate::network::conv::{ConvFeatures, ConvParts};
use crate::network::conv_finetune::{normalized_patches, ConvFinetuneObjective};
use crate::network::objective::Objective;
use crate::network::stack::{FinetuneDecay, StackedNetwork};
use ndarray::{Array1, Array2, ArrayView2};
use rand::Rng;

/// The stage's name in reports and progress.
pub const STAGE: &str = "fine-tuning through features";

/// An upper estimate of the bytes fine-tuning `conv` and a network of `network_params`
/// parameters through `images` images needs (f32): the contrast-normalized patches of every
/// image, θ with its optimizer history, and per thread one image's responses, maps and their
/// deltas.
pub fn memory_bytes(
    conv: &ConvFeatures,
    images: usize,
    network_params: usize,
    cfg: &TrainConfig,
) -> u64 {
    let g = &conv.geometry;
    let (mh, mw) = g.map_size();
    let positions = (mh * mw) as u64;
    let d = g.patch_len() as u64;
    let k = conv.n_filters() as u64;
    let patches = (images as u64).saturating_mul(positions).saturating_mul(d);
    let theta = (k * d + k + network_params as u64)
        .saturating_mul(2 * cfg.finetune.lbfgs_history as u64 + 6);
    let maps = k * g.maps_per_filter() as u64;
    let per_thread = positions
        .saturating_mul(2 * k + 2 * maps)
        .saturating_add(k * d)
        .saturating_mul(rayon::current_num_threads() as u64);
    [patches, theta, per_thread]
        .into_iter()
        .fold(0u64, u64::saturating_add)
        .saturating_mul(4)
}

/// Fine-tunes `conv`'s filters and `network` together on the labelled `images` (rows, the
/// transform's input) with `cfg.finetune`; returns the fine-tuned transform and the stage's
/// report (`network` is updated in place).
pub fn finetune_through_features(
    conv: &ConvFeatures,
    network: &mut StackedNetwork<f32>,
    images: ArrayView2<f32>,
    labels: &[usize],
    cfg: &TrainConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(ConvFeatures, StageReport)> {
    let g = &conv.geometry;
    if images.ncols() != g.input_len() {
        return Err(Error::Shape(format!(
            "images of {} values for features of {}×{}×{} images",
            images.ncols(),
            g.image_height,
            g.image_width,
            g.channels
        )));
    }
    let patches = normalized_patches::<f32>(images, g);
    let decay = FinetuneDecay {
        softmax: cfg.softmax_weight_decay,
        encoders: cfg.finetune_encoder_weight_decay,
    };
    let sizes = network.layer_sizes();
    let mut objective = ConvFinetuneObjective::new(
        g,
        &conv.parts,
        patches.view(),
        labels,
        &sizes,
        decay,
        cfg.finetune_filter_decay,
    )?;
    let parts = &conv.parts;
    let mut start: Vec<f32> = parts.weights.iter().chain(&parts.bias).copied().collect();
    start.extend(network.to_finetune_theta());
    debug_assert_eq!(start.len(), objective.num_params());
    let mut off = Checkpointing::off();
    let index = cfg.hidden_sizes.len() + 1;
    let (theta, report) = stage(
        index,
        STAGE,
        &cfg.finetune,
        &mut objective,
        |_| start,
        &mut Opaque(rng),
        observer,
        &mut off,
    )?;
    let (k, d) = parts.weights.dim();
    network.set_finetune_theta(&theta[k * d + k..]);
    let tuned = ConvParts {
        weights: Array2::from_shape_vec((k, d), theta[..k * d].to_vec()).expect("(K, d)"),
        bias: Array1::from(theta[k * d..k * d + k].to_vec()),
        ..parts.clone()
    };
    let features = ConvFeatures::new(g.clone(), tuned).map_err(Error::InvalidParameter)?;
    Ok((features, report))
}
