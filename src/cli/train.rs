//! `bidirnet train`: greedy layer-wise training, evaluation before and after fine-tuning,
//! and a saved model directory with `report.json` (the work: [`bidirnet::experiments::trained`]).

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::data::Dataset;
use bidirnet::experiments::checkpoints::NetworkCheckpoints;
use bidirnet::experiments::config::{ConvExperiment, TrainExperiment};
use bidirnet::experiments::trained::train_and_save;
use bidirnet::experiments::{
    check_compatible, check_training_classes, load_dataset, load_dataset_split, Split,
};
use bidirnet::kernels::precision::Precision;
use bidirnet::network::activation::Transfer;
use bidirnet::optim::OptimizerKind;
use bidirnet::training::features::{FeatureKind, FeaturesConfig};
use bidirnet::training::train::TrainConfig;
use clap::Args;
use std::path::PathBuf;
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// An experiment file (e.g. experiments/cifar10.toml): the image size and colour, the
    /// front end and the network; the options below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Training data: an image folder (one sub-folder per class), an IDX images file, or
    /// CIFAR-10 batches (a folder of binary or pickle batches: its data_batch_*).
    #[arg(long)]
    data: PathBuf,
    /// IDX labels file for --data.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Train on this many images of each class of --data, drawn with the seed (a small-data
    /// run on a subset of a large folder).
    #[arg(long)]
    train_per_class: Option<usize>,
    /// Test data (same kinds as --data; of a CIFAR-10 batch folder, its test_batch).
    #[arg(long)]
    test: Option<PathBuf>,
    /// IDX labels file for --test.
    #[arg(long)]
    test_labels: Option<PathBuf>,
    /// Hidden layer sizes, comma-separated (MATLAB `hiddenSize` of each auto-encoder)
    /// [default: 300,300].
    #[arg(long, value_delimiter = ',')]
    hidden: Option<Vec<usize>>,
    /// ρ, target mean activation (MATLAB `SparsityProportion`) [default: 0.25].
    #[arg(long)]
    sparsity_proportion: Option<f64>,
    /// β, weight of the sparsity penalty (MATLAB `SparsityRegularization`) [default: 1].
    #[arg(long)]
    sparsity_regularization: Option<f64>,
    /// λ, L2 weight decay of the auto-encoders (MATLAB `L2WeightRegularization`)
    /// [default: 0.003].
    #[arg(long)]
    l2_weight_regularization: Option<f64>,
    /// λ of the softmax head [default: 0.0001].
    #[arg(long)]
    softmax_l2: Option<f64>,
    /// Decoder transfer function (MATLAB `DecoderTransferFunction`; default logsig, and
    /// experiments/conv.toml's purelin with --features conv).
    #[arg(long)]
    decoder: Option<Transfer>,
    /// Optimizer of every stage (MATLAB `TrainingAlgorithm`; scg is MATLAB's `trainscg`)
    /// [default: scg].
    #[arg(long)]
    optimizer: Option<OptimizerKind>,
    /// Iterations of each auto-encoder and of the softmax (MATLAB `MaxEpochs`)
    /// [default: 400].
    #[arg(long)]
    max_epochs: Option<usize>,
    /// Iterations of fine-tuning (0 = no fine-tuning) [default: 400].
    #[arg(long, conflicts_with = "finetune_features")]
    finetune_epochs: Option<usize>,
    /// Fine-tune the convolutional filters together with the network, through the pooling,
    /// for ITERATIONS iterations of the fine-tuning optimizer (instead of fine-tuning the
    /// network alone); the features' standardization is kept.
    #[arg(long, value_name = "ITERATIONS")]
    finetune_features: Option<usize>,
    /// Images are resized to size × size [default: 50].
    #[arg(long)]
    size: Option<usize>,
    /// Read image folders in colour (RGB, channels last) instead of gray.
    #[arg(long)]
    color: bool,
    /// The front end: the pixels (dense, the thesis') or convolutional features learned on
    /// whitened patches (conv, with the settings of experiments/conv.toml) [default: dense,
    /// or the config's].
    #[arg(long)]
    features: Option<FeatureKind>,
    /// The number of convolutional features (filters) K, instead of the config's.
    #[arg(long)]
    conv_features: Option<usize>,
    /// Borrow the convolutional features of a features directory (`bidirnet features
    /// --out`) instead of learning them: only their standardization and the network are
    /// trained here. The images are read in the features' channels.
    #[arg(long, value_name = "FEATURES_DIR")]
    features_from: Option<PathBuf>,
    /// Pool the borrowed features of --features-from over a G × G grid of cells instead of
    /// the features directory's grid (the filters are the same; more cells keep more of
    /// where in the image each filter answered).
    #[arg(long, value_name = "G", requires = "features_from")]
    pool_grid: Option<usize>,
    /// The arithmetic of the training's matrix products: f32, bf16 (inputs rounded to bf16,
    /// f32 sums) or bf16x3 (three bf16 products, ≈ 16 bits), on AMX; a machine without AMX
    /// runs f32 and says so [default: f32].
    #[arg(long)]
    precision: Option<Precision>,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    checkpoints: CheckpointArgs,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
}

/// What a run trains: the network, its front end, the image size and channels, the seed.
struct Resolved {
    network: TrainConfig,
    features: FeaturesConfig,
    size: usize,
    channels: usize,
    seed: u64,
}

impl TrainArgs {
    /// The config file's settings (or the defaults), then every option given on top.
    fn resolve(&self) -> Result<Resolved> {
        let file = match &self.config {
            Some(p) => Some(bidirnet::experiments::config::read::<TrainExperiment>(p)?),
            None => None,
        };
        let (mut cfg, mut features, mut size, mut color, seed) = match &file {
            Some(f) => (
                f.network.clone(),
                f.features.clone(),
                f.data.size,
                f.data.color,
                f.seed,
            ),
            None => (
                TrainConfig::default(),
                FeaturesConfig::default(),
                50,
                false,
                1,
            ),
        };
        match self.features {
            // The file's own front end stays when the option names its kind.
            Some(kind) if file.is_none() || kind != features.kind => {
                apply_features(kind, &mut cfg, &mut features)?
            }
            _ => {}
        }
        self.override_network(&mut cfg);
        if let Some(k) = self.conv_features {
            features.features = k;
        }
        if let Some(s) = self.size {
            size = s;
        }
        color |= self.color;
        if let Some(dir) = &self.features_from {
            if self.conv_features.is_some() {
                anyhow::bail!("--conv-features: the borrowed features of --features-from decide K");
            }
            let dense = features.is_dense();
            color = borrow_features(dir, &mut cfg, &mut features)? == 3;
            features.pool_grid = self.pool_grid;
            if dense {
                self.override_network(&mut cfg);
            }
        }
        through_features(&mut cfg, self.finetune_features);
        cfg.validate()?;
        features.validate()?;
        Ok(Resolved {
            network: cfg,
            features,
            size,
            channels: if color { 3 } else { 1 },
            seed: self.common.seed_or(seed),
        })
    }

    /// The network options given on the command line, over `cfg`.
    fn override_network(&self, cfg: &mut TrainConfig) {
        if let Some(h) = &self.hidden {
            cfg.hidden_sizes = h.clone();
        }
        let values = [
            (&mut cfg.sparsity_target, self.sparsity_proportion),
            (&mut cfg.sparsity_weight, self.sparsity_regularization),
            (&mut cfg.weight_decay, self.l2_weight_regularization),
            (&mut cfg.softmax_weight_decay, self.softmax_l2),
        ];
        for (field, value) in values {
            if let Some(v) = value {
                *field = v;
            }
        }
        if let Some(d) = self.decoder {
            cfg.decoder = d;
        }
        if let Some(p) = self.precision {
            cfg.precision = p;
        }
        for (opt, iters) in [
            (&mut cfg.pretrain, self.max_epochs),
            (&mut cfg.softmax, self.max_epochs),
            (&mut cfg.finetune, self.finetune_epochs),
        ] {
            if let Some(k) = self.optimizer {
                opt.kind = k;
            }
            if let Some(i) = iters {
                opt.max_iterations = i;
            }
        }
    }
}

pub fn run(a: TrainArgs) -> Result<()> {
    a.common.apply_threads()?;
    let Resolved {
        network: cfg,
        features,
        size,
        channels,
        seed,
    } = a.resolve()?;
    let inputs: Vec<&std::path::Path> = [Some(&a.data), a.test.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    bidirnet::io::prepare_out(&a.out, &inputs)?;
    let clock = std::time::Instant::now();
    let mut train = load_dataset(&a.data, a.labels.as_deref(), size, channels)?;
    if let Some(n) = a.train_per_class {
        train = draw_per_class(&train, n, seed)
            .map_err(|e| anyhow::anyhow!("{}: --train-per-class {n}: {e}", a.data.display()))?;
    }
    let test = match &a.test {
        Some(p) => {
            let t = load_dataset_split(p, a.test_labels.as_deref(), size, channels, Split::Test)?;
            check_compatible(&train, &t, p)?;
            Some(t)
        }
        None => None,
    };
    let reading = clock.elapsed().as_secs_f64();
    check_training_memory(&train, test.as_ref(), &cfg, &features)?;
    let mut bars = Bars::new(a.common.quiet, "");
    check_training_classes(&train, &a.data.display().to_string(), &mut bars)?;
    let checkpoints = a.checkpoints.options();
    let ck = NetworkCheckpoints {
        args: &checkpoints,
        dir: Some(a.out.clone()),
        network: "model".into(),
    };
    let trained = train_and_save(
        &train,
        test.as_ref(),
        &cfg,
        &features,
        seed,
        reading,
        &mut bars,
        &ck,
    )?;
    let finetuned = trained.report.after_finetune.is_some();
    for (name, e) in [
        ("before fine-tuning", &trained.report.before_finetune),
        ("after fine-tuning", &trained.report.after_finetune),
    ] {
        if !finetuned && e.is_some() {
            println!(
                "test accuracy: {:.2}%",
                100.0 * e.as_ref().map_or(0.0, |e| e.accuracy)
            );
            continue;
        }
        if let Some(e) = e {
            println!("test accuracy {name}: {:.2}%", 100.0 * e.accuracy);
        }
    }
    println!("model written to {}", a.out.display());
    Ok(())
}

/// `n` examples of each class of `data`, drawn by a ChaCha stream of `seed` of their own (so
/// the network's draws stay those of a run on the whole folder); `n` must be below every
/// class' count.
fn draw_per_class(data: &Dataset<f32>, n: usize, seed: u64) -> bidirnet::Result<Dataset<f32>> {
    use rand::SeedableRng;
    if n == 0 {
        return Err(bidirnet::Error::InvalidParameter(
            "must be at least 1".into(),
        ));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0x5_0B5E7);
    let (_, drawn) = bidirnet::data::split_per_class(data, n, &mut rng)?;
    Ok(drawn)
}

/// Refuses a run whose features and network would need more than the memory limit, before
/// any of it starts: the front end's estimate for the training and test images, and the
/// network's on the features it learns from.
fn check_training_memory(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &FeaturesConfig,
) -> Result<()> {
    let images = train.len() + test.map_or(0, |t| t.len());
    let (front, inputs) = match (features.is_dense(), train.image_size) {
        (false, Some((h, w))) => {
            let g = features.geometry(h, w, train.channels())?;
            let maps = features.features * g.maps_per_filter();
            (features.memory_bytes(images, &g), maps * g.grid * g.grid)
        }
        _ => (0, train.n_features()),
    };
    let network = cfg.memory_bytes(inputs, train.len(), train.n_classes());
    bidirnet::io::check_memory("training", front.saturating_add(network))?;
    Ok(())
}

/// Puts the features of the features directory `dir` in front of `network` (with
/// experiments/conv.toml's decoder when the front end was dense); returns the channels the
/// images must be read in ([`bidirnet::experiments::self_taught::borrow_features`]).
pub fn borrow_features(
    dir: &std::path::Path,
    network: &mut TrainConfig,
    features: &mut FeaturesConfig,
) -> Result<usize> {
    bidirnet::experiments::self_taught::borrow_features(dir, network, features)
}

/// `--finetune-features ITERATIONS`: fine-tuning, for that many iterations, trains the
/// convolutional filters with the network.
pub fn through_features(network: &mut TrainConfig, iterations: Option<usize>) {
    if let Some(n) = iterations {
        network.finetune_features = true;
        network.finetune.max_iterations = n;
    }
}

/// Puts the front end `kind` names in front of `network`: dense (the pixels), or conv with
/// experiments/conv.toml's features and decoder.
pub fn apply_features(
    kind: FeatureKind,
    network: &mut TrainConfig,
    features: &mut FeaturesConfig,
) -> Result<()> {
    match kind {
        FeatureKind::Dense => *features = FeaturesConfig::default(),
        FeatureKind::Conv => ConvExperiment::builtin()?.apply(network, features),
    }
    Ok(())
}
