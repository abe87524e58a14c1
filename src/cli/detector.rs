//! `bidirnet detector`: trains the localizer's detector on real annotated photos and scores
//! it on held-out ones; the experiment is [`bidirnet::experiments::real_detector`].

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::{Common, FrontEndArgs};
use anyhow::Result;
use bidirnet::experiments::real_detector::{self, RealDetectorExperiment};
use bidirnet::experiments::{config_or, RunOptions};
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
    /// The detector's front end (default: the config's [features]; with --features-from
    /// its network is the config's [borrowed_network]).
    #[command(flatten)]
    front_end: FrontEndArgs,
    /// Test photos, scored once at the threshold chosen on the validation photos: a Pascal
    /// VOC set (its test split when ImageSets/Main/test.txt is there) or any annotation file.
    #[arg(long)]
    test: Option<PathBuf>,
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
    if a.quick {
        exp = exp.quick();
    }
    exp.apply_front_end(&a.front_end.front_end(), a.quick)?;
    Ok(exp)
}

pub fn run(a: DetectorArgs) -> Result<()> {
    a.common.apply_threads()?;
    let exp = load_experiment(&a)?;
    let inputs: Vec<&Path> = [Some(a.data.as_path()), a.test.as_deref()]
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
    let default_origin = Path::new("experiments/real_detector.toml");
    let origin = a.config.as_deref().unwrap_or(default_origin);
    let mut bars = Bars::new(a.common.quiet, "");
    let summary = real_detector::run(&exp, &a.data, a.test.as_deref(), origin, &opts, &mut bars)?;
    let r = &summary.report;
    outln!(
        "threshold {} (chosen on the validation photos)",
        r.chosen_threshold
    );
    for (name, summary) in (r.val.iter().map(|v| (&v.annotations, &v.summary)))
        .chain(r.test.iter().map(|t| (&t.annotations, &t.summary)))
    {
        outln!("{name}: {summary}");
    }
    outln!("results in {} ({:.0} s)", a.out.display(), r.seconds);
    Ok(())
}
