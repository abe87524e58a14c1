//! Pooled convolutional features of many blocks of one scene, read from integral images of the
//! scene's feature maps (issue #14, item 3).
//!
//! A model with convolutional features ([`crate::network::conv`]) classifies an `S×S` image
//! from the K feature maps of its p×p patches (stride s), mean-pooled over a g×g grid of cells
//! and standardized. For a block of a scene, the localizer would resize the block to `S×S`
//! and compute its maps: `O(S²·p²·K)` per block. Here instead:
//!
//! 1. for each level `ℓ` of an image pyramid (scales `σ_ℓ`), the scene is resized once to
//!    `⌊σ_ℓ·W⌋ × ⌊σ_ℓ·H⌋` (the localizer's `Area` box filter, as the training crops) and its K maps computed once, at every position
//!    `(i, j)` whose patch covers pixels `[j·s, j·s + p) × [i·s, i·s + p)` of the level;
//! 2. each map gets an integral image `I_k(i, j) = Σ_{i' < i, j' < j} f_k(i', j')` (f64);
//! 3. a block `(x, y, w, h)` of the scene is read at the level whose scale brings `√(w·h)`
//!    closest to `S` (among the levels where it holds g×g positions): its positions are those whose patch lies inside the scaled block,
//!    `j ∈ [⌈σx/s⌉, ⌊(σ(x + w) − p)/s⌋]` (likewise `i`), split into g×g cells by
//!    [`crate::network::conv::cells`] as the training pipeline splits an image's positions,
//!    and the mean of map `k` over a cell `[i0, i1) × [j0, j1)` is
//!    `(I_k(i1, j1) − I_k(i0, j1) − I_k(i1, j0) + I_k(i0, j0)) / ((i1 − i0)(j1 − j0))`:
//!    4 table reads per cell and feature, so a block costs `O(K·g²)` whatever its size.
//!
//! **Exactness.** For a block of exactly the level's `S×S` at a position that is a multiple of
//! the stride, the positions, cells and contrast-normalized patches are those of the crop
//! itself, so the pooled features equal [`ConvFeatures::pooled`] of the crop (tests). For
//! other blocks the training pipeline would resize the crop to `S×S` (Catmull-Rom) and this
//! reads the scene at the nearest pyramid scale instead: the same patches up to the residual
//! scale factor (at most the pyramid step, `√2` by default, halved to `2^{1/4}` on average) and
//! the rounding of the block's edges to the stride; a non-square block's cells are read as
//! rectangles where the training pipeline stretches the crop. Only mean and sum pooling have
//! this property (max pooling has no integral image).
//!
//! **Sum pooling** (Coates et al.'s quadrant sums, the CIFAR-10 features): the `S×S` crop's
//! cell `(c_y, c_x)` holds a fixed number `n_c` of positions (`cells` of its `(S − p)/s + 1`
//! positions a side), so its sum is `n_c` times its mean; a block is read as `n_c` times the
//! mean over its own cell, the sum the training crop would give (exact for an aligned `S×S`
//! block, as the mean is).
//!
//! **Colour.** A model of 3-channel (RGB) features searches a colour scene plane by plane
//! (each level resized from each plane's summed-area table, channels last), and a gray scene
//! as a colour image with R = G = B: each level's gray pixel is given to all three channels,
//! as the detector's training blocks are ([`crate::vision::scene`]).

use crate::error::{Error, Result};
use crate::network::conv::{cells, map_band_rows, standardize_row, ConvFeatures, Pooling};
use crate::network::stack::StackedNetwork;
use crate::vision::detect::{search_all, AllConfig, AllDetections};
use crate::vision::localize::{
    area_resample, check_product_memory, check_target, search, BlockBox, Detection, Integral,
    LocalizerConfig,
};
use crate::vision::scene::{channels_last, Scene};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use rand::Rng;
use rayon::prelude::*;
use std::time::Instant;

/// The ratio of two neighbouring pyramid scales.
pub const PYRAMID_STEP: f64 = std::f64::consts::SQRT_2;

/// Checks a conv model for a search: valid `cfg`, a square gray mean-pooled input, the
/// network reading the features, the target one of its classes.
fn check_conv(
    net: &StackedNetwork<f32>,
    features: &ConvFeatures,
    cfg: &LocalizerConfig,
) -> Result<()> {
    cfg.validate()?;
    let g = &features.geometry;
    if g.image_height != g.image_width {
        return Err(Error::InvalidParameter(format!(
            "the localizer takes square inputs; the features read {}×{} images",
            g.image_height, g.image_width
        )));
    }
    if net.input_size() != features.output_len() {
        return Err(Error::Shape(format!(
            "the network takes {} inputs, the features give {}",
            net.input_size(),
            features.output_len()
        )));
    }
    check_target(net, cfg)?;
    check_product_memory(net, net.input_size(), cfg)
}

/// The pyramid of a scene for a search under `cfg`: from the scale that brings the smallest
/// block to `S` down to the one that brings the scene's shorter side to `S`.
pub fn scene_pyramid<'a>(
    features: &'a ConvFeatures,
    scene: Scene<'_>,
    cfg: &LocalizerConfig,
) -> Result<FeaturePyramid<'a>> {
    let (w, h) = scene.dimensions();
    let smallest = (cfg.min_block * f64::from(w.min(h))).ceil();
    let scales = pyramid_scales(w, h, features.geometry.image_width, smallest, PYRAMID_STEP);
    checked_pyramid(features, scene, &scales)
}

/// The pyramid of `scene` at `scales`, its memory checked against the limit first.
fn checked_pyramid<'a>(
    features: &'a ConvFeatures,
    scene: Scene<'_>,
    scales: &[f64],
) -> Result<FeaturePyramid<'a>> {
    let (w, h) = scene.dimensions();
    crate::io::check_memory(
        &format!(
            "the feature pyramid of a {w} × {h} scene ({} levels)",
            scales.len()
        ),
        pyramid_bytes(features, (w, h), scales),
    )?;
    FeaturePyramid::new(features, scene, scales)
}

/// The ratio below which two grid shapes' scales share a pyramid level: `2^{1/4}`, half the
/// default [`PYRAMID_STEP`] in log scale.
pub const GRID_LEVEL_RATIO: f64 = 1.189_207_115_002_721;

/// The pyramid of a scene for a grid search: the scales `S/side` that bring each grid shape
/// of side `√(w·h)` to the input side `S`, in decreasing order, a scale dropped when it lies
/// within [`GRID_LEVEL_RATIO`] of the last one kept (a block is read at the nearest level).
pub fn grid_pyramid<'a>(
    features: &'a ConvFeatures,
    scene: Scene<'_>,
    sides: &[f64],
) -> Result<FeaturePyramid<'a>> {
    let scales = grid_scales(features.geometry.image_width, sides);
    checked_pyramid(features, scene, &scales)
}

/// The scales of [`grid_pyramid`] for an input side `input_side`.
pub fn grid_scales(input_side: usize, sides: &[f64]) -> Vec<f64> {
    let mut all: Vec<f64> = (sides.iter())
        .filter(|s| **s > 0.0)
        .map(|s| input_side as f64 / s)
        .collect();
    all.sort_by(|a, b| b.total_cmp(a));
    let mut kept: Vec<f64> = vec![];
    for s in all {
        if kept.last().is_none_or(|&k| k / s >= GRID_LEVEL_RATIO) {
            kept.push(s);
        }
    }
    kept
}

/// The bytes a scene's pyramid holds ([`FeaturePyramid::new`]): the scene's integral image
/// (8 bytes a pixel; one a plane for a colour model), every level's integral images of its K maps (8 bytes a position and
/// map), and the levels' pixels and one band of map rows' patches (d values each), filter
/// responses and maps, in f32, all of them at once (the levels are computed in parallel).
pub fn pyramid_bytes(features: &ConvFeatures, (w, h): (u32, u32), scales: &[f64]) -> u64 {
    let g = &features.geometry;
    let (p, stride) = (g.patch_size as u64, g.stride.max(1) as u64);
    let k = features.n_maps() as u64;
    let per_position = (g.patch_len() + features.n_filters()) as u64 + k;
    let steps = |n: u64| if n < p { 0 } else { (n - p) / stride + 1 };
    // A colour model: a summed-area table a plane, and each level's planes and their
    // channels-last image.
    let c = g.channels as u64;
    let scene = (u64::from(w) + 1)
        .saturating_mul(u64::from(h) + 1)
        .saturating_mul(8 * c);
    let pixel_copies = if c > 1 { 2 * c } else { 1 };
    let (mut held, mut working) = (0u64, 0u64);
    for &scale in scales {
        let (lw, lh) = level_size((w, h), scale);
        let (rows, cols) = (steps(lh.into()), steps(lw.into()));
        let table = (rows + 1).saturating_mul(cols + 1).saturating_mul(k);
        held = held.saturating_add(table.saturating_mul(8));
        let pixels = u64::from(lw)
            .saturating_mul(lh.into())
            .saturating_mul(pixel_copies);
        let (mh, mw) = (rows.max(1) as usize, cols as usize);
        let band = (map_band_rows(mw, per_position as usize, mh) as u64).min(rows);
        let band = band.saturating_mul(cols);
        let work = pixels.saturating_add(band.saturating_mul(per_position));
        working = working.saturating_add(work.saturating_mul(4));
    }
    scene.saturating_add(held).saturating_add(working)
}

/// The size of the scene `(w, h)` resized by `scale` (at least one pixel a side).
fn level_size((w, h): (u32, u32), scale: f64) -> (u32, u32) {
    let side = |n: u32| ((f64::from(n) * scale).floor() as u32).max(1);
    (side(w), side(h))
}

/// [`crate::vision::localize::localize`] for a model with convolutional features: the same
/// blocks for the same seed, their features read from the scene's pyramid (built once, its
/// time included).
pub fn localize_conv(
    net: &StackedNetwork<f32>,
    features: &ConvFeatures,
    scene: Scene<'_>,
    cfg: &LocalizerConfig,
    rng: &mut impl Rng,
) -> Result<Detection> {
    let start = Instant::now();
    check_conv(net, features, cfg)?;
    let pyramid = scene_pyramid(features, scene, cfg)?;
    let mut inputs = |b: &[BlockBox]| pyramid.block_features(b);
    search(net, scene.dimensions(), cfg, &mut inputs, start, rng)
}

/// [`localize_conv`] on a pyramid already built ([`scene_pyramid`] of the scene under a
/// `cfg` of the same block range): the same blocks and answer for the same seed; its time
/// leaves out the pyramid's. For many searches of one scene (every class, every threshold).
pub fn localize_in_pyramid(
    net: &StackedNetwork<f32>,
    pyramid: &FeaturePyramid<'_>,
    scene_size: (u32, u32),
    cfg: &LocalizerConfig,
    rng: &mut impl Rng,
) -> Result<Detection> {
    let start = Instant::now();
    check_conv(net, pyramid.features, cfg)?;
    let mut inputs = |b: &[BlockBox]| pyramid.block_features(b);
    search(net, scene_size, cfg, &mut inputs, start, rng)
}

/// [`crate::vision::detect::localize_all`] for a model with convolutional features.
pub fn localize_all_conv(
    net: &StackedNetwork<f32>,
    features: &ConvFeatures,
    scene: Scene<'_>,
    cfg: &LocalizerConfig,
    all: &AllConfig,
    rng: &mut impl Rng,
) -> Result<AllDetections> {
    let start = Instant::now();
    check_conv(net, features, cfg)?;
    let pyramid = match &cfg.grid {
        Some(g) => grid_pyramid(features, scene, &g.sides())?,
        None => scene_pyramid(features, scene, cfg)?,
    };
    let mut inputs = |b: &[BlockBox]| pyramid.block_features(b);
    search_all(net, scene.dimensions(), cfg, all, &mut inputs, start, rng)
}

/// One pyramid level: its scale, the size of its maps, and the integral images of its maps.
struct Level {
    scale: f64,
    /// Map positions along y and x.
    rows: usize,
    cols: usize,
    /// `integral[((i·(cols+1)) + j)·K + k] = I_k(i, j)`.
    integral: Vec<f64>,
}

/// The feature maps of one scene at every pyramid level, ready for [`Self::block_features`].
pub struct FeaturePyramid<'a> {
    features: &'a ConvFeatures,
    levels: Vec<Level>,
    /// What a cell's mean is multiplied by (g², row-major): `n_c` under sum pooling, else 1.
    cell_weights: Vec<f64>,
}

/// Scales `1, 1/step, 1/step², …` down to the one that brings the scene's shorter side to
/// the model's input side `S` (never below it), then the scales above 1 that bring a block of
/// `min_block_side` pixels up to `S`.
pub fn pyramid_scales(
    width: u32,
    height: u32,
    input_side: usize,
    min_block_side: f64,
    step: f64,
) -> Vec<f64> {
    let s = input_side as f64;
    let lowest = s / f64::from(width.min(height));
    let highest = (s / min_block_side.max(1.0)).max(lowest);
    let mut scales = vec![];
    let mut v = highest;
    while v > lowest * 1.0001 {
        scales.push(v);
        v /= step;
    }
    scales.push(lowest);
    scales
}

impl<'a> FeaturePyramid<'a> {
    /// Computes the maps of `scene` at every scale of `scales`, for a gray or RGB model ([`Scene::planes`]).
    pub fn new(features: &'a ConvFeatures, scene: Scene<'_>, scales: &[f64]) -> Result<Self> {
        let g = &features.geometry;
        if g.channels != 1 && g.channels != 3 {
            return Err(Error::InvalidParameter(format!(
                "integral-image block features take gray or RGB models; this one has {} channels",
                g.channels
            )));
        }
        if g.pooling == Pooling::Max {
            return Err(Error::InvalidParameter(
                "integral-image block features need mean or sum pooling (max pooling has no integral image)".into(),
            ));
        }
        let integrals = (scene.planes(g.channels)?.iter())
            .map(|p| Integral::new(p))
            .collect::<Result<Vec<_>>>()?;
        let size = scene.dimensions();
        // Each level depends on the scene alone: the same bits on every thread count. In
        // parallel, the serial parts of a level (patches, encoder, integral images: most of
        // a grid search's time) overlap another level's.
        let levels = scales
            .par_iter()
            .map(|&scale| level(features, size, &integrals, scale))
            .collect::<Result<Vec<_>>>()?;
        let cell_weights = match g.pooling {
            Pooling::Sum => crop_cell_counts(features),
            _ => vec![1.0; g.grid * g.grid],
        };
        Ok(Self {
            features,
            levels,
            cell_weights,
        })
    }

    /// The level whose scale brings the block's size `√(w·h)` closest to `S` (in log scale;
    /// its side for a square) among those where it holds at least g×g positions;
    /// none: the largest scale (and [`pool_block`] refuses the block).
    fn level_for(&self, b: &BlockBox) -> &Level {
        let g = &self.features.geometry;
        let s = g.image_width as f64;
        let side = (f64::from(b.w) * f64::from(b.h)).sqrt();
        let miss = |l: &Level| (l.scale * side / s).ln().abs();
        let fits = |l: &Level| {
            let (j0, j1) = positions(b.x, b.w, l.scale, g.patch_size, g.stride, l.cols);
            let (i0, i1) = positions(b.y, b.h, l.scale, g.patch_size, g.stride, l.rows);
            j1 >= j0 + g.grid && i1 >= i0 + g.grid
        };
        (self.levels.iter().filter(|l| fits(l)))
            .min_by(|a, c| miss(a).total_cmp(&miss(c)))
            .or_else(|| {
                self.levels
                    .iter()
                    .max_by(|a, c| a.scale.total_cmp(&c.scale))
            })
            .expect("at least one level")
    }

    /// The pooled, unstandardized features of each block (layout of
    /// [`ConvFeatures::pooled`]: cell row, cell column, feature).  (blocks, K·g²)
    pub fn pooled(&self, blocks: &[BlockBox]) -> Result<Array2<f32>> {
        self.pool_blocks(blocks, false)
    }

    /// The standardized features of each block: the network's inputs.  (blocks, K·g²)
    pub fn block_features(&self, blocks: &[BlockBox]) -> Result<Array2<f32>> {
        self.pool_blocks(blocks, true)
    }

    /// Each block's pooled features, standardized if asked, one row a
    /// block.
    fn pool_blocks(&self, blocks: &[BlockBox], standardized: bool) -> Result<Array2<f32>> {
        let len = self.features.output_len();
        let p = &self.features.parts;
        let (mean, std) = (p.feature_mean.view(), p.feature_std.view());
        let mut out = Array2::zeros((blocks.len(), len));
        // Each row depends on its block alone: the same bits on every thread count.
        out.axis_iter_mut(Axis(0))
            .into_par_iter()
            .zip(blocks.par_iter())
            .try_for_each(|(mut row, b)| -> Result<()> {
                let row = row.as_slice_mut().expect("rows of a standard matrix");
                pool_block(self.level_for(b), self.features, &self.cell_weights, b, row)?;
                if standardized {
                    standardize_row(row, mean, std);
                }
                Ok(())
            })?;
        Ok(out)
    }
}

/// One level: the scene of `size` (its planes' summed-area tables `integrals`) resized by
/// `scale`, its maps, their integral images.
fn level(
    features: &ConvFeatures,
    size: (u32, u32),
    integrals: &[Integral],
    scale: f64,
) -> Result<Level> {
    let g = &features.geometry;
    let (w, h) = level_size(size, scale);
    let mut geometry = g.clone();
    geometry.image_height = h as usize;
    geometry.image_width = w as usize;
    geometry.grid = 1;
    let k = features.n_maps();
    let mut parts = features.parts.clone();
    parts.feature_mean = Array1::zeros(k);
    parts.feature_std = Array1::ones(k);
    let at_level = ConvFeatures::new(geometry, parts).map_err(|e| {
        Error::InvalidParameter(format!("pyramid level ×{scale:.3} ({w}×{h}): {e}"))
    })?;
    let (rows, cols) = at_level.geometry.map_size();
    // The localizer's `Area` resampling (a box filter from the scene's summed-area table),
    // as the detector's training crops are resized: O(1) per pixel of the level.
    let whole = BlockBox {
        x: 0,
        y: 0,
        w: size.0,
        h: size.1,
    };
    let planes: Vec<Vec<f32>> = (integrals.iter())
        .map(|integral| {
            let mut pixels = vec![0.0f32; (w * h) as usize];
            area_resample(integral, &whole, (w as usize, h as usize), &mut pixels);
            pixels
        })
        .collect();
    let planes: Vec<&[f32]> = planes.iter().map(Vec::as_slice).collect();
    let pixels = channels_last(&planes, g.channels); // (h, w, channels)
                                                     // The maps a band of rows at a time into the integral images: the level's patches and
                                                     // maps are never held whole.
    let mut tables = vec![0.0f64; (rows + 1) * (cols + 1) * k];
    huge_pages(&mut tables);
    at_level.for_each_map_band(ArrayView1::from(&pixels[..]), |y0, maps| {
        integral_rows(&mut tables, maps, y0, cols)
    });
    Ok(Level {
        scale,
        rows,
        cols,
        integral: tables,
    })
}

/// `n_c`, the positions of each cell of the `S×S` crop (row-major over the g×g cells): what
/// a cell's mean is multiplied by under sum pooling.
fn crop_cell_counts(features: &ConvFeatures) -> Vec<f64> {
    let g = &features.geometry;
    let (rows, cols) = g.map_size();
    let mut counts = Vec::with_capacity(g.grid * g.grid);
    for ys in cells(rows, g.grid) {
        for xs in cells(cols, g.grid) {
            counts.push((ys.len() * xs.len()) as f64);
        }
    }
    counts
}

/// Asks the kernel for 2 MiB pages under the whole 2 MiB spans of `v`, a large table not
/// yet touched: one page fault where 512 were (a level's integral images are written once,
/// and their faults were a good part of a search's time). Advice only: nothing changes if
/// it is refused.
#[cfg(target_os = "linux")]
fn huge_pages(v: &mut [f64]) {
    const HUGE: usize = 1 << 21;
    let start = v.as_mut_ptr() as usize;
    let end = start + std::mem::size_of_val(v);
    let (a, b) = (start.div_ceil(HUGE) * HUGE, end / HUGE * HUGE);
    if b > a {
        // SAFETY: [a, b) lies inside `v`, memory this function borrows mutably; the advice
        // changes how the pages are backed, never their contents.
        unsafe { libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_HUGEPAGE) };
    }
}

#[cfg(not(target_os = "linux"))]
fn huge_pages(_: &mut [f64]) {}

/// Rows `y0 + 1 …` of `I_k(i, j)`, every map's integral image interleaved by feature
/// (`(rows+1)·(cols+1)·K`, row and column 0 zero), from the maps of map rows `y0 …`
/// (positions, K), rows `0 … y0` already summed.
fn integral_rows(sum: &mut [f64], maps: ArrayView2<f32>, y0: usize, cols: usize) {
    let k = maps.ncols();
    let stride = (cols + 1) * k;
    let mut line = vec![0.0f64; k];
    for (r, band_row) in maps.axis_chunks_iter(Axis(0), cols.max(1)).enumerate() {
        let i = y0 + r;
        line.iter_mut().for_each(|v| *v = 0.0);
        let (above, here) = sum.split_at_mut((i + 1) * stride);
        let above = &above[i * stride..];
        for (j, m) in band_row.rows().into_iter().enumerate() {
            let a = &above[(j + 1) * k..][..k];
            let h = &mut here[(j + 1) * k..][..k];
            for f in 0..k {
                line[f] += f64::from(m[f]);
                h[f] = a[f] + line[f];
            }
        }
    }
}

/// The positions `[lo, hi)` along one axis whose patch lies inside `[a, a + n)` pixels of the
/// scene, at the level (scale σ, `count` positions).
fn positions(
    a: u32,
    n: u32,
    scale: f64,
    patch: usize,
    stride: usize,
    count: usize,
) -> (usize, usize) {
    let start = f64::from(a) * scale;
    let end = f64::from(a + n) * scale;
    let lo = (start / stride as f64 - 1e-9).ceil().max(0.0) as usize;
    let hi = (((end - patch as f64) / stride as f64 + 1e-9).floor() + 1.0).max(0.0) as usize;
    (lo.min(count), hi.min(count))
}

/// Mean of each map over each of the block's g×g cells (times the crop's `n_c` under sum
/// pooling).
fn pool_block(
    l: &Level,
    features: &ConvFeatures,
    weights: &[f64],
    b: &BlockBox,
    out: &mut [f32],
) -> Result<()> {
    let g = &features.geometry;
    let (p, s, grid, k) = (g.patch_size, g.stride, g.grid, features.n_maps());
    let (j0, j1) = positions(b.x, b.w, l.scale, p, s, l.cols);
    let (i0, i1) = positions(b.y, b.h, l.scale, p, s, l.rows);
    if j1 < j0 + grid || i1 < i0 + grid {
        return Err(Error::Shape(format!(
            "block {}×{} at ({}, {}) holds fewer than {grid}×{grid} patch positions at scale {:.3}",
            b.w, b.h, b.x, b.y, l.scale
        )));
    }
    let stride = (l.cols + 1) * k;
    let at = |i: usize, j: usize| &l.integral[i * stride + j * k..][..k];
    for (cy, ys) in cells(i1 - i0, grid).enumerate() {
        for (cx, xs) in cells(j1 - j0, grid).enumerate() {
            let (ya, yb, xa, xb) = (i0 + ys.start, i0 + ys.end, j0 + xs.start, j0 + xs.end);
            let n = ((yb - ya) * (xb - xa)) as f64 / weights[cy * grid + cx];
            let (d, c, bb, a) = (at(yb, xb), at(ya, xb), at(yb, xa), at(ya, xa));
            let cell = &mut out[(cy * grid + cx) * k..][..k];
            for f in 0..k {
                cell[f] = ((d[f] - c[f] - bb[f] + a[f]) / n) as f32;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::conv::{ConvGeometry, ConvParts};
    use image::{GrayImage, Luma};
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random filters (K = 5, 4×4 patches, stride 2, 2×2 grid, 24×24 input), ZCA = identity.
    fn features(seed: u64) -> ConvFeatures {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (d, k, grid) = (16, 5, 2);
        let geometry = ConvGeometry::mean_pooled((24, 24, 1), 4, 2, grid);
        let parts = ConvParts {
            zca_mean: Array1::zeros(d),
            zca: Array2::eye(d),
            weights: Array2::from_shape_fn((k, d), |_| rng.random_range(-1.0..1.0)),
            bias: Array1::from_shape_fn(k, |_| rng.random_range(-0.5..0.5)),
            feature_mean: Array1::from_elem(k * grid * grid, 0.5),
            feature_std: Array1::from_elem(k * grid * grid, 0.2),
        };
        ConvFeatures::new(geometry, parts).unwrap()
    }

    fn scene(seed: u64) -> GrayImage {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        GrayImage::from_fn(97, 70, |_, _| Luma([rng.random::<u8>()]))
    }

    #[test]
    fn grid_scales_bring_each_shape_to_the_input_side_one_level_per_band() {
        // S = 32: sides 16 → 2, 32 → 1, 60 → 0.533 and 64 → 0.5, within 2^¼ of each other
        // (0.533/0.5 = 1.07): one level, the larger scale's; the zero side is left out.
        let s = grid_scales(32, &[32.0, 64.0, 60.0, 16.0, 0.0]);
        assert_eq!(s.len(), 3);
        assert!((s[0] - 2.0).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12);
        assert!((s[2] - 32.0 / 60.0).abs() < 1e-12);
        assert!(grid_scales(32, &[]).is_empty());
    }

    #[test]
    fn an_aligned_block_of_the_input_size_gives_the_crops_own_features() {
        let f = features(1);
        let scene = scene(2);
        let pyramid = FeaturePyramid::new(&f, Scene::Gray(&scene), &[1.0]).unwrap();
        // Blocks of exactly 24×24 at even (stride-aligned) positions.
        let blocks =
            [(0, 0), (10, 4), (72, 46), (30, 20)].map(|(x, y)| BlockBox { x, y, w: 24, h: 24 });
        let got = pyramid.pooled(&blocks).unwrap();
        for (row, b) in got.rows().into_iter().zip(&blocks) {
            let crop = image::imageops::crop_imm(&scene, b.x, b.y, 24, 24).to_image();
            let px: Vec<f32> = crop
                .as_raw()
                .iter()
                .map(|&v| f32::from(v) / 255.0)
                .collect();
            let direct = f.pooled(Array2::from_shape_vec((1, 576), px).unwrap().view());
            let err = (&row - &direct.row(0))
                .mapv(f32::abs)
                .fold(0.0f32, |a, &v| a.max(v));
            // f64 sums of f32 values: differences at the f32 rounding of the maps (~1e-7).
            assert!(err < 1e-5, "block {b:?}: max |integral − direct| = {err}");
        }
        // Standardized = (pooled − 0.5) / 0.2.
        let st = pyramid.block_features(&blocks[..1]).unwrap();
        assert!((st[[0, 0]] - (got[[0, 0]] - 0.5) / 0.2).abs() < 1e-5);
    }

    #[test]
    fn an_rgb_sum_pooled_model_reads_the_gray_crop_given_to_each_channel() {
        // The CIFAR-10 kind of front end: 3 channels, sum pooling, the soft threshold with the
        // polarity split; 24×24 input, 4×4 patches at stride 2 (11 positions a side, cells of
        // 5 and 6).
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (d, k, grid) = (4 * 4 * 3, 4, 2);
        let geometry = ConvGeometry {
            channels: 3,
            pooling: Pooling::Sum,
            encoder: crate::network::conv::Encoder::SoftThreshold,
            threshold: 0.1,
            split: true,
            ..features(1).geometry
        };
        let maps = 2 * k;
        let parts = ConvParts {
            zca_mean: Array1::zeros(d),
            zca: Array2::eye(d),
            weights: Array2::from_shape_fn((k, d), |_| rng.random_range(-1.0..1.0)),
            bias: Array1::from_shape_fn(k, |_| rng.random_range(-0.5..0.5)),
            feature_mean: Array1::zeros(maps * grid * grid),
            feature_std: Array1::ones(maps * grid * grid),
        };
        let f = ConvFeatures::new(geometry, parts).unwrap();
        let scene = scene(12);
        let pyramid = FeaturePyramid::new(&f, Scene::Gray(&scene), &[1.0]).unwrap();
        let blocks = [(0, 0), (12, 6), (72, 46)].map(|(x, y)| BlockBox { x, y, w: 24, h: 24 });
        let got = pyramid.pooled(&blocks).unwrap();
        let gray: Vec<f32> = (blocks.iter())
            .flat_map(|b| {
                let crop = image::imageops::crop_imm(&scene, b.x, b.y, 24, 24).to_image();
                crop.into_raw().into_iter().map(|v| f32::from(v) / 255.0)
            })
            .collect();
        let gray = Array2::from_shape_vec((3, 576), gray).unwrap();
        let rgb = channels_last(&[gray.as_slice().unwrap()], 3);
        let rgb = Array2::from_shape_vec((3, 576 * 3), rgb).unwrap();
        assert_eq!(rgb.ncols(), 576 * 3);
        assert_eq!(
            rgb.row(0).iter().take(3).collect::<Vec<_>>(),
            vec![&gray[[0, 0]]; 3]
        );
        // Sums of up to 36 positions: the f32 rounding of the maps, relative to the largest.
        let agree = |got: &Array2<f32>, direct: &Array2<f32>, what: &str| {
            let err = (got - direct).mapv(f32::abs).fold(0.0f32, |a, &v| a.max(v));
            let scale = direct.iter().fold(0.0f32, |a, &v| a.max(v.abs()));
            assert!(
                scale > 0.1 && err < 1e-5 * scale.max(1.0),
                "{what}: max |integral − direct| = {err}"
            );
        };
        agree(&got, &f.pooled(rgb.view()), "gray");
        // A colour scene: each channel its own plane, the crop's colour pixels channels last.
        let planes = [scene.clone(), self::scene(13), self::scene(14)];
        let colour = image::RgbImage::from_fn(97, 70, |x, y| {
            image::Rgb(planes.clone().map(|p| p.get_pixel(x, y)[0]))
        });
        let pyramid = FeaturePyramid::new(&f, Scene::Rgb(&colour), &[1.0]).unwrap();
        let got = pyramid.pooled(&blocks).unwrap();
        let crops: Vec<f32> = (blocks.iter())
            .flat_map(|b| {
                let crop = image::imageops::crop_imm(&colour, b.x, b.y, 24, 24).to_image();
                crop.into_raw().into_iter().map(|v| f32::from(v) / 255.0)
            })
            .collect();
        let direct = f.pooled(Array2::from_shape_vec((3, 576 * 3), crops).unwrap().view());
        agree(&got, &direct, "colour");
        // Max pooling is still refused.
        let mut g = f.geometry.clone();
        g.pooling = Pooling::Max;
        let max = ConvFeatures::new(g, f.parts.clone()).unwrap();
        assert!(FeaturePyramid::new(&max, Scene::Gray(&scene), &[1.0]).is_err());
    }

    #[test]
    fn any_block_equals_the_cell_means_of_the_full_resolution_maps() {
        let f = features(3);
        let scene = scene(4);
        let pyramid = FeaturePyramid::new(&f, Scene::Gray(&scene), &[1.0]).unwrap();
        // The level's maps, computed directly (grid 1, unit statistics).
        let mut g = f.geometry.clone();
        (g.image_height, g.image_width, g.grid) = (70, 97, 1);
        let mut parts = f.parts.clone();
        parts.feature_mean = Array1::zeros(5);
        parts.feature_std = Array1::ones(5);
        let whole = ConvFeatures::new(g.clone(), parts).unwrap();
        let px: Vec<f32> = scene
            .as_raw()
            .iter()
            .map(|&v| f32::from(v) / 255.0)
            .collect();
        let maps = whole.maps(ArrayView1::from(&px[..]));
        let (rows, cols) = g.map_size();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..40 {
            // Rectangles of any size and offset, odd ones included.
            let (w, h) = (rng.random_range(9..=97u32), rng.random_range(9..=70u32));
            let b = BlockBox {
                x: rng.random_range(0..=97 - w),
                y: rng.random_range(0..=70 - h),
                w,
                h,
            };
            let got = pyramid.pooled(&[b]).unwrap();
            // Positions with the patch inside the block: j·2 ≥ x and j·2 + 4 ≤ x + w.
            let js: Vec<usize> = (0..cols)
                .filter(|&j| j * 2 >= b.x as usize && j * 2 + 4 <= (b.x + b.w) as usize)
                .collect();
            let is: Vec<usize> = (0..rows)
                .filter(|&i| i * 2 >= b.y as usize && i * 2 + 4 <= (b.y + b.h) as usize)
                .collect();
            for (cy, ys) in cells(is.len(), 2).enumerate() {
                for (cx, xs) in cells(js.len(), 2).enumerate() {
                    for k in 0..5 {
                        let mut sum = 0.0f64;
                        for i in ys.clone() {
                            for j in xs.clone() {
                                sum += f64::from(maps[[is[i] * cols + js[j], k]]);
                            }
                        }
                        let mean = sum / (ys.len() * xs.len()) as f64;
                        let v = f64::from(got[[0, (cy * 2 + cx) * 5 + k]]);
                        assert!(
                            (v - mean).abs() < 1e-5,
                            "{b:?} cell ({cy}, {cx}) map {k}: {v} vs {mean}"
                        );
                    }
                }
            }
        }
        // A block holding fewer than 2×2 positions is an error, not a panic.
        assert!(pyramid
            .pooled(&[BlockBox {
                x: 0,
                y: 0,
                w: 5,
                h: 5
            }])
            .is_err());
    }

    #[test]
    fn conv_searches_draw_the_dense_blocks_and_refuse_bad_models() {
        use crate::network::activation::Transfer;
        use crate::network::autoencoder::SparseAutoencoder;
        use crate::network::softmax::Softmax;
        use crate::vision::localize::random_blocks;
        let f = features(6);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (v, hidden) = (f.output_len(), 3);
        let ae = SparseAutoencoder {
            w1: Array2::from_shape_fn((hidden, v), |_| rng.random_range(-1.0..1.0)),
            b1: Array1::zeros(hidden),
            w2: Array2::zeros((v, hidden)),
            b2: Array1::zeros(v),
            decoder: Transfer::Logsig,
        };
        let head = Softmax {
            w: Array2::from_shape_fn((2, hidden), |_| rng.random_range(-2.0..2.0)),
            b: Array1::zeros(2),
        };
        let net = StackedNetwork::new(vec![ae], head).unwrap();
        let big = scene(7);
        // An impossible threshold: every block tried, the best one reported, and the first
        // blocks are the dense localizer's for the same seed.
        let cfg = LocalizerConfig {
            threshold: 1.0,
            max_blocks: 50,
            min_block: 0.5,
            ..LocalizerConfig::default()
        };
        let det = localize_conv(
            &net,
            &f,
            Scene::Gray(&big),
            &cfg,
            &mut ChaCha8Rng::seed_from_u64(4),
        )
        .unwrap();
        assert!(!det.found && det.blocks_tried == 50 && det.best.is_some());
        let first = random_blocks(97, 70, &cfg, 50, &mut ChaCha8Rng::seed_from_u64(4)).unwrap();
        assert!(first.contains(&det.best.unwrap().0));
        let low = LocalizerConfig {
            threshold: 0.01,
            ..cfg.clone()
        };
        let all = localize_all_conv(
            &net,
            &f,
            Scene::Gray(&big),
            &low,
            &AllConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(4),
        )
        .unwrap();
        assert_eq!(all.blocks_tried, 50);
        assert!(!all.boxes.is_empty() && all.boxes.windows(2).all(|w| w[0].score >= w[1].score));
        // Max pooling has no integral image; a network of the wrong width is refused.
        let mut g = f.geometry.clone();
        g.pooling = Pooling::Max;
        let max = ConvFeatures::new(g, f.parts.clone()).unwrap();
        assert!(localize_conv(&net, &max, Scene::Gray(&big), &cfg, &mut rng).is_err());
        let other = features(1);
        let mut parts = other.parts.clone();
        parts.feature_mean = Array1::zeros(4 * 4);
        parts.feature_std = Array1::ones(4 * 4);
        parts.weights = parts.weights.slice(ndarray::s![..4, ..]).to_owned();
        parts.bias = parts.bias.slice(ndarray::s![..4]).to_owned();
        let narrow = ConvFeatures::new(other.geometry.clone(), parts).unwrap();
        assert!(matches!(
            localize_conv(&net, &narrow, Scene::Gray(&big), &cfg, &mut rng),
            Err(Error::Shape(_))
        ));
    }

    #[test]
    fn levels_follow_the_block_size() {
        let scales = pyramid_scales(640, 480, 24, 48.0, 2f64.sqrt());
        // From 24/48 = 0.5 down to 24/480 = 0.05 by √2: 0.5, 0.354, 0.25, …, then 0.05.
        assert!((scales[0] - 0.5).abs() < 1e-12 && (scales[scales.len() - 1] - 0.05).abs() < 1e-12);
        assert!(scales.windows(2).all(|w| w[0] / w[1] <= 2f64.sqrt() + 1e-9));
        let f = features(5);
        let big = GrayImage::from_pixel(200, 150, Luma([90]));
        let pyramid = FeaturePyramid::new(
            &f,
            Scene::Gray(&big),
            &pyramid_scales(200, 150, 24, 30.0, 2f64.sqrt()),
        )
        .unwrap();
        // A 96×96 block is read at the scale nearest 24/96 = 0.25, a 96×60 one at the scale
        // nearest 24/√(96·60) = 0.316.
        let at = |w, h| pyramid.level_for(&BlockBox { x: 0, y: 0, w, h }).scale;
        assert!((at(96, 96) - 0.25).abs() / 0.25 < 0.2, "{}", at(96, 96));
        let (l, want) = (at(96, 60), 24.0 / (96.0f64 * 60.0).sqrt());
        assert!(
            (l / want).ln().abs() <= 2f64.sqrt().ln() / 2.0 + 1e-9,
            "{l}"
        );
        // A block 10 wide and 140 tall would be read at 0.566 (nearest 24/√(10·140) = 0.64),
        // where its 5.7 pixels hold one patch position across (4×4 patches, stride 2): it is
        // read at 0.8 instead (three positions), not refused.
        let narrow = BlockBox {
            x: 5,
            y: 5,
            w: 10,
            h: 140,
        };
        assert!((pyramid.level_for(&narrow).scale - 0.8).abs() < 1e-9);
        assert!(pyramid.pooled(&[narrow]).is_ok());
        assert!(pyramid
            .pooled(&[BlockBox {
                x: 10,
                y: 10,
                w: 96,
                h: 60
            }])
            .is_ok());
    }
}
