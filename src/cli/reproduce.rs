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
    /// Small data and few iterations (same code path): a smoke test of seconds.
    #[arg(long)]
    quick: bool,
    /// CIFAR-10's training photos (an image folder, one sub-folder per class, or a folder of
    /// its batches) for the self-taught row: office_conv's features learned on them without
    /// labels, then borrowed by the office classifier [default: ../shared/data/cifar10/train
    /// when it is there, except with --quick].
    #[arg(long, value_name = "DIR")]
    cifar: Option<PathBuf>,
    /// No self-taught row, even where the default CIFAR-10 folder is there.
    #[arg(long, conflicts_with = "cifar")]
    no_cifar: bool,
    #[command(flatten)]
    common: Common,
}

pub fn run(a: ReproduceArgs) -> Result<()> {
    a.common.apply_threads()?;
    let mut bars = Bars::new(a.common.quiet, "");
    let cifar = match a.no_cifar {
        true => None,
        false => reproduce::cifar_folder(a.cifar.as_deref(), a.quick),
    };
    let r = reproduce::run_with_cifar(a.common.seed, a.quick, cifar.as_deref(), &a.out, &mut bars)?;
    outln!("{}", report_markdown(&r));
    outln!("report in {}", a.out.join("REPORT.md").display());
    Ok(())
}
