//! `bidirnet office`: the thesis' 8-class office-object classifier (section 4.2) and its
//! Table 1; the experiment is [`bidirnet::experiments::office`].

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::{Common, FrontEndArgs};
use anyhow::Result;
use bidirnet::experiments::localizer::bench_summary;
use bidirnet::experiments::office::{self, table1_markdown, OfficeInputs};
use bidirnet::experiments::office::{DetectorFeatures, OfficeExperiment};
use bidirnet::experiments::{config_or, RunOptions};
use bidirnet::kernels::precision::Precision;
use bidirnet::training::features::FeatureKind;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct OfficeArgs {
    /// Your own photos: one sub-folder per class (default: built-in procedural objects).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Only these sub-folders of --data (and --test) are classes, comma-separated.
    #[arg(long, value_delimiter = ',')]
    classes: Vec<String>,
    /// A separate test folder (default: split --test-per-class images off each class).
    #[arg(long)]
    test: Option<PathBuf>,
    /// Test images per class when splitting (the thesis: 25).
    #[arg(long)]
    test_per_class: Option<usize>,
    /// Use this experiment config instead of the built-in experiments/office.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Small data and few iterations (same code path), for smoke tests.
    #[arg(long)]
    quick: bool,
    /// Images are resized to size × size.
    #[arg(long, default_value_t = 50)]
    size: usize,
    /// Read the --data images in colour (RGB) instead of gray (the config's [data] color).
    #[arg(long)]
    color: bool,
    /// Train on each training image and its mirror image (the config's [data] flips; the
    /// test images are not flipped).
    #[arg(long)]
    flips: bool,
    #[command(flatten)]
    front_end: FrontEndArgs,
    /// The localizer's detector's front end: the block's pixels (dense, the thesis') or its
    /// convolutional features (conv, with the config's [detector.conv]; searched through
    /// integral images of the scene's feature maps). Default: the config's [detector] features.
    #[arg(long)]
    detector_features: Option<FeatureKind>,
    /// The arithmetic of the training's matrix products: f32 (default), bf16 (inputs
    /// rounded to bf16, f32 sums) or bf16x3 (three bf16 products, ≈ 16 bits), on AMX; a
    /// machine without AMX runs f32 and says so. Overrides the config's `precision`.
    #[arg(long)]
    precision: Option<Precision>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    checkpoints: CheckpointArgs,
}

fn load_experiment(a: &OfficeArgs) -> Result<OfficeExperiment> {
    let mut exp = config_or(a.config.as_deref(), OfficeExperiment::builtin)?;
    exp.data.color |= a.color;
    exp.data.flips |= a.flips;
    if let Some(p) = a.precision {
        exp.network.precision = p;
    }
    if a.quick {
        exp = exp.quick();
    }
    if let Some(n) = a.test_per_class {
        exp.test_per_class = n;
    }
    exp.apply_front_end(&a.front_end.front_end(), a.quick)?;
    if let Some(kind) = a.detector_features {
        exp.detector.features = DetectorFeatures::from(kind);
        exp.detector.conv_front_end()?;
    }
    Ok(exp)
}

pub fn run(a: OfficeArgs) -> Result<()> {
    a.common.apply_threads()?;
    let exp = load_experiment(&a)?;
    let inputs: Vec<&std::path::Path> = [a.data.as_deref(), a.test.as_deref()]
        .into_iter()
        .flatten()
        .collect();
    bidirnet::io::prepare_out(&a.out, &inputs)?;
    bidirnet::io::check_folder_kind(&a.out, bidirnet::io::FolderKind::Results)?;
    let opts = RunOptions {
        seed: a.common.seed_or(exp.seed),
        quick: a.quick,
        out: a.out.clone(),
        checkpoints: a.checkpoints.options(),
    };
    let inputs = OfficeInputs {
        data: a.data,
        test: a.test,
        classes: a.classes,
        size: a.size,
        localizer: true,
    };
    let summary = office::run(&exp, &inputs, &opts, &mut Bars::new(a.common.quiet, ""))?;
    outln!("{}", table1_markdown(&summary.table));
    if let Some(r) = &summary.localizer {
        outln!("{}", bench_summary(r));
    }
    outln!("results in {} ({:.0} s)", a.out.display(), summary.seconds);
    Ok(())
}
