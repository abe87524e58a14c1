//! `bidirnet train`: greedy layer-wise training, evaluation before and after fine-tuning,
//! and a saved model directory with `report.json` (the work: [`bidirnet::experiments::trained`]).

use super::checkpoints::CheckpointArgs;
use super::progress::Bars;
use super::{Common, FrontEndArgs};
use anyhow::Result;
use bidirnet::experiments::trained::TrainExperiment;
use bidirnet::experiments::trained::{self, TrainFiles, TrainSetup};
use bidirnet::kernels::precision::Precision;
use bidirnet::network::activation::Transfer;
use bidirnet::optim::OptimizerKind;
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
    /// CIFAR-10 batches (a folder of binary or pickle batches, or the authors' .tar.gz: its
    /// data_batch_*).
    #[arg(long)]
    data: PathBuf,
    /// IDX labels file for --data.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Train on this many images of each class of --data, drawn with the seed (a small-data
    /// run on a subset of a large folder).
    #[arg(long)]
    train_per_class: Option<usize>,
    /// Test data (same kinds as --data; of a CIFAR-10 batch folder or archive, its
    /// test_batch).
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
    /// Images are resized to size × size [default: 50].
    #[arg(long)]
    size: Option<usize>,
    /// Read image folders in colour (RGB, channels last) instead of gray.
    #[arg(long)]
    color: bool,
    /// Train on each training image and its mirror image (the config's [data] flips; the
    /// test images are not flipped).
    #[arg(long)]
    flips: bool,
    #[command(flatten)]
    front_end: FrontEndArgs,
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

impl TrainArgs {
    /// The config file's settings (or the defaults), the front end, then every network
    /// option given on top.
    fn setup(&self) -> Result<TrainSetup> {
        let file = match &self.config {
            Some(p) => Some(bidirnet::experiments::config::read::<TrainExperiment>(p)?),
            None => None,
        };
        let mut setup = TrainSetup::new(file.as_ref());
        let borrowed = self.front_end.features_from.is_some();
        if self.color && !borrowed {
            setup.channels = 3;
        }
        setup.apply_front_end(&self.front_end.front_end())?;
        self.override_network(&mut setup.network);
        if let Some(s) = self.size {
            setup.size = s;
        }
        setup.flips |= self.flips;
        setup.seed = self.common.seed_or(setup.seed);
        setup.validate()?;
        Ok(setup)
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
    let setup = a.setup()?;
    let files = TrainFiles {
        data: a.data,
        labels: a.labels,
        train_per_class: a.train_per_class,
        test: a.test,
        test_labels: a.test_labels,
        out: a.out,
    };
    let mut bars = Bars::new(a.common.quiet, "");
    let t = trained::run(&setup, &files, &a.checkpoints.options(), &mut bars)?;
    match (&t.report.before_finetune, &t.report.after_finetune) {
        (Some(before), Some(after)) => {
            outln!(
                "test accuracy before fine-tuning: {:.2}%",
                100.0 * before.accuracy
            );
            outln!(
                "test accuracy after fine-tuning: {:.2}%",
                100.0 * after.accuracy
            );
        }
        (Some(e), None) => outln!("test accuracy: {:.2}%", 100.0 * e.accuracy),
        (None, Some(e)) => outln!(
            "test accuracy after fine-tuning: {:.2}%",
            100.0 * e.accuracy
        ),
        (None, None) => {}
    }
    outln!("model written to {}", files.out.display());
    Ok(())
}
