//! What the sub-commands share: the options every computing command takes ([`Common`],
//! [`Resources`]), the front end between the images and the network ([`FrontEndArgs`]), and
//! the thread pools and memory limit they set.

use anyhow::{Context, Result};
use bidirnet::experiments::front_end::FrontEnd;
use bidirnet::training::features::FeatureKind;
use std::path::PathBuf;

/// Options shared by the commands that compute.
#[derive(clap::Args, Debug, Clone)]
pub struct Common {
    /// Seed of every random draw (default: the experiment's, or 1).
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub resources: Resources,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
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
    /// Sizes the thread pools and sets the memory limit ([`Resources::apply`]); every
    /// command calls it first.
    pub fn apply_threads(&self) -> Result<()> {
        self.resources.apply()
    }
}

/// The threads and the memory limit alone, for the commands that draw nothing at random
/// and show no progress (`eval`, `synth`, `fuse`, `viz`).
#[derive(clap::Args, Debug, Clone)]
pub struct Resources {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Memory limit for what the input decides, e.g. 8G, 512M; a run that would need more
    /// is refused before it starts (default: 3/4 of the smaller of the physical memory and
    /// `ulimit -v`).
    #[arg(long, value_parser = parse_bytes)]
    pub max_memory: Option<u64>,
}

impl Resources {
    /// Sizes the thread pools and sets the memory limit; the command calls it first.
    pub fn apply(&self) -> Result<()> {
        if let Some(bytes) = self.max_memory {
            bidirnet::io::set_memory_limit(bytes);
        }
        apply_threads(self.threads)
    }
}

/// The front end between the images and the network, on every command that trains one
/// (`train`, `office`, `rooms`, `detector`): [`FrontEnd`] of the library, over the
/// experiment's own `[features]`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FrontEndArgs {
    /// The front end: the pixels (dense, the thesis') or convolutional features learned on
    /// whitened patches (conv, with the settings of experiments/conv.toml); a kind the
    /// experiment already has keeps its own settings (default: the config's, else dense).
    #[arg(long)]
    pub features: Option<FeatureKind>,
    /// The number of convolutional features (filters) K, instead of the config's.
    #[arg(long)]
    pub conv_features: Option<usize>,
    /// Borrow the convolutional features of a features directory (`bidirnet features
    /// --out`) instead of learning them: only their standardization and the network are
    /// trained here. The images are read in the features' channels.
    #[arg(long, value_name = "FEATURES_DIR")]
    pub features_from: Option<PathBuf>,
    /// Pool the borrowed features of --features-from over a G × G grid of cells instead of
    /// the features directory's grid (the filters are the same; more cells keep more of
    /// where in the image each filter answered).
    #[arg(long, value_name = "G", requires = "features_from")]
    pub pool_grid: Option<usize>,
    /// Fine-tune the convolutional filters together with the network, through the pooling,
    /// for ITERATIONS iterations of the fine-tuning optimizer (instead of fine-tuning the
    /// network alone); the features' standardization is kept.
    #[arg(long, value_name = "ITERATIONS")]
    pub finetune_features: Option<usize>,
}

impl FrontEndArgs {
    /// The library's front end these options set.
    pub fn front_end(&self) -> FrontEnd {
        FrontEnd {
            kind: self.features,
            conv_features: self.conv_features,
            features_from: self.features_from.clone(),
            pool_grid: self.pool_grid,
            finetune_features: self.finetune_features,
        }
    }
}

/// Sizes the thread pools (rayon, and the GEMM's through MATMUL_NUM_THREADS) to `threads`,
/// else to the environment's `RAYON_NUM_THREADS` lowered to the cap
/// ([`bidirnet::threads`]), else to every core.
pub fn apply_threads(threads: Option<usize>) -> Result<()> {
    let n = match threads {
        Some(n) => {
            bidirnet::threads::check_count(&format!("--threads {n}"), n)?;
            Some(n)
        }
        // rayon would start the environment's count at its first use, and panic when the
        // system refuses it: the pool is built here, its count capped, its failure an error.
        None => bidirnet::threads::environment_limit(&bidirnet::threads::RAYON_VARS).map(
            |(n, warning)| {
                if let Some(w) = warning {
                    eprintln!("{w}");
                }
                n
            },
        ),
    };
    // matrixmultiply counts physical cores, rayon logical ones: give both the same count.
    if n.is_none() && std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        let cores = bidirnet::threads::cores();
        std::env::set_var("MATMUL_NUM_THREADS", cores.to_string());
    }
    if let Some(n) = n {
        if threads.is_some() || std::env::var_os("MATMUL_NUM_THREADS").is_none() {
            // matrixmultiply reads this once, at its first threaded product.
            std::env::set_var("MATMUL_NUM_THREADS", n.to_string());
        }
        bidirnet::threads::build_global(n).context("cannot size the thread pool")?;
    }
    Ok(())
}
