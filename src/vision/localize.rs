//! The randomized block localizer of the thesis (Section 4.2, "Randomized Object Detector",
//! Figure 14): "random sized blocks of image containing a certain object are used and passed
//! through the classifier to detect the object". The thesis reports 1 to 13 seconds per
//! object; the goal here is a median under 20 ms on a 640×480 scene.
//!
//! # Algorithm
//!
//! Let `m = min(W, H)` for a `W×H` scene. Each block is a **square** whose side is drawn
//! uniformly (integer pixels) in `[⌈min_block·m⌉, ⌊max_block·m⌋]`, then its top-left corner
//! uniformly among the positions that keep the block inside the scene: `x ∈ [0, W − s]`,
//! `y ∈ [0, H − s]`. Blocks are square because the classifier was trained on images resized
//! to `S×S` ([`crate::data::image_to_input`]); a non-square block would be stretched and look
//! unlike any training image. The three numbers of a block (side, x, y, in that order) are
//! the only draws from the caller's `rng`, block after block, so the sequence of blocks is a
//! function of the seed alone — whatever the batch size — and [`random_blocks`] reproduces it.
//!
//! Each block is cut out, resized to `S×S` and classified by the stacked network.
//!
//! # Stopping rule
//!
//! The answer is the **first block in draw order** whose probability for `target` (or,
//! without a target, for its most probable class) reaches `threshold`. With `batch = 1` the
//! blocks are classified one at a time as in the thesis; with `batch = B` they are drawn `B`
//! at a time, classified with one `predict_proba` call on a `(B, S²)` matrix, and the batch is
//! scanned in order, stopping at the first hit. `blocks_tried` counts the blocks up to and
//! including the hit, so both modes report the same block, class and count for the same seed
//! (batched mode merely draws — and classifies — up to `B − 1` blocks past the hit, so the
//! `rng` is left further advanced). A probability can differ in its last bits between a 1-row
//! and a `B`-row matrix product; only a block lying within that rounding of `threshold` could
//! be decided differently. Without a hit the search stops after `max_blocks` blocks with
//! `found = false`; [`Detection::best`] is always the most probable block seen (first on ties).
//!
//! [`Stop::Best`] changes the rule: every one of the `max_blocks` blocks is classified, and
//! the answer is the most probable of them (first in draw order on ties) if it reaches the
//! threshold. The first block above a high threshold is often a part of the object or a
//! block twice its size; the most probable of 2000 is more often the object itself.
//!
//! # Resampling
//!
//! - [`Resample::Exact`]: `crop_imm` then [`crate::data::image_to_input`] — bit-for-bit the
//!   training preprocessing (antialiased Catmull-Rom), but the resize costs `O(s²)` per block.
//! - [`Resample::Area`]: a box filter read from an integral image (summed-area table, `u64`)
//!   built once per scene, so each output pixel is 4 table reads: `O(S²)` per block whatever
//!   its size. Output pixel `j` of a block of side `s` averages source columns
//!   `[x + e(j), x + e(j+1))` with **integer-rounded edges** `e(j) = round(j·s/S)` (likewise
//!   rows): the cells tile the block exactly, each edge within ½ pixel of its exact position,
//!   and the sums are exact integers, so a constant image gives the constant exactly. When
//!   the block is smaller than `S` (`s < S`) an empty cell takes the single pixel at its
//!   edge (nearest neighbour). Box and antialiased Catmull-Rom both average over one output
//!   pixel's footprint; they differ by the cubic's wider, sharpening kernel, which changes a
//!   smooth image little (see the tests).
//!
//! Rows of the block matrix are filled in parallel with rayon; every row depends only on its
//! block, so the result is deterministic.

use crate::error::{Error, Result};
use crate::figures::text::{Canvas, Fitted};
use crate::kernels::real::Real;
use crate::network::stack::StackedNetwork;
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_hollow_rect_mut};
use imageproc::rect::Rect;
use ndarray::{Array2, Axis};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How a block is resized to the network's `S×S` input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Resample {
    /// Crop then [`crate::data::image_to_input`]: identical to the training preprocessing.
    Exact,
    /// Box-filter average from an integral image: `O(1)` per output pixel (the default: the
    /// localizer's goal is speed).
    #[default]
    Area,
}

impl Resample {
    /// The lowercase name (as in JSON and on the command line).
    pub fn name(self) -> &'static str {
        match self {
            Resample::Exact => "exact",
            Resample::Area => "area",
        }
    }
}

impl std::fmt::Display for Resample {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Resample {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "exact" => Ok(Resample::Exact),
            "area" => Ok(Resample::Area),
            _ => Err(format!("unknown resampling '{s}' (expected exact or area)")),
        }
    }
}

/// When a search stops ([`LocalizerConfig::stop`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stop {
    /// At the first block, in draw order, that reaches the threshold (the thesis).
    #[default]
    First,
    /// After all `max_blocks` blocks: the most probable one, if it reaches the threshold.
    Best,
}

impl Stop {
    /// The lowercase name (as in configs and on the command line).
    pub fn name(self) -> &'static str {
        match self {
            Stop::First => "first",
            Stop::Best => "best",
        }
    }

    /// For `skip_serializing_if`: the thesis' rule writes no key.
    pub fn is_first(&self) -> bool {
        *self == Stop::First
    }
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Stop {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "first" => Ok(Stop::First),
            "best" => Ok(Stop::Best),
            _ => Err(format!(
                "unknown stopping rule '{s}' (expected first or best)"
            )),
        }
    }
}

/// The settings of [`localize`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerConfig {
    /// The class looked for; `None`: any class (each block's most probable one).
    pub target: Option<usize>,
    /// The probability a block must reach to be the answer, in `(0, 1]`.
    pub threshold: f64,
    /// The most blocks tried before giving up.
    pub max_blocks: usize,
    /// The smallest block side, as a fraction of `min(scene width, height)`.
    pub min_block: f64,
    /// The largest block side, as a fraction of `min(scene width, height)`.
    pub max_block: f64,
    /// Blocks classified per `predict_proba` call; 1 = one at a time, as in the thesis.
    pub batch: usize,
    /// How blocks are resized to the network input.
    pub resample: Resample,
    /// A class that is never an answer (a detector's "background"): without a target, a block
    /// whose most probable class is this one is passed over.
    pub background: Option<usize>,
    /// Width / height ratios of the blocks (e.g. those of the training boxes): each block
    /// draws one uniformly after its side and is a rectangle of the side's area. Empty: square
    /// blocks, the thesis' draw.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub aspect_ratios: Vec<f64>,
    /// Local refinement after the stopping rule: this many blocks around the answer (centre
    /// shifted by up to ±20% of its sides, sides scaled by 2^±¼), and the one most probable
    /// for the answer's class becomes the answer. 0: none, the thesis' search.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub refine: usize,
    /// With `refine`: the answer is the mean box of the hit and of the blocks around it that
    /// reach the threshold for its class ("box voting": S. Gidaris, N. Komodakis, *Object
    /// detection via a multi-region & semantic segmentation-aware CNN model*, ICCV 2015)
    /// instead of the most probable one; its probability is theirs, averaged.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub refine_vote: bool,
    /// When the search stops: at the first block reaching the threshold (the thesis) or
    /// after `max_blocks` blocks, at the most probable (see the [module docs](self)).
    #[serde(default, skip_serializing_if = "Stop::is_first")]
    pub stop: Stop,
    /// The every-object search ([`crate::vision::detect::localize_all`]) and the training
    /// blocks of a detector on a dense grid of per-class block shapes
    /// ([`crate::vision::grid`]) instead of random blocks; `None`: random blocks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<crate::vision::grid::GridSearch>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        Self {
            target: None,
            threshold: 0.9,
            max_blocks: 2000,
            min_block: 0.2,
            max_block: 0.9,
            batch: 64,
            resample: Resample::Area,
            background: None,
            aspect_ratios: Vec::new(),
            refine: 0,
            refine_vote: false,
            stop: Stop::First,
            grid: None,
        }
    }
}

/// Checks that a search threshold named `name` (for the message) is a probability in `(0, 1]`.
pub fn check_threshold(name: &str, threshold: f64) -> Result<()> {
    if !(threshold > 0.0 && threshold <= 1.0) {
        return Err(Error::InvalidParameter(format!(
            "{name} must be in (0, 1], got {threshold}"
        )));
    }
    Ok(())
}

impl LocalizerConfig {
    /// Checks `threshold ∈ (0, 1]`, `0 < min_block ≤ max_block ≤ 1`, `batch ≥ 1`,
    /// `max_blocks ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        check_threshold("localizer threshold", self.threshold)?;
        if !(self.min_block > 0.0 && self.min_block <= self.max_block && self.max_block <= 1.0) {
            return bad(format!(
                "block sizes must satisfy 0 < min_block ≤ max_block ≤ 1, got min_block = {}, \
                 max_block = {}",
                self.min_block, self.max_block
            ));
        }
        if self.batch == 0 {
            return bad("localizer batch must be ≥ 1".into());
        }
        if self.max_blocks == 0 {
            return bad("localizer max_blocks must be ≥ 1".into());
        }
        if self.target.is_some() && self.target == self.background {
            return bad(format!(
                "the target class {} is the background class, which is never an answer",
                self.target.unwrap_or_default()
            ));
        }
        if let Some(r) = self
            .aspect_ratios
            .iter()
            .find(|r| !(r.is_finite() && **r > 0.0))
        {
            return bad(format!("block aspect ratios must be positive, got {r}"));
        }
        match &self.grid {
            Some(g) => g.validate(),
            None => Ok(()),
        }
    }
}

pub use crate::vision::block::BlockBox;

/// The outcome of [`localize`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Whether a block reached the threshold.
    pub found: bool,
    /// The answer block, if found.
    pub block: Option<BlockBox>,
    /// The answer class, if found.
    pub class: Option<usize>,
    /// The answer's probability (0 when not found).
    pub probability: f64,
    /// Blocks classified up to and including the answer (`max_blocks` when not found).
    pub blocks_tried: usize,
    /// Wall-clock time of the search, integral image and extraction included.
    pub elapsed_ms: f64,
    /// The most probable block seen, its class and probability, even if below threshold.
    pub best: Option<(BlockBox, usize, f64)>,
}

/// The integer range of block sides for a `width×height` scene under `cfg`.
pub(super) fn side_range(width: u32, height: u32, cfg: &LocalizerConfig) -> Result<(u32, u32)> {
    let m = width.min(height);
    let lo = (cfg.min_block * f64::from(m)).ceil();
    let hi = (cfg.max_block * f64::from(m)).floor().min(f64::from(m));
    if m == 0 || lo < 1.0 || lo > f64::from(m) {
        return Err(Error::InvalidParameter(format!(
            "a {width}×{height} scene is smaller than the smallest block \
             (min_block {} of {m} pixels must be at least 1 pixel)",
            cfg.min_block
        )));
    }
    let lo = lo as u32;
    // ⌈min·m⌉ can exceed ⌊max·m⌋ when min_block and max_block are within 1/m: one size then.
    Ok((lo, (hi as u32).max(lo)))
}

/// Draws one block: side, then (with aspect ratios) the ratio r, then x, then y. A ratio
/// makes the block `round(s·√r) × round(s/√r)`, each side within the scene.
pub(super) fn draw_block(
    width: u32,
    height: u32,
    (lo, hi): (u32, u32),
    ratios: &[f64],
    rng: &mut impl Rng,
) -> BlockBox {
    let s = rng.random_range(lo..=hi);
    let (w, h) = if ratios.is_empty() {
        (s, s)
    } else {
        let r = ratios[rng.random_range(0..ratios.len())].sqrt();
        let side = |v: f64, max: u32| (v.round() as u32).clamp(1, max);
        (
            side(f64::from(s) * r, width),
            side(f64::from(s) / r, height),
        )
    };
    let x = rng.random_range(0..=width - w);
    let y = rng.random_range(0..=height - h);
    BlockBox { x, y, w, h }
}

/// The first `n` blocks [`localize`] examines on a `width×height` scene for this `rng` state
/// (the draws are the same whatever `cfg.batch`).
pub fn random_blocks(
    width: u32,
    height: u32,
    cfg: &LocalizerConfig,
    n: usize,
    rng: &mut impl Rng,
) -> Result<Vec<BlockBox>> {
    cfg.validate()?;
    let range = side_range(width, height, cfg)?;
    Ok((0..n)
        .map(|_| draw_block(width, height, range, &cfg.aspect_ratios, rng))
        .collect())
}

/// `n` blocks of a `width×height` scene drawn as a detector's training blocks: from the grid
/// when `cfg` has one ([`crate::vision::grid::GridSearch::sample`]), else [`random_blocks`].
pub fn sample_blocks(
    width: u32,
    height: u32,
    cfg: &LocalizerConfig,
    n: usize,
    rng: &mut impl Rng,
) -> Result<Vec<BlockBox>> {
    match &cfg.grid {
        Some(g) => Ok(g.sample(width, height, n, rng)),
        None => random_blocks(width, height, cfg, n, rng),
    }
}

/// A summed-area table: `sum[(y·(W+1) + x)]` = Σ of pixels above-left of `(x, y)`.
pub(super) struct Integral {
    stride: usize,
    sum: Vec<u64>,
}

impl Integral {
    /// The table of `img`, refused above the memory limit (8 bytes a pixel).
    pub(super) fn new(img: &GrayImage) -> Result<Self> {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let stride = w + 1;
        let what = format!("the integral image of a {w} × {h} scene");
        let mut sum: Vec<u64> = crate::io::try_zeroed(&what, stride * (h + 1))?;
        let raw = img.as_raw();
        for y in 0..h {
            let mut row = 0u64;
            for x in 0..w {
                row += u64::from(raw[y * w + x]);
                sum[(y + 1) * stride + x + 1] = sum[y * stride + x + 1] + row;
            }
        }
        Ok(Self { stride, sum })
    }

    /// Σ of pixels in columns `[x0, x1)`, rows `[y0, y1)`.
    #[inline]
    fn rect(&self, x0: usize, x1: usize, y0: usize, y1: usize) -> u64 {
        let s = &self.sum;
        let (a, b) = (y0 * self.stride, y1 * self.stride);
        s[b + x1] + s[a + x0] - s[a + x1] - s[b + x0]
    }
}

/// Cell edges `[lo, hi)` of the `side` output pixels over `[0, s)`: `round(j·s/side)`, each
/// cell at least one pixel (clamped to the block).
fn cell_edges(s: u32, side: usize) -> Vec<(usize, usize)> {
    let (s, n) = (s as usize, side);
    let edge = |j: usize| (j * s + n / 2) / n;
    (0..n)
        .map(|j| {
            let lo = edge(j).min(s - 1);
            (lo, edge(j + 1).max(lo + 1))
        })
        .collect()
}

/// Fills one row with the `Area` resampling of `b` to `side×side`.
fn area_row<F: Real>(integral: &Integral, b: &BlockBox, side: usize, row: &mut [F]) {
    area_resample(integral, b, (side, side), row);
}

/// The `Area` resampling of `b` to `out_w×out_h` pixels, row-major, into `row`: each output
/// pixel is the mean of its cell of the block (cell edges `round(j·w/out_w)`), scaled to [0, 1].
pub(super) fn area_resample<F: Real>(
    integral: &Integral,
    b: &BlockBox,
    (out_w, out_h): (usize, usize),
    row: &mut [F],
) {
    let (bx, by) = (b.x as usize, b.y as usize);
    let out = |total: u64, n: usize| F::lit(total as f64 / (n as f64 * 255.0));
    if (b.w as usize) < out_w || (b.h as usize) < out_h {
        // Upsampling: cells may be empty and are widened to one pixel, so they overlap.
        let cols = cell_edges(b.w, out_w);
        for (i, &(r0, r1)) in cell_edges(b.h, out_h).iter().enumerate() {
            for (j, &(c0, c1)) in cols.iter().enumerate() {
                let total = integral.rect(bx + c0, bx + c1, by + r0, by + r1);
                row[i * out_w + j] = out(total, (r1 - r0) * (c1 - c0));
            }
        }
        return;
    }
    // The cells tile the block: read the cell corners once, one row of corners at a time,
    // and difference neighbours (exact integer sums; c·n / (n·255) = c/255 exactly).
    let edges = |s: u32, n: usize| -> Vec<usize> {
        let s = s as usize;
        (0..=n).map(|j| (j * s + n / 2) / n).collect()
    };
    let (xe, ye) = (edges(b.w, out_w), edges(b.h, out_h));
    let stride = integral.stride;
    let corners = |y: usize, dst: &mut Vec<u64>| {
        let line = &integral.sum[(by + y) * stride + bx..(by + y) * stride + bx + b.w as usize + 1];
        dst.clear();
        dst.extend(xe.iter().map(|&x| line[x]));
    };
    let (mut top, mut bottom) = (Vec::with_capacity(out_w + 1), Vec::with_capacity(out_w + 1));
    corners(ye[0], &mut top);
    for i in 0..out_h {
        corners(ye[i + 1], &mut bottom);
        let nh = ye[i + 1] - ye[i];
        for j in 0..out_w {
            let total = bottom[j + 1] + top[j] - bottom[j] - top[j + 1];
            row[i * out_w + j] = out(total, nh * (xe[j + 1] - xe[j]));
        }
        std::mem::swap(&mut top, &mut bottom);
    }
}

/// Fills `out`, a row-major `(blocks.len(), side²)` buffer, from blocks already checked to
/// lie in the scene.
pub(super) fn fill<F: Real>(
    scene: &GrayImage,
    integral: Option<&Integral>,
    blocks: &[BlockBox],
    side: usize,
    out: &mut [F],
) {
    out.par_chunks_mut(side * side)
        .zip(blocks.par_iter())
        .for_each(|(row, b)| match integral {
            Some(ii) => area_row(ii, b, side, row),
            None => {
                let crop = image::imageops::crop_imm(scene, b.x, b.y, b.w, b.h).to_image();
                let v: Vec<F> = crate::data::image_to_input(&crop, side);
                row.copy_from_slice(&v);
            }
        });
}

fn to_matrix<F: Real>(buf: Vec<F>, rows: usize, side: usize) -> Result<Array2<F>> {
    Array2::from_shape_vec((rows, side * side), buf)
        .map_err(|e| Error::Shape(format!("block matrix of {rows} rows of {side}²: {e}")))
}

fn check_blocks(scene: &GrayImage, blocks: &[BlockBox], side: usize) -> Result<()> {
    if side == 0 || side > u32::MAX as usize {
        return Err(Error::InvalidParameter(format!(
            "the input side must be between 1 and {}, got {side}",
            u32::MAX
        )));
    }
    let (w, h) = scene.dimensions();
    if let Some((i, b)) = blocks.iter().enumerate().find(|(_, b)| !b.fits(w, h)) {
        return Err(Error::Shape(format!(
            "block {i} ({}×{} at ({}, {})) is empty or not inside the {w}×{h} scene",
            b.w, b.h, b.x, b.y
        )));
    }
    Ok(())
}

/// Cuts every block out of `scene` and resizes it to `side×side`: one row per block,
/// row-major pixels scaled to `[0, 1]` (the layout of [`crate::data::image_to_input`]).
///
/// Errors if `side` is 0 or a block is empty or not inside the scene.
pub fn extract_blocks<F: Real>(
    scene: &GrayImage,
    blocks: &[BlockBox],
    side: usize,
    resample: Resample,
) -> Result<Array2<F>> {
    check_blocks(scene, blocks, side)?;
    let integral = (resample == Resample::Area)
        .then(|| Integral::new(scene))
        .transpose()?;
    // Sizes from the input: reserved fallibly (an error, not an abort).
    let n = blocks.len().saturating_mul(side.saturating_mul(side));
    let mut out: Vec<F> = crate::io::try_with_capacity("the blocks cut from a scene", n)?;
    out.resize(n, F::zero());
    fill(scene, integral.as_ref(), blocks, side, &mut out);
    to_matrix(out, blocks.len(), side)
}

/// Searches `scene` for an object with random square blocks (see the module documentation):
/// the first block whose class probability reaches `cfg.threshold` is the answer.
///
/// `input_side` is the side `S` the network was trained on (`net.input_size() = S²`).
/// Errors on an invalid configuration, a target class the network does not have, a network
/// whose input is not `S²`, or a scene too small for the smallest block.
pub fn localize<F: Real>(
    net: &StackedNetwork<F>,
    scene: &GrayImage,
    input_side: usize,
    cfg: &LocalizerConfig,
    rng: &mut impl Rng,
) -> Result<Detection> {
    let start = Instant::now();
    check_search(net, input_side, cfg)?;
    let mut inputs = pixel_inputs(scene, input_side, cfg)?;
    search(net, scene.dimensions(), cfg, &mut inputs, start, rng)
}

/// The network inputs of a batch of blocks, as a `(blocks, inputs)` matrix.
pub(super) type BlockInputs<'a, F> = dyn FnMut(&[BlockBox]) -> Result<Array2<F>> + 'a;

/// The block pixels resized to `S×S` ([`Resample`]), the integral image built once.
pub(super) fn pixel_inputs<'a, F: Real>(
    scene: &'a GrayImage,
    input_side: usize,
    cfg: &LocalizerConfig,
) -> Result<impl FnMut(&[BlockBox]) -> Result<Array2<F>> + 'a> {
    let integral = (cfg.resample == Resample::Area)
        .then(|| Integral::new(scene))
        .transpose()?;
    Ok(move |blocks: &[BlockBox]| {
        let mut buf = vec![F::zero(); blocks.len() * input_side * input_side];
        fill(scene, integral.as_ref(), blocks, input_side, &mut buf);
        to_matrix(buf, blocks.len(), input_side)
    })
}

/// The search of [`localize`] over blocks whose inputs `inputs` computes.
pub(super) fn search<F: Real>(
    net: &StackedNetwork<F>,
    (w, h): (u32, u32),
    cfg: &LocalizerConfig,
    inputs: &mut BlockInputs<'_, F>,
    start: Instant,
    rng: &mut impl Rng,
) -> Result<Detection> {
    let range = side_range(w, h, cfg)?;
    let mut blocks = Vec::with_capacity(cfg.batch.min(cfg.max_blocks));
    let mut best: Option<(BlockBox, usize, f64)> = None;
    let mut hit = None;
    let mut tried = 0;
    'search: while tried < cfg.max_blocks {
        let n = cfg.batch.min(cfg.max_blocks - tried);
        blocks.clear();
        blocks.extend((0..n).map(|_| draw_block(w, h, range, &cfg.aspect_ratios, rng)));
        let x = inputs(&blocks)?;
        let p = net.predict_proba(x.view());
        for (i, (row, b)) in p.axis_iter(Axis(0)).zip(&blocks).enumerate() {
            let (class, prob) = match cfg.target {
                Some(t) => (t, row[t].as_f64()),
                None => row
                    .iter()
                    .enumerate()
                    .fold((0, f64::NEG_INFINITY), |(bi, bv), (c, v)| {
                        if v.as_f64() > bv {
                            (c, v.as_f64())
                        } else {
                            (bi, bv)
                        }
                    }),
            };
            if cfg.background == Some(class) {
                continue;
            }
            if best.is_none_or(|(_, _, bp)| prob > bp) {
                best = Some((*b, class, prob));
            }
            if cfg.stop == Stop::First && prob >= cfg.threshold {
                hit = Some((*b, class, prob));
                tried += i + 1;
                break 'search;
            }
        }
        tried += n;
    }
    if cfg.stop == Stop::Best {
        hit = best.filter(|&(_, _, p)| p >= cfg.threshold);
    }
    let Some(hit) = hit else {
        return Ok(Detection {
            found: false,
            block: None,
            class: None,
            probability: 0.0,
            blocks_tried: tried,
            elapsed_ms: start.elapsed().as_secs_f64() * 1e3,
            best,
        });
    };
    let (block, probability, extra) = refine(net, (w, h), cfg, inputs, hit, rng)?;
    Ok(Detection {
        found: true,
        block: Some(block),
        class: Some(hit.1),
        probability,
        blocks_tried: tried + extra,
        elapsed_ms: start.elapsed().as_secs_f64() * 1e3,
        best,
    })
}

/// [`LocalizerConfig::refine`]: `cfg.refine` blocks around `hit` (drawn from `rng` after the
/// search's), classified in one batch; the block most probable for the hit's class (the hit
/// itself on ties), its probability and the number of blocks classified.
fn refine<F: Real>(
    net: &StackedNetwork<F>,
    (w, h): (u32, u32),
    cfg: &LocalizerConfig,
    inputs: &mut BlockInputs<'_, F>,
    (hit, class, prob): (BlockBox, usize, f64),
    rng: &mut impl Rng,
) -> Result<(BlockBox, f64, usize)> {
    if cfg.refine == 0 {
        return Ok((hit, prob, 0));
    }
    let around: Vec<BlockBox> = (0..cfg.refine).map(|_| jittered(&hit, w, h, rng)).collect();
    let p = net.predict_proba(inputs(&around)?.view());
    let probs = p.axis_iter(Axis(0)).map(|row| row[class].as_f64());
    if cfg.refine_vote {
        let voters: Vec<(BlockBox, f64)> = std::iter::once((hit, prob))
            .chain(around.iter().copied().zip(probs))
            .filter(|&(_, q)| q >= cfg.threshold)
            .collect();
        return Ok((mean_box(&voters), mean_of(&voters), cfg.refine));
    }
    let mut best = (hit, prob);
    for (b, q) in around.iter().zip(probs) {
        if q > best.1 {
            best = (*b, q);
        }
    }
    Ok((best.0, best.1, cfg.refine))
}

/// The mean of `boxes`' edges, rounded to pixels (`boxes` is not empty).
fn mean_box(boxes: &[(BlockBox, f64)]) -> BlockBox {
    let n = boxes.len() as f64;
    let mean = |f: fn(&BlockBox) -> u32| {
        (boxes.iter().map(|(b, _)| f64::from(f(b))).sum::<f64>() / n).round() as u32
    };
    let (x, y) = (mean(|b| b.x), mean(|b| b.y));
    let (right, bottom) = (mean(|b| b.x + b.w), mean(|b| b.y + b.h));
    BlockBox {
        x,
        y,
        w: (right - x).max(1),
        h: (bottom - y).max(1),
    }
}

/// The mean probability of `boxes` (not empty).
fn mean_of(boxes: &[(BlockBox, f64)]) -> f64 {
    boxes.iter().map(|(_, q)| q).sum::<f64>() / boxes.len() as f64
}

/// A block near `b`: each side scaled by 2^u, u uniform in [−¼, ¼], the centre shifted by up
/// to ±20% of the side, kept inside the `w×h` scene.
fn jittered(b: &BlockBox, w: u32, h: u32, rng: &mut impl Rng) -> BlockBox {
    let f = 2f64.powf(rng.random_range(-0.25..=0.25));
    let side = |s: u32, max: u32| ((f64::from(s) * f).round() as u32).clamp(1, max);
    let (bw, bh) = (side(b.w, w), side(b.h, h));
    let mut centre =
        |x: u32, s: u32| f64::from(x) + f64::from(s) * (0.5 + rng.random_range(-0.2..=0.2));
    let (cx, cy) = (centre(b.x, b.w), centre(b.y, b.h));
    let place = |c: f64, s: u32, max: u32| {
        (c - f64::from(s) / 2.0)
            .round()
            .clamp(0.0, f64::from(max - s)) as u32
    };
    BlockBox {
        x: place(cx, bw, w),
        y: place(cy, bh, h),
        w: bw,
        h: bh,
    }
}

/// Checks a search's configuration against the network: a valid `cfg`, `S²` inputs, a
/// target class the network has, products that fit the memory limit.
pub(super) fn check_search<F: Real>(
    net: &StackedNetwork<F>,
    input_side: usize,
    cfg: &LocalizerConfig,
) -> Result<()> {
    cfg.validate()?;
    if input_side.checked_mul(input_side) != Some(net.input_size()) || input_side == 0 {
        return Err(Error::Shape(format!(
            "the network takes {} inputs, not {input_side}² (input side {input_side})",
            net.input_size()
        )));
    }
    check_target(net, cfg)?;
    check_product_memory(net, net.input_size(), cfg)
}

/// The bytes of the largest product of a search: its rows (a batch of `min(batch,
/// max_blocks)` blocks, or the `refine` blocks around a hit) times the raw input of a block
/// (`raw_len` values) and every layer's width, inputs and outputs (2×), in `F`.
pub fn product_bytes(
    layer_sizes: &[usize],
    raw_len: usize,
    cfg: &LocalizerConfig,
    f: usize,
) -> u64 {
    let rows = cfg.batch.min(cfg.max_blocks).max(cfg.refine) as u64;
    let widths = (layer_sizes.iter().sum::<usize>() as u64).saturating_add(raw_len as u64);
    rows.saturating_mul(widths).saturating_mul(2 * f as u64)
}

/// Refuses a search whose largest product ([`product_bytes`]) exceeds the memory limit.
pub(super) fn check_product_memory<F: Real>(
    net: &StackedNetwork<F>,
    raw_len: usize,
    cfg: &LocalizerConfig,
) -> Result<()> {
    let rows = cfg.batch.min(cfg.max_blocks).max(cfg.refine);
    let bytes = product_bytes(&net.layer_sizes(), raw_len, cfg, std::mem::size_of::<F>());
    crate::io::check_memory(&format!("a localizer product of {rows} blocks"), bytes)
}

/// Checks that the target class, if any, is one of the network's.
pub(super) fn check_target<F: Real>(net: &StackedNetwork<F>, cfg: &LocalizerConfig) -> Result<()> {
    if let Some(t) = cfg.target {
        if t >= net.num_classes() {
            return Err(Error::InvalidParameter(format!(
                "target class {t} is not below the network's {} classes",
                net.num_classes()
            )));
        }
    }
    Ok(())
}

/// The box colour of a detection (Figure 14 draws a red box).
const FOUND: Rgb<u8> = Rgb([230, 30, 30]);
/// The box colour of the best block of a search that found nothing.
const NOT_FOUND: Rgb<u8> = Rgb([240, 200, 0]);

/// The scene in colour with the detection drawn as in Figure 14: a red box and the label
/// `"sofa 0.97, 0.012 s, 143 blocks"`. Without a hit the best block is drawn in yellow,
/// labelled `"not found: best sofa 0.42, …"`; with no block at all only the time and count
/// are written. A class without a name is shown as `class N`.
pub fn annotate(scene: &GrayImage, det: &Detection, class_names: &[String]) -> RgbImage {
    annotate_canvas(scene, det, class_names).img
}

/// The figure of [`annotate`], with the box of its label.
fn annotate_canvas(scene: &GrayImage, det: &Detection, class_names: &[String]) -> Canvas {
    let img = RgbImage::from_fn(scene.width(), scene.height(), |x, y| {
        let v = scene.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    });
    let name = |c: usize| {
        class_names
            .get(c)
            .cloned()
            .unwrap_or_else(|| format!("class {c}"))
    };
    let stats = format!("{:.3} s, {} blocks", det.elapsed_ms / 1e3, det.blocks_tried);
    let shown = match (det.found, det.block, det.class, det.best) {
        (true, Some(b), Some(c), _) => Some((
            b,
            FOUND,
            format!("{} {:.2}, {stats}", name(c), det.probability),
        )),
        (_, _, _, Some((b, c, p))) => Some((
            b,
            NOT_FOUND,
            format!("not found: best {} {p:.2}, {stats}", name(c)),
        )),
        _ => None,
    };
    let size = if scene.width() >= 480 { 20.0 } else { 13.0 };
    let mut fig = Canvas {
        img,
        texts: Vec::new(),
    };
    match shown {
        Some((b, color, label)) => {
            // A 3-pixel frame, clipped by imageproc at the borders.
            for t in 0..3u32 {
                if b.w > 2 * t && b.h > 2 * t {
                    let r = Rect::at((b.x + t) as i32, (b.y + t) as i32)
                        .of_size(b.w - 2 * t, b.h - 2 * t);
                    draw_hollow_rect_mut(&mut fig.img, r, color);
                }
            }
            label_at(&mut fig, (b.x, b.y), &label, size, color);
        }
        None => label_at(
            &mut fig,
            (0, 0),
            &format!("nothing tried, {stats}"),
            size,
            NOT_FOUND,
        ),
    }
    fig
}

/// Text on a black strip (readable on any scene), kept inside the image: above the point
/// `(x, y)` (a box's top-left corner) when there is room, else just below it; moved left so
/// that it does not run off the right edge; wrapped when wider than the image.
pub(super) fn label_at(
    fig: &mut Canvas,
    (x, y): (u32, u32),
    text: &str,
    size: f32,
    color: Rgb<u8>,
) {
    let (width, height) = fig.img.dimensions();
    let fitted = Fitted::wrapped(text, size, width.saturating_sub(4).max(1));
    let (w, h) = (fitted.width() + 4, fitted.height() + 4);
    let left = x.min(width.saturating_sub(w));
    let top = if y >= h {
        y - h
    } else {
        (y + 3).min(height.saturating_sub(h))
    };
    let strip = Rect::at(left as i32, top as i32).of_size(w, h);
    draw_filled_rect_mut(&mut fig.img, strip, Rgb([0, 0, 0]));
    fig.fitted(&fitted, left as i32 + 2, None, top as i32 + 2, color);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::activation::Transfer;
    use crate::network::autoencoder::SparseAutoencoder;
    use crate::network::softmax::Softmax;
    use image::Luma;
    use ndarray::{Array1, Array2};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The network input side of the tests: 8×8 = 64 inputs (small and fast).
    const SIDE: usize = 8;

    /// A hand-built 64 → 2 → 2 network that answers "bright" (class 1) on bright blocks.
    ///
    /// With m the mean input, hidden unit 1 is h₁ = σ(20(m − 0.85)) (weights 20/64, bias −17)
    /// and h₂ = σ(−20(m − 0.85)) = 1 − h₁. The head has W = [[−3, 3], [3, −3]], b = 0, so
    /// z₁ − z₀ = 6(h₁ − h₂) = 6(2h₁ − 1) and p₁ = σ(6(2h₁ − 1)) ∈ (σ(−6), σ(6)) =
    /// (0.0025, 0.9975): it never saturates, so a threshold of 1.0 is never reached.
    /// p₁ ≥ 0.9 ⇔ 6(2h₁ − 1) ≥ ln 9 = 2.197 ⇔ h₁ ≥ 0.683 ⇔ 20(m − 0.85) ≥ 0.768 ⇔ m ≥ 0.888:
    /// a block is "bright" when at least ~89 % of it is white (on a black scene).
    fn bright_net() -> StackedNetwork<f32> {
        let v = SIDE * SIDE;
        let g = 20.0 / v as f32;
        let mut w1 = Array2::zeros((2, v));
        w1.row_mut(0).fill(g);
        w1.row_mut(1).fill(-g);
        let ae = SparseAutoencoder {
            w1,
            b1: Array1::from(vec![-17.0, 17.0]),
            w2: Array2::zeros((v, 2)),
            b2: Array1::zeros(v),
            decoder: Transfer::Logsig,
        };
        let head = Softmax {
            w: ndarray::array![[-3.0, 3.0], [3.0, -3.0]],
            b: Array1::zeros(2),
        };
        StackedNetwork::new(vec![ae], head).unwrap()
    }

    /// A black 160×120 scene with a white `side×side` square at (x, y).
    fn scene_with_square(x: u32, y: u32, side: u32) -> (GrayImage, BlockBox) {
        let b = BlockBox {
            x,
            y,
            w: side,
            h: side,
        };
        let img = GrayImage::from_fn(160, 120, |px, py| {
            let inside = px >= x && px < x + side && py >= y && py < y + side;
            Luma([if inside { 255 } else { 0 }])
        });
        (img, b)
    }

    /// Blocks of 0.35..0.45 of 120 = 42..54 pixels around a 48-pixel square (0.4·120).
    /// Worst IoU of a hit (m ≥ 0.888): a 42-pixel block inside the square has IoU
    /// 42²/48² = 0.77; a 42-pixel block 88.8 % inside has ≥ 0.888·1764/(1764 + 2304 −
    /// 0.888·1764) = 0.63; a 54-pixel block can hold at most 48²/54² = 0.79 < 0.888 white, so
    /// it never hits. Every hit therefore has IoU ≥ 0.5.
    fn bright_cfg() -> LocalizerConfig {
        LocalizerConfig {
            target: Some(1),
            threshold: 0.9,
            max_blocks: 2000,
            min_block: 0.35,
            max_block: 0.45,
            batch: 64,
            resample: Resample::Area,
            background: None,
            aspect_ratios: Vec::new(),
            refine: 0,
            refine_vote: false,
            stop: Stop::First,
            grid: None,
        }
    }

    #[test]
    fn refinement_answers_the_most_probable_block_around_the_first_hit() {
        let (scene, _) = scene_with_square(90, 40, 48);
        let net = bright_net();
        let plain = bright_cfg();
        let refined = LocalizerConfig {
            refine: 64,
            ..bright_cfg()
        };
        let run = |cfg: &LocalizerConfig| {
            localize(&net, &scene, SIDE, cfg, &mut ChaCha8Rng::seed_from_u64(4)).unwrap()
        };
        let (a, b) = (run(&plain), run(&refined));
        // The same search up to the hit, then 64 blocks around it.
        assert!(a.found && b.found);
        assert_eq!(b.blocks_tried, a.blocks_tried + 64);
        assert!(b.probability >= a.probability, "{b:?} vs {a:?}");
        let x: Array2<f32> =
            extract_blocks(&scene, &[b.block.unwrap()], SIDE, Resample::Area).unwrap();
        let p = net.predict_proba(x.view())[[0, 1]] as f64;
        assert!((p - b.probability).abs() < 1e-6);
        // Same seed, same answer.
        assert_eq!(run(&refined).block, b.block);
        // Refinement is off in the thesis' config and not written to its reports.
        assert!(!serde_json::to_string(&plain).unwrap().contains("refine"));
    }

    #[test]
    fn box_voting_answers_the_mean_of_the_blocks_that_reach_the_threshold() {
        let (scene, truth) = scene_with_square(90, 40, 48);
        let net = bright_net();
        let voted = LocalizerConfig {
            refine: 64,
            refine_vote: true,
            ..bright_cfg()
        };
        let run = |cfg: &LocalizerConfig| {
            localize(&net, &scene, SIDE, cfg, &mut ChaCha8Rng::seed_from_u64(4)).unwrap()
        };
        let plain = run(&bright_cfg());
        let d = run(&voted);
        assert!(d.found);
        assert_eq!(d.blocks_tried, plain.blocks_tried + 64);
        assert!(d.probability >= voted.threshold, "{d:?}");
        // Every voter is a hit, and every hit has IoU ≥ 0.5 (see bright_cfg).
        assert!(d.block.unwrap().iou(&truth) >= 0.5, "{d:?}");
        assert_eq!(run(&voted).block, d.block);
        let mean = mean_box(&[
            (
                BlockBox {
                    x: 0,
                    y: 10,
                    w: 10,
                    h: 10,
                },
                1.0,
            ),
            (
                BlockBox {
                    x: 4,
                    y: 0,
                    w: 20,
                    h: 10,
                },
                0.5,
            ),
        ]);
        assert_eq!(
            mean,
            BlockBox {
                x: 2,
                y: 5,
                w: 15,
                h: 10
            }
        );
        assert_eq!(mean_of(&[(mean, 1.0), (mean, 0.5)]), 0.75);
        assert!(!serde_json::to_string(&bright_cfg())
            .unwrap()
            .contains("vote"));
    }

    #[test]
    fn aspect_ratios_draw_rectangles_and_leave_squares_alone() {
        let cfg = LocalizerConfig {
            aspect_ratios: vec![0.5, 2.0],
            ..bright_cfg()
        };
        let blocks = random_blocks(160, 120, &cfg, 200, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        // Sides 42–54 (0.35–0.45 of 120): r = 2 gives w ≈ 1.41·s, h ≈ s/1.41, and back.
        assert!(blocks.iter().all(|b| b.fits(160, 120)));
        assert!(blocks.iter().any(|b| b.w > b.h) && blocks.iter().any(|b| b.w < b.h));
        assert!(blocks.iter().all(|b| {
            let r = f64::from(b.w) / f64::from(b.h);
            (r / 2.0 - 1.0).abs() < 0.06 || (r / 0.5 - 1.0).abs() < 0.06
        }));
        // Without ratios, the thesis' square draws, unchanged.
        let squares = random_blocks(
            160,
            120,
            &bright_cfg(),
            5,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        assert!(squares.iter().all(|b| b.w == b.h));
        let bad = LocalizerConfig {
            aspect_ratios: vec![1.0, 0.0],
            ..bright_cfg()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn finds_the_bright_square_and_stops_at_the_first_hit() {
        let (scene, truth) = scene_with_square(90, 40, 48);
        let net = bright_net();
        for resample in [Resample::Area, Resample::Exact] {
            let cfg = LocalizerConfig {
                resample,
                ..bright_cfg()
            };
            let det =
                localize(&net, &scene, SIDE, &cfg, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
            assert!(det.found, "{resample}: {det:?}");
            let b = det.block.unwrap();
            assert!(b.iou(&truth) >= 0.5, "{resample}: {b:?} vs {truth:?}");
            assert_eq!(det.class, Some(1));
            assert!(det.probability >= 0.9);
            assert_eq!(det.best.unwrap().0, b);
            // The answer is the blocks_tried-th block of the seed's sequence, and every
            // block before it is below threshold: it stopped at the first hit.
            let seq = random_blocks(
                160,
                120,
                &cfg,
                det.blocks_tried,
                &mut ChaCha8Rng::seed_from_u64(1),
            )
            .unwrap();
            assert_eq!(seq[det.blocks_tried - 1], b);
            let x: Array2<f32> = extract_blocks(&scene, &seq, SIDE, resample).unwrap();
            let p = net.predict_proba(x.view());
            let hits: Vec<usize> = (0..seq.len()).filter(|&i| p[[i, 1]] >= 0.9).collect();
            assert_eq!(hits, vec![det.blocks_tried - 1]);
        }
    }

    #[test]
    fn stopping_at_the_best_answers_the_most_probable_of_all_blocks() {
        let (scene, _) = scene_with_square(90, 40, 48);
        let net = bright_net();
        // One batch of all 300 blocks: the probabilities below are those the search saw.
        let cfg = LocalizerConfig {
            stop: Stop::Best,
            max_blocks: 300,
            batch: 300,
            ..bright_cfg()
        };
        let run = |cfg: &LocalizerConfig| {
            localize(&net, &scene, SIDE, cfg, &mut ChaCha8Rng::seed_from_u64(1)).unwrap()
        };
        let det = run(&cfg);
        assert!(det.found, "{det:?}");
        assert_eq!(det.blocks_tried, 300);
        let seq = random_blocks(160, 120, &cfg, 300, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let x: Array2<f32> = extract_blocks(&scene, &seq, SIDE, cfg.resample).unwrap();
        let p = net.predict_proba(x.view());
        let most = (0..300).fold(0, |m, i| if p[[i, 1]] > p[[m, 1]] { i } else { m });
        assert_eq!(det.block, Some(seq[most]));
        assert_eq!(det.probability, f64::from(p[[most, 1]]));
        // Several blocks reach the threshold, and the thesis' rule answers the first of them.
        let hits: Vec<usize> = (0..300).filter(|&i| p[[i, 1]] >= 0.9).collect();
        assert!(
            hits.len() >= 2 && hits[0] != most,
            "{hits:?}, most probable {most}"
        );
        let first = run(&LocalizerConfig {
            stop: Stop::First,
            ..cfg.clone()
        });
        assert_eq!(
            (first.block, first.blocks_tried),
            (Some(seq[hits[0]]), hits[0] + 1)
        );
        // The refinement starts from the most probable block; none reaching the threshold
        // is no answer after every block.
        let refined = run(&LocalizerConfig {
            refine: 16,
            ..cfg.clone()
        });
        assert!(refined.found && refined.probability >= det.probability);
        assert_eq!(refined.blocks_tried, 316);
        let never = run(&LocalizerConfig {
            threshold: 1.0,
            ..cfg.clone()
        });
        assert!(!never.found && never.block.is_none());
        assert_eq!(never.best.unwrap().0, seq[most]);
        assert_eq!("best".parse::<Stop>(), Ok(Stop::Best));
        let e = "last".parse::<Stop>().unwrap_err();
        assert!(e.contains("first or best"), "{e}");
    }

    #[test]
    fn impossible_threshold_tries_every_block_and_reports_the_best() {
        let (scene, _) = scene_with_square(90, 40, 48);
        // p₁ ≤ σ(6) = 0.9975 < 1 (see bright_net), so threshold 1.0 is never reached. 100
        // blocks: not a multiple of the batch 64, so the last batch is partial.
        let cfg = LocalizerConfig {
            threshold: 1.0,
            max_blocks: 100,
            ..bright_cfg()
        };
        let det = localize(
            &bright_net(),
            &scene,
            SIDE,
            &cfg,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        assert!(!det.found);
        assert_eq!((det.blocks_tried, det.block, det.class), (100, None, None));
        let (b, c, p) = det.best.unwrap();
        assert_eq!(c, 1);
        assert!(p > 0.0 && p < 1.0);
        let seq = random_blocks(160, 120, &cfg, 100, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        assert!(seq.contains(&b));
        // Without a target, each block's most probable class counts: the first dark block
        // has p₀ up to 0.9975 ≥ 0.9 and ends the search at once (the rule, not a bug).
        let any = LocalizerConfig {
            target: None,
            ..bright_cfg()
        };
        let det = localize(
            &bright_net(),
            &scene,
            SIDE,
            &any,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        assert!(
            det.found && det.class == Some(0) && det.blocks_tried <= 3,
            "{det:?}"
        );
    }

    #[test]
    fn batched_and_one_at_a_time_agree_and_seeds_matter() {
        let net = bright_net();
        let mut firsts = Vec::new();
        // Three scenes (square positions chosen by hand, all inside 160×120) × four seeds.
        for &(sx, sy) in &[(90, 40), (10, 60), (56, 10)] {
            let (scene, _) = scene_with_square(sx, sy, 48);
            for seed in 0..4u64 {
                let run = |batch, max_blocks| {
                    let cfg = LocalizerConfig {
                        batch,
                        max_blocks,
                        ..bright_cfg()
                    };
                    localize(
                        &net,
                        &scene,
                        SIDE,
                        &cfg,
                        &mut ChaCha8Rng::seed_from_u64(seed),
                    )
                    .unwrap()
                };
                for max_blocks in [2000, 37] {
                    // 37: often not found, a partial last batch (37 < 64), compares `best`.
                    let (a, b) = (run(1, max_blocks), run(64, max_blocks));
                    assert_eq!(
                        (a.found, a.block, a.class, a.blocks_tried),
                        (b.found, b.block, b.class, b.blocks_tried)
                    );
                    assert_eq!(a.best.map(|t| (t.0, t.1)), b.best.map(|t| (t.0, t.1)));
                    // 1-row and 64-row products agree far more closely than any knife edge.
                    assert!((a.probability - b.probability).abs() < 1e-5);
                }
                let again = run(64, 2000);
                assert_eq!(
                    again,
                    Detection {
                        elapsed_ms: again.elapsed_ms,
                        ..run(64, 2000)
                    }
                );
                let cfg = bright_cfg();
                firsts.push(
                    random_blocks(160, 120, &cfg, 5, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap(),
                );
            }
        }
        // Different seeds: different sequences (4 seeds, same scene size, 5 blocks each).
        for i in 0..4 {
            for j in 0..i {
                assert_ne!(firsts[i], firsts[j]);
            }
        }
    }

    #[test]
    fn area_matches_exact_on_a_smooth_image_and_constants_exactly() {
        // A smooth scene: a slow sinusoidal pattern (periods ~ 60–80 px ≫ a block cell).
        let scene = GrayImage::from_fn(160, 120, |x, y| {
            let v = 127.5 + 100.0 * ((x as f64 / 12.0).sin() * (y as f64 / 10.0).cos());
            Luma([v.round() as u8])
        });
        let cfg = LocalizerConfig {
            min_block: 0.2,
            max_block: 0.9,
            ..bright_cfg()
        };
        let blocks = random_blocks(160, 120, &cfg, 50, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let a: Array2<f64> = extract_blocks(&scene, &blocks, SIDE, Resample::Area).unwrap();
        let e: Array2<f64> = extract_blocks(&scene, &blocks, SIDE, Resample::Exact).unwrap();
        let mad = (&a - &e).mapv(f64::abs).mean().unwrap();
        // Bound: both filters average one cell (3–13 px here); on a pattern of amplitude
        // 100/255 = 0.39 and wavelength 2π·10 ≈ 63 px, the kernels' difference (Catmull-Rom's
        // wider, negative-lobed footprint vs. a box, plus ≤ ½ px edge rounding) changes a
        // value by a few percent of the amplitude, i.e. well under 0.05.
        assert!(mad < 0.05, "mean |area − exact| = {mad}");
        println!("mean |area − exact| on the smooth scene: {mad:.4}");
        // Each row is the matching single-block extraction (rows are independent).
        let one: Array2<f64> = extract_blocks(&scene, &blocks[7..8], SIDE, Resample::Area).unwrap();
        assert_eq!(one.row(0), a.row(7));
        // A constant image: integer sums c·n / (n·255) is exactly c/255, as image_to_input.
        let flat = GrayImage::from_pixel(160, 120, Luma([77]));
        let c: Array2<f32> = extract_blocks(&flat, &blocks, SIDE, Resample::Area).unwrap();
        assert!(c.iter().all(|&v| v == (77.0f64 / 255.0) as f32));
        // Blocks smaller than the side (upsampling: 3 px → 8) take nearest pixels.
        let tiny = [BlockBox {
            x: 5,
            y: 5,
            w: 3,
            h: 3,
        }];
        let c: Array2<f32> = extract_blocks(&flat, &tiny, SIDE, Resample::Area).unwrap();
        assert!(c.iter().all(|&v| v == (77.0f64 / 255.0) as f32));
    }

    #[test]
    fn iou_of_hand_worked_boxes() {
        let a = BlockBox {
            x: 0,
            y: 0,
            w: 10,
            h: 10,
        };
        // Shifted by 5 in x: overlap 5×10 = 50; union 100 + 100 − 50 = 150; IoU = 1/3.
        let b = BlockBox {
            x: 5,
            y: 0,
            w: 10,
            h: 10,
        };
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
        // Shifted by (5, 5): overlap 5×5 = 25; union 200 − 25 = 175; IoU = 1/7.
        let c = BlockBox {
            x: 5,
            y: 5,
            w: 10,
            h: 10,
        };
        assert!((a.iou(&c) - 1.0 / 7.0).abs() < 1e-12);
        // Nested 4×4 at (2, 2): overlap 16; union 100; IoU = 0.16.
        let d = BlockBox {
            x: 2,
            y: 2,
            w: 4,
            h: 4,
        };
        assert!((a.iou(&d) - 0.16).abs() < 1e-12);
        // Touching edges (x = 10): overlap 0.
        let e = BlockBox {
            x: 10,
            y: 0,
            w: 10,
            h: 10,
        };
        assert_eq!(a.iou(&e), 0.0);
        assert_eq!(a.iou(&a), 1.0);
        assert_eq!(b.iou(&a), a.iou(&b));
    }

    #[test]
    fn errors_are_reported_not_panics() {
        let net = bright_net();
        let (scene, _) = scene_with_square(90, 40, 48);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let bad_cfgs = [
            LocalizerConfig {
                threshold: 0.0,
                ..bright_cfg()
            },
            LocalizerConfig {
                threshold: f64::NAN,
                ..bright_cfg()
            },
            LocalizerConfig {
                min_block: 0.5,
                max_block: 0.4,
                ..bright_cfg()
            },
            LocalizerConfig {
                max_block: 1.5,
                ..bright_cfg()
            },
            LocalizerConfig {
                batch: 0,
                ..bright_cfg()
            },
            LocalizerConfig {
                max_blocks: 0,
                ..bright_cfg()
            },
            LocalizerConfig {
                target: Some(2),
                ..bright_cfg()
            },
        ];
        for cfg in &bad_cfgs {
            let r = localize(&net, &scene, SIDE, cfg, &mut rng);
            assert!(matches!(r, Err(Error::InvalidParameter(_))), "{cfg:?}");
        }
        // 7² = 49 ≠ 64 inputs.
        assert!(matches!(
            localize(&net, &scene, 7, &bright_cfg(), &mut rng),
            Err(Error::Shape(_))
        ));
        // A 2×2 scene: 0.35·2 rounds up to a 1-pixel block, fine; an empty scene is not.
        let small = GrayImage::new(2, 2);
        assert!(localize(&net, &small, SIDE, &bright_cfg(), &mut rng).is_ok());
        let empty = GrayImage::new(0, 5);
        assert!(matches!(
            localize(&net, &empty, SIDE, &bright_cfg(), &mut rng),
            Err(Error::InvalidParameter(_))
        ));
        let outside = [BlockBox {
            x: 150,
            y: 0,
            w: 20,
            h: 20,
        }];
        assert!(extract_blocks::<f32>(&scene, &outside, SIDE, Resample::Area).is_err());
        assert!(extract_blocks::<f32>(&scene, &[], 0, Resample::Exact).is_err());
        assert_eq!("area".parse::<Resample>(), Ok(Resample::Area));
        assert_eq!("exact".parse::<Resample>(), Ok(Resample::Exact));
        assert!("bicubic".parse::<Resample>().is_err());
        assert_eq!(
            serde_json::to_string(&Resample::Exact).unwrap(),
            "\"exact\""
        );
    }

    #[test]
    fn annotate_draws_a_coloured_box_and_label() {
        let (scene, _) = scene_with_square(90, 40, 48);
        let det = localize(
            &bright_net(),
            &scene,
            SIDE,
            &bright_cfg(),
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let names = vec!["dark".to_string(), "bright".to_string()];
        let img = annotate(&scene, &det, &names);
        assert_eq!(img.dimensions(), scene.dimensions());
        let b = det.block.unwrap();
        // The box's left edge is red, and red appears nowhere in the gray scene itself.
        assert_eq!(*img.get_pixel(b.x, b.y + b.h / 2), FOUND);
        let red = img.pixels().filter(|p| **p == FOUND).count();
        assert!(red > 4 * b.w as usize, "{red} red pixels");
        // Not found: the best block in yellow.
        let miss = Detection {
            found: false,
            block: None,
            class: None,
            probability: 0.0,
            ..det
        };
        let img = annotate(&scene, &miss, &names);
        assert!(img.pixels().any(|p| *p == NOT_FOUND));
        assert!(!img.pixels().any(|p| *p == FOUND));
    }

    #[test]
    fn annotate_keeps_the_label_whole_and_inside_the_scene() {
        // A box at the right edge and at the top, with a long non-ASCII class name: the
        // label is moved left (and wrapped if need be), never cut by the border.
        let (scene, _) = scene_with_square(0, 0, 1);
        let names = vec!["стул".to_string(), "größe_of_a_long_name".to_string()];
        let det = Detection {
            found: true,
            block: Some(BlockBox {
                x: 130,
                y: 0,
                w: 30,
                h: 30,
            }),
            class: Some(1),
            probability: 0.97,
            blocks_tried: 143,
            elapsed_ms: 12.0,
            best: None,
        };
        let fig = annotate_canvas(&scene, &det, &names);
        assert!(!fig.texts.is_empty());
        assert!(fig.outside().is_empty(), "{:?}", fig.outside());
        let written: String = fig.texts.iter().map(|t| t.text.as_str()).collect();
        assert!(written.contains("größe_of_a_long_name"), "{written}");
        assert!(written.contains("143 blocks"), "{written}");
    }

    /// Rough timings (printed with `--nocapture`; nothing asserted): extracting and resizing
    /// 1000 random blocks (default 0.2–0.9 sizes) of a 640×480 scene to 50×50 (the thesis'
    /// 2500 inputs), in both modes.
    #[test]
    fn timing_extract_1000_blocks_of_a_640x480_scene() {
        let scene = GrayImage::from_fn(640, 480, |x, y| Luma([((x * 7 + y * 13) % 256) as u8]));
        let cfg = LocalizerConfig::default();
        let blocks =
            random_blocks(640, 480, &cfg, 1000, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let t = Instant::now();
        let ii = Integral::new(&scene).unwrap();
        println!(
            "integral image of 640x480: {:.2} ms",
            t.elapsed().as_secs_f64() * 1e3
        );
        let mut x = vec![0f32; 1000 * 2500];
        let t = Instant::now();
        fill(&scene, Some(&ii), &blocks, 50, &mut x);
        println!(
            "area fill only (integral prebuilt, as in localize): {:.1} ms",
            t.elapsed().as_secs_f64() * 1e3
        );
        for resample in [Resample::Area, Resample::Exact] {
            let t = Instant::now();
            let x: Array2<f32> = extract_blocks(&scene, &blocks, 50, resample).unwrap();
            let ms = t.elapsed().as_secs_f64() * 1e3;
            assert_eq!(x.dim(), (1000, 2500));
            println!(
                "extract 1000 blocks 640x480 -> 50x50, {resample}: {ms:.1} ms ({:.3} ms/block, {} rayon threads)",
                ms / 1000.0,
                rayon::current_num_threads()
            );
        }
    }

    /// A network of the thesis' size (2500 → 300 → 300 → 2, Section 4.2 / Figure 13) that
    /// answers "bright" when at least ~`c` of the block is white: encoder 1 units 0/1 are
    /// σ(±20(m − c)), encoder 2 units 0/1 are σ(±6(h₀ − h₁)), the head reads those two like
    /// `bright_net`; every other weight is 0 but still costs its multiply-adds.
    fn thesis_sized_bright_net(c: f32) -> StackedNetwork<f32> {
        let (v, h) = (2500, 300);
        let mut w1 = Array2::zeros((h, v));
        w1.row_mut(0).fill(20.0 / v as f32);
        w1.row_mut(1).fill(-20.0 / v as f32);
        let mut b1 = Array1::zeros(h);
        b1[0] = -20.0 * c;
        b1[1] = 20.0 * c;
        let mut w2 = Array2::zeros((h, h));
        w2[[0, 0]] = 6.0;
        w2[[0, 1]] = -6.0;
        w2[[1, 0]] = -6.0;
        w2[[1, 1]] = 6.0;
        let ae = |w1: Array2<f32>, b1| SparseAutoencoder {
            w2: w1.t().to_owned(),
            b2: Array1::zeros(w1.ncols()),
            w1,
            b1,
            decoder: Transfer::Logsig,
        };
        let mut head = Array2::zeros((2, h));
        head[[0, 0]] = -3.0;
        head[[0, 1]] = 3.0;
        head[[1, 0]] = 3.0;
        head[[1, 1]] = -3.0;
        let head = Softmax {
            w: head,
            b: Array1::zeros(2),
        };
        StackedNetwork::new(vec![ae(w1, b1), ae(w2, Array1::zeros(h))], head).unwrap()
    }

    /// Rough end-to-end timings (printed; nothing asserted) on a 640×480 black scene with a
    /// 200×200 white square, default configuration (blocks 0.2–0.9 of 480, threshold 0.9,
    /// target "bright"), thesis-sized network, 11 seeds (an odd count, for a median).
    #[test]
    fn timing_localize_640x480_thesis_sized_network() {
        let net = thesis_sized_bright_net(0.6);
        let scene = GrayImage::from_fn(640, 480, |x, y| {
            let inside = (300..500).contains(&x) && (150..350).contains(&y);
            Luma([if inside { 255 } else { 0 }])
        });
        let truth = BlockBox {
            x: 300,
            y: 150,
            w: 200,
            h: 200,
        };
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        for batch in [64, 1] {
            let cfg = LocalizerConfig {
                target: Some(1),
                batch,
                ..LocalizerConfig::default()
            };
            let dets: Vec<Detection> = (0..11u64)
                .map(|seed| {
                    localize(&net, &scene, 50, &cfg, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap()
                })
                .collect();
            let found = dets.iter().filter(|d| d.found).count();
            let ious: Vec<f64> = dets
                .iter()
                .filter_map(|d| d.block.map(|b| b.iou(&truth)))
                .collect();
            println!(
                "localize 640x480, batch {batch}: found {found}/11, median {:.1} ms, median {} \
                 blocks, max {:.1} ms, median IoU {:.2}",
                median(dets.iter().map(|d| d.elapsed_ms).collect()),
                median(dets.iter().map(|d| d.blocks_tried as f64).collect()),
                dets.iter().map(|d| d.elapsed_ms).fold(0.0, f64::max),
                if ious.is_empty() { 0.0 } else { median(ious) },
            );
            // Per-block cost: an impossible threshold forces exactly 256 blocks.
            let cfg = LocalizerConfig {
                threshold: 1.0,
                max_blocks: 256,
                ..cfg
            };
            let d = localize(&net, &scene, 50, &cfg, &mut ChaCha8Rng::seed_from_u64(99)).unwrap();
            println!(
                "  256 blocks, batch {batch}: {:.1} ms ({:.3} ms/block)",
                d.elapsed_ms,
                d.elapsed_ms / 256.0
            );
        }
    }
}
