//! Training a stacked network the way the thesis (and MATLAB's `trainAutoencoder` → `stack` →
//! `train`) does: greedy layer-wise pre-training of sparse auto-encoders, a softmax head on the
//! last features, then fine-tuning of the whole stack by back-propagation.
//!
//! 1. auto-encoder 1 learns to reconstruct X; its hidden features H₁ = σ(X W⁽¹⁾ᵀ + b⁽¹⁾);
//! 2. auto-encoder l learns to reconstruct Hₗ₋₁; …;
//! 3. softmax on H_L with cross-entropy + (λ_s/2)‖W‖²;
//! 4. fine-tuning: [`crate::stack::FinetuneObjective`] over every encoder and the head.
//!
//! Each stage is one call of [`crate::optim::minimize`], reported through a [`TrainObserver`]
//! (progress bars, loss curves). Every random draw comes from the RNG passed in, in a fixed
//! order (weights of AE 1, AE 2, …, softmax, then any mini-batch shuffles), so a seed fixes the
//! model.
//!
//! Reference: UFLDL tutorial, "Stacked Autoencoders" and "Fine-tuning Stacked AEs";
//! Bengio et al., *Greedy layer-wise training of deep networks*, NIPS 2006.

use crate::activation::Transfer;
use crate::autoencoder::{SparseAeObjective, SparseAeParams, SparseAutoencoder};
use crate::error::{Error, Result};
use crate::optim::{minimize, OptimReport, OptimizerConfig, Progress};
use crate::real::Real;
use crate::softmax::{Softmax, SoftmaxObjective};
use crate::stack::{FinetuneDecay, FinetuneObjective, StackedNetwork};
use ndarray::ArrayView2;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Everything that defines a training run except the data and the seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Hidden sizes h₁, …, h_L (the thesis: [300, 300]).
    pub hidden_sizes: Vec<usize>,
    /// ρ (MATLAB `SparsityProportion`).
    pub sparsity_target: f64,
    /// β (MATLAB `SparsityRegularization`).
    pub sparsity_weight: f64,
    /// λ of the auto-encoders (MATLAB `L2WeightRegularization`).
    pub weight_decay: f64,
    /// Decoder transfer function of every auto-encoder.
    pub decoder: Transfer,
    /// λ of the softmax head, in its own training and in fine-tuning.
    pub softmax_weight_decay: f64,
    /// λ on the encoder weights during fine-tuning (UFLDL: 0).
    pub finetune_encoder_weight_decay: f64,
    /// Optimizer of each auto-encoder.
    pub pretrain: OptimizerConfig,
    /// Optimizer of the softmax head.
    pub softmax: OptimizerConfig,
    /// Optimizer of fine-tuning; `max_iterations = 0` skips fine-tuning.
    pub finetune: OptimizerConfig,
}

impl Default for TrainConfig {
    /// The thesis' office classifier (section 4.2): 300-300, ρ = 0.25, λ = 0.003, β = 1,
    /// scaled conjugate gradient as MATLAB's default, 400 / 400 / 400 iterations.
    fn default() -> Self {
        let opt = |iters| OptimizerConfig {
            kind: crate::optim::OptimizerKind::Scg,
            max_iterations: iters,
            ..OptimizerConfig::default()
        };
        Self {
            hidden_sizes: vec![300, 300],
            sparsity_target: 0.25,
            sparsity_weight: 1.0,
            weight_decay: 0.003,
            decoder: Transfer::Logsig,
            softmax_weight_decay: 1e-4,
            finetune_encoder_weight_decay: 0.0,
            pretrain: opt(400),
            softmax: opt(400),
            finetune: opt(400),
        }
    }
}

impl TrainConfig {
    /// The auto-encoder hyper-parameters of layer `l` (0-based).
    pub fn layer_params(&self, l: usize) -> SparseAeParams {
        SparseAeParams {
            hidden_size: self.hidden_sizes[l],
            sparsity_target: self.sparsity_target,
            sparsity_weight: self.sparsity_weight,
            weight_decay: self.weight_decay,
            decoder: self.decoder,
        }
    }
    /// The optimizer of every stage: pre-training, softmax, fine-tuning.
    pub fn stages_mut(&mut self) -> [&mut OptimizerConfig; 3] {
        [&mut self.pretrain, &mut self.softmax, &mut self.finetune]
    }
    /// Checks every range once.
    pub fn validate(&self) -> Result<()> {
        if self.hidden_sizes.is_empty() {
            return Err(Error::InvalidParameter(
                "at least one hidden layer is needed".into(),
            ));
        }
        for l in 0..self.hidden_sizes.len() {
            self.layer_params(l).validate()?;
        }
        for (name, v) in [
            ("softmax weight decay", self.softmax_weight_decay),
            (
                "fine-tuning encoder weight decay",
                self.finetune_encoder_weight_decay,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "{name} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        self.pretrain.validate()?;
        self.softmax.validate()?;
        self.finetune.validate()
    }
}

/// Receives the progress of training (the CLI draws bars; tests stay quiet).
pub trait TrainObserver {
    /// A stage (e.g. "autoencoder 1") starts, with its iteration budget.
    fn stage_start(&mut self, _stage: &str, _max_iterations: usize) {}
    /// One optimizer iteration finished.
    fn iteration(&mut self, _stage: &str, _progress: &Progress) {}
    /// The stage finished.
    fn stage_end(&mut self, _stage: &str, _report: &StageReport) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl TrainObserver for Silent {}

/// What one stage did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageReport {
    /// "autoencoder 1", …, "softmax", "fine-tuning".
    pub stage: String,
    /// The optimizer used.
    pub optimizer: String,
    /// Iterations, evaluations, costs and the loss curve.
    pub optimization: OptimReport,
    /// Wall-clock time of the stage.
    pub seconds: f64,
}

fn run_stage<F: Real, O: crate::objective::BatchObjective<F>>(
    stage: &str,
    cfg: &OptimizerConfig,
    objective: &mut O,
    theta: &mut [F],
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<StageReport> {
    observer.stage_start(stage, cfg.max_iterations);
    let start = Instant::now();
    let report = minimize(cfg, objective, theta, rng, &mut |p| {
        observer.iteration(stage, p)
    })
    .map_err(|e| e.in_stage(stage))?;
    let stage_report = StageReport {
        stage: stage.to_string(),
        optimizer: cfg.kind.name().to_string(),
        optimization: report,
        seconds: start.elapsed().as_secs_f64(),
    };
    observer.stage_end(stage, &stage_report);
    Ok(stage_report)
}

/// Trains one sparse auto-encoder on the rows of `x`.
pub fn train_autoencoder<F: Real>(
    x: ArrayView2<F>,
    params: &SparseAeParams,
    optimizer: &OptimizerConfig,
    stage: &str,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(SparseAutoencoder<F>, StageReport)> {
    let init = SparseAutoencoder::<F>::init(x.ncols(), params.hidden_size, params.decoder, rng);
    let mut theta = init.to_theta();
    let mut objective = SparseAeObjective::new(x, params)?;
    let report = run_stage(stage, optimizer, &mut objective, &mut theta, rng, observer)?;
    let ae = SparseAutoencoder::from_theta(&theta, x.ncols(), params.hidden_size, params.decoder);
    Ok((ae, report))
}

/// Trains a softmax head on fixed `features`.
pub fn train_softmax<F: Real>(
    features: ArrayView2<F>,
    labels: &[usize],
    classes: usize,
    weight_decay: f64,
    optimizer: &OptimizerConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(Softmax<F>, StageReport)> {
    let mut theta = Softmax::<F>::init(features.ncols(), classes, rng).to_theta();
    let mut objective = SoftmaxObjective::new(features, labels, classes, weight_decay)?;
    let report = run_stage(
        "softmax",
        optimizer,
        &mut objective,
        &mut theta,
        rng,
        observer,
    )?;
    Ok((
        Softmax::from_theta(&theta, features.ncols(), classes),
        report,
    ))
}

/// Greedy layer-wise pre-training of every auto-encoder, then the softmax head (no fine-tuning).
pub fn pretrain<F: Real>(
    x: ArrayView2<F>,
    labels: &[usize],
    classes: usize,
    cfg: &TrainConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(StackedNetwork<F>, Vec<StageReport>)> {
    cfg.validate()?;
    let mut reports = Vec::new();
    let mut autoencoders = Vec::new();
    let mut features = x.to_owned();
    for l in 0..cfg.hidden_sizes.len() {
        let stage = format!("autoencoder {}", l + 1);
        let (ae, report) = train_autoencoder(
            features.view(),
            &cfg.layer_params(l),
            &cfg.pretrain,
            &stage,
            rng,
            observer,
        )?;
        features = ae.encode(features.view());
        autoencoders.push(ae);
        reports.push(report);
    }
    let (softmax, report) = train_softmax(
        features.view(),
        labels,
        classes,
        cfg.softmax_weight_decay,
        &cfg.softmax,
        rng,
        observer,
    )?;
    reports.push(report);
    Ok((StackedNetwork::new(autoencoders, softmax)?, reports))
}

/// Fine-tunes every encoder and the head together on labelled data.
pub fn finetune<F: Real>(
    network: &mut StackedNetwork<F>,
    x: ArrayView2<F>,
    labels: &[usize],
    cfg: &TrainConfig,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<StageReport> {
    let decay = FinetuneDecay {
        softmax: cfg.softmax_weight_decay,
        encoders: cfg.finetune_encoder_weight_decay,
    };
    let mut objective = FinetuneObjective::new(x, labels, &network.layer_sizes(), decay)?;
    let mut theta = network.to_finetune_theta();
    let report = run_stage(
        "fine-tuning",
        &cfg.finetune,
        &mut objective,
        &mut theta,
        rng,
        observer,
    )?;
    network.set_finetune_theta(&theta);
    Ok(report)
}

/// The confusion matrix of `network` on a labelled data set.
pub fn evaluate<F: Real>(
    network: &StackedNetwork<F>,
    data: &crate::data::Dataset<F>,
) -> Result<crate::metrics::ConfusionMatrix> {
    let predicted = network.predict(data.inputs.view());
    crate::metrics::ConfusionMatrix::from_predictions(
        data.class_names.clone(),
        &data.labels,
        &predicted,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::OptimizerKind;
    use ndarray::Array2;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Two classes of 8-pixel "images": class 0 bright on the left half, class 1 on the right.
    fn halves(n: usize, rng: &mut ChaCha8Rng) -> (Array2<f64>, Vec<usize>) {
        let labels: Vec<usize> = (0..n).map(|i| i % 2).collect();
        let x = Array2::from_shape_fn((n, 8), |(i, j)| {
            let on = (j < 4) == (labels[i] == 0);
            let base = if on { 0.8 } else { 0.2 };
            base + rng.random_range(-0.15..0.15)
        });
        (x, labels)
    }

    fn tiny_config() -> TrainConfig {
        let opt = |iters| OptimizerConfig {
            kind: OptimizerKind::Lbfgs,
            max_iterations: iters,
            ..OptimizerConfig::default()
        };
        TrainConfig {
            hidden_sizes: vec![6, 4],
            pretrain: opt(50),
            softmax: opt(50),
            finetune: opt(50),
            ..TrainConfig::default()
        }
    }

    #[test]
    fn greedy_then_finetune_learns_a_separable_task() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (x, y) = halves(40, &mut rng);
        let cfg = tiny_config();
        let (mut net, stages) = pretrain(x.view(), &y, 2, &cfg, &mut rng, &mut Silent).unwrap();
        let names: Vec<&str> = stages.iter().map(|s| s.stage.as_str()).collect();
        assert_eq!(names, ["autoencoder 1", "autoencoder 2", "softmax"]);
        let ft = finetune(&mut net, x.view(), &y, &cfg, &mut rng, &mut Silent).unwrap();
        assert!(ft.optimization.final_cost < ft.optimization.initial_cost);
        let correct = net
            .predict(x.view())
            .iter()
            .zip(&y)
            .filter(|(p, t)| p == t)
            .count();
        assert_eq!(correct, 40, "a linearly separable task is learned exactly");
    }

    #[test]
    fn same_seed_same_network() {
        let (x, y) = halves(20, &mut ChaCha8Rng::seed_from_u64(2));
        let cfg = tiny_config();
        let run = |seed| {
            pretrain(
                x.view(),
                &y,
                2,
                &cfg,
                &mut ChaCha8Rng::seed_from_u64(seed),
                &mut Silent,
            )
            .unwrap()
            .0
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn a_nan_loss_names_the_stage_and_iteration() {
        let (mut x, y) = halves(10, &mut ChaCha8Rng::seed_from_u64(3));
        x[[3, 2]] = f64::NAN;
        let e = pretrain(
            x.view(),
            &y,
            2,
            &tiny_config(),
            &mut ChaCha8Rng::seed_from_u64(0),
            &mut Silent,
        )
        .unwrap_err();
        match e {
            Error::NonFinite { stage, iteration } => {
                assert_eq!(stage, "autoencoder 1");
                assert_eq!(iteration, 0);
            }
            other => panic!("expected NonFinite, got {other}"),
        }
    }
}
