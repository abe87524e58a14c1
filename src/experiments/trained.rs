//! Training one stacked network and evaluating it on test data before and after fine-tuning
//! (MATLAB's `trainAutoencoder` → `stack` → `train`), with checkpoints, and saving it as a
//! model directory with `report.json` and its confusion matrices (`bidirnet train`, and every
//! network of `poc`, `office` and `rooms`).

use super::checkpoints::{CheckpointOptions, NetworkCheckpoints, CHECKPOINT_FILE};
use super::config::{at_least_one, parse, Experiment};
use super::front_end::FrontEnd;
use super::front_end::Prepared;
use super::{
    check_compatible, check_training_classes, load_dataset, load_dataset_split, Observer, Split,
};
use crate::data::model_io::{Model, Preprocessing};
use crate::data::Dataset;
use crate::eval::metrics::EvalReport;
use crate::figures::confusion_png;
use crate::io::write_json;
use crate::kernels::limits::MachineLimits;
use crate::network::conv::ConvFeatures;
use crate::network::stack::StackedNetwork;
use crate::training::conv_finetune::{self, finetune_through_features};
use crate::training::features::{learn_conv_features, transform_with_progress, FeaturesConfig};
use crate::training::train::{
    evaluate, finetune_with, pretrain_with, Checkpointing, StageReport, TrainConfig,
};
use crate::training::work::{stage_limits, stage_work, RunShape, StageLimit};
use anyhow::{Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    /// The final evaluation on the test data: `after_finetune`, or `before_finetune` when
    /// nothing is fine-tuned (a head on fixed features).
    pub test: Option<EvalReport>,
    /// Wall-clock seconds of each part of the run: "reading", each stage ("patch features" —
    /// learning the filters —, "autoencoder 1", …, "softmax", "fine-tuning"), "encoding
    /// train", "encoding test" and "total".
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub seconds: BTreeMap<String, f64>,
    /// The process' peak resident memory (`VmHWM` of `/proc/self/status`), where known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_memory_bytes: Option<u64>,
    /// The machine's FMA peak and bandwidth, measured at the end of a `bidirnet train` run
    /// with counted stages ([`crate::kernels::limits`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<MachineLimits>,
    /// Each counted stage's seconds beside its limit on this machine
    /// ([`crate::training::work`]), by the names of `seconds`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub stage_limits: BTreeMap<String, StageLimit>,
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
    observer: &mut dyn Observer,
    ck: &mut Checkpointing<'_, f32>,
) -> crate::Result<Stages> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (x, y, k) = (train.inputs.view(), &train.labels, train.n_classes());
    let (mut network, mut stages) = pretrain_with(x, y, k, cfg, &mut rng, observer, ck)?;
    let eval = |net: &StackedNetwork<f32>| -> crate::Result<Option<EvalReport>> {
        Ok(match test {
            Some(t) => Some(EvalReport::from(&evaluate(net, t)?)),
            None => None,
        })
    };
    let before_finetune = eval(&network)?;
    if cfg.finetune.max_iterations == 0 {
        return Ok((network, stages, before_finetune, None));
    }
    stages.push(finetune_with(
        &mut network,
        x,
        y,
        cfg,
        &mut rng,
        observer,
        ck,
    )?);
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
    observer: &mut dyn Observer,
    ck: &NetworkCheckpoints,
) -> Result<Trained> {
    cfg.validate()?;
    ck.check()?;
    let identity = ck.identity(train, cfg, seed);
    let resume = ck.resume_point(&identity)?;
    if let (Some(r), Some(dir)) = (&resume, &ck.dir) {
        observer.note(&format!(
            "resuming {} from {} ({} stages finished)",
            ck.network,
            dir.join(CHECKPOINT_FILE).display(),
            r.finished.len()
        ));
    }
    let mut sink = ck.sink(identity);
    let result = {
        let mut checkpointing = Checkpointing::new(ck.args.checkpoint_every, &mut sink, resume)?;
        train_stages(train, test, cfg, seed, observer, &mut checkpointing)
    };
    let stages = result.map_err(|e| sink.explain(e))?;
    Ok(assemble(train, test, cfg, seed, stages))
}

/// [`train_and_evaluate`] without a model folder, touching no file (the Python package's
/// `fit`): the same random draws, so the same model bytes.
pub fn train_and_evaluate_in_memory(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    seed: u64,
    observer: &mut dyn Observer,
) -> Result<Trained> {
    let ck = NetworkCheckpoints::none("model");
    train_and_evaluate(train, test, cfg, seed, observer, &ck)
}

/// The model and its report from the trained stages.
fn assemble(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    seed: u64,
    (network, stages, before_finetune, after_finetune): Stages,
) -> Trained {
    // What ran is recorded (bf16 without AMX ran f32).
    let cfg = &cfg.as_run();
    let preprocessing = match train.image_size {
        Some((h, w)) => Preprocessing::image_with_channels(
            h,
            w,
            train.channels(),
            crate::data::RESIZE_FILTER_NAME,
        ),
        None => Preprocessing::vector(),
    };
    let training = serde_json::json!({ "seed": seed, "config": cfg });
    let model = Model {
        network,
        class_names: train.class_names.clone(),
        preprocessing,
        training,
        features: None,
    };
    let report = TrainReport {
        bidirnet_version: env!("CARGO_PKG_VERSION").into(),
        seed,
        config: cfg.clone(),
        train_examples: train.len(),
        test_examples: test.map(|t| t.len()),
        classes: train.class_names.clone(),
        stages,
        test: after_finetune.clone().or_else(|| before_finetune.clone()),
        before_finetune,
        after_finetune,
        seconds: BTreeMap::new(),
        peak_memory_bytes: None,
        limits: None,
        stage_limits: BTreeMap::new(),
    };
    Trained { model, report }
}

/// [`train_and_evaluate`] behind the front end `features` chooses: with `kind = "conv"`,
/// convolutional features are first learned on the training images (from their own seed, so
/// that the network's draws are those of a dense run), both sets are transformed, and the
/// network learns from the features; the model keeps the features and the images' size.
/// The features are relearned, not checkpointed, when a run resumes (the same bits: they
/// depend on the seed and the images only).
pub fn train_and_evaluate_with(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &Prepared,
    seed: u64,
    observer: &mut dyn Observer,
    ck: &NetworkCheckpoints,
) -> Result<Trained> {
    behind_features(
        train,
        test,
        cfg,
        features,
        seed,
        observer,
        |train, test, cfg, observer| train_and_evaluate(train, test, cfg, seed, observer, ck),
    )
}

/// [`train_and_evaluate_with`] without checkpoints, touching no file (the Python package's
/// `fit`), as [`train_and_evaluate_in_memory`].
pub fn train_and_evaluate_in_memory_with(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &Prepared,
    seed: u64,
    observer: &mut dyn Observer,
) -> Result<Trained> {
    behind_features(
        train,
        test,
        cfg,
        features,
        seed,
        observer,
        |train, test, cfg, observer| train_and_evaluate_in_memory(train, test, cfg, seed, observer),
    )
}

/// Runs `network` (which trains the network on the data it is given) on the images
/// themselves when `features` is dense, else on their convolutional features, learned here.
/// With `network.finetune_features`, the network's own fine-tuning is replaced by one
/// through the features ([`through_features`]).
fn behind_features(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &Prepared,
    seed: u64,
    observer: &mut dyn Observer,
    network: impl FnOnce(
        &Dataset<f32>,
        Option<&Dataset<f32>>,
        &TrainConfig,
        &mut dyn Observer,
    ) -> Result<Trained>,
) -> Result<Trained> {
    let (borrowed, features) = (features.borrowed.as_deref(), &features.config);
    if features.is_dense() {
        if cfg.finetune_features {
            anyhow::bail!(
                "network.finetune_features needs convolutional features ([features] kind = \"conv\")"
            );
        }
        return network(train, test, cfg, observer);
    }
    let (h, w) = train
        .image_size
        .context("convolutional features need images (an image folder, not vectors)")?;
    let channels = train.channels();
    let learned = match borrowed {
        Some(b) => {
            let mut patches = b.features.clone();
            if let Some(g) = features.pool_grid {
                patches.meta.config.grid = g;
            }
            patches.fit(train.inputs.view(), (h, w), observer)?
        }
        None if features.from.is_some() => {
            anyhow::bail!("the borrowed features of {:?} were not read", features.from)
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(FEATURES_STREAM);
            let images = train.inputs.view();
            learn_conv_features(images, (h, w, channels), features, &mut rng, observer)?
        }
    };
    let conv = learned.features;
    let with_inputs = |d: &Dataset<f32>, inputs| Dataset {
        inputs,
        labels: d.labels.clone(),
        class_names: d.class_names.clone(),
        image_size: None,
    };
    // The training images were transformed while fitting the statistics; the test set once.
    let ftrain = with_inputs(train, learned.train_features);
    let clock = std::time::Instant::now();
    let ftest = match test {
        Some(t) => {
            let f =
                transform_with_progress(&conv, t.inputs.view(), "encoding test images", observer)?;
            Some(with_inputs(t, f))
        }
        None => None,
    };
    let test_seconds = clock.elapsed().as_secs_f64();
    let through = cfg.finetune_features && cfg.finetune.max_iterations > 0;
    let mut head_cfg = cfg.clone();
    if through {
        head_cfg.finetune.max_iterations = 0;
    }
    let mut trained = network(&ftrain, ftest.as_ref(), &head_cfg, observer)?;
    let seconds = &mut trained.report.seconds;
    seconds.insert("encoding train".into(), learned.encoding_seconds);
    if test.is_some() {
        seconds.insert("encoding test".into(), test_seconds);
    }
    trained.model.preprocessing =
        Preprocessing::image_with_channels(h, w, channels, crate::data::RESIZE_FILTER_NAME);
    match borrowed {
        Some(b) => {
            let used = FeaturesConfig {
                from: features.from.clone(),
                pool_grid: features.pool_grid,
                ..b.features.meta.config.clone()
            };
            trained.model.training["features"] = serde_json::to_value(used)?;
            trained.model.training["features_from"] = b.record();
        }
        None => trained.model.training["features"] = serde_json::to_value(features)?,
    }
    let conv = match through {
        true => through_features(&mut trained, conv, train, test, cfg, seed, observer)?,
        false => conv,
    };
    trained.model.features = Some(conv);
    if let Some(report) = learned.report {
        trained.report.stages.insert(0, report);
    }
    Ok(trained)
}

/// Fine-tunes `conv` and the trained network together on the training images
/// ([`finetune_through_features`]), then evaluates the result on `test` (`after_finetune`);
/// the report and the model record `cfg`, whose fine-tuning this was.
fn through_features(
    trained: &mut Trained,
    conv: ConvFeatures,
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    seed: u64,
    observer: &mut dyn Observer,
) -> Result<ConvFeatures> {
    let network = &mut trained.model.network;
    let params = network.finetune_layout().len();
    let bytes = conv_finetune::memory_bytes(&conv, train.len(), params, cfg);
    crate::io::check_memory("fine-tuning through the features", bytes)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(FINETUNE_FEATURES_STREAM);
    let images = train.inputs.view();
    let (tuned, stage) = finetune_through_features(
        &conv,
        network,
        images,
        &train.labels,
        cfg,
        &mut rng,
        observer,
    )?;
    let report = &mut trained.report;
    report
        .seconds
        .insert(conv_finetune::STAGE.into(), stage.seconds);
    report.stages.push(stage);
    if let Some(t) = test {
        let f = transform_with_progress(&tuned, t.inputs.view(), "encoding test images", observer)?;
        let encoded = Dataset {
            inputs: f,
            labels: t.labels.clone(),
            class_names: t.class_names.clone(),
            image_size: None,
        };
        let after = EvalReport::from(&evaluate(&trained.model.network, &encoded)?);
        report.test = Some(after.clone());
        report.after_finetune = Some(after);
    }
    report.config = cfg.as_run();
    trained.model.training["config"] = serde_json::to_value(&report.config)?;
    Ok(tuned)
}

/// The ChaCha stream of fine-tuning through the features (a mini-batch optimizer's draws).
const FINETUNE_FEATURES_STREAM: u64 = 0xF3A8;

/// The ChaCha stream the features' draws come from (the network's use stream 0).
pub(crate) const FEATURES_STREAM: u64 = 0xF3A7;

/// Filters drawn in `filters.png` (the first ones of a larger front end).
const FILTERS_DRAWN: usize = 400;

/// Saves the model, `report.json`, the confusion matrices and, for a model with
/// convolutional features, its filters (`filters.png`) into `out`; a figure of an earlier run
/// that this one does not draw (no test set, no features) is removed, so that none sits
/// next to the new model.
pub fn save_trained(t: &Trained, out: &Path, title: &str) -> Result<()> {
    let stage = crate::io::StagedFolder::begin(out, &[super::checkpoints::CHECKPOINT_FILE])?;
    write_trained(t, stage.path(), title).map_err(|e| stage.rename_error(e))?;
    stage.commit()?;
    Ok(())
}

/// The files of [`save_trained`], into the staged folder `out`.
fn write_trained(t: &Trained, out: &Path, title: &str) -> Result<()> {
    t.model.save(out)?;
    write_json(&out.join("report.json"), &t.report)?;
    let filters = out.join("filters.png");
    match &t.model.features {
        Some(f) => super::figures::conv_filters(f, FILTERS_DRAWN, &filters)?,
        None => crate::io::remove_stale(&filters)?,
    }
    for (name, eval) in [
        ("before_finetune", &t.report.before_finetune),
        ("after_finetune", &t.report.after_finetune),
    ] {
        let path = out.join(format!("confusion_{name}.png"));
        let Some(e) = eval else {
            crate::io::remove_stale(&path)?;
            continue;
        };
        let cm = crate::eval::metrics::ConfusionMatrix::from_counts(
            e.classes.clone(),
            e.confusion.clone(),
        )?;
        confusion_png(&cm, &format!("{title} ({})", name.replace('_', " ")), &path)?;
    }
    Ok(())
}

/// `bidirnet train`: trains on `train` (evaluating on `test`), saves the model directory
/// `ck.dir` and deletes the run's checkpoints once it is written; `reading_seconds` (the time
/// the data took to read) goes into the report's timings.
#[allow(clippy::too_many_arguments)]
pub fn train_and_save(
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &Prepared,
    seed: u64,
    reading_seconds: f64,
    observer: &mut dyn Observer,
    ck: &NetworkCheckpoints,
) -> Result<Trained> {
    cfg.validate()?;
    observer.note(&format!(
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
    let dir = ck
        .dir
        .clone()
        .context("train_and_save: no model folder to save into")?;
    let dirs = [dir.clone()];
    ck.args.check(&dirs)?;
    let clock = std::time::Instant::now();
    let mut cpu = CpuClock::new(observer);
    let mut trained = train_and_evaluate_with(train, test, cfg, features, seed, &mut cpu, ck)?;
    let cpu_seconds = cpu.seconds;
    let report = &mut trained.report;
    for st in &report.stages {
        report.seconds.entry(st.stage.clone()).or_insert(st.seconds);
    }
    report.seconds.insert("reading".into(), reading_seconds);
    report.seconds.insert(
        "total".into(),
        reading_seconds + clock.elapsed().as_secs_f64(),
    );
    report.peak_memory_bytes = crate::io::peak_resident_bytes();
    set_limits(
        &mut trained,
        train,
        test,
        cfg,
        &features.config,
        &cpu_seconds,
    );
    save_trained(&trained, &dir, "test").with_context(|| format!("saving {}", dir.display()))?;
    ck.args.finish(&dirs)?;
    Ok(trained)
}

/// The stages' work counted from the run's sizes and, when any is counted, the machine's
/// limits measured (after the run, on its threads) and each such stage's time against them.
fn set_limits(
    trained: &mut Trained,
    train: &Dataset<f32>,
    test: Option<&Dataset<f32>>,
    cfg: &TrainConfig,
    features: &FeaturesConfig,
    cpu_seconds: &BTreeMap<String, f64>,
) {
    let conv = trained.model.features.as_ref();
    let shape = RunShape {
        train_examples: train.len(),
        test_examples: test.map(|t| t.len()),
        layer_sizes: trained.model.network.layer_sizes(),
        conv: conv.map(|c| (&c.geometry, c.n_filters())),
        features,
        head_solver: cfg.head_solver,
    };
    let work = stage_work(&shape, &trained.report.stages);
    if work.is_empty() {
        return;
    }
    let limits = crate::kernels::limits::measure();
    let report = &mut trained.report;
    report.stage_limits = stage_limits(&report.seconds, cpu_seconds, &work, &limits);
    report.limits = Some(limits);
}

/// An observer that passes everything on to `inner` and takes the process' CPU seconds of
/// each stage, from its start to its end (a stage of items from its first call to its last),
/// by the names of the report's `seconds`.
struct CpuClock<'a> {
    inner: &'a mut dyn Observer,
    started: BTreeMap<String, f64>,
    seconds: BTreeMap<String, f64>,
}

impl<'a> CpuClock<'a> {
    fn new(inner: &'a mut dyn Observer) -> Self {
        CpuClock {
            inner,
            started: BTreeMap::new(),
            seconds: BTreeMap::new(),
        }
    }

    fn start(&mut self, stage: &str) {
        if let Some(now) = crate::kernels::limits::process_cpu_seconds() {
            self.started.insert(report_name(stage).into(), now);
        }
    }

    fn end(&mut self, stage: &str) {
        let name = report_name(stage);
        let now = crate::kernels::limits::process_cpu_seconds();
        if let (Some(t0), Some(now)) = (self.started.remove(name), now) {
            self.seconds.insert(name.into(), now - t0);
        }
    }
}

/// The report's name of an observer's stage (the encodings report as items of their own
/// names).
fn report_name(stage: &str) -> &str {
    match stage {
        "encoding training images" => "encoding train",
        "encoding test images" => "encoding test",
        other => other,
    }
}

impl crate::training::train::TrainObserver for CpuClock<'_> {
    fn stage_start(&mut self, stage: &str, max_iterations: usize) {
        self.start(stage);
        self.inner.stage_start(stage, max_iterations);
    }
    fn iteration(&mut self, stage: &str, progress: &crate::optim::Progress) {
        self.inner.iteration(stage, progress);
    }
    fn stage_end(&mut self, stage: &str, report: &StageReport) {
        self.end(stage);
        self.inner.stage_end(stage, report);
    }
    fn items(&mut self, stage: &str, done: usize, total: usize) {
        if done == 0 {
            self.start(stage);
        }
        if done == total {
            self.end(stage);
        }
        self.inner.items(stage, done, total);
    }
    fn interrupted(&mut self) -> bool {
        self.inner.interrupted()
    }
}

impl Observer for CpuClock<'_> {
    fn network(&mut self, network: &str) {
        self.inner.network(network);
    }
    fn note(&mut self, text: &str) {
        self.inner.note(text);
    }
    fn warning(&mut self, text: &str) {
        self.inner.warning(text);
    }
}

/// What `bidirnet train` trains: the network, its front end, the image size and channels,
/// the seed.
#[derive(Clone, Debug)]
pub struct TrainSetup {
    pub network: TrainConfig,
    pub features: FeaturesConfig,
    /// Images are resized to size × size.
    pub size: usize,
    /// 1 (gray) or 3 (RGB, channels last).
    pub channels: usize,
    /// Each training image also as its mirror image (the test images stay as they are).
    pub flips: bool,
    pub seed: u64,
}

impl TrainSetup {
    /// An experiment file's settings (`train --config`), or without one the thesis' network
    /// on 50 × 50 gray pixels, seed 1.
    pub fn new(file: Option<&TrainExperiment>) -> TrainSetup {
        match file {
            Some(f) => TrainSetup {
                network: f.network.clone(),
                features: f.features.clone(),
                size: f.data.size,
                channels: f.data.channels(),
                flips: f.data.flips,
                seed: f.seed,
            },
            None => TrainSetup {
                network: TrainConfig::default(),
                features: FeaturesConfig::default(),
                size: 50,
                channels: 1,
                flips: false,
                seed: 1,
            },
        }
    }

    /// `front_end` over the setup's own; the images are read in the borrowed features'
    /// channels when it borrows some.
    pub fn apply_front_end(&mut self, front_end: &FrontEnd) -> Result<()> {
        let applied = front_end.apply_to_network(&mut self.network, &mut self.features)?;
        if let Some(c) = applied.channels {
            self.channels = c;
        }
        Ok(())
    }

    /// Every range checked.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        self.features.validate()?;
        Ok(())
    }
}

/// Where `bidirnet train` reads its data and writes its model.
#[derive(Clone, Debug)]
pub struct TrainFiles {
    /// An image folder, an IDX images file, or CIFAR-10 batches.
    pub data: PathBuf,
    /// The IDX labels of `data`.
    pub labels: Option<PathBuf>,
    /// Train on this many images of each class of `data`, drawn with the seed.
    pub train_per_class: Option<usize>,
    pub test: Option<PathBuf>,
    pub test_labels: Option<PathBuf>,
    /// The model directory.
    pub out: PathBuf,
}

/// `bidirnet train`: reads the data, refuses a run above the memory limit before it starts,
/// trains behind the front end (reading borrowed features once), evaluates on the test data
/// and saves the model directory `files.out` with its report.
pub fn run(
    setup: &TrainSetup,
    files: &TrainFiles,
    checkpoints: &CheckpointOptions,
    observer: &mut dyn Observer,
) -> Result<Trained> {
    setup.validate()?;
    let inputs: Vec<&Path> = [Some(&files.data), files.test.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    let borrowed = setup.features.from.as_deref();
    crate::io::prepare_out(&files.out, &[&inputs[..], borrowed.as_slice()].concat())?;
    crate::io::check_folder_kind(&files.out, crate::io::FolderKind::Model)?;
    let clock = std::time::Instant::now();
    let (train, test) = read_train_test(setup, files)?;
    let reading = clock.elapsed().as_secs_f64();
    check_training_memory(&train, test.as_ref(), &setup.network, &setup.features)?;
    check_training_classes(&train, &files.data.display().to_string(), observer)?;
    let features = Prepared::load(&setup.features)?;
    let ck = NetworkCheckpoints {
        args: checkpoints,
        dir: Some(files.out.clone()),
        network: "model".into(),
    };
    let (cfg, seed) = (&setup.network, setup.seed);
    train_and_save(
        &train,
        test.as_ref(),
        cfg,
        &features,
        seed,
        reading,
        observer,
        &ck,
    )
}

/// The training data (drawn per class when asked) and the test data, checked compatible.
fn read_train_test(
    setup: &TrainSetup,
    files: &TrainFiles,
) -> Result<(Dataset<f32>, Option<Dataset<f32>>)> {
    let (size, channels) = (setup.size, setup.channels);
    let mut train = load_dataset(&files.data, files.labels.as_deref(), size, channels)?;
    if let Some(n) = files.train_per_class {
        train = draw_per_class(&train, n, setup.seed)
            .map_err(|e| anyhow::anyhow!("{}: --train-per-class {n}: {e}", files.data.display()))?;
    }
    if setup.flips {
        // Mirror images after the draw, so that a photo and its mirror train together.
        train = train
            .with_mirror_images()
            .map_err(|e| anyhow::anyhow!("{}: flips: {e}", files.data.display()))?;
    }
    let test = match &files.test {
        Some(p) => {
            let labels = files.test_labels.as_deref();
            let t = load_dataset_split(p, labels, size, channels, Split::Test)?;
            check_compatible(&train, &t, p)?;
            Some(t)
        }
        None => None,
    };
    Ok((train, test))
}

/// `n` examples of each class of `data`, drawn by a ChaCha stream of `seed` of their own (so
/// the network's draws stay those of a run on the whole folder); `n` must be below every
/// class' count.
fn draw_per_class(data: &Dataset<f32>, n: usize, seed: u64) -> crate::Result<Dataset<f32>> {
    if n == 0 {
        return Err(crate::Error::InvalidParameter("must be at least 1".into()));
    }
    // split_per_class counts its part as test examples: the message here names the draw.
    for (class, name) in data.class_names.iter().enumerate() {
        let count = data.labels.iter().filter(|&&l| l == class).count();
        if count <= n {
            return Err(crate::Error::InvalidParameter(format!(
                "class '{}' has {count} training examples; at most {} of each class can be drawn",
                crate::error::excerpt(name),
                count.saturating_sub(1)
            )));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0x5_0B5E7);
    let (_, drawn) = crate::data::split_per_class(data, n, &mut rng)?;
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
    crate::io::check_memory("training", front.saturating_add(network))?;
    Ok(())
}

const CIFAR10: &str = include_str!("../../experiments/cifar10.toml");

/// An experiment file for `bidirnet train --config` (`experiments/cifar10.toml`): how the
/// images are read, the front end and the network on top; the data sets come from the
/// command line, whose options override the file's.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainExperiment {
    pub name: String,
    pub reproduces: String,
    /// The seed when `--seed` is not given.
    pub seed: u64,
    pub data: TrainData,
    #[serde(default, skip_serializing_if = "FeaturesConfig::is_dense")]
    pub features: FeaturesConfig,
    pub network: TrainConfig,
}

/// The `[data]` table of a training experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainData {
    /// Images are resized to `size × size` (CIFAR-10: 32, its own size).
    pub size: usize,
    /// Read in colour (RGB, channels last) instead of gray.
    pub color: bool,
    /// Each training image also as its mirror image (left and right swapped; Coates & Ng
    /// 2011 and Krizhevsky et al. 2012 train on both); the test images stay as they are.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub flips: bool,
}

impl TrainData {
    /// 3 when the images are read in colour, else 1.
    pub fn channels(&self) -> usize {
        if self.color {
            3
        } else {
            1
        }
    }
}

impl TrainExperiment {
    /// The built-in `experiments/cifar10.toml`.
    pub fn cifar10() -> crate::Result<Self> {
        parse(CIFAR10, "experiments/cifar10.toml")
    }
}

impl Experiment for TrainExperiment {
    fn validate(&self) -> crate::Result<()> {
        at_least_one("data.size", self.data.size)?;
        self.features.validate()?;
        self.network.validate()
    }
}
