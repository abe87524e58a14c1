//! Sub-commands of the `bidirnet` binary. Names of options follow MATLAB's
//! `trainAutoencoder` / `trainSoftmaxLayer` where one exists.

mod bench;
mod checkpoints;
mod detector;
mod eval;
mod figures;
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

use anyhow::{bail, Context, Result};
use bidirnet::data::{load_idx, load_image_folder, Dataset};
use bidirnet::experiments::config::Experiment;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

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
    /// Run every experiment of experiments/ on the built-in data and write REPORT.md.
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

/// Runs one command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Synth(a) => synth_cmd::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Poc(a) => poc::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Viz(a) => viz::run(a),
        Command::Office(a) => office::run(a),
        Command::Localize(a) => localize::run_localize(a),
        Command::LocalizeBench(a) => localize::run_bench(a),
        Command::Fuse(a) => fuse::run(a),
        Command::Rooms(a) => rooms::run(a),
    }
}

/// Options shared by the commands that compute.
#[derive(clap::Args, Debug, Clone)]
pub struct Common {
    /// Seed of every random draw (default: the experiment's, or 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

impl Common {
    /// The seed given on the command line, or `default`.
    pub fn seed_or(&self, default: u64) -> u64 {
        self.seed.unwrap_or(default)
    }
    /// Sizes the thread pools (see [`apply_threads`]).
    pub fn apply_threads(&self) -> Result<()> {
        apply_threads(self.threads)
    }
}

/// The thread option alone, for the commands that draw nothing at random and show no
/// progress (`eval`).
#[derive(clap::Args, Debug, Clone)]
pub struct Threads {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Sizes the thread pools (rayon, and the GEMM's through MATMUL_NUM_THREADS) to `threads`,
/// or to every core.
pub fn apply_threads(threads: Option<usize>) -> Result<()> {
    // matrixmultiply counts physical cores, rayon logical ones: give both the same count.
    if threads.is_none() && std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::env::set_var("MATMUL_NUM_THREADS", n.to_string());
    }
    if let Some(n) = threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        // matrixmultiply reads this once, at its first threaded product.
        std::env::set_var("MATMUL_NUM_THREADS", n.to_string());
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("cannot size the thread pool")?;
    }
    Ok(())
}

/// Reads, parses and validates the experiment config `path`, or takes the built-in one.
pub fn experiment_or<T: Experiment>(
    path: Option<&Path>,
    builtin: impl FnOnce() -> bidirnet::Result<T>,
) -> Result<T> {
    match path {
        Some(p) => Ok(bidirnet::experiments::config::read(p)?),
        None => Ok(builtin()?),
    }
}

/// Loads a labelled data set: an image folder (one sub-folder per class), or IDX images with
/// an IDX labels file.
pub fn load_dataset(path: &Path, labels: Option<&PathBuf>, size: usize) -> Result<Dataset<f32>> {
    let ds = if path.is_dir() {
        if labels.is_some() {
            bail!(
                "{}: --labels is for IDX files, not image folders",
                path.display()
            );
        }
        load_image_folder(path, size)?
    } else {
        load_idx(path, labels.map(|p| p.as_path()))?
    };
    Ok(ds)
}

/// Fails unless two data sets have the same classes (in the same order) and input size.
pub fn check_compatible(train: &Dataset<f32>, test: &Dataset<f32>, test_path: &Path) -> Result<()> {
    if train.n_features() != test.n_features() {
        bail!(
            "{}: inputs have {} values, the training data {}",
            test_path.display(),
            test.n_features(),
            train.n_features()
        );
    }
    if train.class_names != test.class_names {
        bail!(
            "{}: classes {:?} differ from the training classes {:?}",
            test_path.display(),
            test.class_names,
            train.class_names
        );
    }
    Ok(())
}
