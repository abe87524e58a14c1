//! `bidirnet eval`: a saved model scored on labelled data read as the model reads its inputs
//! (its image size, channels and features): the confusion matrix and the thesis' Appendix A
//! rates ([`crate::eval::metrics`]), as JSON and as a figure.

use super::{load_dataset_split, Observer, Split};
use crate::data::model_io::Model;
use crate::data::Dataset;
use crate::eval::metrics::{ConfusionMatrix, EvalReport};
use crate::io::write_json;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// What `bidirnet eval` reads and writes.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The model directory.
    pub model: PathBuf,
    /// Labelled data: an image folder, an IDX images file (with `labels`), CIFAR-10 batches.
    pub data: PathBuf,
    pub labels: Option<PathBuf>,
    /// The evaluation as JSON.
    pub json: Option<PathBuf>,
    /// The confusion matrix as a PNG.
    pub png: Option<PathBuf>,
}

/// Scores the model on the data, writes the JSON and the figure asked for, and returns the
/// confusion matrix; for a model on borrowed features, says whether they are still those at
/// the recorded path.
pub fn run(e: &Evaluation, obs: &mut dyn Observer) -> Result<ConfusionMatrix> {
    let outputs: Vec<(&str, &Path)> = [("--json", &e.json), ("--png", &e.png)]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
        .collect();
    crate::io::distinct_outputs(&outputs)?;
    for p in e.json.iter().chain(&e.png) {
        crate::io::prepare_out_file(p, &[&e.model, &e.data])?;
    }
    let model = Model::<f32>::load(&e.model)?;
    if let Some(line) = crate::training::self_taught::check_recorded(&model.training) {
        obs.warning(&line);
    }
    let data = load_for_model(&model, &e.data, e.labels.as_ref())?;
    let pred = model
        .network
        .predict(model.inputs(data.inputs.view()).view());
    let cm = ConfusionMatrix::from_predictions(model.class_names.clone(), &data.labels, &pred)?;
    if let Some(p) = &e.json {
        write_json(p, &EvalReport::from(&cm))?;
    }
    if let Some(p) = &e.png {
        crate::figures::confusion_png(&cm, "evaluation", p)?;
    }
    Ok(cm)
}

/// Re-labels `data` with the model's class indices (matching class names).
fn align_classes(data: &mut Dataset<f32>, model_classes: &[String], path: &Path) -> Result<()> {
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
fn load_for_model(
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
