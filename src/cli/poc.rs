//! `bidirnet poc`: the thesis' proof of concept (section 4.1, Figures 5–11); the experiment is
//! [`bidirnet::experiments::poc`].

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::poc::PocExperiment;
use bidirnet::experiments::{config_or, poc, RunOptions};
use bidirnet::kernels::precision::Precision;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct PocArgs {
    /// Which test of section 4.1: 1 (H = 300, Figure 10) or 2 (H = 400, Figure 11);
    /// default 1. Not with --config (the file says what to run).
    #[arg(long)]
    test: Option<u32>,
    /// Use this experiment config instead of the built-in one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Small data and few iterations (same code path), for smoke tests.
    #[arg(long)]
    quick: bool,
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

pub fn run(a: PocArgs) -> Result<()> {
    a.common.apply_threads()?;
    if let (Some(t), Some(c)) = (a.test, &a.config) {
        anyhow::bail!(
            "--test {t} and --config {}: the config replaces the built-in test; give one",
            c.display()
        );
    }
    let exp = config_or(a.config.as_deref(), || {
        PocExperiment::builtin(a.test.unwrap_or(1))
    })?;
    let mut exp = if a.quick { exp.quick() } else { exp };
    if let Some(p) = a.precision {
        exp.network.precision = p;
    }
    bidirnet::io::prepare_out(&a.out, &[])?;
    bidirnet::io::check_folder_kind(&a.out, bidirnet::io::FolderKind::Results)?;
    let seed = a.common.seed_or(exp.seed);
    let opts = RunOptions {
        seed,
        quick: a.quick,
        out: a.out.clone(),
        checkpoints: a.checkpoints.options(),
    };
    let s = poc::run(&exp, &opts, &mut Bars::new(a.common.quiet, ""))?;
    outln!(
        "{}: shapes {:.1}%, patterns {:.1}%, fused shapes {:.1}%, fused patterns {:.1}% ({} test pairs, seed {seed}, {:.0} s)",
        s.experiment,
        100.0 * s.shapes_accuracy,
        100.0 * s.patterns_accuracy,
        100.0 * s.fused_shapes_accuracy,
        100.0 * s.fused_patterns_accuracy,
        s.test_pairs,
        s.seconds
    );
    outln!("results in {}", a.out.display());
    Ok(())
}
