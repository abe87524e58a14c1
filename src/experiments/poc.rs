//! The thesis' proof of concept (section 4.1, Figures 5–11; `bidirnet poc`), driven by a
//! declarative config of `experiments/`: synthetic shapes and patterns, one stacked network
//! for each, and the bidirectional network fusing them in both directions.

use super::checkpoints::{dirs, NetworkCheckpoints};
use super::trained::{save_trained, train_and_evaluate, Trained};
use super::{figures, Observer, RunOptions};
use crate::data::Dataset;
use crate::eval::metrics::{ConfusionMatrix, EvalReport};
use crate::figures::confusion_png;
use crate::fusion::bam::Association;
use crate::io::write_json;
use anyhow::{bail, Result};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

mod config;
pub use config::{FusionConfig, PocExperiment, QuickOverrides};

/// The accuracies of one run, as written to `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PocSummary {
    pub experiment: String,
    pub reproduces: String,
    pub seed: u64,
    pub quick: bool,
    pub hidden_sizes: Vec<usize>,
    /// Noise of the training and of the test images (Figures 5–8).
    pub train_noise: synth::NoiseConfig,
    pub test_noise: synth::NoiseConfig,
    pub test_pairs: usize,
    /// Shape network alone (after fine-tuning).
    pub shapes_accuracy: f64,
    /// Pattern network alone (after fine-tuning).
    pub patterns_accuracy: f64,
    pub shapes_accuracy_before_finetune: f64,
    pub patterns_accuracy_before_finetune: f64,
    /// Shape class from shape scores fused with pattern evidence through M.
    pub fused_shapes_accuracy: f64,
    /// Pattern class from pattern scores fused with shape evidence through Mᵀ.
    pub fused_patterns_accuracy: f64,
    /// Each fused direction beats both single networks (the strict reading of the thesis).
    pub fused_beats_both: bool,
    /// Each fused direction beats the network it starts from (fused → shape > shape net,
    /// fused → pattern > pattern net).
    pub each_direction_improves: bool,
    pub seconds: f64,
}

/// Rows of pixels and labels as a data set.
fn to_dataset(samples: &[synth::Sample], size: u32) -> Dataset<f32> {
    let d = (size * size) as usize;
    let mut inputs = Array2::zeros((samples.len(), d));
    for (mut row, s) in inputs.rows_mut().into_iter().zip(samples) {
        row.assign(&ndarray::ArrayView1::from(&s.pixels_f32()[..]));
    }
    Dataset {
        inputs,
        labels: samples.iter().map(|s| s.label).collect(),
        class_names: synth::Shape::ALL
            .iter()
            .map(|s| s.name().to_string())
            .collect(),
        image_size: Some((size as usize, size as usize)),
    }
}

fn write_confusion(out: &Path, name: &str, title: &str, cm: &ConfusionMatrix) -> Result<()> {
    write_json(
        &out.join(format!("confusion_{name}.json")),
        &EvalReport::from(cm),
    )?;
    confusion_png(cm, title, &out.join(format!("confusion_{name}.png")))?;
    Ok(())
}

/// The model folders of `poc`, one per network.
const NETWORKS: [&str; 2] = ["shapes_model", "patterns_model"];

/// Runs one proof-of-concept experiment into `opts.out` and returns its summary (also written
/// as `summary.json`); the checkpoints (each network's in its model folder) are deleted once
/// every result is written.
/// The results are written aside and swapped in whole ([`super::staged_results`]).
pub fn run(exp: &PocExperiment, opts: &RunOptions, obs: &mut dyn Observer) -> Result<PocSummary> {
    let model_dirs = dirs(&opts.out, &NETWORKS);
    opts.checkpoints.check(&model_dirs)?;
    super::check_run_mode(&opts.out, opts.quick)?;
    let summary = super::staged_results(&opts.out, |dest| {
        run_into(exp, opts, dest, &model_dirs, obs)
    })?;
    opts.checkpoints.finish(&model_dirs)?;
    Ok(summary)
}

/// [`run`] into the staged folder `out`; the checkpoints in `model_dirs` (of `opts.out`).
fn run_into(
    exp: &PocExperiment,
    opts: &RunOptions,
    out: &Path,
    model_dirs: &[std::path::PathBuf],
    obs: &mut dyn Observer,
) -> Result<PocSummary> {
    let (seed, quick, checkpoints) = (opts.seed, opts.quick, &opts.checkpoints);
    let start = Instant::now();
    let ck = |i: usize, network: &str| NetworkCheckpoints {
        args: checkpoints,
        dir: Some(model_dirs[i].clone()),
        network: network.into(),
    };
    super::write_resolved_config(out, opts, exp)?;

    // Seeds of the three random parts, drawn in a fixed order from the run's seed.
    let mut master = ChaCha8Rng::seed_from_u64(seed);
    let (data_seed, shapes_seed, patterns_seed): (u64, u64, u64) =
        (master.random(), master.random(), master.random());
    let data = synth::generate_poc(&exp.data, &mut ChaCha8Rng::seed_from_u64(data_seed))?;
    let size = exp.data.size;
    let (shapes_train, shapes_test) = (
        to_dataset(&data.shapes_train, size),
        to_dataset(&data.shapes_test, size),
    );
    let (patterns_train, patterns_test) = (
        to_dataset(&data.patterns_train, size),
        to_dataset(&data.patterns_test, size),
    );
    if shapes_test.labels != patterns_test.labels || shapes_train.labels != patterns_train.labels {
        bail!("internal: shape and pattern samples are not paired by class");
    }

    obs.network("shapes:");
    obs.note(&format!(
        "{}: {} ({}seed {seed})",
        exp.name,
        exp.reproduces,
        if quick { "quick, " } else { "" }
    ));
    let shapes = train_and_evaluate(
        &shapes_train,
        Some(&shapes_test),
        &exp.network,
        shapes_seed,
        obs,
        &ck(0, "shapes"),
    )?;
    obs.network("patterns:");
    let patterns = train_and_evaluate(
        &patterns_train,
        Some(&patterns_test),
        &exp.network,
        patterns_seed,
        obs,
        &ck(1, "patterns"),
    )?;
    save_trained(&shapes, &out.join(NETWORKS[0]), "shapes")?;
    save_trained(&patterns, &out.join(NETWORKS[1]), "patterns")?;
    let fig = out.join("figures");
    for (name, t, train, test) in [
        ("shapes", &shapes, &shapes_train, &shapes_test),
        ("patterns", &patterns, &patterns_train, &patterns_test),
    ] {
        figures::samples(train, 4, &fig.join(format!("samples_{name}_train.png")))?;
        figures::samples(test, 4, &fig.join(format!("samples_{name}_test.png")))?;
        figures::reconstructions(
            &t.model,
            test,
            &fig.join(format!("reconstructions_{name}.png")),
        )?;
        let title = format!("{name}: loss per iteration");
        figures::training_curves(
            &t.report.stages,
            &title,
            &fig.join(format!("training_curves_{name}.png")),
        )?;
        figures::weights(
            &t.model,
            1,
            100,
            &fig.join(format!("weights_{name}_layer1.png")),
        )?;
    }

    // The bidirectional network: M from the paired training labels, fusion on paired test samples.
    let classes = shapes_train.class_names.clone();
    let assoc = Association::from_pairs(
        &shapes_train.labels,
        &patterns_train.labels,
        classes.len(),
        classes.len(),
    )?;
    write_json(&out.join("association.json"), &assoc)?;
    let ps = shapes
        .model
        .network
        .predict_proba(shapes_test.inputs.view())
        .mapv(|v| v as f64);
    let pp = patterns
        .model
        .network
        .predict_proba(patterns_test.inputs.view())
        .mapv(|v| v as f64);
    let fused_shapes = assoc.fuse_batch(ps.view(), pp.view(), exp.fusion.top_k)?;
    let fused_patterns = assoc
        .transposed()
        .fuse_batch(pp.view(), ps.view(), exp.fusion.top_k)?;

    let truth = &shapes_test.labels;
    let argmax = |p: &Array2<f64>| crate::network::stack::argmax_rows(p.view());
    let predictions = [
        ("shapes", "shape network", argmax(&ps)),
        ("patterns", "pattern network", argmax(&pp)),
        ("fused_shapes", "bidirectional: shapes", fused_shapes),
        ("fused_patterns", "bidirectional: patterns", fused_patterns),
    ];
    let mut acc = Vec::new();
    for (name, title, pred) in &predictions {
        let cm = ConfusionMatrix::from_predictions(classes.clone(), truth, pred)?;
        write_confusion(out, name, title, &cm)?;
        acc.push(cm.accuracy());
    }
    let before = |t: &Trained| {
        t.report
            .before_finetune
            .as_ref()
            .map_or(f64::NAN, |e| e.accuracy)
    };
    let summary = PocSummary {
        experiment: exp.name.clone(),
        reproduces: exp.reproduces.clone(),
        seed,
        quick,
        hidden_sizes: exp.network.hidden_sizes.clone(),
        train_noise: exp.data.train_noise,
        test_noise: exp.data.test_noise,
        test_pairs: truth.len(),
        shapes_accuracy: acc[0],
        patterns_accuracy: acc[1],
        shapes_accuracy_before_finetune: before(&shapes),
        patterns_accuracy_before_finetune: before(&patterns),
        fused_shapes_accuracy: acc[2],
        fused_patterns_accuracy: acc[3],
        fused_beats_both: acc[2] > acc[0].max(acc[1]) && acc[3] > acc[0].max(acc[1]),
        each_direction_improves: acc[2] > acc[0] && acc[3] > acc[1],
        seconds: start.elapsed().as_secs_f64(),
    };
    write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}
