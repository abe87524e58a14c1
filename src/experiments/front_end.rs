//! The front end: what turns an image into the network's input, resolved once for every
//! task that trains a network on images (`train`, `office`, `rooms`, `detector`, Python's
//! `StackedAutoencoderClassifier`).
//!
//! Three front ends, one `[features]` table ([`FeaturesConfig`]):
//! - dense: the pixels themselves (the thesis');
//! - conv: K filters learned here by a sparse auto-encoder on whitened p×p×c patches,
//!   f_k = σ(W_k·x̂ + b_k) (or the soft threshold max(0, W_k·x̂ − α)) at every position,
//!   pooled over a g×g grid and standardized (UFLDL's "convolution and pooling"; Coates, Lee
//!   & Ng, AISTATS 2011), with `experiments/conv.toml`'s settings ([`ConvExperiment`]);
//! - borrowed: the filters of a features directory (`bidirnet features --out`, self-taught
//!   learning, Raina et al., ICML 2007), only their standardization fitted on the task's
//!   images, pooled over the directory's grid or the task's (`pool_grid`).
//!
//! Over a conv or borrowed front end the filters can also be fine-tuned with the network,
//! through the pooling (`finetune_features`, [`crate::network::conv_finetune`]).
//!
//! [`FrontEnd`] is what a caller sets over an experiment's own front end (the CLI flattens its
//! `FrontEndArgs` into one, Python sends the same fields); [`FrontEnd::apply`] resolves it
//! into the experiment's `[features]` and `[network]`, reading only the description of a
//! borrowed directory (the header of its tensors file). [`Prepared::load`] then reads the
//! borrowed tensors once for the whole run: every network of the run (the office classifier,
//! each fold of the rooms) uses that one copy.

use crate::error::{Error, Result};
use crate::network::activation::Transfer;
use crate::training::features::{FeatureKind, FeaturesConfig};
use crate::training::self_taught::{BorrowedFeatures, PatchFeatures};
use crate::training::train::TrainConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `experiments/conv.toml`, built in.
const CONV: &str = include_str!("../../experiments/conv.toml");

/// `experiments/conv.toml`: the convolutional front end's defaults (`--features conv`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvExperiment {
    pub name: String,
    pub reproduces: String,
    /// The decoder of the network's auto-encoders on top of the features: the pooled
    /// features are standardized (unbounded), which a sigmoid decoder cannot reconstruct.
    pub decoder: Transfer,
    pub features: FeaturesConfig,
}

impl ConvExperiment {
    /// The built-in `experiments/conv.toml`.
    pub fn builtin() -> Result<Self> {
        super::config::parse(CONV, "experiments/conv.toml")
    }

    /// Puts these features in front of `network`, whose auto-encoders get [`Self::decoder`].
    pub fn apply(&self, network: &mut TrainConfig, features: &mut FeaturesConfig) {
        network.decoder = self.decoder;
        *features = self.features.clone();
    }
}

impl super::config::Experiment for ConvExperiment {
    fn validate(&self) -> Result<()> {
        if self.features.is_dense() {
            return Err(Error::InvalidParameter(
                "features.kind must be \"conv\" in a conv experiment".into(),
            ));
        }
        self.features.validate()
    }
}

/// What a caller sets over an experiment's front end; `None` leaves the experiment's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrontEnd {
    /// dense or conv (`--features`): a kind other than the experiment's replaces its
    /// `[features]` (by the defaults, or by `experiments/conv.toml`'s); the same kind keeps them.
    pub kind: Option<FeatureKind>,
    /// K, the number of filters learned (`--conv-features`).
    pub conv_features: Option<usize>,
    /// A features directory to borrow the filters from (`--features-from`).
    pub features_from: Option<PathBuf>,
    /// g of the borrowed features' pooling, instead of the directory's (`--pool-grid`).
    pub pool_grid: Option<usize>,
    /// Iterations of fine-tuning the filters with the network (`--finetune-features`).
    pub finetune_features: Option<usize>,
}

/// What [`FrontEnd::apply`] decided beyond the `[features]` table.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Applied {
    /// The channels the images must be read in: the borrowed features' (1 or 3); `None`: the
    /// experiment's own.
    pub channels: Option<usize>,
}

impl FrontEnd {
    /// Whether it changes nothing.
    pub fn is_empty(&self) -> bool {
        *self == FrontEnd::default()
    }

    /// Resolves these settings into an experiment's `features` and the decoder its network's
    /// auto-encoders get (`decoder`: `Some` when the front end decides it — conv.toml's for a
    /// conv front end put in place of a dense one —, `None` for a dense one: the network's).
    /// Order: the kind, K, the borrowed directory and its grid; fine-tuning is the network's
    /// ([`Self::apply_to_network`]).
    ///
    /// # Errors
    /// `--features dense` or `--conv-features` beside `--features-from` or beside the
    /// experiment's own `[features] from` (the directory decides the front end),
    /// `--pool-grid` without it, and an unreadable directory.
    pub fn apply(
        &self,
        features: &mut FeaturesConfig,
        decoder: &mut Option<Transfer>,
    ) -> Result<Applied> {
        let bad = |m: &str| Err(Error::InvalidParameter(m.into()));
        if self.features_from.is_some() {
            if self.kind == Some(FeatureKind::Dense) {
                return bad("--features dense: --features-from borrows convolutional features");
            }
            if self.conv_features.is_some() {
                return bad("--conv-features: the borrowed features of --features-from decide K");
            }
        } else if self.pool_grid.is_some() {
            return bad("--pool-grid goes with --features-from (the grid of borrowed features)");
        } else if let Some(dir) = &features.from {
            // The experiment borrows features already: a dense front end or another K would
            // silently drop them.
            let from = dir.display();
            if self.kind == Some(FeatureKind::Dense) {
                return Err(Error::InvalidParameter(format!(
                    "--features dense: the experiment's [features] borrows convolutional \
                     features (from = {from}); remove one of the two"
                )));
            }
            if self.conv_features.is_some() {
                return Err(Error::InvalidParameter(format!(
                    "--conv-features: the borrowed features of the experiment's [features] \
                     (from = {from}) decide K"
                )));
            }
        }
        match self.kind {
            Some(kind) if kind != features.kind => self.replace_kind(kind, features, decoder)?,
            _ => {}
        }
        if let Some(k) = self.conv_features {
            features.features = k;
        }
        let mut applied = Applied::default();
        if let Some(dir) = &self.features_from {
            if features.is_dense() {
                self.replace_kind(FeatureKind::Conv, features, decoder)?;
            }
            let (borrowed, channels) = borrowed_config(dir)?;
            *features = FeaturesConfig {
                pool_grid: self.pool_grid,
                ..borrowed
            };
            applied.channels = Some(channels);
        }
        Ok(applied)
    }

    /// [`Self::apply`] over a network and its `features`, then fine-tuning through the
    /// features (`finetune_features`: that many iterations of the network's fine-tuning
    /// optimizer, which then trains the filters too).
    pub fn apply_to_network(
        &self,
        network: &mut TrainConfig,
        features: &mut FeaturesConfig,
    ) -> Result<Applied> {
        let mut decoder = None;
        let applied = self.apply(features, &mut decoder)?;
        if let Some(d) = decoder {
            network.decoder = d;
        }
        self.finetune(network);
        Ok(applied)
    }

    /// `finetune_features` on `network`.
    pub fn finetune(&self, network: &mut TrainConfig) {
        if let Some(n) = self.finetune_features {
            network.finetune_features = true;
            network.finetune.max_iterations = n;
        }
    }

    /// `features` becomes the defaults of `kind`: the pixels, or conv.toml's features (whose
    /// decoder the network gets).
    fn replace_kind(
        &self,
        kind: FeatureKind,
        features: &mut FeaturesConfig,
        decoder: &mut Option<Transfer>,
    ) -> Result<()> {
        match kind {
            FeatureKind::Dense => {
                *features = FeaturesConfig::default();
                *decoder = None;
            }
            FeatureKind::Conv => {
                let conv = ConvExperiment::builtin()?;
                *features = conv.features;
                *decoder = Some(conv.decoder);
            }
        }
        Ok(())
    }
}

/// The `[features]` of a task that borrows the features of `dir` (theirs, with `from` =
/// `dir`) and the channels its images must be read in, from the description of the
/// directory alone ([`PatchFeatures::read_meta`]).
pub fn borrowed_config(dir: &Path) -> Result<(FeaturesConfig, usize)> {
    let meta = PatchFeatures::read_meta(dir)?;
    let cfg = FeaturesConfig {
        kind: FeatureKind::Conv,
        from: Some(dir.to_path_buf()),
        ..meta.config
    };
    Ok((cfg, meta.channels))
}

/// A front end ready to run: its `[features]` and, when they are borrowed, the features
/// directory read once for the whole run.
#[derive(Clone, Debug)]
pub struct Prepared {
    pub config: FeaturesConfig,
    /// The tensors of `config.from`, with their path and sha256.
    pub borrowed: Option<Arc<BorrowedFeatures>>,
}

impl Prepared {
    /// `config`, with the directory of `config.from` read (an experiment file's `[features]
    /// from = …` makes the other fields the directory's, as `--features-from` does); the
    /// borrowed features must be those [`FrontEnd::apply`] resolved (their K, patch and
    /// channels), or the directory changed in between and the run is refused.
    pub fn load(config: &FeaturesConfig) -> Result<Prepared> {
        let Some(dir) = &config.from else {
            return Ok(Prepared {
                config: config.clone(),
                borrowed: None,
            });
        };
        let b = PatchFeatures::load(dir)?;
        let theirs = &b.features.meta.config;
        if config.features != theirs.features || config.patch_size != theirs.patch_size {
            return Err(Error::format(
                dir,
                "the features directory changed while the run started (its filters are not \
                 those its description named)",
            ));
        }
        let resolved = FeaturesConfig {
            kind: FeatureKind::Conv,
            from: Some(dir.clone()),
            pool_grid: config.pool_grid,
            ..theirs.clone()
        };
        Ok(Prepared {
            config: resolved,
            borrowed: Some(Arc::new(b)),
        })
    }

    /// The thesis' pixels, nothing to read.
    pub fn dense() -> Prepared {
        Prepared {
            config: FeaturesConfig::default(),
            borrowed: None,
        }
    }

    /// The channels of the borrowed features, `None` for the task's own front end.
    pub fn borrowed_channels(&self) -> Option<usize> {
        self.borrowed.as_ref().map(|b| b.features.meta.channels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_kind_keeps_the_experiments_features_and_another_replaces_them() {
        let mut features = ConvExperiment::builtin().unwrap().features;
        features.features = 7;
        let mut decoder = None;
        let conv = FrontEnd {
            kind: Some(FeatureKind::Conv),
            ..FrontEnd::default()
        };
        conv.apply(&mut features, &mut decoder).unwrap();
        assert_eq!((features.features, decoder), (7, None));
        let dense = FrontEnd {
            kind: Some(FeatureKind::Dense),
            ..FrontEnd::default()
        };
        dense.apply(&mut features, &mut decoder).unwrap();
        assert!(features.is_dense());
        conv.apply(&mut features, &mut decoder).unwrap();
        assert_eq!(features, ConvExperiment::builtin().unwrap().features);
        assert_eq!(decoder, Some(Transfer::Purelin));
    }

    #[test]
    fn borrowed_features_refuse_a_dense_kind_and_k_and_a_grid_needs_them() {
        let mut features = FeaturesConfig::default();
        let mut decoder = None;
        for (fe, says) in [
            (
                FrontEnd {
                    kind: Some(FeatureKind::Dense),
                    features_from: Some("f".into()),
                    ..FrontEnd::default()
                },
                "--features dense",
            ),
            (
                FrontEnd {
                    conv_features: Some(3),
                    features_from: Some("f".into()),
                    ..FrontEnd::default()
                },
                "--conv-features",
            ),
            (
                FrontEnd {
                    pool_grid: Some(3),
                    ..FrontEnd::default()
                },
                "--pool-grid",
            ),
        ] {
            let e = fe
                .apply(&mut features, &mut decoder)
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{e}");
        }
    }

    #[test]
    fn an_experiment_that_borrows_features_refuses_a_dense_kind_and_k() {
        // Before: `--features dense` replaced the experiment's borrowed features silently.
        let borrowing = FeaturesConfig {
            kind: FeatureKind::Conv,
            from: Some("feats".into()),
            ..FeaturesConfig::default()
        };
        for (fe, says) in [
            (
                FrontEnd {
                    kind: Some(FeatureKind::Dense),
                    ..FrontEnd::default()
                },
                "--features dense: the experiment's [features] borrows",
            ),
            (
                FrontEnd {
                    conv_features: Some(3),
                    ..FrontEnd::default()
                },
                "--conv-features: the borrowed features",
            ),
        ] {
            let mut features = borrowing.clone();
            let e = fe.apply(&mut features, &mut None).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("feats"), "{e}");
            assert_eq!(features, borrowing);
        }
    }

    #[test]
    fn finetuning_through_the_features_sets_the_networks_finetuning() {
        let mut network = TrainConfig::default();
        let fe = FrontEnd {
            kind: Some(FeatureKind::Conv),
            finetune_features: Some(12),
            ..FrontEnd::default()
        };
        let mut features = FeaturesConfig::default();
        fe.apply_to_network(&mut network, &mut features).unwrap();
        assert!(network.finetune_features);
        assert_eq!(network.finetune.max_iterations, 12);
        assert_eq!(network.decoder, Transfer::Purelin);
        assert!(!features.is_dense());
    }
}
