//! Training a stacked network the way the thesis (and MATLAB's `trainAutoencoder` → `stack` →
//! `train`) does: greedy layer-wise pre-training of sparse auto-encoders, a softmax head on the
//! last features, then fine-tuning of the whole stack by back-propagation.
//!
//! 1. auto-encoder 1 learns to reconstruct X; its hidden features H₁ = σ(X W⁽¹⁾ᵀ + b⁽¹⁾);
//! 2. auto-encoder l learns to reconstruct Hₗ₋₁; …;
//! 3. softmax on H_L with cross-entropy + (λ_s/2)‖W‖²;
//! 4. fine-tuning: [`crate::network::stack::FinetuneObjective`] over every encoder and the head.
//!
//! Each stage is one call of [`crate::optim::minimize_resumable`], reported through a
//! [`TrainObserver`] (progress bars, loss curves). [`pretrain_with`] and [`finetune_with`]
//! take a [`Checkpointing`]: checkpoints every N iterations and at each stage's end, the last
//! finite parameters when the loss becomes non-finite, and resuming from a checkpoint
//! ([`crate::training::checkpoint`]); [`pretrain`] and [`finetune`] are the same runs without them. Every random draw comes from the RNG passed in, in a fixed
//! order (weights of AE 1, AE 2, …, softmax, then any mini-batch shuffles), so a seed fixes the
//! model.
//!
//! Reference: UFLDL tutorial, "Stacked Autoencoders" and "Fine-tuning Stacked AEs";
//! Bengio et al., *Greedy layer-wise training of deep networks*, NIPS 2006.

use crate::error::{Error, Result};
use crate::kernels::precision::Precision;
use crate::kernels::real::Real;
use crate::network::activation::Transfer;
use crate::network::autoencoder::{SparseAeObjective, SparseAeParams, SparseAutoencoder};
use crate::network::objective::Objective;
use crate::network::softmax::{HeadLoss, Softmax, SoftmaxObjective};
use crate::network::stack::{FinetuneDecay, FinetuneObjective, StackedNetwork};
use crate::optim::{minimize_resumable, OptimState, OptimizerConfig, Progress, Snapshot};
use crate::training::checkpoint::{
    CurrentStage, FinishedStage, Opaque, ResumableRng, ResumeStage, RngState, TrainResume,
    TrainSnapshot,
};
pub use crate::training::report::StageReport;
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
    /// The loss of the head's own training: the softmax's cross-entropy (the default) or the
    /// one-vs-all squared hinge (L2-SVM); fine-tuning always uses the cross-entropy.
    #[serde(skip_serializing_if = "HeadLoss::is_cross_entropy")]
    pub head_loss: HeadLoss,
    /// How the head's own training is solved: by the `softmax` optimizer on the primal (the
    /// default), or, for `head_loss = "squared_hinge"`, by dual coordinate descent
    /// ([`crate::network::svm`]: `softmax.max_iterations` epochs at most, each class stopping
    /// when its projected gradient's ‖·‖∞ is at most `softmax.grad_tol` or an epoch lowers
    /// its dual by at most `softmax.rel_tol`·max(1, |D|); the bias is decayed with the
    /// weights, as liblinear's).
    #[serde(skip_serializing_if = "HeadSolver::is_optimizer")]
    pub head_solver: HeadSolver,
    /// λ on the encoder weights during fine-tuning (UFLDL: 0).
    pub finetune_encoder_weight_decay: f64,
    /// Optimizer of each auto-encoder.
    pub pretrain: OptimizerConfig,
    /// Optimizer of the softmax head.
    pub softmax: OptimizerConfig,
    /// Optimizer of fine-tuning; `max_iterations = 0` skips fine-tuning.
    pub finetune: OptimizerConfig,
    /// On convolutional features: fine-tuning also trains the patch filters, through the
    /// pooling ([`crate::network::conv_finetune`]); the features' standardization stays.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub finetune_features: bool,
    /// λ_f of that fine-tuning: (λ_f/2)‖W − W₀‖² keeps the filters near those it started from.
    #[serde(skip_serializing_if = "is_zero")]
    pub finetune_filter_decay: f64,
    /// The arithmetic of the auto-encoders' and fine-tuning's matrix products (`f32`, `bf16`,
    /// `bf16x3`; see [`crate::kernels::precision`]); weights and element-wise work stay f32.
    /// Without AMX a bf16 run is an f32 run (said once on stderr).
    #[serde(skip_serializing_if = "Precision::is_f32")]
    pub precision: Precision,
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
            head_loss: HeadLoss::CrossEntropy,
            head_solver: HeadSolver::Optimizer,
            finetune_encoder_weight_decay: 0.0,
            pretrain: opt(400),
            softmax: opt(400),
            finetune: opt(400),
            finetune_features: false,
            finetune_filter_decay: 0.0,
            precision: Precision::F32,
        }
    }
}

impl TrainConfig {
    /// This config as this machine runs it, for the records: `precision` becomes f32 where
    /// AMX is absent ([`crate::kernels::linalg::runs_in`], which says so once), so that a
    /// model never claims a bf16 run that ran f32.
    pub fn as_run(&self) -> TrainConfig {
        TrainConfig {
            precision: crate::kernels::linalg::runs_in(self.precision),
            ..self.clone()
        }
    }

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
    /// An upper estimate of the bytes a run on `examples` examples of `inputs` values and
    /// `classes` classes needs beyond its data (in f32): the largest stage's parameters θ,
    /// gradient and optimizer history (L-BFGS: 2m vectors, SCG and Adam fewer), plus its
    /// activations and deltas for every example.
    pub fn memory_bytes(&self, inputs: usize, examples: usize, classes: usize) -> u64 {
        let m = |o: &OptimizerConfig| 2 * o.lbfgs_history as u64 + 6;
        let (mut sizes, mut worst, mut all_params) = (vec![inputs as u64], 0u64, 0u64);
        sizes.extend(self.hidden_sizes.iter().map(|&h| h as u64));
        sizes.push(classes as u64);
        let n = examples as u64;
        let head = sizes.len() - 2;
        for (l, w) in sizes.windows(2).enumerate() {
            let (v, h) = (w[0], w[1]);
            let params = v.saturating_mul(h).saturating_mul(2).saturating_add(v + h);
            all_params = all_params.saturating_add(params / 2);
            // The head reads its input in place: only its outputs are per example.
            let per_example = if l == head { h } else { v.saturating_add(h) };
            let stage = params
                .saturating_mul(m(&self.pretrain))
                .saturating_add(n.saturating_mul(per_example).saturating_mul(3));
            worst = worst.max(stage);
        }
        let total: u64 = sizes.iter().fold(0u64, |a, &s| a.saturating_add(s));
        let finetune = all_params
            .saturating_mul(m(&self.finetune))
            .saturating_add(n.saturating_mul(total).saturating_mul(3));
        worst.max(finetune).saturating_mul(4)
    }

    /// Checks every range once.
    pub fn validate(&self) -> Result<()> {
        for l in 0..self.hidden_sizes.len() {
            self.layer_params(l).validate()?;
        }
        // Fine-tuning may be skipped (0); a stage that must run cannot run 0 iterations.
        for (name, o) in [("pretrain", &self.pretrain), ("softmax", &self.softmax)] {
            if o.max_iterations == 0 {
                return Err(Error::InvalidParameter(format!(
                    "{name}.max_iterations must be ≥ 1 (an untrained stage), got 0"
                )));
            }
        }
        for (name, v) in [
            ("softmax weight decay", self.softmax_weight_decay),
            (
                "fine-tuning encoder weight decay",
                self.finetune_encoder_weight_decay,
            ),
            ("finetune_filter_decay", self.finetune_filter_decay),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "{name} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        if self.head_solver == HeadSolver::DualCd {
            if self.head_loss != HeadLoss::SquaredHinge {
                return Err(Error::InvalidParameter(
                    "head_solver = \"dual_cd\" needs head_loss = \"squared_hinge\"".into(),
                ));
            }
            if self.softmax_weight_decay <= 0.0 {
                return Err(Error::InvalidParameter(
                    "head_solver = \"dual_cd\" needs softmax_weight_decay > 0".into(),
                ));
            }
        }
        self.pretrain.validate()?;
        self.softmax.validate()?;
        self.finetune.validate()
    }
}

/// How the head is trained (`[network] head_solver`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadSolver {
    /// The `softmax` optimizer (L-BFGS, SCG or Adam) on the primal cost.
    #[default]
    Optimizer,
    /// One-vs-all L2-SVMs by dual coordinate descent (Hsieh et al., ICML 2008).
    DualCd,
}

impl HeadSolver {
    /// The default (for `skip_serializing_if`).
    pub fn is_optimizer(&self) -> bool {
        *self == HeadSolver::Optimizer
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
    /// A stage that goes through `total` items (images encoded, say) has done `done`; its
    /// first call has `done = 0`, its last `done = total`.
    fn items(&mut self, _stage: &str, _done: usize, _total: usize) {}
    /// Asked once per optimizer iteration, right after [`TrainObserver::iteration`]: `true`
    /// stops training with [`Error::Interrupted`] (Ctrl-C in Python). The parameters are not
    /// touched; nothing is saved beyond the checkpoints already written.
    fn interrupted(&mut self) -> bool {
        false
    }
}

/// An observer that ignores everything.
pub struct Silent;
impl TrainObserver for Silent {}

/// Checkpoints of a run, delivered by [`Checkpointing`] (the CLI writes them to files).
pub trait CheckpointSink<F> {
    /// A checkpoint: every `every` iterations of a stage, and at each stage's end.
    fn save(&mut self, snapshot: &TrainSnapshot<'_, F>) -> Result<()>;
    /// The loss became non-finite: `snapshot.current` holds the last finite θ (no optimizer
    /// state). Called whether or not periodic checkpoints are on.
    fn non_finite(&mut self, snapshot: &TrainSnapshot<'_, F>) -> Result<()>;
}

/// Checkpointing and resuming of one training run, passed to [`pretrain_with`] and
/// [`finetune_with`] (the same value to both, in that order).
///
/// Stages are indexed 0..L−1 (auto-encoders), L (softmax), L+1 (fine-tuning). When resuming,
/// the finished stages are rebuilt from the checkpoint without drawing from the RNG, the RNG
/// is restored when the first unfinished stage begins, and that stage continues from the
/// saved θ and optimizer state: the run ends bit-identical to an uninterrupted one.
pub struct Checkpointing<'a, F> {
    every: Option<usize>,
    sink: Option<&'a mut dyn CheckpointSink<F>>,
    finished: Vec<FinishedStage<F>>,
    /// The resume point, consumed by the first stage not in `finished`.
    pending: Option<(Option<ResumeStage<F>>, Option<RngState>)>,
}

/// How a stage begins.
enum Begin<F> {
    /// Finished in the checkpoint: its θ and report.
    Done(FinishedStage<F>),
    /// In progress in the checkpoint: θ and the optimizer state.
    Continue(Vec<F>, OptimState<F>),
    /// From freshly drawn parameters.
    Fresh,
}

impl<'a, F: Real> Checkpointing<'a, F> {
    /// No checkpoints, no resume: the plain run.
    pub fn off() -> Self {
        Self {
            every: None,
            sink: None,
            finished: Vec::new(),
            pending: None,
        }
    }

    /// Checkpoints to `sink` every `every` optimizer iterations (Adam: epochs) and at each
    /// stage's end (`every = None`: only a non-finite loss is reported), continuing from
    /// `resume` when given.
    pub fn new(
        every: Option<usize>,
        sink: &'a mut dyn CheckpointSink<F>,
        resume: Option<TrainResume<F>>,
    ) -> Result<Self> {
        if every == Some(0) {
            return Err(Error::InvalidParameter(
                "checkpoints every 0 iterations: give at least 1".into(),
            ));
        }
        let (finished, pending) = match resume {
            None => (Vec::new(), None),
            Some(r) => {
                if r.current.as_ref().is_some_and(|c| c.optimizer.is_none()) {
                    return Err(Error::InvalidParameter(
                        "a non-finite checkpoint holds no optimizer state and cannot be resumed"
                            .into(),
                    ));
                }
                (r.finished, Some((r.current, r.rng)))
            }
        };
        Ok(Self {
            every,
            sink: Some(sink),
            finished,
            pending,
        })
    }

    /// The stages finished so far (when checkpointing or resuming).
    pub fn finished(&self) -> &[FinishedStage<F>] {
        &self.finished
    }

    /// Decides how stage `index` (named `name`, with `n` parameters) begins; restores the RNG
    /// at the resume point.
    fn begin<R: ResumableRng>(
        &mut self,
        index: usize,
        name: &str,
        n: usize,
        rng: &mut R,
    ) -> Result<Begin<F>> {
        if let Some(done) = self.finished.get(index) {
            check_stage(index, name, n, &done.report.stage, done.theta.len())?;
            return Ok(Begin::Done(done.clone()));
        }
        let Some((current, rng_state)) = self.pending.take() else {
            return Ok(Begin::Fresh);
        };
        let rng_state = rng_state
            .ok_or_else(|| Error::InvalidParameter("the checkpoint holds no RNG state".into()))?;
        rng.restore_state(&rng_state)?;
        Ok(match current {
            None => Begin::Fresh,
            Some(c) => {
                check_stage(index, name, n, &c.name, c.theta.len())?;
                match c.optimizer {
                    Some(o) => Begin::Continue(c.theta, o),
                    None => Begin::Fresh, // refused in `new`
                }
            }
        })
    }

    /// Whether checkpoints are written.
    fn saving(&self) -> bool {
        self.every.is_some() && self.sink.is_some()
    }

    /// The mid-stage checkpoint after `snap`'s iteration, when one is due.
    fn periodic(
        &mut self,
        stage: &str,
        snap: Snapshot<'_, F>,
        rng: Option<RngState>,
    ) -> Result<()> {
        let due = self
            .every
            .is_some_and(|e| snap.state.iteration().is_multiple_of(e));
        let Some(sink) = self.sink.as_deref_mut().filter(|_| due) else {
            return Ok(());
        };
        let rng = Some(rng.ok_or_else(no_rng_state)?);
        sink.save(&TrainSnapshot {
            finished: &self.finished,
            current: Some(CurrentStage {
                name: stage,
                theta: snap.theta,
                optimizer: Some(snap.state),
            }),
            rng,
        })
    }

    /// Records a finished stage and writes the stage-end checkpoint.
    fn end(&mut self, theta: &[F], report: &StageReport, rng: Option<RngState>) -> Result<()> {
        if !self.saving() {
            return Ok(());
        }
        let rng = Some(rng.ok_or_else(no_rng_state)?);
        self.finished.push(FinishedStage {
            theta: theta.to_vec(),
            report: report.clone(),
        });
        match self.sink.as_deref_mut() {
            Some(sink) => sink.save(&TrainSnapshot {
                finished: &self.finished,
                current: None,
                rng,
            }),
            None => Ok(()),
        }
    }

    /// Hands the last finite θ of stage `stage` to the sink.
    fn non_finite(&mut self, stage: &str, theta: &[F], rng: Option<RngState>) -> Result<()> {
        match self.sink.as_deref_mut() {
            Some(sink) => sink.non_finite(&TrainSnapshot {
                finished: &self.finished,
                current: Some(CurrentStage {
                    name: stage,
                    theta,
                    optimizer: None,
                }),
                rng,
            }),
            None => Ok(()),
        }
    }
}

fn no_rng_state() -> Error {
    Error::InvalidParameter("checkpointing needs a ChaCha RNG whose state can be saved".into())
}

/// For `skip_serializing_if`.
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Fails unless a checkpoint's stage `index` is the one this run is at.
fn check_stage(index: usize, name: &str, n: usize, saved: &str, saved_len: usize) -> Result<()> {
    if saved != name || saved_len != n {
        return Err(Error::InvalidParameter(format!(
            "the checkpoint's stage {index} is {saved:?} with {saved_len} parameters, \
             this run's is {name:?} with {n}"
        )));
    }
    Ok(())
}

/// Runs one stage: from the checkpoint (finished, or continued) or from `init(rng)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn stage<F, O, R>(
    index: usize,
    name: &str,
    cfg: &OptimizerConfig,
    objective: &mut O,
    init: impl FnOnce(&mut R) -> Vec<F>,
    rng: &mut R,
    observer: &mut dyn TrainObserver,
    ck: &mut Checkpointing<'_, F>,
) -> Result<(Vec<F>, StageReport)>
where
    F: Real,
    O: crate::network::objective::BatchObjective<F>,
    R: ResumableRng,
{
    let (mut theta, resume) = match ck.begin(index, name, objective.num_params(), rng)? {
        Begin::Done(done) => return Ok((done.theta, done.report)),
        Begin::Continue(theta, state) => (theta, Some(state)),
        Begin::Fresh => (init(rng), None),
    };
    observer.stage_start(name, cfg.max_iterations);
    let start = Instant::now();
    // The monitor and the snapshot hook are two closures; the interrupt passes between them
    // through a cell. The snapshot hook runs after every iteration (before any checkpoint).
    let stop = std::cell::Cell::new(false);
    let result = minimize_resumable(
        cfg,
        objective,
        &mut theta,
        rng,
        resume,
        &mut |p| {
            observer.iteration(name, p);
            if observer.interrupted() {
                stop.set(true);
            }
        },
        &mut |snap, r: &R| {
            if stop.get() {
                return Err(Error::Interrupted(format!(
                    "{name}: interrupted at iteration {}",
                    snap.state.iteration()
                )));
            }
            ck.periodic(name, snap, r.save_state())
        },
    );
    let report = match result {
        Ok(r) => r,
        Err(e @ Error::NonFinite { .. }) => {
            // θ holds the last finite parameters (the optimizers restore them).
            ck.non_finite(name, &theta, rng.save_state())?;
            return Err(e.in_stage(name));
        }
        Err(e) => return Err(e),
    };
    let stage_report = StageReport {
        stage: name.to_string(),
        optimizer: cfg.kind.name().to_string(),
        optimization: report,
        seconds: start.elapsed().as_secs_f64(),
    };
    ck.end(&theta, &stage_report, rng.save_state())?;
    observer.stage_end(name, &stage_report);
    Ok((theta, stage_report))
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
    autoencoder_stage(
        0,
        x,
        (params, Precision::F32),
        optimizer,
        stage,
        &mut Opaque(rng),
        observer,
        &mut Checkpointing::off(),
    )
}

#[allow(clippy::too_many_arguments)]
fn autoencoder_stage<F: Real, R: ResumableRng>(
    index: usize,
    x: ArrayView2<F>,
    (params, precision): (&SparseAeParams, Precision),
    optimizer: &OptimizerConfig,
    name: &str,
    rng: &mut R,
    observer: &mut dyn TrainObserver,
    ck: &mut Checkpointing<'_, F>,
) -> Result<(SparseAutoencoder<F>, StageReport)> {
    let (v, h) = (x.ncols(), params.hidden_size);
    let mut objective = SparseAeObjective::new(x, params)?.with_precision(precision);
    let init = |r: &mut R| SparseAutoencoder::<F>::init(v, h, params.decoder, r).to_theta();
    let (theta, report) = stage(
        index,
        name,
        optimizer,
        &mut objective,
        init,
        rng,
        observer,
        ck,
    )?;
    Ok((
        SparseAutoencoder::from_theta(&theta, v, h, params.decoder),
        report,
    ))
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
    let head = SoftmaxStage {
        labels,
        classes,
        weight_decay,
        loss: HeadLoss::CrossEntropy,
        solver: HeadSolver::Optimizer,
        optimizer,
    };
    head.run(
        0,
        features,
        &mut Opaque(rng),
        observer,
        &mut Checkpointing::off(),
    )
}

/// The softmax stage's settings.
struct SoftmaxStage<'a> {
    labels: &'a [usize],
    classes: usize,
    weight_decay: f64,
    loss: HeadLoss,
    solver: HeadSolver,
    optimizer: &'a OptimizerConfig,
}

impl SoftmaxStage<'_> {
    fn run<F: Real, R: ResumableRng>(
        &self,
        index: usize,
        features: ArrayView2<F>,
        rng: &mut R,
        observer: &mut dyn TrainObserver,
        ck: &mut Checkpointing<'_, F>,
    ) -> Result<(Softmax<F>, StageReport)> {
        let (d, k) = (features.ncols(), self.classes);
        if self.solver == HeadSolver::DualCd {
            return self.run_dual_cd(index, features, rng, observer, ck);
        }
        let mut objective = SoftmaxObjective::new(features, self.labels, k, self.weight_decay)?
            .with_loss(self.loss);
        let init = |r: &mut R| Softmax::<F>::init(d, k, r).to_theta();
        let (theta, report) = stage(
            index,
            "softmax",
            self.optimizer,
            &mut objective,
            init,
            rng,
            observer,
            ck,
        )?;
        Ok((Softmax::from_theta(&theta, d, k), report))
    }

    /// The head as one-vs-all L2-SVMs by dual coordinate descent
    /// ([`crate::network::svm::dual_cd`]), checkpointed at its end like an optimizer's stage
    /// (an interrupted one is repeated). The report's history is the dual bound after each
    /// epoch; its final cost is the primal Σ_c J_c at the solution (the head's squared-hinge
    /// cost plus (λ/2)‖b‖²), its initial cost that at w̄ = 0 (one per class).
    fn run_dual_cd<F: Real, R: ResumableRng>(
        &self,
        index: usize,
        features: ArrayView2<F>,
        rng: &mut R,
        observer: &mut dyn TrainObserver,
        ck: &mut Checkpointing<'_, F>,
    ) -> Result<(Softmax<F>, StageReport)> {
        const NAME: &str = "softmax";
        let (d, k, lambda) = (features.ncols(), self.classes, self.weight_decay);
        if let Begin::Done(done) = ck.begin(index, NAME, d * k + k, rng)? {
            return Ok((Softmax::from_theta(&done.theta, d, k), done.report));
        }
        let max_epochs = self.optimizer.max_iterations;
        observer.stage_start(NAME, max_epochs);
        let start = Instant::now();
        let mut stopped = None;
        let solution = crate::network::svm::dual_cd(
            features,
            self.labels,
            k,
            lambda,
            crate::network::svm::DualCdStop {
                max_epochs,
                grad_tol: self.optimizer.grad_tol,
                rel_tol: self.optimizer.rel_tol,
            },
            rng,
            &mut |epoch, bound, pg| {
                let p = Progress {
                    iteration: epoch,
                    max_iterations: max_epochs,
                    evaluations: epoch,
                    cost: bound,
                    grad_norm: pg,
                };
                observer.iteration(NAME, &p);
                if observer.interrupted() {
                    stopped = Some(epoch);
                }
                stopped.is_none()
            },
        )?;
        if let Some(epoch) = stopped {
            return Err(Error::Interrupted(format!(
                "{NAME}: interrupted at epoch {epoch}"
            )));
        }
        let head = Softmax {
            w: solution.w.slice(ndarray::s![.., ..d]).mapv(|v| F::lit(v)),
            b: solution.w.column(d).mapv(|v| F::lit(v)),
        };
        let theta = head.to_theta();
        let mut primal = SoftmaxObjective::new(features, self.labels, k, lambda)?
            .with_loss(HeadLoss::SquaredHinge);
        let mut grad = vec![F::zero(); theta.len()];
        let bias_decay = 0.5 * lambda * head.b.iter().map(|b| b.as_f64().powi(2)).sum::<f64>();
        let final_cost = primal.cost_grad(&theta, &mut grad).as_f64() + bias_decay;
        let epochs = solution.epochs.iter().copied().max().unwrap_or(0);
        let report = StageReport {
            stage: NAME.to_string(),
            optimizer: "dual_cd".to_string(),
            optimization: crate::optim::OptimReport {
                iterations: epochs,
                // One class' pass over the examples: Σ_c (epochs class c ran).
                evaluations: solution.epochs.iter().sum(),
                initial_cost: k as f64,
                final_cost,
                stop: match solution.epochs.contains(&max_epochs) {
                    true => crate::optim::StopReason::MaxIterations,
                    false => crate::optim::StopReason::GradientTolerance,
                },
                history: solution.dual_bound,
            },
            seconds: start.elapsed().as_secs_f64(),
        };
        ck.end(&theta, &report, rng.save_state())?;
        observer.stage_end(NAME, &report);
        Ok((head, report))
    }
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
    let mut off = Checkpointing::off();
    pretrain_with(
        x,
        labels,
        classes,
        cfg,
        &mut Opaque(rng),
        observer,
        &mut off,
    )
}

/// [`pretrain`] with checkpoints and resuming (see [`Checkpointing`]).
pub fn pretrain_with<F: Real, R: ResumableRng>(
    x: ArrayView2<F>,
    labels: &[usize],
    classes: usize,
    cfg: &TrainConfig,
    rng: &mut R,
    observer: &mut dyn TrainObserver,
    ck: &mut Checkpointing<'_, F>,
) -> Result<(StackedNetwork<F>, Vec<StageReport>)> {
    cfg.validate()?;
    let mut reports = Vec::new();
    let mut autoencoders = Vec::new();
    // Each layer's input: x itself for the first (not a copy), then the last features.
    let mut features: Option<ndarray::Array2<F>> = None;
    for l in 0..cfg.hidden_sizes.len() {
        let name = format!("autoencoder {}", l + 1);
        let input = features.as_ref().map_or(x, |f| f.view());
        let (ae, report) = autoencoder_stage(
            l,
            input,
            (&cfg.layer_params(l), cfg.precision),
            &cfg.pretrain,
            &name,
            rng,
            observer,
            ck,
        )?;
        features = Some(ae.encode(input));
        autoencoders.push(ae);
        reports.push(report);
    }
    let head = SoftmaxStage {
        labels,
        classes,
        weight_decay: cfg.softmax_weight_decay,
        loss: cfg.head_loss,
        solver: cfg.head_solver,
        optimizer: &cfg.softmax,
    };
    let index = cfg.hidden_sizes.len();
    // Without hidden layers the head reads x itself (no copy of a large feature matrix).
    let input = features.as_ref().map_or(x, |f| f.view());
    let (softmax, report) = head.run(index, input, rng, observer, ck)?;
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
    let mut off = Checkpointing::off();
    finetune_with(
        network,
        x,
        labels,
        cfg,
        &mut Opaque(rng),
        observer,
        &mut off,
    )
}

/// [`finetune`] with checkpoints and resuming (see [`Checkpointing`]).
pub fn finetune_with<F: Real, R: ResumableRng>(
    network: &mut StackedNetwork<F>,
    x: ArrayView2<F>,
    labels: &[usize],
    cfg: &TrainConfig,
    rng: &mut R,
    observer: &mut dyn TrainObserver,
    ck: &mut Checkpointing<'_, F>,
) -> Result<StageReport> {
    let decay = FinetuneDecay {
        softmax: cfg.softmax_weight_decay,
        encoders: cfg.finetune_encoder_weight_decay,
    };
    let mut objective = FinetuneObjective::new(x, labels, &network.layer_sizes(), decay)?
        .with_precision(cfg.precision);
    let start = network.to_finetune_theta();
    let (theta, report) = stage(
        cfg.hidden_sizes.len() + 1,
        "fine-tuning",
        &cfg.finetune,
        &mut objective,
        |_| start,
        rng,
        observer,
        ck,
    )?;
    network.set_finetune_theta(&theta);
    Ok(report)
}

/// The confusion matrix of `network` on a labelled data set.
pub fn evaluate<F: Real>(
    network: &StackedNetwork<F>,
    data: &crate::data::Dataset<F>,
) -> Result<crate::eval::metrics::ConfusionMatrix> {
    let predicted = network.predict(data.inputs.view());
    crate::eval::metrics::ConfusionMatrix::from_predictions(
        data.class_names.clone(),
        &data.labels,
        &predicted,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::OptimReport;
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

    /// Asks to stop once it has seen `after` iterations; counts the stages started.
    struct StopAfter {
        after: usize,
        seen: usize,
        stages: usize,
    }
    impl TrainObserver for StopAfter {
        fn stage_start(&mut self, _stage: &str, _max_iterations: usize) {
            self.stages += 1;
        }
        fn iteration(&mut self, _stage: &str, _progress: &Progress) {
            self.seen += 1;
        }
        fn interrupted(&mut self) -> bool {
            self.seen >= self.after
        }
    }

    #[test]
    fn an_observer_stops_training_with_interrupted() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (x, y) = halves(40, &mut rng);
        let cfg = tiny_config();
        // 60 iterations: the first auto-encoder (50) is done, the second is stopped at 10.
        let mut obs = StopAfter {
            after: 60,
            seen: 0,
            stages: 0,
        };
        let err = pretrain(x.view(), &y, 2, &cfg, &mut rng, &mut obs).unwrap_err();
        match err {
            Error::Interrupted(m) => assert!(m.starts_with("autoencoder 2: interrupted"), "{m}"),
            e => panic!("expected Interrupted, got {e}"),
        }
        assert_eq!(
            (obs.seen, obs.stages),
            (60, 2),
            "stopped after the first iteration asked"
        );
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

    /// Keeps every checkpoint in memory, as owned resume points.
    #[derive(Default)]
    struct Memory {
        saved: Vec<TrainResume<f64>>,
        non_finite: Option<(String, Vec<f64>)>,
    }

    impl CheckpointSink<f64> for Memory {
        fn save(&mut self, s: &TrainSnapshot<'_, f64>) -> Result<()> {
            self.saved.push(TrainResume {
                finished: s.finished.to_vec(),
                current: s.current.map(|c| ResumeStage {
                    name: c.name.to_string(),
                    theta: c.theta.to_vec(),
                    optimizer: c.optimizer.map(|o| o.to_state()),
                }),
                rng: s.rng.clone(),
            });
            Ok(())
        }
        fn non_finite(&mut self, s: &TrainSnapshot<'_, f64>) -> Result<()> {
            let c = s.current.expect("a non-finite snapshot names its stage");
            self.non_finite = Some((c.name.to_string(), c.theta.to_vec()));
            Ok(())
        }
    }

    /// Pre-training and fine-tuning with checkpoints every `every` iterations; the network
    /// and the stage reports without their timings.
    fn run_with(
        x: &Array2<f64>,
        y: &[usize],
        cfg: &TrainConfig,
        every: Option<usize>,
        resume: Option<TrainResume<f64>>,
        sink: &mut Memory,
    ) -> (StackedNetwork<f64>, Vec<OptimReport>) {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut ck = Checkpointing::new(every, sink, resume).unwrap();
        let (mut net, mut stages) =
            pretrain_with(x.view(), y, 2, cfg, &mut rng, &mut Silent, &mut ck).unwrap();
        stages.push(
            finetune_with(&mut net, x.view(), y, cfg, &mut rng, &mut Silent, &mut ck).unwrap(),
        );
        (net, stages.into_iter().map(|s| s.optimization).collect())
    }

    #[test]
    fn resuming_from_any_checkpoint_ends_bit_identical() {
        let (x, y) = halves(24, &mut ChaCha8Rng::seed_from_u64(5));
        for kind in [
            OptimizerKind::Lbfgs,
            OptimizerKind::Scg,
            OptimizerKind::Adam,
        ] {
            let mut cfg = tiny_config();
            for o in cfg.stages_mut() {
                o.kind = kind;
                o.max_iterations = 12;
                o.adam.batch_size = 5;
            }
            let plain = {
                let mut rng = ChaCha8Rng::seed_from_u64(4);
                let (mut net, _) = pretrain(x.view(), &y, 2, &cfg, &mut rng, &mut Silent).unwrap();
                finetune(&mut net, x.view(), &y, &cfg, &mut rng, &mut Silent).unwrap();
                net
            };
            let mut all = Memory::default();
            let (net, reports) = run_with(&x, &y, &cfg, Some(5), None, &mut all);
            assert_eq!(net, plain, "{kind}: checkpointing changes nothing");
            // 4 stages: 2 mid-stage checkpoints (iterations 5, 10) unless a stage stops early,
            // and one at each stage's end.
            assert!(
                all.saved.len() >= 4 + 2,
                "{kind}: {} checkpoints",
                all.saved.len()
            );
            for (i, point) in all.saved.iter().enumerate() {
                let mut again = Memory::default();
                let (resumed, r) = run_with(&x, &y, &cfg, Some(5), Some(point.clone()), &mut again);
                assert_eq!(resumed, net, "{kind}: resumed from checkpoint {i}");
                assert_eq!(r, reports, "{kind}: reports, resumed from checkpoint {i}");
                // The resumed run writes the checkpoints the straight one wrote after i.
                let untimed = |v: &[TrainResume<f64>]| -> Vec<TrainResume<f64>> {
                    let mut v = v.to_vec();
                    for r in &mut v {
                        r.finished.iter_mut().for_each(|f| f.report.seconds = 0.0);
                    }
                    v
                };
                assert_eq!(
                    untimed(&again.saved),
                    untimed(&all.saved[i + 1..]),
                    "{kind}: checkpoints after {i}"
                );
            }
        }
    }

    #[test]
    fn a_checkpoint_of_another_run_is_refused() {
        let (x, y) = halves(12, &mut ChaCha8Rng::seed_from_u64(6));
        let mut mem = Memory::default();
        run_with(&x, &y, &tiny_config(), Some(20), None, &mut mem);
        let point = mem.saved[0].clone(); // after autoencoder 1
        let mut other = tiny_config();
        other.hidden_sizes = vec![7, 4];
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut sink = Memory::default();
        let mut ck = Checkpointing::new(None, &mut sink, Some(point)).unwrap();
        let e = pretrain_with(x.view(), &y, 2, &other, &mut rng, &mut Silent, &mut ck).unwrap_err();
        assert!(
            e.to_string()
                .contains("\"autoencoder 1\" with 110 parameters"),
            "{e}"
        );
    }

    #[test]
    fn a_nan_loss_hands_over_the_last_finite_parameters() {
        let (mut x, y) = halves(10, &mut ChaCha8Rng::seed_from_u64(3));
        x[[3, 2]] = f64::NAN;
        let mut sink = Memory::default();
        let mut ck = Checkpointing::new(None, &mut sink, None).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let e = pretrain_with(
            x.view(),
            &y,
            2,
            &tiny_config(),
            &mut rng,
            &mut Silent,
            &mut ck,
        );
        assert!(matches!(e, Err(Error::NonFinite { iteration: 0, .. })));
        let (stage, theta) = sink.non_finite.expect("the sink got the last finite θ");
        assert_eq!(stage, "autoencoder 1");
        // The loss was NaN at θ₀ already, so the last finite θ is the initial draw.
        let init = SparseAutoencoder::<f64>::init(
            8,
            6,
            Transfer::Logsig,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        assert_eq!(theta, init.to_theta());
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
