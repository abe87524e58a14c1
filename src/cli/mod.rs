//! The `bidirnet` binary's dispatcher: one sub-command per file, each "parse, call the
//! library, print"; what they share is in [`common`]. Names of options follow MATLAB's
//! `trainAutoencoder` / `trainSoftmaxLayer` where one exists. Results go to the standard
//! output through [`outln!`] and [`out!`] alone, whose failure (a full disk, a closed pipe)
//! is the command's error, one line on stderr, instead of `println!`'s panic.

/// `println!` whose failure to write is returned (`?`) from the enclosing function as an
/// error naming the standard output.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*), true)?
    };
}

/// `print!` whose failure to write is returned, as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*), false)?
    };
}

mod bench;
mod checkpoints;
mod common;
mod detector;
mod eval;
mod features_cmd;
mod fuse;
mod localize;
mod office;
mod poc;
mod progress;
mod reproduce;
mod rooms;
mod synth_cmd;
mod train;
mod viz;

pub use checkpoints::STOPPED_STATUS;
pub use common::{Common, FrontEndArgs, Resources};

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "bidirnet",
    version,
    about = "Sparse stacked auto-encoders and bidirectional fusion of classifiers"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write built-in data as image folders: PoC shapes/patterns, office objects, or scenes.
    Synth(synth_cmd::SynthArgs),
    /// Train a stacked sparse auto-encoder classifier (greedy layer-wise + fine-tuning).
    Train(train::TrainArgs),
    /// Learn convolutional features without labels on many images, for --features-from.
    Features(features_cmd::FeaturesArgs),
    /// Evaluate a saved model on labelled data: confusion matrix and per-class metrics.
    Eval(eval::EvalArgs),
    /// Run the thesis' proof of concept (section 4.1), data included.
    Poc(poc::PocArgs),
    /// The thesis' office-object classifier and its Table 1 (section 4.2).
    Office(office::OfficeArgs),
    /// Find an object in a scene by classifying random blocks (section 4.2, Figure 14).
    Localize(localize::LocalizeArgs),
    /// Time the localizer over a folder of scenes with ground truth.
    LocalizeBench(localize::LocalizeBenchArgs),
    /// Train the localizer's detector on real annotated photos and score it on held-out ones.
    Detector(detector::DetectorArgs),
    /// Run the thesis' experiments on the built-in data (proof of concept, office objects and
    /// the localizer, on pixels and conv features, and a self-taught row) and write REPORT.md.
    Reproduce(reproduce::ReproduceArgs),
    /// Figures of a saved model (learned features).
    Viz(viz::VizArgs),
    /// Time the thesis' workloads (loss + gradient, inference, L-BFGS, GEMM roofline).
    Bench(bench::BenchArgs),
    /// Fuse scene and object classifier scores through the association (Table 2, chapter 5).
    Fuse(fuse::FuseArgs),
    /// Place classification helped by objects on the IKEA room photos (Table 2, chapter 5).
    Rooms(rooms::RoomsArgs),
}

/// Writes `args` (and a newline when `newline`) to the standard output and flushes it: a
/// write that fails is an error naming the standard output, never a panic.
pub fn write_stdout(args: std::fmt::Arguments<'_>, newline: bool) -> Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_fmt(args)
        .and_then(|()| match newline {
            true => stdout.write_all(b"\n"),
            false => Ok(()),
        })
        .and_then(|()| stdout.flush())
        .map_err(|e| anyhow::anyhow!("cannot write the results to the standard output: {e}"))
}

/// Runs one command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Synth(a) => synth_cmd::run(a),
        Command::Train(a) => train::run(a),
        Command::Features(a) => features_cmd::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Poc(a) => poc::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Viz(a) => viz::run(a),
        Command::Office(a) => office::run(a),
        Command::Localize(a) => localize::run_localize(a),
        Command::Detector(a) => detector::run(a),
        Command::LocalizeBench(a) => localize::run_bench(a),
        Command::Fuse(a) => fuse::run(a),
        Command::Rooms(a) => rooms::run(a),
    }
}
