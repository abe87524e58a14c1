//! `bidirnet features`: patch features learned without labels on many images (self-taught
//! learning, [`crate::training::self_taught`]) and saved as a features directory that
//! `--features-from` (a `[features] from = "…"` key) lends to other tasks.
//!
//! The images come from image folders or CIFAR-10 batches (their training half), read at one
//! size and colour; their labels are ignored. With `max_images`, that many are drawn from all
//! of them with the seed.

use super::{load_dataset, Observer};
use crate::experiments::figures::conv_filters;
use crate::io::write_json;
use crate::training::features::FeaturesConfig;
use crate::training::report::StageReport;
use crate::training::self_taught::{FeatureSource, PatchFeatures};
use anyhow::{bail, Result};
use ndarray::{Array2, Axis};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What `bidirnet features` learns from, and how.
#[derive(Clone, Debug)]
pub struct FeaturesRun {
    /// Image folders or CIFAR-10 batch folders / files.
    pub data: Vec<PathBuf>,
    /// Images are read at `size × size`, in `channels` (1 or 3).
    pub size: usize,
    pub channels: usize,
    /// Draw at most this many of the images (all when `None`).
    pub max_images: Option<usize>,
    pub features: FeaturesConfig,
    pub seed: u64,
}

/// `report.json` of a features directory.
#[derive(Clone, Debug, Serialize)]
pub struct FeaturesReport {
    pub source: FeatureSource,
    /// sha256 of `features.safetensors`.
    pub sha256: String,
    /// The patch auto-encoder's stage.
    pub stage: StageReport,
    /// Wall-clock seconds: reading, learning, total.
    pub seconds: BTreeMap<String, f64>,
}

/// The ChaCha stream of the draw of `max_images` (the features' own draws use
/// `trained`'s features stream, as a training run's do).
const DRAW_STREAM: u64 = 0xD7A3;

/// Learns the features of `run` and writes the features directory `out` (with `filters.png`
/// and `report.json`).
pub fn learn_features(
    run: &FeaturesRun,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<FeaturesReport> {
    if run.data.is_empty() {
        bail!("--data: give at least one image folder or CIFAR-10 batch folder");
    }
    if !run.features.is_dense() && run.features.from.is_some() {
        bail!("features.from: a features run learns its own features");
    }
    let clock = std::time::Instant::now();
    let images = read_images(run)?;
    let reading = clock.elapsed().as_secs_f64();
    let mut rng = ChaCha8Rng::seed_from_u64(run.seed);
    rng.set_stream(super::trained::FEATURES_STREAM);
    let data = run.data.iter().map(|p| p.display().to_string()).collect();
    let cfg = FeaturesConfig {
        kind: crate::training::features::FeatureKind::Conv,
        ..run.features.clone()
    };
    let shape = (run.size, run.size, run.channels);
    let (features, stage) = PatchFeatures::learn(
        images.view(),
        shape,
        &cfg,
        (data, run.seed),
        &mut rng,
        observer,
    )?;
    let learning = clock.elapsed().as_secs_f64() - reading;
    let sha256 = features.save(out)?;
    conv_filters(&features.as_conv()?, 400, &out.join("filters.png"))?;
    let report = FeaturesReport {
        source: features.meta.source.clone(),
        sha256,
        stage,
        seconds: BTreeMap::from([
            ("reading".to_string(), reading),
            ("learning".to_string(), learning),
            ("total".to_string(), clock.elapsed().as_secs_f64()),
        ]),
    };
    write_json(&out.join("report.json"), &report)?;
    Ok(report)
}

/// Every image of `run.data` (rows, in order), or `max_images` of them drawn with the seed.
fn read_images(run: &FeaturesRun) -> Result<Array2<f32>> {
    let mut parts = Vec::with_capacity(run.data.len());
    for path in &run.data {
        let d = load_dataset(path, None, run.size, run.channels)?;
        if d.image_size.is_none() {
            bail!(
                "{}: features are learned from images, not vectors",
                path.display()
            );
        }
        parts.push(d.inputs);
    }
    let views: Vec<_> = parts.iter().map(|p| p.view()).collect();
    let mut all = ndarray::concatenate(Axis(0), &views)?;
    drop(parts);
    if let Some(n) = run.max_images {
        if n == 0 {
            bail!("--max-images must be at least 1");
        }
        if n < all.nrows() {
            use rand::seq::index::sample;
            let mut rng = ChaCha8Rng::seed_from_u64(run.seed);
            rng.set_stream(DRAW_STREAM);
            let mut rows = sample(&mut rng, all.nrows(), n).into_vec();
            rows.sort_unstable();
            all = all.select(Axis(0), &rows);
        }
    }
    Ok(all)
}
