//! `bidirnet reproduce`: every experiment of `experiments/` on the built-in data and a
//! `REPORT.md`; the work is [`bidirnet::experiments::reproduce`].

use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::reproduce::{self, report_markdown};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// Output folder.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Small data and few iterations (same code path): under a minute.
    #[arg(long)]
    quick: bool,
    #[command(flatten)]
    common: Common,
}

pub fn run(a: ReproduceArgs) -> Result<()> {
    a.common.apply_threads()?;
    let mut bars = Bars::new(a.common.quiet, "");
    let r = reproduce::run(a.common.seed, a.quick, &a.out, &mut bars)?;
    println!("{}", report_markdown(&r));
    println!("report in {}", a.out.join("REPORT.md").display());
    Ok(())
}
