//! The thesis' 8-class office-object classifier (section 4.2; `bidirnet office`) and its
//! Table 1, on built-in procedural objects or on a folder of real photos, with (on the
//! built-in data) the randomized block localizer's detector and its timing.

use super::checkpoints::{dirs, NetworkCheckpoints};
use super::detector::{detector_dataset, mining_rounds, BlockSampling, LabelledScene};
use super::front_end::Prepared;
use super::localizer::{bench_scenes, object_box, write_bench, BenchReport};
use super::trained::{save_trained, train_and_evaluate_with};
use super::{check_compatible, figures, load_dataset, Observer, RunOptions};
use crate::data::{split_per_class, Dataset};
use crate::eval::metrics::EvalReport;
use crate::io::{write_atomic, write_json};
use crate::vision::scene::Scene;
use anyhow::{bail, Context, Result};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

mod config;
pub use config::{
    DetectorConfig, DetectorConv, DetectorFeatures, OfficeData, OfficeExperiment, OfficeQuick,
};

/// The thesis' overall test accuracies (section 4.2).
pub const THESIS_BEFORE: f64 = 0.715;
pub const THESIS_AFTER: f64 = 0.77;

/// One row of the thesis' Table 1.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Table1Row {
    pub class: String,
    /// 1-based, as in the thesis.
    pub label: usize,
    /// Training + test images of the class.
    pub images: usize,
    /// Per-class accuracy (= sensitivity) before fine-tuning.
    pub accuracy_before_finetune: f64,
    pub accuracy_after_finetune: f64,
    /// After fine-tuning, as in the thesis.
    pub specificity: f64,
    pub sensitivity: f64,
    pub tp: u64,
    pub tn: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub training_images: usize,
    pub testing_images: usize,
}

/// `table1.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Table1 {
    pub experiment: String,
    pub data: String,
    pub seed: u64,
    pub quick: bool,
    pub rows: Vec<Table1Row>,
    pub accuracy_before_finetune: f64,
    pub accuracy_after_finetune: f64,
    pub thesis_accuracy_before_finetune: f64,
    pub thesis_accuracy_after_finetune: f64,
    pub training_images: usize,
    pub testing_images: usize,
    /// The full evaluations, same objects as `bidirnet eval --json`.
    pub before_finetune: EvalReport,
    pub after_finetune: EvalReport,
    pub seconds: f64,
}

fn table1(
    train: &Dataset<f32>,
    test: &Dataset<f32>,
    before: &EvalReport,
    after: &EvalReport,
) -> Vec<Table1Row> {
    let (ntr, nte) = (train.class_counts(), test.class_counts());
    after
        .per_class
        .iter()
        .enumerate()
        .map(|(k, m)| Table1Row {
            class: m.class.clone(),
            label: k + 1,
            images: ntr[k] + nte[k],
            accuracy_before_finetune: before.per_class[k].sensitivity,
            accuracy_after_finetune: m.sensitivity,
            specificity: m.specificity,
            sensitivity: m.sensitivity,
            tp: m.tp,
            tn: m.tn,
            fp: m.fp,
            fn_: m.fn_,
            training_images: ntr[k],
            testing_images: nte[k],
        })
        .collect()
}

/// Table 1 as Markdown, with the thesis' overall figures beside ours.
pub fn table1_markdown(t: &Table1) -> String {
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    let mut s = String::from(
        "| Class | Label | Images | Accuracy before fine-tuning | Accuracy after fine-tuning | Specificity | Sensitivity | TP | TN | FP | FN | Training images | Testing images |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &t.rows {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.class,
            r.label,
            r.images,
            pct(r.accuracy_before_finetune),
            pct(r.accuracy_after_finetune),
            pct(r.specificity),
            pct(r.sensitivity),
            r.tp,
            r.tn,
            r.fp,
            r.fn_,
            r.training_images,
            r.testing_images
        );
    }
    s += &format!(
        "\nOverall test accuracy: {} before fine-tuning, {} after ({} training and {} test images; the thesis: {} and {} on 2018 and 200).\n",
        pct(t.accuracy_before_finetune),
        pct(t.accuracy_after_finetune),
        t.training_images,
        t.testing_images,
        pct(t.thesis_accuracy_before_finetune),
        pct(t.thesis_accuracy_after_finetune)
    );
    s
}

/// The built-in procedural objects as a data set.
fn builtin_data(cfg: &synth::OfficeConfig, seed: u64) -> Result<Dataset<f32>> {
    let samples = synth::generate_office(cfg, &mut ChaCha8Rng::seed_from_u64(seed))?;
    let side = cfg.size as usize;
    let mut inputs = Array2::zeros((samples.len(), side * side));
    for (mut row, s) in inputs.rows_mut().into_iter().zip(&samples) {
        row.assign(&ndarray::ArrayView1::from(&s.pixels_f32()[..]));
    }
    Ok(Dataset {
        inputs,
        labels: samples.iter().map(|s| s.label).collect(),
        class_names: synth::OfficeClass::ALL
            .iter()
            .map(|c| c.name().to_string())
            .collect(),
        image_size: Some((side, side)),
    })
}

/// Where `office` takes its images from.
pub struct OfficeInputs {
    pub data: Option<PathBuf>,
    pub test: Option<PathBuf>,
    pub classes: Vec<String>,
    pub size: usize,
    /// Train and time the localizer after the classifier (built-in data only).
    pub localizer: bool,
}

impl OfficeInputs {
    /// The built-in procedural objects at 50×50, with the localizer or without it.
    pub fn builtin(localizer: bool) -> Self {
        Self {
            data: None,
            test: None,
            classes: Vec::new(),
            size: 50,
            localizer,
        }
    }
}

/// What one office run produced.
pub struct OfficeSummary {
    pub table: Table1,
    /// The localizer timing (built-in data only).
    pub localizer: Option<BenchReport>,
    pub seconds: f64,
}

/// The model folders of `office`: the classifier's and the localizer's detector's.
const NETWORKS: [&str; 2] = ["model", "detector_model"];

/// Runs the office experiment into `opts.out`: Table 1, figures, and (on built-in data) the
/// localizer and its timing; the checkpoints are deleted once every result is written.
///
/// The results are written aside and swapped in whole ([`super::staged_results`]).
pub fn run(
    exp: &OfficeExperiment,
    a: &OfficeInputs,
    opts: &RunOptions,
    obs: &mut dyn Observer,
) -> Result<OfficeSummary> {
    if a.data.is_none() && exp.data.color {
        bail!("data.color = true (--color) needs --data: the built-in office objects are drawn in gray");
    }
    if a.data.is_none() && a.localizer {
        // Options after the config (--detector-features, --quick) may have changed it.
        exp.check_detector_memory("")?;
    }
    let model_dirs = dirs(&opts.out, &NETWORKS);
    opts.checkpoints.check(&model_dirs)?;
    super::check_run_mode(&opts.out, opts.quick)?;
    let summary = super::staged_results(&opts.out, |dest| {
        run_into(exp, a, opts, dest, &model_dirs, obs)
    })?;
    opts.checkpoints.finish(&model_dirs)?;
    Ok(summary)
}

/// [`run`] into the staged folder `out`; the checkpoints in `model_dirs` (of `opts.out`).
fn run_into(
    exp: &OfficeExperiment,
    a: &OfficeInputs,
    opts: &RunOptions,
    out: &Path,
    model_dirs: &[std::path::PathBuf],
    obs: &mut dyn Observer,
) -> Result<OfficeSummary> {
    let (seed, quick, checkpoints) = (opts.seed, opts.quick, &opts.checkpoints);
    let start = Instant::now();
    super::write_resolved_config(out, opts, exp)?;
    let mut master = ChaCha8Rng::seed_from_u64(seed);
    let (data_seed, split_seed, train_seed): (u64, u64, u64) =
        (master.random(), master.random(), master.random());
    let channels = exp.data.channels();
    let load = |p: &Path| -> Result<Dataset<f32>> {
        if a.classes.is_empty() {
            load_dataset(p, None, a.size, channels)
        } else {
            Ok(crate::data::load_image_folder_channels(
                p,
                Some(&a.classes),
                a.size,
                channels,
            )?)
        }
    };
    let (all, origin) = match &a.data {
        Some(p) => (load(p)?, p.display().to_string()),
        None => (
            builtin_data(&exp.data.generator, data_seed)?,
            "built-in procedural office objects (synth::office)".to_string(),
        ),
    };
    let (train, test) = match &a.test {
        Some(p) => {
            let t = load(p)?;
            check_compatible(&all, &t, p)?;
            (all, t)
        }
        None => {
            let split = split_per_class(
                &all,
                exp.test_per_class,
                &mut ChaCha8Rng::seed_from_u64(split_seed),
            )
            .with_context(|| format!("{origin}: cannot split"))?;
            drop(all); // the split holds copies: free the unsplit images for the rest of the run
            split
        }
    };
    super::check_training_classes(&train, &origin, obs)?;
    warn_if_few_training_images(&train, &test, obs);
    // The classifier trains on the mirror images too; Table 1 and the detector see the photos.
    let photos = train;
    let mirrored = exp
        .data
        .flips
        .then(|| photos.with_mirror_images())
        .transpose()?;
    let train = mirrored.as_ref().unwrap_or(&photos);
    figures::samples(&photos, 6, &out.join("figure12_samples.png"))?; // Figure 12
    obs.network("office:");
    obs.note(&format!(
        "{}: {} classes, {} training{} and {} test images from {origin}",
        exp.name,
        train.n_classes(),
        photos.len(),
        if mirrored.is_some() {
            " (and their mirror images)"
        } else {
            ""
        },
        test.len()
    ));
    let ck = NetworkCheckpoints {
        args: checkpoints,
        dir: Some(model_dirs[0].clone()),
        network: "office".into(),
    };
    let features = Prepared::load(&exp.features)?;
    let trained = train_and_evaluate_with(
        train,
        Some(&test),
        &exp.network,
        &features,
        train_seed,
        obs,
        &ck,
    )?;
    save_trained(&trained, &out.join(NETWORKS[0]), "office")?;
    let before = trained
        .report
        .before_finetune
        .clone()
        .expect("test data given");
    let after = trained
        .report
        .after_finetune
        .clone()
        .unwrap_or_else(|| before.clone());
    let table = Table1 {
        experiment: exp.name.clone(),
        data: origin,
        seed,
        quick,
        rows: table1(&photos, &test, &before, &after),
        accuracy_before_finetune: before.accuracy,
        accuracy_after_finetune: after.accuracy,
        thesis_accuracy_before_finetune: THESIS_BEFORE,
        thesis_accuracy_after_finetune: THESIS_AFTER,
        training_images: photos.len(),
        testing_images: test.len(),
        before_finetune: before,
        after_finetune: after,
        seconds: start.elapsed().as_secs_f64(),
    };
    write_json(&out.join("table1.json"), &table)?;
    write_atomic(&out.join("table1.md"), table1_markdown(&table).as_bytes())?;
    for name in [
        "confusion_before_finetune.png",
        "confusion_after_finetune.png",
    ] {
        let src = out.join("model").join(name);
        if src.exists() {
            write_atomic(
                &out.join(name),
                &std::fs::read(&src).with_context(|| format!("{}", src.display()))?,
            )?;
        } else {
            crate::io::remove_stale(&out.join(name))?;
        }
    }
    let fig = &out.join("figures");
    figures::training_curves(
        &trained.report.stages,
        "office: loss per iteration",
        &fig.join("training_curves_office.png"),
    )?;
    // A head on the features alone (hidden_sizes = []) has no auto-encoder to draw.
    let layer1 = fig.join("weights_office_layer1.png");
    if trained.model.network.autoencoders.is_empty() {
        crate::io::remove_stale(&layer1)?;
    } else {
        figures::weights(&trained.model, 1, 100, &layer1)?;
    }
    // A model draws one of the two; the other, from an earlier run, is removed.
    let (whitening, reconstructions) = (
        fig.join("whitening_office.png"),
        fig.join("reconstructions_office.png"),
    );
    match &trained.model.features {
        Some(f) => {
            figures::whitening(f, &test, 8, &whitening)?;
            crate::io::remove_stale(&reconstructions)?;
        }
        None => {
            figures::reconstructions(&trained.model, &test, &reconstructions)?;
            crate::io::remove_stale(&whitening)?;
        }
    }
    let localizer = if a.data.is_none() && a.localizer {
        let detector_seed: u64 = master.random();
        let ck = NetworkCheckpoints {
            args: checkpoints,
            dir: Some(model_dirs[1].clone()),
            network: "detector".into(),
        };
        Some(run_detector(exp, &photos, detector_seed, out, obs, &ck)?)
    } else {
        if a.localizer {
            obs.note("the localizer stage needs the built-in office classes; skipped for --data");
        }
        for stale in ["localizer.json", "localizer_histogram.png"] {
            crate::io::remove_stale(&out.join(stale))?;
        }
        None
    };
    Ok(OfficeSummary {
        table,
        localizer,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Warns once when a class keeps fewer training images than it gives to the test set (a
/// small photo folder under the default `--test-per-class 25`).
fn warn_if_few_training_images(train: &Dataset<f32>, test: &Dataset<f32>, obs: &mut dyn Observer) {
    let (tr, te) = (train.class_counts(), test.class_counts());
    let few: Vec<String> = train
        .class_names
        .iter()
        .zip(tr.iter().zip(&te))
        .filter(|(_, (n, t))| n < t)
        .map(|(c, (n, t))| format!("{c} ({n} training, {t} test)"))
        .collect();
    if !few.is_empty() {
        obs.warning(&format!(
            "warning: fewer training than test images for {}; lower --test-per-class or add images",
            few.join(", ")
        ));
    }
}

/// The blocks cut from each training scene.
fn sampling(cfg: &DetectorConfig) -> BlockSampling {
    BlockSampling {
        crops_per_object: cfg.crops_per_object,
        crop_jitter: cfg.crop_jitter,
        near_misses_per_object: cfg.near_misses_per_object,
        near_miss_offset: cfg.near_miss_offset,
        near_miss_scale: cfg.near_miss_scale,
        background_per_scene: cfg.background_per_scene,
        max_background_iou: cfg.max_background_iou,
    }
}

/// The boxes and classes of the objects of each scene.
fn labelled(scenes: &[synth::Scene]) -> Vec<LabelledScene<'_>> {
    scenes
        .iter()
        .map(|s| LabelledScene {
            image: Scene::Gray(&s.image),
            objects: s.objects.iter().map(|o| (object_box(o), o.label)).collect(),
            avoid: vec![],
        })
        .collect()
}

/// Trains the localizer's classifier, writes the test scenes and times the localizer on them.
fn run_detector(
    exp: &OfficeExperiment,
    objects: &Dataset<f32>,
    seed: u64,
    out: &Path,
    obs: &mut dyn Observer,
    ck: &NetworkCheckpoints,
) -> Result<BenchReport> {
    let resolved = exp.detector.resolved()?;
    let cfg = &resolved;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (scene_seed, test_seed, crop_seed, train_seed, bench_seed): (u64, u64, u64, u64, u64) = (
        rng.random(),
        rng.random(),
        rng.random(),
        rng.random(),
        rng.random(),
    );
    let train_scenes = synth::generate_scenes(
        &cfg.scenes,
        cfg.train_scenes,
        &mut ChaCha8Rng::seed_from_u64(scene_seed),
    )?;
    let (object_side, _) = objects.image_size.context("the office data are images")?;
    let side = cfg.input_side.unwrap_or(object_side);
    let mut data = detector_dataset(
        objects,
        cfg.object_images,
        &labelled(&train_scenes),
        &sampling(cfg),
        &cfg.localizer,
        side,
        1,
        &mut ChaCha8Rng::seed_from_u64(crop_seed),
    )?;
    // The scenes' pixels (1200 × 320 × 240 bytes) are needed again only to mine them.
    let train_scenes = cfg.mining.as_ref().map(|_| train_scenes);
    obs.note(&format!(
        "detector: {} training images (objects, scene crops, background)",
        data.len()
    ));
    obs.network("detector:");
    // The classifier's network settings, less fine-tuning through its features (the
    // detector's front end is its own).
    let mut network = crate::training::train::TrainConfig {
        finetune_features: false,
        finetune_filter_decay: 0.0,
        ..exp.network.clone()
    };
    if let Some(hidden) = &cfg.hidden_sizes {
        network.hidden_sizes = hidden.clone();
    }
    for o in network.stages_mut() {
        o.max_iterations = cfg.max_iterations;
    }
    network.finetune.max_iterations = cfg.finetune_iterations.unwrap_or(cfg.max_iterations);
    let mut features = crate::training::features::FeaturesConfig::default();
    if let Some(conv) = cfg.conv_front_end()? {
        network.decoder = conv.decoder;
        features = conv.features.clone();
    }
    let features = Prepared::load(&features)?;
    let mut trained =
        train_and_evaluate_with(&data, None, &network, &features, train_seed, obs, ck)?;
    if let (Some(m), Some(scenes)) = (&cfg.mining, &train_scenes) {
        let mut mine_rng = ChaCha8Rng::seed_from_u64(rng.random());
        let scenes = labelled(scenes);
        mining_rounds(
            &mut trained,
            &mut data,
            &scenes,
            &cfg.localizer,
            m,
            &network,
            &mut mine_rng,
            obs,
        )?;
    }
    save_trained(&trained, &out.join(NETWORKS[1]), "detector")?;
    let scenes_dir = out.join("scenes");
    let test_scenes = synth::generate_scenes(
        &cfg.scenes,
        cfg.test_scenes,
        &mut ChaCha8Rng::seed_from_u64(test_seed),
    )?;
    synth::write_scenes(&scenes_dir, &test_scenes)?;
    let annotated = out.join("localized");
    let report = bench_scenes(
        &trained.model,
        &scenes_dir,
        &cfg.localizer,
        bench_seed,
        Some(&annotated),
    )?;
    write_bench(
        &report,
        Some(&out.join("localizer.json")),
        Some(&out.join("localizer_histogram.png")),
    )?;
    Ok(report)
}
