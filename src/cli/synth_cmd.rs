//! `bidirnet synth`: the proof-of-concept data written as image folders.

use anyhow::Result;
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
}

pub fn run(a: SynthArgs) -> Result<()> {
    let mut cfg = synth::PocConfig::default();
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
