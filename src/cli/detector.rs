//! `bidirnet detector`: trains the localizer's detector on real annotated photos and scores
//! it on held-out ones; the experiment is [`bidirnet::experiments::real_detector`].

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::config::ConvExperiment;
use bidirnet::experiments::real_detector::{self, RealDetectorExperiment};
use bidirnet::experiments::{config_or, RunOptions};
use bidirnet::training::features::{FeatureKind, FeaturesConfig};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct DetectorArgs {
    /// The experiment (default: the built-in experiments/real_detector.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The folder that the config's [data] paths are relative to (for the built-in config:
    /// the one holding ikea/ and real-boxes/).
    #[arg(long)]
    data: PathBuf,
    /// The front end: the blocks' pixels (dense, the thesis') or convolutional features
    /// (conv: the config's [features] when it is conv, else experiments/conv.toml's).
    /// Default: the config's [features].
    #[arg(long)]
    features: Option<FeatureKind>,
    /// Borrow the convolutional features of a features directory (`bidirnet features --out`)
    /// instead of learning them on the blocks (the config's [features] from): only their
    /// standardization is fitted here, and the network is the config's [borrowed_network].
    #[arg(long, value_name = "FEATURES_DIR", conflicts_with = "features")]
    features_from: Option<PathBuf>,
    /// A few photos and iterations (same code path), for smoke tests.
    #[arg(long)]
    quick: bool,
    /// Output folder: model/, report.json, val_<i>.json and val_<i>_pr.png.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    checkpoints: CheckpointArgs,
}

fn load_experiment(a: &DetectorArgs) -> Result<RealDetectorExperiment> {
    let mut exp = config_or(a.config.as_deref(), RealDetectorExperiment::builtin)?;
    match a.features {
        Some(FeatureKind::Dense) => {
            exp.features = FeaturesConfig::default();
            exp.decoder = None;
        }
        Some(FeatureKind::Conv) if exp.features.is_dense() => {
            let conv = ConvExperiment::builtin()?;
            exp.decoder = Some(conv.decoder);
            exp.features = conv.features;
        }
        _ => {}
    }
    if let Some(dir) = &a.features_from {
        exp.borrow_features(dir)?;
    }
    Ok(if a.quick { exp.quick() } else { exp })
}

pub fn run(a: DetectorArgs) -> Result<()> {
    a.common.apply_threads()?;
    let exp = load_experiment(&a)?;
    bidirnet::io::prepare_out(&a.out, &[a.data.as_path()])?;
    let opts = RunOptions {
        seed: a.common.seed_or(exp.seed),
        quick: a.quick,
        out: a.out.clone(),
        checkpoints: a.checkpoints.options(),
    };
    let origin = a
        .config
        .clone()
        .unwrap_or_else(|| Path::new("experiments/real_detector.toml").into());
    let summary = real_detector::run(
        &exp,
        &a.data,
        &origin,
        &opts,
        &mut Bars::new(a.common.quiet, ""),
    )?;
    let r = &summary.report;
    println!(
        "threshold {} (chosen on the validation photos)",
        r.chosen_threshold
    );
    for v in &r.val {
        println!("{}: {}", v.annotations, v.summary);
    }
    println!("results in {} ({:.0} s)", a.out.display(), r.seconds);
    Ok(())
}
