//! `bidirnet features`: patch features learned without labels on many images (self-taught
//! learning, [`crate::training::self_taught`]) and saved as a features directory that
//! `--features-from` (a `[features] from = "…"` key) lends to other tasks.
//!
//! The images come from image folders or CIFAR-10 batches (their training half), read at one
//! size and colour; their labels are ignored. With `max_images`, that many are drawn from all
//! of them with the seed.

use super::trained::TrainExperiment;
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

/// `bidirnet features`: the run of `exp` (the CLI's default: `experiments/cifar10.toml`) on
/// `data` with `options` on top, checked; `out` prepared (never inside an input), then the
/// features learned and written there ([`learn_features`]). Returns the run and its report.
pub fn run(
    exp: &TrainExperiment,
    data: Vec<PathBuf>,
    options: &FeaturesOptions,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<(FeaturesRun, FeaturesReport)> {
    let run = FeaturesRun::resolve(exp, data, options)?;
    let inputs: Vec<&Path> = run.data.iter().map(PathBuf::as_path).collect();
    crate::io::prepare_out(out, &inputs)?;
    crate::io::check_folder_kind(out, crate::io::FolderKind::Features)?;
    let report = learn_features(&run, out, observer)?;
    Ok((run, report))
}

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
    // Written aside and swapped in whole: never a report.json beside other tensors.
    let staged = crate::io::StagedFolder::begin(out, &[])?;
    let dir = staged.path();
    let sha256 = features.save(dir).map_err(|e| staged.renamed(e))?;
    conv_filters(&features.as_conv()?, 400, &dir.join("filters.png"))
        .map_err(|e| staged.rename_error(e))?;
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
    write_json(&dir.join("report.json"), &report).map_err(|e| staged.renamed(e))?;
    staged.commit()?;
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

/// What `bidirnet features` (and Python's `learn_features`) take beside the images: every
/// field overrides the experiment file's (`None`, `false`: the file's).
#[derive(Clone, Debug, Default)]
pub struct FeaturesOptions {
    /// Images resized to size × size, instead of the file's `[data] size`.
    pub size: Option<usize>,
    /// Gray (1-channel) features whatever the file's `[data] color`.
    pub gray: bool,
    pub max_images: Option<usize>,
    /// K, instead of the file's `[features] features`.
    pub conv_features: Option<usize>,
    /// Random patches, instead of the file's `[features] patches`.
    pub patches: Option<usize>,
    /// [`FeaturesConfig::quick`] applied last.
    pub quick: bool,
    /// The seed, instead of the file's.
    pub seed: Option<u64>,
}

impl FeaturesRun {
    /// The run of `bidirnet features --data <data> [--config …]`: the `[data]` size and colour
    /// and the `[features]` table of `exp` (the CLI's default: `experiments/cifar10.toml`),
    /// with `o` on top, checked.
    pub fn resolve(exp: &TrainExperiment, data: Vec<PathBuf>, o: &FeaturesOptions) -> Result<Self> {
        if data.is_empty() {
            bail!("--data: give at least one image folder or CIFAR-10 batch folder");
        }
        let mut features = exp.features.clone();
        if features.kind != crate::training::features::FeatureKind::Conv {
            bail!("the config's [features] must be kind = \"conv\" to learn features");
        }
        if let Some(k) = o.conv_features {
            features.features = k;
        }
        if let Some(n) = o.patches {
            features.patches = n;
        }
        if o.quick {
            features = features.quick();
        }
        features.validate()?;
        let size = o.size.unwrap_or(exp.data.size);
        if size == 0 {
            bail!("size must be at least 1");
        }
        Ok(FeaturesRun {
            data,
            size,
            channels: if exp.data.color && !o.gray { 3 } else { 1 },
            max_images: o.max_images,
            features,
            seed: o.seed.unwrap_or(exp.seed),
        })
    }
}

/// Which borrowed features a model ran with (a report's `features` entry): the features
/// directory, their sha256, and what is at the path the model recorded now.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FeaturesUsed {
    /// The features directory: the one given (`--features-from`), else the one recorded.
    pub path: String,
    /// sha256 of the model's features (`training.features_from.sha256`).
    pub sha256: String,
    /// The path the model recorded (`training.features_from.path`).
    pub recorded_path: String,
    /// What `recorded_path` holds now: "unchanged" (those features), "changed" (others) or
    /// "missing" (no features file there); the model carries its own copy either way.
    pub at_recorded_path: String,
    /// Whether they were checked against a directory given (`--features-from`).
    pub checked: bool,
}

/// The borrowed features a model's `training` record names, with what is at their recorded
/// path now: `None` when the model borrowed none.
pub fn features_used(training: &serde_json::Value) -> Option<FeaturesUsed> {
    let from = training.get("features_from")?;
    let path = from.get("path")?.as_str()?.to_string();
    let sha256 = from.get("sha256")?.as_str()?.to_string();
    let bytes = from.get("bytes").and_then(|b| b.as_u64());
    use crate::training::self_taught::{at_recorded_path, AtRecordedPath};
    let at = match at_recorded_path(Path::new(&path), &sha256, bytes) {
        AtRecordedPath::Unchanged => "unchanged",
        AtRecordedPath::Changed(_) => "changed",
        AtRecordedPath::Missing(_) => "missing",
    };
    Some(FeaturesUsed {
        recorded_path: path.clone(),
        path,
        sha256,
        at_recorded_path: at.into(),
        checked: false,
    })
}

/// Checks that `model` (read from `model_path`) was trained on the borrowed features of the
/// features directory `dir` — its record names their sha256 and the filters and whitening it
/// carries are theirs — and says which features it runs with; a model trained without
/// borrowed features, or on others, is refused in one line naming both.
pub fn check_borrowed_from(
    model: &crate::data::model_io::Model<f32>,
    model_path: &Path,
    dir: &Path,
) -> Result<FeaturesUsed> {
    let given = PatchFeatures::load(dir)?;
    let short = |s: &str| s.chars().take(12).collect::<String>();
    let flag = format!("--features-from {}", dir.display());
    let Some(mut used) = features_used(&model.training) else {
        let own = match &model.features {
            Some(_) => "its convolutional features were learned with it",
            None => "it reads the pixels",
        };
        bail!(
            "{flag}: the model {} was trained without borrowed features ({own}); only a model \
             trained with --features-from can be checked against a features directory",
            model_path.display()
        );
    };
    if used.sha256 != given.sha256 {
        bail!(
            "{flag}: the model {} was trained on other features (sha256 {}… from {}), not on \
             these (sha256 {}…)",
            model_path.display(),
            short(&used.sha256),
            used.recorded_path,
            short(&given.sha256)
        );
    }
    let f = &given.features;
    let same = model.features.as_ref().is_some_and(|m| {
        let p = &m.parts;
        p.zca_mean == f.zca_mean && p.zca == f.zca && p.weights == f.weights && p.bias == f.bias
    });
    if !same {
        bail!(
            "{flag}: the model {} records these features (sha256 {}…) but the filters it \
             carries are not theirs: the model was altered",
            model_path.display(),
            short(&given.sha256)
        );
    }
    used.path = given.path.display().to_string();
    used.checked = true;
    Ok(used)
}
