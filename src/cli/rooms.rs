//! `bidirnet rooms`: place classification helped by objects on the IKEA room photos (Table 2,
//! chapter 5); the experiment is [`bidirnet::experiments::rooms`].

use super::progress::Bars;
use super::{Common, FrontEndArgs};
use anyhow::Result;
use bidirnet::experiments::rooms::{self, table2_markdown, RoomsExperiment};
use bidirnet::experiments::{config_or, RunOptions};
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
    /// The place classifier's front end (default: the config's [scene.features]).
    #[command(flatten)]
    front_end: FrontEndArgs,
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
    exp.scene.color |= a.color;
    if a.quick {
        exp = exp.quick();
    }
    exp.apply_front_end(&a.front_end.front_end(), a.quick)?;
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
    out!("{}", table2_markdown(&report));
    outln!("results in {} ({:.0} s)", a.out.display(), report.seconds);
    Ok(())
}
