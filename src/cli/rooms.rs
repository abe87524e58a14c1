//! `bidirnet rooms`: place classification helped by objects on the IKEA room photos (Table 2,
//! chapter 5); the experiment is [`bidirnet::experiments::rooms`].

use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::rooms::{self, table2_markdown, RoomsExperiment};
use bidirnet::experiments::{config_or, RunOptions};
use bidirnet::training::features::FeatureKind;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RoomsArgs {
    /// The IKEA data: room_scenes.json, room_scenes/ and the product-photo folders.
    #[arg(long, default_value = "../shared/data/ikea")]
    data: PathBuf,
    /// Use this experiment config instead of the built-in experiments/rooms.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of cross-validation folds (default: the config's).
    #[arg(long)]
    folds: Option<usize>,
    /// Tiny networks and searches (same code path), for smoke tests.
    #[arg(long)]
    quick: bool,
    /// The place classifier's front end: the pixels (dense, the thesis') or convolutional
    /// features (conv, with experiments/conv.toml's settings; default: the config's
    /// [scene.features]).
    #[arg(long)]
    features: Option<FeatureKind>,
    /// Borrow the place classifier's convolutional features from a features directory
    /// (`bidirnet features --out`); the photos are read in the features' channels.
    #[arg(long, value_name = "FEATURES_DIR")]
    features_from: Option<PathBuf>,
    /// Pool the borrowed features of --features-from over a G × G grid of cells instead of
    /// the features directory's grid (the filters are the same; more cells keep more of
    /// where in the image each filter answered).
    #[arg(long, value_name = "G", requires = "features_from")]
    pool_grid: Option<usize>,
    /// Fine-tune the convolutional filters together with the network, through the pooling,
    /// for ITERATIONS iterations of the fine-tuning optimizer (instead of fine-tuning the
    /// network alone); the features' standardization is kept.
    #[arg(long, value_name = "ITERATIONS")]
    finetune_features: Option<usize>,
    /// Read the room photos of the place classifier in colour (RGB) instead of gray.
    #[arg(long)]
    color: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    common: Common,
}

fn load_experiment(a: &RoomsArgs) -> Result<RoomsExperiment> {
    let mut exp = config_or(a.config.as_deref(), RoomsExperiment::builtin)?;
    if let Some(kind) = a.features {
        let scene = &mut exp.scene;
        super::train::apply_features(kind, &mut scene.network, &mut scene.features)?;
    }
    exp.scene.color |= a.color;
    if a.quick {
        exp = exp.quick();
    }
    if let Some(dir) = &a.features_from {
        let scene = &mut exp.scene;
        let channels = super::train::borrow_features(dir, &mut scene.network, &mut scene.features)?;
        scene.features.pool_grid = a.pool_grid;
        scene.color = channels == 3;
    }
    super::train::through_features(&mut exp.scene.network, a.finetune_features);
    if let Some(k) = a.folds {
        exp.folds = k;
    }
    exp.check()?;
    Ok(exp)
}

pub fn run(a: RoomsArgs) -> Result<()> {
    a.common.apply_threads()?;
    let exp = load_experiment(&a)?;
    let opts = RunOptions {
        quick: a.quick,
        ..RunOptions::new(a.common.seed_or(exp.seed), a.out.clone())
    };
    let report = rooms::run(&exp, &a.data, &opts, &mut Bars::new(a.common.quiet, ""))?;
    print!("{}", table2_markdown(&report));
    println!("results in {} ({:.0} s)", a.out.display(), report.seconds);
    Ok(())
}
