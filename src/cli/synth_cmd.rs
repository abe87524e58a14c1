//! `bidirnet synth`: the proof-of-concept data written as image folders, with the noise and
//! sizes of the proof-of-concept experiment config.

use super::poc::PocExperiment;
use anyhow::{Context, Result};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder: <out>/shapes/{train,test}/<class>/, <out>/patterns/{train,test}/<class>/.
    #[arg(long)]
    out: PathBuf,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Training images per class.
    #[arg(long)]
    train_per_class: Option<usize>,
    /// Test images per class.
    #[arg(long)]
    test_per_class: Option<usize>,
    /// Take the [data] table of this experiment config (default: experiments/poc_test1.toml).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: SynthArgs) -> Result<()> {
    let mut cfg = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read", p.display()))?;
            PocExperiment::parse(&text, &p.display().to_string())?.data
        }
        None => PocExperiment::builtin(1)?.data,
    };
    if let Some(n) = a.train_per_class {
        cfg.train_per_class = n;
    }
    if let Some(n) = a.test_per_class {
        cfg.test_per_class = n;
    }
    let data = synth::generate_poc(&cfg, &mut ChaCha8Rng::seed_from_u64(a.seed))?;
    let n = synth::write_poc(&a.out, &data)?;
    println!("wrote {n} images to {}", a.out.display());
    Ok(())
}
