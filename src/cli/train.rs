//! `bidirnet train`: greedy layer-wise training, evaluation before and after fine-tuning,
//! and a saved model directory with `report.json`.

use super::checkpoints::{CheckpointArgs, NetworkCheckpoints, CHECKPOINT_FILE};
use super::progress::Bars;
use super::{check_compatible, load_dataset, Common};
use anyhow::{Context, Result};
use bidirnet::data::model_io::{Model, Preprocessing};
use bidirnet::data::Dataset;
use bidirnet::eval::metrics::EvalReport;
use bidirnet::figures::confusion_png;
use bidirnet::io::write_json;
use bidirnet::network::activation::Transfer;
use bidirnet::network::stack::StackedNetwork;
use bidirnet::optim::OptimizerKind;
use bidirnet::training::train::{
    evaluate, finetune_with, pretrain_with, Checkpointing, StageReport, TrainConfig,
};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    /// Decoder transfer function (MATLAB `DecoderTransferFunction`).
    #[arg(long, default_value = "logsig")]
    decoder: Transfer,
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
            decoder: self.decoder,
            softmax_weight_decay: self.softmax_l2,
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

/// What `report.json` holds.
#[derive(Serialize)]
pub struct TrainReport {
    pub bidirnet_version: String,
    pub seed: u64,
    pub config: TrainConfig,
    pub train_examples: usize,
    pub test_examples: Option<usize>,
    pub classes: Vec<String>,
    pub stages: Vec<StageReport>,
    pub before_finetune: Option<EvalReport>,
    pub after_finetune: Option<EvalReport>,
}

/// A trained model with its evaluations.
pub struct Trained {
    pub model: Model<f32>,
    pub report: TrainReport,
}

/// The network, its stage reports and its evaluations before and after fine-tuning.
type Stages = (
    StackedNetwork<f32>,
    Vec<StageReport>,
    Option<EvalReport>,
    Option<EvalReport>,
);

/// Pre-training, evaluation, fine-tuning and evaluation, with checkpoints.
fn train_stages(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    seed: u64,
    bars: &mut Bars,
    ck: &mut Checkpointing<'_, f32>,
) -> bidirnet::Result<Stages> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (x, y, k) = (train.inputs.view(), &train.labels, train.n_classes());
    let (mut network, mut stages) = pretrain_with(x, y, k, cfg, &mut rng, bars, ck)?;
    let eval = |net: &StackedNetwork<f32>| -> bidirnet::Result<Option<EvalReport>> {
        Ok(match test {
            Some(t) => Some(EvalReport::from(&evaluate(net, t)?)),
            None => None,
        })
    };
    let before_finetune = eval(&network)?;
    if cfg.finetune.max_iterations == 0 {
        return Ok((network, stages, before_finetune, None));
    }
    stages.push(finetune_with(&mut network, x, y, cfg, &mut rng, bars, ck)?);
    let after_finetune = eval(&network)?;
    Ok((network, stages, before_finetune, after_finetune))
}

/// Trains on `train`, evaluating on `test` before and after fine-tuning, with the
/// checkpoints (and resuming) of `ck`.
pub fn train_and_evaluate(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    seed: u64,
    bars: &mut Bars,
    ck: &NetworkCheckpoints,
) -> Result<Trained> {
    cfg.validate()?;
    let identity = ck.identity(train, cfg, seed);
    let resume = ck.resume_point(&identity)?;
    if let Some(r) = &resume {
        bars.note(&format!(
            "resuming {} from {} ({} stages finished)",
            ck.network,
            ck.dir.join(CHECKPOINT_FILE).display(),
            r.finished.len()
        ));
    }
    let mut sink = ck.sink(identity);
    let result = {
        let mut checkpointing = Checkpointing::new(ck.args.checkpoint_every, &mut sink, resume)?;
        train_stages(train, test, cfg, seed, bars, &mut checkpointing)
    };
    let (network, stages, before_finetune, after_finetune) = result.map_err(|e| sink.explain(e))?;
    let preprocessing = match train.image_size {
        Some((h, w)) => Preprocessing::image(h, w, bidirnet::data::RESIZE_FILTER_NAME),
        None => Preprocessing::vector(),
    };
    let training = serde_json::json!({ "seed": seed, "config": cfg });
    let model = Model {
        network,
        class_names: train.class_names.clone(),
        preprocessing,
        training,
    };
    let report = TrainReport {
        bidirnet_version: env!("CARGO_PKG_VERSION").into(),
        seed,
        config: cfg.clone(),
        train_examples: train.len(),
        test_examples: test.map(|t| t.len()),
        classes: train.class_names.clone(),
        stages,
        before_finetune,
        after_finetune,
    };
    Ok(Trained { model, report })
}

/// Saves the model, `report.json` and the confusion matrices into `out`.
pub fn save_trained(t: &Trained, out: &Path, title: &str) -> Result<()> {
    t.model.save(out)?;
    write_json(&out.join("report.json"), &t.report)?;
    for (name, eval) in [
        ("before_finetune", &t.report.before_finetune),
        ("after_finetune", &t.report.after_finetune),
    ] {
        if let Some(e) = eval {
            let cm = bidirnet::eval::metrics::ConfusionMatrix::from_counts(
                e.classes.clone(),
                e.confusion.clone(),
            )?;
            confusion_png(
                &cm,
                &format!("{title} ({})", name.replace('_', " ")),
                &out.join(format!("confusion_{name}.png")),
            )?;
        }
    }
    Ok(())
}

pub fn run(a: TrainArgs) -> Result<()> {
    a.common.apply_threads()?;
    let cfg = a.config();
    cfg.validate()?;
    let train = load_dataset(&a.data, a.labels.as_ref(), a.size)?;
    let test = match &a.test {
        Some(p) => {
            let t = load_dataset(p, a.test_labels.as_ref(), a.size)?;
            check_compatible(&train, &t, p)?;
            Some(t)
        }
        None => None,
    };
    let mut bars = Bars::new(a.common.quiet, "");
    bars.note(&format!(
        "training {}-{}-{} on {} examples",
        train.n_features(),
        cfg.hidden_sizes
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        train.n_classes(),
        train.len()
    ));
    let dirs = [a.out.clone()];
    a.checkpoints.check(&dirs)?;
    let ck = NetworkCheckpoints {
        args: &a.checkpoints,
        dir: a.out.clone(),
        network: "model".into(),
    };
    let seed = a.common.seed_or(1);
    let trained = train_and_evaluate(&train, test.as_ref(), &cfg, seed, &mut bars, &ck)?;
    save_trained(&trained, &a.out, "test")
        .with_context(|| format!("saving {}", a.out.display()))?;
    a.checkpoints.finish(&dirs)?;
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
