//! `reproduce`'s self-taught row on its own, for measuring it without the rest of
//! `reproduce`: the office classifier on office_conv's front end learned on the office images
//! themselves (the row without borrowed features), then the same front end learned without
//! labels on CIFAR-10 photos and borrowed (`experiments::reproduce::self_taught_row`); neither
//! trains the localizer.
//!
//! `cargo run --release --example self_taught_row -- CIFAR_DIR OUT [SEED] [--quick]`

use anyhow::{bail, Result};
use bidirnet::experiments::front_end::ConvExperiment;
use bidirnet::experiments::office::{self, OfficeExperiment, OfficeInputs};
use bidirnet::experiments::reproduce::self_taught_row;
use bidirnet::experiments::{Observer, RunOptions};
use bidirnet::training::train::TrainObserver;
use std::path::PathBuf;
use std::time::Instant;

/// Stage lines on stderr.
struct Lines;
impl TrainObserver for Lines {
    fn stage_end(&mut self, stage: &str, r: &bidirnet::training::train::StageReport) {
        eprintln!(
            "  {stage}: {} iterations, {:.1} s",
            r.optimization.iterations, r.seconds
        );
    }
}
impl Observer for Lines {
    fn note(&mut self, text: &str) {
        eprintln!("{text}");
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let plain: Vec<&String> = args.iter().filter(|a| *a != "--quick").collect();
    let (cifar, out) = match plain.as_slice() {
        [c, o, ..] => (PathBuf::from(c), PathBuf::from(o)),
        _ => bail!("usage: self_taught_row CIFAR_DIR OUT [SEED] [--quick]"),
    };
    let mut exp = OfficeExperiment::builtin()?;
    if quick {
        exp = exp.quick();
    }
    ConvExperiment::builtin()?.apply(&mut exp.network, &mut exp.features);
    if quick {
        exp.features = exp.features.quick();
    }
    let seed = match plain.get(2) {
        Some(s) => s.parse()?,
        None => exp.seed,
    };
    bidirnet::io::prepare_out(&out, &[&cifar])?;
    let inputs = OfficeInputs::builtin(false);
    let opts = RunOptions {
        quick,
        ..RunOptions::new(seed, out.join("office_conv"))
    };
    let clock = Instant::now();
    let own = office::run(&exp, &inputs, &opts, &mut Lines)?;
    let own_seconds = clock.elapsed().as_secs_f64();
    let opts = RunOptions {
        out: out.join("self_taught"),
        ..opts
    };
    let clock = Instant::now();
    let row = self_taught_row(&cifar, &exp, &opts, &mut Lines)?;
    let row_seconds = clock.elapsed().as_secs_f64();
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    println!("| front end | before fine-tuning | after fine-tuning | seconds |");
    println!("|---|---|---|---|");
    let t = &own.table;
    println!(
        "| conv features learned on the office images | {} | {} | {own_seconds:.0} |",
        pct(t.accuracy_before_finetune),
        pct(t.accuracy_after_finetune)
    );
    let t = &row.office;
    println!(
        "| the same learned on {} CIFAR-10 photos (self-taught) | {} | {} | {row_seconds:.0} (features {:.0}) |",
        row.features.source.images,
        pct(t.accuracy_before_finetune),
        pct(t.accuracy_after_finetune),
        row.features.seconds["total"]
    );
    Ok(())
}
