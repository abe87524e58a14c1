//! Layer 10, experiments: the thesis' experiments, each run from a validated config, with
//! progress through an [`Observer`] and a typed report that the run also writes to its output
//! folder. The CLI and any other front end (tests, notebooks, Python) call these functions.
//!
//! - [`config`]: the experiment files of `experiments/`, parsed and validated;
//! - [`checkpoints`]: `--checkpoint-every` / `--resume` of every training run, on disk;
//! - [`trained`]: train-and-evaluate one stacked network and save it as a model directory;
//! - [`figures`]: the figures every run writes (samples, features, reconstructions, curves);
//! - [`poc`]: the proof of concept (section 4.1, Figures 5–11, Tests 1 and 2);
//! - [`office`]: the office-object classifier and its Table 1 (section 4.2);
//! - [`detector`]: the localizer's detector data (blocks, background, hard examples);
//! - [`localizer`]: the localizer over scenes with ground truth, timed (Figure 14);
//! - [`annotated`]: the localizer on annotated photos (COCO, YOLO, VOC): search rate, AP@0.5;
//! - [`rooms`]: places helped by objects on the IKEA room photos (Table 2, chapter 5);
//! - [`reproduce`]: every experiment on the built-in data, and `REPORT.md`;
//! - [`bench`]: the thesis' workloads timed (`bidirnet bench`, `BENCHMARKS.md`).
//!
//! Errors of this layer are [`anyhow::Error`]s whose chain names the file and the problem;
//! the root cause is a [`crate::Error`] where the library raised it.

pub mod annotated;
pub mod bench;
pub mod checkpoints;
pub mod config;
pub mod detector;
pub mod evaluate;
pub mod figures;
pub mod front_end;
pub mod localizer;
pub mod office;
pub mod poc;
pub mod real_detector;
pub mod reproduce;
pub mod rooms;
pub mod search;
pub mod self_taught;
pub mod trained;

pub use crate::data::cifar::Split;
use crate::data::{load_idx, load_image_folder_channels, Dataset};
use crate::io::write_atomic;
use crate::training::train::TrainObserver;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// What a run reports while it works: the training stages (through [`TrainObserver`]), the
/// network they belong to, and one-line notes. Every method has a default that ignores it.
pub trait Observer: TrainObserver {
    /// The stages that follow belong to `network` (a label such as "shapes:"; "" for none).
    fn network(&mut self, _network: &str) {}
    /// A one-line message for the user.
    fn note(&mut self, _text: &str) {}
    /// A one-line warning about the run's inputs (a front end shows it even when quiet).
    fn warning(&mut self, text: &str) {
        self.note(text);
    }
}

/// An observer that ignores everything.
pub struct Quiet;
impl TrainObserver for Quiet {}
impl Observer for Quiet {}

/// What every experiment run takes besides its config.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Seed of every random draw of the run.
    pub seed: u64,
    /// Whether the config is a `[quick]` variant (recorded in the reports).
    pub quick: bool,
    /// The output folder.
    pub out: PathBuf,
    /// Checkpoints and resuming.
    pub checkpoints: checkpoints::CheckpointOptions,
}

impl RunOptions {
    /// A run with `seed` into `out`, not quick, without checkpoints.
    pub fn new(seed: u64, out: impl Into<PathBuf>) -> Self {
        Self {
            seed,
            quick: false,
            out: out.into(),
            checkpoints: checkpoints::CheckpointOptions::default(),
        }
    }
}

/// Reads, parses and validates the experiment config `path`, or takes the built-in one.
pub fn config_or<T: config::Experiment>(
    path: Option<&Path>,
    builtin: impl FnOnce() -> crate::Result<T>,
) -> Result<T> {
    match path {
        Some(p) => Ok(config::read(p)?),
        None => Ok(builtin()?),
    }
}

/// The first line of `config.resolved.toml`: the mode of the run that wrote the folder.
fn mode_line(quick: bool) -> &'static str {
    if quick {
        "# bidirnet run: quick"
    } else {
        "# bidirnet run: full"
    }
}

fn mode_name(quick: bool) -> &'static str {
    if quick {
        "quick"
    } else {
        "full"
    }
}

/// The mode (quick: true) recorded in the results folder `out`, and the file that says so:
/// the first line of `config.resolved.toml`, else the `quick` field of `report.json` or
/// `summary.json` (the reports of earlier versions).
fn recorded_mode(out: &Path) -> Option<(bool, PathBuf)> {
    let config = out.join("config.resolved.toml");
    if let Ok(text) = crate::io::read_text(&config) {
        let first = text.lines().next().unwrap_or("");
        for quick in [true, false] {
            if first == mode_line(quick) {
                return Some((quick, config));
            }
        }
    }
    ["report.json", "summary.json"]
        .into_iter()
        .find_map(|name| {
            let path = out.join(name);
            let text = crate::io::read_text(&path).ok()?;
            let json: serde_json::Value = serde_json::from_str(&text).ok()?;
            Some((json.get("quick")?.as_bool()?, path))
        })
}

/// Refuses a run (quick when `quick`) into a results folder `out` that holds the results of
/// the other mode, before any work: its files would mix a smoke test with a result.
pub fn check_run_mode(out: &Path, quick: bool) -> Result<()> {
    match recorded_mode(out) {
        Some((recorded, file)) if recorded != quick => bail!(
            "{}: holds the results of a {} run ({}); a {} run would mix with them: \
             give another --out or delete the folder",
            out.display(),
            mode_name(recorded),
            file.display(),
            mode_name(quick)
        ),
        _ => Ok(()),
    }
}

/// Writes a run's resolved config into `dest`, the staged results folder of `opts.out`
/// (`config.resolved.toml`, its first line the run's mode), the first thing every experiment
/// writes; `opts.out` must not hold the results of the other mode ([`check_run_mode`]).
pub fn write_resolved_config(
    dest: &Path,
    opts: &RunOptions,
    exp: &impl serde::Serialize,
) -> Result<()> {
    check_run_mode(&opts.out, opts.quick)?;
    let out = dest;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let resolved = toml::to_string_pretty(exp).context("cannot serialize the resolved config")?;
    let text = format!("{}\n{resolved}", mode_line(opts.quick));
    write_atomic(&out.join("config.resolved.toml"), text.as_bytes())?;
    Ok(())
}

/// Runs `body` on a results folder written aside and swapped in whole
/// ([`crate::io::StagedFolder`]): `body` writes every result under the path it is given, and
/// the folder `out` becomes that folder only once `body` succeeded; a run that fails or is
/// killed half-way leaves `out` as it was. The checkpoints of its model folders
/// (`--checkpoint-every`) are the exception: they are written into `out` itself, where
/// `--resume` finds them after a failure, and left out of the new folder.
pub fn staged_results<T>(out: &Path, body: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let staged = crate::io::StagedFolder::begin(out, &[checkpoints::CHECKPOINT_FILE])?;
    let value = body(staged.path()).map_err(|e| staged.rename_error(e))?;
    staged.commit()?;
    Ok(value)
}

/// Refuses a training set whose examples fall in fewer than two classes (nothing to tell
/// apart), and warns once, through `obs`, of the classes with fewer than two examples;
/// `origin` names the data in both.
pub fn check_training_classes(
    train: &Dataset<f32>,
    origin: &str,
    obs: &mut dyn Observer,
) -> Result<()> {
    let counts = train.class_counts();
    let present: Vec<&String> = train
        .class_names
        .iter()
        .zip(&counts)
        .filter(|(_, &n)| n > 0)
        .map(|(c, _)| c)
        .collect();
    if present.len() < 2 {
        bail!(
            "{origin}: the training examples are all of one class ({}); a classifier needs \
             at least two classes with examples",
            present
                .first()
                .map_or("none".to_string(), |c| format!("{c:?}"))
        );
    }
    let few: Vec<String> = train
        .class_names
        .iter()
        .zip(&counts)
        .filter(|(_, &n)| n < 2)
        .map(|(c, n)| format!("{c:?} ({n})"))
        .collect();
    if !few.is_empty() {
        obs.warning(&format!(
            "warning: {origin}: classes with fewer than two training examples: {}",
            few.join(", ")
        ));
    }
    Ok(())
}

/// Loads a labelled data set: an image folder (one sub-folder per class; `channels` 1 reads
/// gray, 3 RGB), or IDX images with an IDX labels file (gray).
pub fn load_dataset(
    path: &Path,
    labels: Option<&Path>,
    size: usize,
    channels: usize,
) -> Result<Dataset<f32>> {
    load_dataset_split(path, labels, size, channels, Split::Train)
}

/// [`load_dataset`] for one half of a CIFAR-10 batch folder or archive (`.tar.gz`):
/// `data_batch_*` for [`Split::Train`] (`--data`), `test_batch` for [`Split::Test`]
/// (`--test`); an image folder, an IDX file or a single batch file is read whole either way.
pub fn load_dataset_split(
    path: &Path,
    labels: Option<&Path>,
    size: usize,
    channels: usize,
    split: Split,
) -> Result<Dataset<f32>> {
    if crate::data::cifar_archive::is_archive(path) {
        if labels.is_some() {
            bail!(
                "{}: --labels is for IDX files, not CIFAR-10 archives",
                path.display()
            );
        }
        let ds = crate::data::cifar_archive::load_archive(path, split, size, channels)?;
        return Ok(ds);
    }
    if crate::data::cifar::is_cifar(path) {
        if labels.is_some() {
            bail!(
                "{}: --labels is for IDX files, not CIFAR-10 batches",
                path.display()
            );
        }
        return Ok(crate::data::cifar::load_cifar(path, split, size, channels)?);
    }
    let ds = if path.is_dir() {
        if labels.is_some() {
            bail!(
                "{}: --labels is for IDX files, not image folders",
                path.display()
            );
        }
        load_image_folder_channels(path, None, size, channels)?
    } else {
        // A path that is not there is reported as such (by the IDX reader), not as an IDX
        // file read in colour.
        if channels != 1 && path.exists() {
            bail!(
                "{}: colour is for image folders; IDX images are gray",
                path.display()
            );
        }
        load_idx(path, labels)?
    };
    Ok(ds)
}

/// Fails unless two data sets have the same classes (in the same order) and input size.
pub fn check_compatible(train: &Dataset<f32>, test: &Dataset<f32>, test_path: &Path) -> Result<()> {
    if train.n_features() != test.n_features() {
        bail!(
            "{}: inputs have {} values, the training data {}",
            test_path.display(),
            test.n_features(),
            train.n_features()
        );
    }
    if train.class_names != test.class_names {
        bail!(
            "{}: classes {:?} differ from the training classes {:?}",
            test_path.display(),
            test.class_names,
            train.class_names
        );
    }
    Ok(())
}

/// An error chain on one line, as the CLI prints it and the Python package raises it:
/// causes joined by ": " (a cause its parent already prints shown once), and messages with
/// line breaks of their own (a TOML parse error) folded.
pub fn one_line(e: &anyhow::Error) -> String {
    let fold = |m: String| {
        m.lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut line = String::new();
    for cause in e.chain().map(|c| fold(c.to_string())) {
        if line.is_empty() {
            line = cause;
        } else if !line.ends_with(&cause) {
            line = format!("{line}: {cause}");
        }
    }
    line
}
