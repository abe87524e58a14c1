//! `--checkpoint-every N` and `--resume` of the training runs (`train`, `poc`, `office`).
//!
//! Each network a command trains has its own model folder, and its checkpoint is
//! `checkpoint.safetensors` there (format: [`crate::training::checkpoint`]), tied to the run by an
//! identity (network name, seed, resolved training config, number, size and checksum of the
//! training examples, class names). `--resume` reruns the same command: networks whose
//! checkpoint holds every stage are rebuilt without training, the one in progress continues
//! where its checkpoint stopped, networks without a checkpoint train from the start; the
//! results are byte-identical to an uninterrupted run's (timings aside). A checkpoint of
//! another run is refused with the first differing field. Once a command has written all its
//! results, it deletes its checkpoints.
//!
//! When a loss becomes non-finite, the last finite parameters are written to
//! `nonfinite.safetensors` in the model folder (same format, `kind` "non_finite"), and the
//! error says so. A network trained without a model folder ([`NetworkCheckpoints::none`]:
//! `rooms`, the Python package) writes nothing at all, not even those.

use crate::data::model_io::fnv1a64_iter;
use crate::data::Dataset;
use crate::error::Error;
use crate::training::checkpoint::{self, CheckpointKind, TrainResume, TrainSnapshot};
use crate::training::train::{CheckpointSink, TrainConfig};
use anyhow::{bail, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// The checkpoint file in a model folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// The last finite parameters of a diverged run, in a model folder.
pub const NON_FINITE_FILE: &str = "nonfinite.safetensors";
/// Checkpoints of a run: how often to write them, whether to resume from them.
#[derive(Debug, Clone, Default)]
pub struct CheckpointOptions {
    /// Save the training state every N optimizer iterations (Adam: epochs) and at the end of
    /// each stage (`--checkpoint-every`).
    pub checkpoint_every: Option<usize>,
    /// Continue an interrupted run of the same experiment from its checkpoints (`--resume`).
    pub resume: bool,
    /// Testing: stop the run with [`Error::Interrupted`] right after writing this many
    /// checkpoints, as if it had been killed there (nothing else is written).
    pub stop_after_checkpoints: Option<usize>,
    /// Checkpoints written so far by this run (for `stop_after_checkpoints`).
    written: Arc<AtomicUsize>,
}

impl CheckpointOptions {
    /// No checkpoints (`reproduce`).
    pub fn off() -> Self {
        Self::default()
    }

    /// Checkpoints every `checkpoint_every` iterations (if given), resuming from earlier ones
    /// when `resume`; `stop_after_checkpoints` as the field says.
    pub fn new(
        checkpoint_every: Option<usize>,
        resume: bool,
        stop_after_checkpoints: Option<usize>,
    ) -> Self {
        Self {
            checkpoint_every,
            resume,
            stop_after_checkpoints,
            written: Arc::default(),
        }
    }

    /// Checks the options; `dirs` are the command's model folders (for `--resume`).
    pub fn check(&self, dirs: &[PathBuf]) -> Result<()> {
        if self.checkpoint_every == Some(0) {
            bail!("--checkpoint-every must be at least 1");
        }
        if self.resume && !dirs.iter().any(|d| d.join(CHECKPOINT_FILE).exists()) {
            let names: Vec<String> = dirs
                .iter()
                .map(|d| d.join(CHECKPOINT_FILE).display().to_string())
                .collect();
            bail!(
                "--resume: no checkpoint to resume from ({} absent)",
                names.join(", ")
            );
        }
        Ok(())
    }

    /// Whether checkpoints are written or read at all.
    fn active(&self) -> bool {
        self.checkpoint_every.is_some() || self.resume
    }

    /// Deletes the checkpoints of a command that finished.
    pub fn finish(&self, dirs: &[PathBuf]) -> Result<()> {
        if !self.active() {
            return Ok(());
        }
        for d in dirs {
            let p = d.join(CHECKPOINT_FILE);
            if p.exists() {
                std::fs::remove_file(&p)
                    .map_err(|e| anyhow::anyhow!("{}: cannot remove: {e}", p.display()))?;
            }
        }
        Ok(())
    }
}

/// The checkpoints of one network of a command.
pub struct NetworkCheckpoints<'a> {
    pub args: &'a CheckpointOptions,
    /// The network's model folder; `None`: no folder, no file is ever written or read.
    pub dir: Option<PathBuf>,
    /// Its name in the command ("model", "shapes", "patterns", "office", "detector").
    pub network: String,
}

/// The options of a network without checkpoints.
static OFF: std::sync::OnceLock<CheckpointOptions> = std::sync::OnceLock::new();

impl NetworkCheckpoints<'static> {
    /// A network trained without a model folder: no checkpoint, no resuming, and no
    /// `nonfinite.safetensors` after a non-finite loss (the error alone says it).
    pub fn none(network: &str) -> Self {
        Self {
            args: OFF.get_or_init(CheckpointOptions::off),
            dir: None,
            network: network.to_string(),
        }
    }
}

impl NetworkCheckpoints<'_> {
    /// Refuses options that would write checkpoints without a model folder.
    pub fn check(&self) -> Result<()> {
        if self.dir.is_none() && self.args.active() {
            bail!(
                "{}: checkpoints need a model folder (this network has none)",
                self.network
            );
        }
        Ok(())
    }

    /// What ties a checkpoint to this training run.
    pub fn identity(&self, data: &Dataset<f32>, cfg: &TrainConfig, seed: u64) -> Value {
        // Hashed value by value: a byte copy of the inputs would add their size to the peak.
        let inputs = fnv1a64_iter(data.inputs.iter().map(|v| v.to_le_bytes()));
        let labels = fnv1a64_iter(data.labels.iter().map(|l| l.to_le_bytes()));
        json!({
            "network": self.network,
            "seed": seed,
            "config": cfg,
            "data": {
                "examples": data.len(),
                "features": data.n_features(),
                "classes": data.class_names,
                "inputs_checksum": format!("{inputs:016x}"),
                "labels_checksum": format!("{labels:016x}"),
            },
        })
    }

    /// The checkpoint to continue from, when resuming and this network has one.
    pub fn resume_point(&self, identity: &Value) -> Result<Option<TrainResume<f32>>> {
        let Some(path) = self.dir.as_ref().map(|d| d.join(CHECKPOINT_FILE)) else {
            return Ok(None);
        };
        if !self.args.resume || !path.exists() {
            return Ok(None);
        }
        let c = checkpoint::read::<f32>(&path)?;
        if c.kind != CheckpointKind::Resumable {
            bail!("{}: not a resumable checkpoint", path.display());
        }
        if let Some(d) = checkpoint::first_difference(&c.identity, identity) {
            bail!(
                "{}: written by a different run: {d} (rerun without --resume to start afresh)",
                path.display()
            );
        }
        Ok(Some(c.state))
    }

    /// The sink that writes this network's checkpoint files.
    pub fn sink(&self, identity: Value) -> DiskSink {
        DiskSink {
            dir: self.dir.clone(),
            identity,
            settings: json!({ "checkpoint_every": self.args.checkpoint_every }),
            stop_after: self.args.stop_after_checkpoints,
            written: self.args.written.clone(),
            non_finite_saved: None,
        }
    }
}

/// Writes checkpoints into a model folder (none: writes nothing).
pub struct DiskSink {
    dir: Option<PathBuf>,
    identity: Value,
    settings: Value,
    stop_after: Option<usize>,
    written: Arc<AtomicUsize>,
    /// Where the last finite parameters went, after a non-finite loss.
    pub non_finite_saved: Option<PathBuf>,
}

impl DiskSink {
    fn write(
        &self,
        name: &str,
        kind: CheckpointKind,
        s: &TrainSnapshot<'_, f32>,
    ) -> crate::Result<Option<PathBuf>> {
        let Some(dir) = &self.dir else {
            return Ok(None);
        };
        let path = dir.join(name);
        checkpoint::write(&path, kind, &self.identity, &self.settings, s)?;
        Ok(Some(path))
    }

    /// Adds where the last finite parameters were saved to a non-finite error.
    pub fn explain(&self, e: Error) -> anyhow::Error {
        match (&e, &self.non_finite_saved) {
            (Error::NonFinite { .. }, Some(p)) => {
                anyhow::anyhow!(
                    "{e}; the last finite parameters are saved in {}",
                    p.display()
                )
            }
            _ => e.into(),
        }
    }
}

impl CheckpointSink<f32> for DiskSink {
    fn save(&mut self, s: &TrainSnapshot<'_, f32>) -> crate::Result<()> {
        let Some(path) = self.write(CHECKPOINT_FILE, CheckpointKind::Resumable, s)? else {
            return Ok(());
        };
        let written = self.written.fetch_add(1, Ordering::SeqCst) + 1;
        if self.stop_after == Some(written) {
            return Err(Error::Interrupted(format!(
                "stopped after {written} checkpoints (--stop-after-checkpoints); resume from {}",
                path.display()
            )));
        }
        Ok(())
    }

    fn non_finite(&mut self, s: &TrainSnapshot<'_, f32>) -> crate::Result<()> {
        self.non_finite_saved = self.write(NON_FINITE_FILE, CheckpointKind::NonFinite, s)?;
        Ok(())
    }
}

/// The model folders of a run's networks, for [`CheckpointOptions::check`] and `finish`.
pub fn dirs(out: &Path, names: &[&str]) -> Vec<PathBuf> {
    names.iter().map(|n| out.join(n)).collect()
}
