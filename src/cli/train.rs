//! `bidirnet train`: greedy layer-wise training, evaluation before and after fine-tuning,
//! and a saved model directory with `report.json` (the work: [`bidirnet::experiments::trained`]).

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::experiments::checkpoints::NetworkCheckpoints;
use bidirnet::experiments::config::ConvExperiment;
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
    /// Training data: an image folder (one sub-folder per class) or an IDX images file.
    #[arg(long)]
    data: PathBuf,
    /// IDX labels file for --data.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Test data (same kinds as --data).
    #[arg(long)]
    test: Option<PathBuf>,
    /// IDX labels file for --test.
    #[arg(long)]
    test_labels: Option<PathBuf>,
    /// Hidden layer sizes, comma-separated (MATLAB `hiddenSize` of each auto-encoder).
    #[arg(long, value_delimiter = ',', default_value = "300,300")]
    hidden: Vec<usize>,
    /// ρ, target mean activation (MATLAB `SparsityProportion`).
    #[arg(long, default_value_t = 0.25)]
    sparsity_proportion: f64,
    /// β, weight of the sparsity penalty (MATLAB `SparsityRegularization`).
    #[arg(long, default_value_t = 1.0)]
    sparsity_regularization: f64,
    /// λ, L2 weight decay of the auto-encoders (MATLAB `L2WeightRegularization`).
    #[arg(long, default_value_t = 0.003)]
    l2_weight_regularization: f64,
    /// λ of the softmax head.
    #[arg(long, default_value_t = 1e-4)]
    softmax_l2: f64,
    /// Decoder transfer function (MATLAB `DecoderTransferFunction`; default logsig, and
    /// experiments/conv.toml's purelin with --features conv).
    #[arg(long)]
    decoder: Option<Transfer>,
    /// Optimizer of every stage (MATLAB `TrainingAlgorithm`; scg is MATLAB's `trainscg`).
    #[arg(long, default_value = "scg")]
    optimizer: OptimizerKind,
    /// Iterations of each auto-encoder and of the softmax (MATLAB `MaxEpochs`).
    #[arg(long, default_value_t = 400)]
    max_epochs: usize,
    /// Iterations of fine-tuning (0 = no fine-tuning).
    #[arg(long, default_value_t = 400)]
    finetune_epochs: usize,
    /// Images are resized to size × size.
    #[arg(long, default_value_t = 50)]
    size: usize,
    /// Read image folders in colour (RGB, channels last) instead of gray.
    #[arg(long)]
    color: bool,
    /// The front end: the pixels (dense, the thesis') or convolutional features learned on
    /// whitened patches (conv, with the settings of experiments/conv.toml).
    #[arg(long, default_value = "dense")]
    features: FeatureKind,
    /// The arithmetic of the training's matrix products: f32, bf16 (inputs rounded to bf16,
    /// f32 sums) or bf16x3 (three bf16 products, ≈ 16 bits), on AMX; a machine without AMX
    /// runs f32 and says so.
    #[arg(long, default_value = "f32")]
    precision: Precision,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    checkpoints: CheckpointArgs,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
}

impl TrainArgs {
    fn config(&self) -> TrainConfig {
        let mut cfg = TrainConfig {
            hidden_sizes: self.hidden.clone(),
            sparsity_target: self.sparsity_proportion,
            sparsity_weight: self.sparsity_regularization,
            weight_decay: self.l2_weight_regularization,
            decoder: self.decoder.unwrap_or(Transfer::Logsig),
            softmax_weight_decay: self.softmax_l2,
            precision: self.precision,
            ..TrainConfig::default()
        };
        for (opt, iters) in [
            (&mut cfg.pretrain, self.max_epochs),
            (&mut cfg.softmax, self.max_epochs),
            (&mut cfg.finetune, self.finetune_epochs),
        ] {
            opt.kind = self.optimizer;
            opt.max_iterations = iters;
        }
        cfg
    }
}

pub fn run(a: TrainArgs) -> Result<()> {
    a.common.apply_threads()?;
    let mut cfg = a.config();
    let mut features = FeaturesConfig::default();
    apply_features(a.features, &mut cfg, &mut features)?;
    if let Some(d) = a.decoder {
        cfg.decoder = d;
    }
    cfg.validate()?;
    let inputs: Vec<&std::path::Path> = [Some(&a.data), a.test.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    bidirnet::io::prepare_out(&a.out, &inputs)?;
    let channels = if a.color { 3 } else { 1 };
    let train = load_dataset(&a.data, a.labels.as_deref(), a.size, channels)?;
    let test = match &a.test {
        Some(p) => {
            let t = load_dataset_split(p, a.test_labels.as_deref(), a.size, channels, Split::Test)?;
            check_compatible(&train, &t, p)?;
            Some(t)
        }
        None => None,
    };
    bidirnet::io::check_memory(
        "training",
        cfg.memory_bytes(train.n_features(), train.len(), train.n_classes()),
    )?;
    let mut bars = Bars::new(a.common.quiet, "");
    check_training_classes(&train, &a.data.display().to_string(), &mut bars)?;
    let checkpoints = a.checkpoints.options();
    let ck = NetworkCheckpoints {
        args: &checkpoints,
        dir: Some(a.out.clone()),
        network: "model".into(),
    };
    let seed = a.common.seed_or(1);
    let trained = train_and_save(&train, test.as_ref(), &cfg, &features, seed, &mut bars, &ck)?;
    for (name, e) in [
        ("before fine-tuning", &trained.report.before_finetune),
        ("after fine-tuning", &trained.report.after_finetune),
    ] {
        if let Some(e) = e {
            println!("test accuracy {name}: {:.2}%", 100.0 * e.accuracy);
        }
    }
    println!("model written to {}", a.out.display());
    Ok(())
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
