//! Self-taught learning (R. Raina, A. Battle, H. Lee, B. Packer, A. Y. Ng, *Self-taught
//! Learning: Transfer Learning from Unlabeled Data*, ICML 2007; UFLDL "Self-Taught
//! Learning"): the patch features of [`super::features`] are learned once, without labels,
//! on many images, and saved on their own; each small labelled task then reuses them and fits
//! only what depends on its own images: the map geometry of its image size, the pooled
//! features' standardization (mean and σ of each of the K·g² features over its training
//! images, no labels used) and its classifier.
//!
//! What is learned and saved ([`PatchFeatures`]): μ and W_zca of the ZCA whitening of the
//! contrast-normalized p × p × c patches, and the encoder W, b of the patch auto-encoder; with
//! them the settings that decide the transform (p, c, stride, g, pooling, encoder, α, split,
//! ε_c). A *features directory* holds `features.safetensors` (the four tensors, the
//! description in its header) and `features.json` (the same description, for reading). The
//! sha256 of `features.safetensors` identifies the features; a model trained on borrowed
//! features records their path and sha256 (`training.features_from` of its `model.json`).

use super::features::{learn_patches, FeaturesConfig, LearnedFeatures};
use super::report::StageReport;
use super::train::TrainObserver;
use crate::error::{Error, Result};
use crate::network::conv::{ConvFeatures, ConvParts};
use ndarray::{Array1, Array2, ArrayView2};
use rand::Rng;
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The tensors file of a features directory.
pub const FEATURES_FILE: &str = crate::io::FolderKind::Features.marker();
/// Its description, for reading (the tensors file's header holds the same).
pub const FEATURES_META_FILE: &str = "features.json";
/// The header key of the description inside [`FEATURES_FILE`].
const META_KEY: &str = "bidirnet_features";
/// The features format this version writes and reads.
pub const FEATURES_FORMAT_VERSION: u32 = 1;

/// Where features were learned (for the record).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSource {
    /// The data folders or files, as given.
    pub data: Vec<String>,
    /// Images learned from, and their size.
    pub images: usize,
    pub image_height: usize,
    pub image_width: usize,
    pub seed: u64,
}

/// The description of a features directory (`features.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeaturesMeta {
    /// Always "bidirnet-features".
    pub format: String,
    pub format_version: u32,
    pub bidirnet_version: String,
    /// c: the patches' channels (1 gray, 3 RGB).
    pub channels: usize,
    /// How they were learned; its geometry fields (patch size, stride, grid, pooling,
    /// encoder, α, split, ε_c) decide the transform of every task that borrows them.
    pub config: FeaturesConfig,
    pub source: FeatureSource,
}

/// Patch features learned without labels, ready to be fitted to a task's images.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchFeatures {
    pub meta: FeaturesMeta,
    /// μ (p²c), W_zca (p²c × p²c), W (K × p²c), b (K).
    pub zca_mean: Array1<f32>,
    pub zca: Array2<f32>,
    pub weights: Array2<f32>,
    pub bias: Array1<f32>,
}

/// Features read from a directory, with where they came from.
#[derive(Clone, Debug)]
pub struct BorrowedFeatures {
    pub features: PatchFeatures,
    pub path: PathBuf,
    /// sha256 of the directory's [`FEATURES_FILE`], as 64 hex digits.
    pub sha256: String,
}

impl PatchFeatures {
    /// Learns the features on `images` ((n, h·w·c), values in [0, 1], labels not needed),
    /// exactly as [`super::features::learn_conv_features`] does before it fits the
    /// standardization; also returns the patch auto-encoder's stage report.
    pub fn learn(
        images: ArrayView2<f32>,
        (height, width, channels): (usize, usize, usize),
        cfg: &FeaturesConfig,
        source: (Vec<String>, u64),
        rng: &mut impl Rng,
        observer: &mut dyn TrainObserver,
    ) -> Result<(Self, StageReport)> {
        let learned = learn_patches(images, (height, width, channels), cfg, rng, observer)?;
        let parts = learned.parts;
        let meta = FeaturesMeta {
            format: "bidirnet-features".into(),
            format_version: FEATURES_FORMAT_VERSION,
            bidirnet_version: env!("CARGO_PKG_VERSION").into(),
            channels,
            config: FeaturesConfig {
                from: None,
                ..cfg.clone()
            },
            source: FeatureSource {
                data: source.0,
                images: images.nrows(),
                image_height: height,
                image_width: width,
                seed: source.1,
            },
        };
        let features = PatchFeatures {
            meta,
            zca_mean: parts.zca_mean,
            zca: parts.zca,
            weights: parts.weights,
            bias: parts.bias,
        };
        Ok((features, learned.report))
    }

    /// K, the number of filters.
    pub fn n_filters(&self) -> usize {
        self.weights.nrows()
    }

    /// The transform for a task's `height` × `width` images (of this features' channels),
    /// with the standardization fitted on `images`, and `images` transformed.
    pub fn fit(
        &self,
        images: ArrayView2<f32>,
        (height, width): (usize, usize),
        observer: &mut dyn TrainObserver,
    ) -> Result<LearnedFeatures> {
        let c = self.meta.channels;
        if images.ncols() != height * width * c {
            return Err(Error::Shape(format!(
                "the borrowed features are for {c}-channel images; these have {} values for \
                 {height}×{width} pixels ({})",
                images.ncols(),
                if c == 3 {
                    "read them in colour: --color"
                } else {
                    "read them in gray"
                }
            )));
        }
        let g = self.meta.config.geometry(height, width, c)?;
        let parts = self.parts(Array1::zeros(0), Array1::zeros(0));
        super::features::fit_standardization(images, g, parts, observer)
    }

    /// The transform for `height` × `width` images with the standardization a [`Self::fit`]
    /// found (`feature_mean`, `feature_std`: K·g² each), rebuilt where it runs (a worker
    /// process of a cluster): the same bits as the fitted transform.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when the image size or the statistics do not fit.
    pub fn with_standardization(
        &self,
        (height, width): (usize, usize),
        feature_mean: Array1<f32>,
        feature_std: Array1<f32>,
    ) -> Result<ConvFeatures> {
        let g = self
            .meta
            .config
            .geometry(height, width, self.meta.channels)?;
        if feature_std.iter().any(|s| !(s.is_finite() && *s >= 0.0))
            || feature_mean.iter().any(|m| !m.is_finite())
        {
            return Err(Error::InvalidParameter(
                "the standardization needs finite means and standard deviations of at least 0"
                    .into(),
            ));
        }
        ConvFeatures::new(g, self.parts(feature_mean, feature_std)).map_err(Error::InvalidParameter)
    }

    /// The whitening and the filters, with the pooled features' standardization given.
    fn parts(&self, feature_mean: Array1<f32>, feature_std: Array1<f32>) -> ConvParts {
        ConvParts {
            zca_mean: self.zca_mean.clone(),
            zca: self.zca.clone(),
            weights: self.weights.clone(),
            bias: self.bias.clone(),
            feature_mean,
            feature_std,
        }
    }

    /// The bytes of [`FEATURES_FILE`] and the text of [`FEATURES_META_FILE`].
    pub fn to_bytes(&self, path: &Path) -> Result<(Vec<u8>, String)> {
        let mut json = serde_json::to_string_pretty(&self.meta)
            .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
        json.push('\n');
        let tensors = [
            (
                "zca_mean",
                vec![self.zca_mean.len()],
                f32_bytes(self.zca_mean.iter()),
            ),
            ("zca", self.zca.shape().to_vec(), f32_bytes(self.zca.iter())),
            (
                "weights",
                self.weights.shape().to_vec(),
                f32_bytes(self.weights.iter()),
            ),
            ("bias", vec![self.bias.len()], f32_bytes(self.bias.iter())),
        ];
        let views = tensors
            .iter()
            .map(|(n, s, d)| TensorView::new(Dtype::F32, s.clone(), d).map(|v| (*n, v)))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::format(path, format!("cannot build tensors: {e}")))?;
        let header = Some(HashMap::from([(META_KEY.to_string(), json.clone())]));
        let bytes = safetensors::serialize(views, &header)
            .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
        Ok((bytes, json))
    }

    /// Writes a features directory; returns the sha256 of its tensors file.
    pub fn save(&self, dir: &Path) -> Result<String> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let path = dir.join(FEATURES_FILE);
        let (bytes, json) = self.to_bytes(&path)?;
        crate::io::write_atomic(&path, &bytes)?;
        crate::io::write_atomic(&dir.join(FEATURES_META_FILE), json.as_bytes())?;
        Ok(sha256_hex(&bytes))
    }

    /// Reads a features directory written by [`PatchFeatures::save`], checking every shape.
    ///
    /// A directory that a staged run of this process wrote and borrows is read where it is
    /// now, under its final name ([`crate::io::staged_location`]).
    pub fn load(dir: &Path) -> Result<BorrowedFeatures> {
        let named = dir;
        let dir = &crate::io::staged_location(dir);
        let path = dir.join(FEATURES_FILE);
        not_a_model_directory(dir, &path)?;
        let len = std::fs::metadata(&path)
            .map_err(|e| Error::io(&path, e))?
            .len();
        let bytes_needed = len.saturating_mul(2);
        crate::io::check_memory(&format!("{}: the features", path.display()), bytes_needed)?;
        let bytes = crate::io::read_limited(&path, len)?;
        let features = Self::from_bytes(&bytes, &path)?;
        let path = match dir == named {
            true => std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf()),
            false => crate::io::final_location_resolved(&dir.canonicalize().unwrap_or(dir.clone())),
        };
        Ok(BorrowedFeatures {
            features,
            path,
            sha256: sha256_hex(&bytes),
        })
    }

    /// The description of the features directory `dir` from the header of its tensors file
    /// alone (a few kB whatever K): what resolving a task's front end needs, before the run
    /// reads the tensors ([`Self::load`]).
    pub fn read_meta(dir: &Path) -> Result<FeaturesMeta> {
        use std::io::Read;
        let dir = &crate::io::staged_location(dir);
        let path = dir.join(FEATURES_FILE);
        not_a_model_directory(dir, &path)?;
        let bad = |m: String| Error::format(&path, m);
        let mut file = crate::io::open_regular(&path)?;
        let mut len = [0u8; 8];
        file.read_exact(&mut len)
            .map_err(|_| bad("not a valid safetensors file: shorter than its header".into()))?;
        let n = u64::from_le_bytes(len);
        if n > MAX_HEADER_BYTES {
            return Err(bad(format!(
                "not a valid safetensors file: a header of {n} bytes (at most {MAX_HEADER_BYTES})"
            )));
        }
        let mut header = Vec::new();
        (&mut file)
            .take(n)
            .read_to_end(&mut header)
            .map_err(|e| Error::io(&path, e))?;
        if header.len() as u64 != n {
            return Err(bad(
                "not a valid safetensors file: its header is cut short".into()
            ));
        }
        let value: serde_json::Value = serde_json::from_slice(&header)
            .map_err(|e| bad(format!("not a valid safetensors file: {e}")))?;
        let text = value.get("__metadata__").and_then(|m| m.get(META_KEY));
        parse_meta(text.and_then(|t| t.as_str()), &path)
    }

    /// Features from the bytes of a [`FEATURES_FILE`]; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |m: String| Error::format(path, m);
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("not a valid safetensors file: {e}")))?;
        let text = header.metadata().as_ref().and_then(|m| m.get(META_KEY));
        let meta = parse_meta(text.map(String::as_str), path)?;
        let tensors = SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("not a valid safetensors file: {e}")))?;
        let d = meta.config.patch_size * meta.config.patch_size * meta.channels;
        let k = meta.config.features;
        let get = |name: &str, shape: &[usize]| -> Result<Vec<f32>> {
            let t = tensors
                .tensor(name)
                .map_err(|_| bad(format!("tensor '{name}' is missing")))?;
            if t.dtype() != Dtype::F32 || t.shape() != shape {
                return Err(bad(format!(
                    "tensor '{name}' is {:?} {:?}, expected F32 {shape:?}",
                    t.dtype(),
                    t.shape()
                )));
            }
            let values: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if values.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("tensor '{name}' holds non-finite values")));
            }
            Ok(values)
        };
        let matrix = |name: &str, r: usize, c: usize| -> Result<Array2<f32>> {
            Ok(Array2::from_shape_vec((r, c), get(name, &[r, c])?).expect("checked shape"))
        };
        let features = PatchFeatures {
            zca_mean: Array1::from(get("zca_mean", &[d])?),
            zca: matrix("zca", d, d)?,
            weights: matrix("weights", k, d)?,
            bias: Array1::from(get("bias", &[k])?),
            meta,
        };
        Ok(features)
    }

    /// The filters in raw-patch space, through a transform on a one-patch image (for
    /// `filters.png`).
    pub fn as_conv(&self) -> Result<ConvFeatures> {
        let p = self.meta.config.patch_size;
        let cfg = FeaturesConfig {
            grid: 1,
            ..self.meta.config.clone()
        };
        let g = cfg.geometry(p, p, self.meta.channels)?;
        let pooled = self.n_filters() * g.maps_per_filter();
        let parts = self.parts(Array1::zeros(pooled), Array1::ones(pooled));
        ConvFeatures::new(g, parts).map_err(Error::InvalidParameter)
    }
}

/// The most bytes a features file's JSON header may hold (safetensors' own limit).
const MAX_HEADER_BYTES: u64 = 100 << 20;

/// Refuses a model directory given where a features directory is expected.
fn not_a_model_directory(dir: &Path, features_file: &Path) -> Result<()> {
    if !features_file.exists() && dir.join("model.safetensors").exists() {
        return Err(Error::format(
            dir,
            "this is a model directory; --features-from takes the directory \
             `bidirnet features --out` wrote",
        ));
    }
    Ok(())
}

/// The description `text` (the header's `bidirnet_features` entry) of the features file
/// `path`, checked: its format, its version and its `[features]` ranges.
fn parse_meta(text: Option<&str>, path: &Path) -> Result<FeaturesMeta> {
    let bad = |m: String| Error::format(path, m);
    let text =
        text.ok_or_else(|| bad("not a features file (no bidirnet_features header)".into()))?;
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| bad(format!("invalid description: {e}")))?;
    if let Some(v) = value.get("format_version").and_then(|v| v.as_u64()) {
        if v > FEATURES_FORMAT_VERSION as u64 {
            return Err(bad(format!(
                "features format {v} is newer than this bidirnet reads \
                 ({FEATURES_FORMAT_VERSION}); upgrade bidirnet"
            )));
        }
    }
    let meta: FeaturesMeta =
        serde_json::from_value(value).map_err(|e| bad(format!("invalid description: {e}")))?;
    if meta.format != "bidirnet-features" {
        return Err(bad(format!(
            "format is '{}', not bidirnet-features",
            meta.format
        )));
    }
    meta.config.validate()?;
    Ok(meta)
}

impl BorrowedFeatures {
    /// What a model trained on these features records (`training.features_from`): their
    /// folder, the sha256 of their tensors file and its size in bytes.
    pub fn record(&self) -> serde_json::Value {
        let file = self.path.join(FEATURES_FILE);
        let bytes = std::fs::metadata(&file).map(|m| m.len()).ok();
        let mut record = serde_json::json!({
            "path": self.path.display().to_string(),
            "sha256": self.sha256,
        });
        if let Some(n) = bytes {
            record["bytes"] = n.into();
        }
        record
    }
}

/// The largest features file [`at_recorded_path`] hashes: K = 4096 filters of 12 × 12 × 3
/// patches (W_zca and W) hold about 8 MiB; a file a hundred times larger is not features.
const MAX_RECORDED_BYTES: u64 = 1 << 30;

/// What the recorded path of borrowed features holds now ([`at_recorded_path`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AtRecordedPath {
    /// The features recorded.
    Unchanged,
    /// Other bytes, or another size, or no regular file: what was found.
    Changed(String),
    /// No features file there, or none that can be read: why.
    Missing(String),
}

/// What `dir/features.safetensors` holds now against the `sha256` (and size in `bytes`, in
/// models that record it) a model recorded. The file is hashed as it is read, in pieces, and
/// not at all when its size already differs from the one recorded, or when it passes
/// [`MAX_RECORDED_BYTES`].
pub fn at_recorded_path(dir: &Path, sha256: &str, bytes: Option<u64>) -> AtRecordedPath {
    let file = dir.join(FEATURES_FILE);
    let meta = match std::fs::metadata(&file) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return AtRecordedPath::Missing(format!("{} is no longer there", file.display()))
        }
        Err(e) => {
            return AtRecordedPath::Missing(format!("{} cannot be read: {e}", file.display()))
        }
        Ok(m) => m,
    };
    if !meta.is_file() {
        let why = format!("{} is not a regular file", file.display());
        return AtRecordedPath::Changed(why);
    }
    if let Some(n) = bytes.filter(|&n| n != meta.len()) {
        return AtRecordedPath::Changed(format!("{} bytes, {n} recorded", meta.len()));
    }
    if meta.len() > MAX_RECORDED_BYTES {
        let why = format!(
            "{} MiB, too large to be features; not read",
            meta.len() >> 20
        );
        return AtRecordedPath::Changed(why);
    }
    match sha256_of_file(&file) {
        Ok(sum) if sum == sha256 => AtRecordedPath::Unchanged,
        Ok(_) => AtRecordedPath::Changed("other bytes".into()),
        Err(e) => AtRecordedPath::Missing(e.to_string()),
    }
}

/// Whether the features a model records (`training.features_from`) are still those at their
/// path: `None` when the model borrowed none, else a line saying what was found
/// ([`at_recorded_path`]).
pub fn check_recorded(training: &serde_json::Value) -> Option<String> {
    let from = training.get("features_from")?;
    let path = from.get("path")?.as_str()?;
    let want = from.get("sha256")?.as_str()?;
    let bytes = from.get("bytes").and_then(|b| b.as_u64());
    let short: String = want.chars().take(12).collect();
    let tail = "the model carries its own copy";
    let message = match at_recorded_path(Path::new(path), want, bytes) {
        AtRecordedPath::Unchanged => format!("features from {path} (sha256 {short}…, unchanged)"),
        AtRecordedPath::Changed(why) => format!(
            "warning: the features at {path} changed since this model was trained ({why}; \
             sha256 {short}… recorded); {tail}"
        ),
        AtRecordedPath::Missing(why) => {
            format!("features from {path} (sha256 {short}…; {why}: {tail})")
        }
    };
    Some(message)
}

/// The sha256 of the regular file `path`, read in pieces of 1 MiB.
fn sha256_of_file(path: &Path) -> Result<String> {
    use std::io::Read;
    let mut file = crate::io::open_regular(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        match file.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => hasher.update(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

fn f32_bytes<'a>(values: impl Iterator<Item = &'a f32>) -> Vec<u8> {
    values.flat_map(|v| v.to_le_bytes()).collect()
}

/// The sha256 of `bytes`, as 64 lower-case hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::OptimizerConfig;
    use crate::training::features::{learn_conv_features, FeatureKind};
    use crate::training::train::Silent;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn images(seed: u64, n: usize) -> Array2<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Array2::from_shape_simple_fn((n, 10 * 12 * 3), || rng.random_range(0.0f32..1.0))
    }

    fn config() -> FeaturesConfig {
        FeaturesConfig {
            kind: FeatureKind::Conv,
            patch_size: 4,
            stride: 2,
            features: 5,
            patches: 300,
            optimizer: OptimizerConfig {
                max_iterations: 15,
                ..OptimizerConfig::default()
            },
            ..FeaturesConfig::default()
        }
    }

    fn learned(x: &Array2<f32>) -> PatchFeatures {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let source = (vec!["here".to_string()], 3);
        let shape = (10, 12, 3);
        PatchFeatures::learn(x.view(), shape, &config(), source, &mut rng, &mut Silent)
            .unwrap()
            .0
    }

    #[test]
    fn learned_then_fitted_on_the_same_images_is_learn_conv_features_bit_for_bit() {
        let x = images(1, 9);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let whole =
            learn_conv_features(x.view(), (10, 12, 3), &config(), &mut rng, &mut Silent).unwrap();
        let fitted = learned(&x).fit(x.view(), (10, 12), &mut Silent).unwrap();
        assert_eq!(fitted.features, whole.features);
        assert_eq!(fitted.train_features, whole.train_features);
        assert!(fitted.report.is_none());
    }

    #[test]
    fn rebuilt_from_a_fit_s_statistics_the_transform_is_the_fitted_one() {
        let x = images(1, 9);
        let f = learned(&x);
        let fitted = f.fit(x.view(), (10, 12), &mut Silent).unwrap();
        let parts = &fitted.features.parts;
        let (mean, std) = (parts.feature_mean.clone(), parts.feature_std.clone());
        let rebuilt = f
            .with_standardization((10, 12), mean.clone(), std.clone())
            .unwrap();
        assert_eq!(rebuilt, fitted.features);
        assert_eq!(rebuilt.transform(x.view()), fitted.train_features);
        let mut bad = std.clone();
        bad[0] = f32::NAN;
        assert!(f.with_standardization((10, 12), mean.clone(), bad).is_err());
        assert!(f
            .with_standardization((10, 12), mean, std.slice_move(ndarray::s![1..]))
            .is_err());
    }

    #[test]
    fn fitted_to_another_image_size_the_statistics_are_the_task_s_own() {
        let f = learned(&images(1, 9));
        let other =
            Array2::from_shape_fn((4, 16 * 14 * 3), |(i, j)| ((i * 7 + j) % 11) as f32 / 11.0);
        let fitted = f.fit(other.view(), (16, 14), &mut Silent).unwrap();
        assert_eq!(fitted.features.geometry.image_height, 16);
        assert_eq!(fitted.features.parts.weights, f.weights);
        assert_eq!(fitted.train_features.nrows(), 4);
        let gray = Array2::zeros((4, 16 * 14));
        let e = f
            .fit(gray.view(), (16, 14), &mut Silent)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--color"), "{e}");
    }

    #[test]
    fn saved_features_load_equal_and_a_damaged_file_is_refused() {
        let f = learned(&images(2, 6));
        let dir = tempfile::tempdir().unwrap();
        let sha = f.save(dir.path()).unwrap();
        let back = PatchFeatures::load(dir.path()).unwrap();
        assert_eq!(back.features, f);
        assert_eq!(back.sha256, sha);
        let path = dir.path().join(FEATURES_FILE);
        let bytes = std::fs::read(&path).unwrap();
        for cut in [0, 7, bytes.len() / 2, bytes.len() - 1] {
            let e = PatchFeatures::from_bytes(&bytes[..cut], &path).unwrap_err();
            assert!(e.to_string().contains("features.safetensors"), "{e}");
        }
        let mut nan = f.clone();
        nan.weights[(0, 0)] = f32::NAN;
        let (bytes, _) = nan.to_bytes(&path).unwrap();
        let e = PatchFeatures::from_bytes(&bytes, &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-finite"), "{e}");
    }
}
