//! Sub-commands of the `bidirnet` binary. Names of options follow MATLAB's
//! `trainAutoencoder` / `trainSoftmaxLayer` where one exists.

mod bench;
mod checkpoints;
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

use anyhow::{bail, Context, Result};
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
    /// Memory limit for what the input decides (data, network, optimizer history), e.g.
    /// 8G, 512M; a run that would need more is refused before it starts (default: 3/4 of
    /// the smaller of the physical memory and `ulimit -v`).
    #[arg(long, value_parser = parse_bytes)]
    pub max_memory: Option<u64>,
}

/// `N`, `NK`, `NM`, `NG` or `NT` (powers of 1024) as bytes, at least 1 MiB.
fn parse_bytes(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let (digits, shift) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let shift = match c.to_ascii_uppercase() {
                'K' => 10,
                'M' => 20,
                'G' => 30,
                'T' => 40,
                _ => return Err(format!("unknown unit in {s:?} (K, M, G or T)")),
            };
            (&t[..i], shift)
        }
        _ => (t, 0),
    };
    let n: u64 = digits
        .parse()
        .map_err(|_| format!("{s:?} is not a size such as 8G or 512M"))?;
    let bytes = n
        .checked_shl(shift)
        .filter(|b| b >> shift == n)
        .ok_or_else(|| format!("{s:?} is too large"))?;
    if bytes < 1 << 20 {
        return Err(format!("{s:?} is less than 1M"));
    }
    Ok(bytes)
}

impl Common {
    /// The seed given on the command line, or `default`.
    pub fn seed_or(&self, default: u64) -> u64 {
        self.seed.unwrap_or(default)
    }
    /// Sizes the thread pools (see [`apply_threads`]) and sets the memory limit
    /// (`--max-memory`); every command calls it first.
    pub fn apply_threads(&self) -> Result<()> {
        if let Some(bytes) = self.max_memory {
            bidirnet::io::set_memory_limit(bytes);
        }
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

/// The most worker threads `--threads` takes: a pool larger than any machine's cores only
/// waits on itself, and starting 100 000 threads takes minutes before failing.
const MAX_THREADS: usize = 1024;
/// The stack each worker thread reserves (Rust's default for spawned threads, which rayon
/// keeps), counted against the memory limit: `ulimit -v` counts it too.
const THREAD_STACK_BYTES: u64 = 2 << 20;

/// Refuses a `--threads` above [`MAX_THREADS`], or whose stacks exceed the memory limit.
fn check_thread_count(n: usize) -> Result<()> {
    if n > MAX_THREADS {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        bail!("--threads {n}: at most {MAX_THREADS} threads (this machine has {cores} cores)");
    }
    let stacks = (n as u64).saturating_mul(THREAD_STACK_BYTES);
    bidirnet::io::check_memory(&format!("--threads {n} (the threads' stacks)"), stacks)?;
    Ok(())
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
        check_thread_count(n)?;
        // matrixmultiply reads this once, at its first threaded product.
        std::env::set_var("MATMUL_NUM_THREADS", n.to_string());
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("cannot size the thread pool")?;
    }
    Ok(())
}
