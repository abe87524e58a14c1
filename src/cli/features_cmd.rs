//! `bidirnet features`: convolutional features learned without labels on image folders or
//! CIFAR-10 batches, written as a features directory for `--features-from` (the work:
//! [`bidirnet::experiments::self_taught`]).

use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::self_taught::{self, FeaturesOptions};
use bidirnet::experiments::trained::TrainExperiment;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct FeaturesArgs {
    /// Images to learn from, labels ignored: image folders (one sub-folder per class) or
    /// CIFAR-10 batches (a batch folder's or .tar.gz archive's data_batch_*, or a batch
    /// file); several allowed.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// An experiment file whose [data] size and colour and [features] table are used
    /// (default: the built-in experiments/cifar10.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Images are resized to size × size, instead of the config's.
    #[arg(long)]
    size: Option<usize>,
    /// Learn gray (1-channel) features, for tasks read in gray, whatever the config says.
    #[arg(long)]
    gray: bool,
    /// Learn from at most this many images, drawn with the seed from all of --data.
    #[arg(long)]
    max_images: Option<usize>,
    /// The number of features (filters) K, instead of the config's.
    #[arg(long)]
    conv_features: Option<usize>,
    /// Random patches the patch auto-encoder learns from, instead of the config's.
    #[arg(long)]
    patches: Option<usize>,
    /// Small and fast (at most 32 features from 2000 patches, 25 iterations): smoke tests.
    #[arg(long)]
    quick: bool,
    #[command(flatten)]
    common: Common,
    /// The features directory to write.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: FeaturesArgs) -> Result<()> {
    a.common.apply_threads()?;
    let exp = match &a.config {
        Some(p) => bidirnet::experiments::config::read::<TrainExperiment>(p)?,
        None => TrainExperiment::cifar10()?,
    };
    let options = FeaturesOptions {
        size: a.size,
        gray: a.gray,
        max_images: a.max_images,
        conv_features: a.conv_features,
        patches: a.patches,
        quick: a.quick,
        seed: a.common.seed,
    };
    let mut bars = Bars::new(a.common.quiet, "");
    let (run, report) = self_taught::run(&exp, a.data, &options, &a.out, &mut bars)?;
    outln!(
        "{} features of {}×{}×{} patches learned from {} images in {:.0} s",
        run.features.features,
        run.features.patch_size,
        run.features.patch_size,
        run.channels,
        report.source.images,
        report.seconds["total"]
    );
    outln!(
        "features written to {} (sha256 {})",
        a.out.display(),
        report.sha256
    );
    Ok(())
}
