//! `bidirnet bench`: the thesis' workloads timed from the release binary
//! ([`bidirnet::experiments::bench`]), for comparison with the PyTorch / numpy peers.

use super::Common;
use anyhow::Result;
use bidirnet::experiments::bench;
use bidirnet::io::write_json;
use bidirnet::kernels::dispatch;
use bidirnet::kernels::precision::Precision;
use clap::Args;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Comma-separated workload names (default: all).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Timed repetitions per workload (after one warm-up).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// The arithmetic of the matrix products of gemm_2048, ae_loss_grad, finetune_loss_grad,
    /// lbfgs_200 and office: f32 (default), bf16 or bf16x3 (AMX; a machine without AMX
    /// runs f32 and says so).
    #[arg(long, default_value = "f32")]
    precision: Precision,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// `--json`'s object: the kernel path, then one [`bench::Timing`] per workload.
#[derive(Serialize)]
struct Report<'a> {
    /// The f32 kernels' instruction-set path (`scalar`, `avx2` or `avx512`).
    kernels: &'static str,
    #[serde(flatten)]
    workloads: &'a BTreeMap<String, bench::Timing>,
}

pub fn run(a: BenchArgs) -> Result<()> {
    a.common.apply_threads()?;
    if let Some(p) = &a.json {
        bidirnet::io::prepare_out_file(p, &[])?;
    }
    let kernels = dispatch::selected().name();
    outln!(
        "{:>20}: {kernels} (set {} to force one)",
        "kernels",
        dispatch::ENV
    );
    // The first line the callback could not print: the run stops being shown, its error kept.
    let mut unprinted: Option<anyhow::Error> = None;
    let results = bench::run(
        &a.only,
        a.runs,
        a.common.seed_or(0),
        a.precision,
        &mut |name, t| {
            let gf = t
                .gflops
                .map_or(String::new(), |g| format!(", {g:.1} GFLOP/s"));
            let fl = t
                .final_loss
                .map_or(String::new(), |l| format!(", loss {l:.5}"));
            let fl = t
                .evaluations
                .map_or(fl.clone(), |e| format!("{fl}, {e} evaluations"));
            let show = || -> Result<()> {
                outln!(
                    "{name:>20}: median {:9.2} ms (min {:.2}, {} runs){gf}{fl}",
                    t.median_ms,
                    t.min_ms,
                    t.runs
                );
                for (stage, seconds, evaluations) in &t.stages {
                    outln!("{stage:>26}: {seconds:8.2} s, {evaluations} evaluations");
                }
                Ok(())
            };
            if unprinted.is_none() {
                unprinted = show().err();
            }
        },
    )?;
    if let Some(e) = unprinted {
        return Err(e);
    }
    if let Some(p) = &a.json {
        let report = Report {
            kernels,
            workloads: &results,
        };
        write_json(p, &report)?;
    }
    Ok(())
}
