//! `bidirnet eval`: a saved model on labelled data — confusion matrix, per-class table, JSON.

use super::Resources;
use anyhow::{bail, Result};
use bidirnet::data::model_io::Model;
use bidirnet::data::Dataset;
use bidirnet::eval::metrics::{ConfusionMatrix, EvalReport};
use bidirnet::experiments::{load_dataset_split, Split};
use bidirnet::io::write_json;
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Model directory written by `bidirnet train`.
    #[arg(long)]
    model: PathBuf,
    /// Labelled data: an image folder or an IDX images file.
    #[arg(long)]
    data: PathBuf,
    /// IDX labels file for --data.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Write the evaluation as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also draw the confusion matrix as a PNG here.
    #[arg(long)]
    png: Option<PathBuf>,
    #[command(flatten)]
    resources: Resources,
}

/// Re-labels `data` with the model's class indices (matching class names).
pub fn align_classes(data: &mut Dataset<f32>, model_classes: &[String], path: &Path) -> Result<()> {
    let mut map = Vec::with_capacity(data.class_names.len());
    for name in &data.class_names {
        match model_classes.iter().position(|c| c == name) {
            Some(i) => map.push(i),
            None => bail!(
                "{}: class '{name}' is not one of the model's classes {model_classes:?}",
                path.display()
            ),
        }
    }
    data.labels.iter_mut().for_each(|y| *y = map[*y]);
    data.class_names = model_classes.to_vec();
    Ok(())
}

/// Loads data prepared as the model expects (same image size), checking the input size.
pub fn load_for_model(
    model: &Model<f32>,
    path: &Path,
    labels: Option<&PathBuf>,
) -> Result<Dataset<f32>> {
    let size = model.preprocessing.image_height.unwrap_or(50);
    let channels = model.preprocessing.channels();
    // A CIFAR-10 batch folder is evaluated on its test batch.
    let mut data = load_dataset_split(
        path,
        labels.map(|p| p.as_path()),
        size,
        channels,
        Split::Test,
    )?;
    let expected = model.raw_input_len();
    if data.n_features() != expected {
        bail!(
            "{}: inputs have {} values but the model expects {expected}",
            path.display(),
            data.n_features()
        );
    }
    align_classes(&mut data, &model.class_names, path)?;
    Ok(data)
}

pub fn run(a: EvalArgs) -> Result<()> {
    a.resources.apply()?;
    let outputs: Vec<(&str, &Path)> = [("--json", &a.json), ("--png", &a.png)]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
        .collect();
    bidirnet::io::distinct_outputs(&outputs)?;
    for p in a.json.iter().chain(&a.png) {
        bidirnet::io::prepare_out_file(p, &[&a.model, &a.data])?;
    }
    let model = Model::<f32>::load(&a.model)?;
    // A model on borrowed features: are they still those at the recorded path?
    if let Some(line) = bidirnet::training::self_taught::check_recorded(&model.training) {
        eprintln!("{line}");
    }
    let data = load_for_model(&model, &a.data, a.labels.as_ref())?;
    let pred = model
        .network
        .predict(model.inputs(data.inputs.view()).view());
    let cm = ConfusionMatrix::from_predictions(model.class_names.clone(), &data.labels, &pred)?;
    // The table opens with the accuracy and the number of examples.
    print!("{}", cm.to_markdown());
    if let Some(p) = &a.json {
        write_json(p, &EvalReport::from(&cm))?;
    }
    if let Some(p) = &a.png {
        bidirnet::figures::confusion_png(&cm, "evaluation", p)?;
    }
    Ok(())
}
