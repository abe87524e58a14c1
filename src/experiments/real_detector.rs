//! `bidirnet detector`: a detector for objects of real photos (issue #14, item 4), trained the
//! way the office experiment trains the localizer's ([`super::detector`]), on annotated
//! photos instead of generated scenes, and scored on held-out annotated photos with
//! [`super::annotated::bench_annotations`] (the thesis' single-target search rate and VOC AP@0.5).
//!
//! The training set, at `input_side × input_side` pixels, gray (with `color = true`, the
//! photos' colour, three channels last, for convolutional features learned on colour
//! patches, searched in colour: [`crate::vision::scene`]):
//! - **positives**: whole product photos of the classes (`[data] products`, one folder per
//!   class) and `crops_per_object` jittered crops of every box of a class in the training
//!   annotations whose shorter side is at least `min_object_side` pixels (the others, and
//!   crowd regions, are only kept clear of the negatives);
//! - **negatives** ("background"): near misses around every box and random localizer blocks
//!   of the training photos whose IoU with every box of a class stays below
//!   `max_background_iou`, and random blocks of the room photos whose item lists name none of
//!   `[data.rooms] exclude` (the IKEA rooms without a seat or a table);
//! - `[mining]` rounds of hard examples ([`super::detector::mine_hard_blocks`]: false positives
//!   clear of every box, missed positives on them), each followed by more fine-tuning; with
//!   `[data.rooms] mine`, the negative rooms are searched too;
//! - `[augment]`: each positive also mirrored and as random crops;
//!   `[data] background_per_negative_photo`: more background from the photos without boxes;
//! - `[calibration]`: per-class temperature scaling ([`crate::training::calibration`]) fitted
//!   on the blocks of a held-out share of the training photos and folded into the head.
//!
//! With `[features] from` (`--features-from`) the front end is a borrowed features directory
//! (issue #25, self-taught learning): its geometry is kept, its standardization fitted on the
//! blocks, `[borrowed_network]` trained on them; an RGB directory reads gray blocks and
//! scenes as R = G = B ([`crate::vision::conv_blocks`]).
//!
//! The blocks' shapes follow the training boxes: `aspect_ratios` quantiles of their
//! width / height ratios (Annotations::aspect_quantiles) become the localizer's. The
//! search threshold is chosen on the `[data] val` photos (the best search rate over
//! `[choose] thresholds`, ties to the higher threshold), and the reports at the chosen
//! threshold are written per validation source.
//!
//! With `[grid]` ([`GridConfig`]) the every-object search runs on a dense grid of block shapes
//! per class, read from the training boxes ([`crate::vision::grid`]).
//!
//! Every path of `[data]` is relative to `--data` and stays inside it ([`crate::io::inside`]).

use super::annotated::{
    annotated_searches, annotated_summary, bench_annotations, write_annotated_bench,
    AnnotatedReport, ApSettings,
};
use super::checkpoints::{dirs, NetworkCheckpoints};
use super::config::{check_quick_sizes, parse, Experiment};
use super::detector::MiningConfig;
use super::detector::{detector_dataset, mining_rounds, BlockSampling, LabelledScene};
use super::front_end::{borrowed_config, FrontEnd, Prepared};
use super::localizer::{SCENE_COLOR, SUPPRESSION};
use super::trained::{save_trained, train_and_evaluate_with};
use super::{Observer, RunOptions};
use crate::data::annotations::{
    read_annotations, read_voc_split, AnnotatedImage, Annotations, ClassMap, UniqueEntries,
};
use crate::data::Dataset;
use crate::error::{excerpt, Error};
use crate::io::{inside, write_json};
use crate::network::activation::Transfer;
use crate::training::calibration::{calibrate, Calibration};
use crate::training::features::FeaturesConfig;
use crate::training::train::TrainConfig;
use crate::vision::detect::Suppression;
use crate::vision::grid::{class_shapes, GridSearch};
use crate::vision::localize::{extract_blocks, BlockBox, LocalizerConfig, Resample};
use crate::vision::scene::{channels_last, Scene};
use anyhow::{bail, Context, Result};
use image::GrayImage;
use ndarray::{Array2, Axis};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

const REAL_DETECTOR: &str = include_str!("../../experiments/real_detector.toml");

/// `experiments/real_detector.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealDetectorExperiment {
    pub name: String,
    pub reproduces: String,
    pub seed: u64,
    /// The detector's object classes (a "background" class follows them). An annotation's
    /// class matches one by name, spaces and underscores alike (`dining table`).
    pub classes: Vec<String>,
    /// Annotation class → detector class, for synonyms (`sofa = "couch"`).
    #[serde(default)]
    pub class_map: BTreeMap<String, String>,
    /// Blocks and product photos are resized to `input_side × input_side`.
    pub input_side: usize,
    /// Train on the photos' colour (RGB, channels last) and search them in colour; the
    /// model records it (`training.scene_color`). Needs convolutional features (learned
    /// here, or borrowed RGB ones) and photos only (no `[data] products` or `rooms`, which
    /// are read gray). Absent: gray.
    #[serde(default)]
    pub color: bool,
    /// The decoder of the network's auto-encoders; absent: `[network]`'s.
    #[serde(default)]
    pub decoder: Option<Transfer>,
    /// Aspect ratios of the localizer's blocks: this many quantiles of the training boxes'
    /// width / height ratios (0: the thesis' squares).
    pub aspect_ratios: usize,
    pub data: RealData,
    /// How the training blocks are cut from each photo.
    pub sampling: BlockSampling,
    /// A box whose shorter side has fewer pixels is no positive (only kept clear of).
    pub min_object_side: u32,
    pub network: TrainConfig,
    /// The front end (`[features]`, as in office.toml; dense by default).
    #[serde(default, skip_serializing_if = "FeaturesConfig::is_dense")]
    pub features: FeaturesConfig,
    /// The network when the features are borrowed (`[features] from`, `--features-from`):
    /// the K·g² pooled features of a large borrowed front end (12 800 for the CIFAR-10 one)
    /// call for a smaller network than `[network]`, a softmax head by default. Absent:
    /// `[network]`.
    #[serde(default)]
    pub borrowed_network: Option<TrainConfig>,
    /// The search (its `threshold` is replaced by the one chosen on `[data] val`).
    pub localizer: LocalizerConfig,
    #[serde(default)]
    pub mining: Option<MiningConfig>,
    /// More views of each positive (absent: none).
    #[serde(default)]
    pub augment: Option<Augmentation>,
    /// Calibrated probabilities (absent: the network's own).
    #[serde(default)]
    pub calibration: Option<CalibrationConfig>,
    /// Every object on a dense grid of each class' block shapes (absent: random blocks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<GridConfig>,
    pub choose: Choose,
    pub quick: RealQuick,
}

/// `[augment]`: more training views of every positive image (product photo, box crop),
/// each labelled as the image.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augmentation {
    /// Add the mirror image (left–right) of every positive.
    pub flips: bool,
    /// Add this many random square crops of every positive, each resized back to
    /// `input_side` (the localizer's area filter).
    pub crops: usize,
    /// A crop's side is `(1 − u·crop_fraction)·input_side`, u uniform in [0, 1], at a
    /// uniform position inside the image.
    pub crop_fraction: f64,
}

/// `[grid]`: the every-object search (the AP pass) on a dense grid of block shapes per class
/// ([`crate::vision::grid`]), the shapes read from the class' training boxes (those that are
/// positives); the background and mined blocks of the training photos are drawn from the
/// same grid. The thesis' single-target searches keep their random blocks.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Quantiles of the boxes' sizes `√(w·h)` per class, 1 to 8.
    pub sizes: usize,
    /// Quantiles of the boxes' aspects `w / h` per class, 1 to 8.
    pub aspects: usize,
    /// The step between blocks as a fraction of the block's side, in (0, 1].
    pub stride: f64,
    /// The NMS IoU of the every-object search (the AP pass), in [0, 1]; absent: 0.5, as
    /// without a grid. Neighbouring grid blocks of a large object overlap by less than
    /// 0.5 and would each stay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nms_iou: Option<f64>,
    /// What an overlap above `nms_iou` does in the AP pass: `"greedy"` (the box goes, the
    /// default) or `"linear"` (Soft-NMS: its score decayed), [`crate::vision::detect`].
    #[serde(default)]
    pub suppression: Suppression,
    /// Box voting in the AP pass: each kept box moved to the score-weighted mean of the
    /// candidates overlapping it by at least this IoU; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vote_iou: Option<f64>,
}

impl GridConfig {
    fn validate(&self) -> crate::Result<()> {
        let ok = (1..=8).contains(&self.sizes)
            && (1..=8).contains(&self.aspects)
            && self.stride > 0.0
            && self.stride <= 1.0
            && self.nms_iou.is_none_or(|v| (0.0..=1.0).contains(&v))
            && self.vote_iou.is_none_or(|v| v > 0.0 && v <= 1.0);
        if !ok {
            return Err(Error::InvalidParameter(format!(
                "grid: sizes and aspects must be 1 to 8, stride in (0, 1], nms_iou in [0, 1] and \
                 vote_iou in (0, 1], got {}, {}, {}, {:?} and {:?}",
                self.sizes, self.aspects, self.stride, self.nms_iou, self.vote_iou
            )));
        }
        Ok(())
    }
}

impl RealDetectorExperiment {
    /// The AP pass' settings: the defaults, with `[grid]`'s suppression when given.
    fn ap_settings(&self) -> ApSettings {
        let mut ap = ApSettings::default();
        if let Some(g) = &self.grid {
            ap.all.nms_iou = g.nms_iou.unwrap_or(ap.all.nms_iou);
            ap.all.suppression = g.suppression;
            ap.all.vote_iou = g.vote_iou;
        }
        ap
    }
}

/// `[calibration]`: per-class temperature scaling ([`crate::training::calibration`]) fitted
/// on the blocks of a share of the training photos that the detector is not trained on (the
/// validation photos stay for choosing the threshold).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// The share of the annotated training photos held out for it (drawn with the seed).
    pub photos: f64,
    /// λ, the weight of ‖t‖² + ‖β‖² (keeps a small calibration set from over-fitting).
    pub l2: f64,
    /// L-BFGS iterations.
    pub max_iterations: usize,
}

/// Where the photos come from (paths relative to `--data`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealData {
    /// A folder with one sub-folder of product photos per class (classes without one are
    /// left out); absent: none.
    #[serde(default)]
    pub products: Option<String>,
    /// Room photos that serve as negatives; absent: none.
    #[serde(default)]
    pub rooms: Option<RoomNegatives>,
    /// Annotated training photos.
    pub train: Vec<AnnotationSource>,
    /// Annotated photos for choosing the threshold (and reported).
    #[serde(default)]
    pub val: Vec<AnnotationSource>,
    /// Instead of `val`: this share of the training photos, drawn with the seed, held out of
    /// training to choose the threshold on (a set shipped with a training split only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_share: Option<f64>,
    /// More random background blocks from each training photo that holds no box of the
    /// classes (the annotations list every object, so all of such a photo is background),
    /// besides `[sampling] background_per_scene`.
    #[serde(default)]
    pub background_per_negative_photo: usize,
}

/// An annotation file and its image folder (absent: the reader's default).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnnotationSource {
    pub annotations: String,
    #[serde(default)]
    pub images: Option<String>,
    /// A Pascal VOC split: only the images `ImageSets/Main/<split>.txt` lists (beside the
    /// `annotations` folder, or inside a VOC set's root).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<String>,
}

/// Room photos with item lists (`room_scenes.json` of the IKEA data: `{"file": {"items":
/// [...]}}`); a room whose items contain none of `exclude` (as substrings) is a negative.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomNegatives {
    pub index: String,
    pub folder: String,
    pub exclude: Vec<String>,
    /// Random blocks cut from each such room.
    pub blocks_per_room: usize,
    /// The `[mining]` rounds search these rooms too (every high-scoring block of a room
    /// without the objects is a false positive).
    #[serde(default)]
    pub mine: bool,
}

/// `[choose]`: the search thresholds tried on the validation photos.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Choose {
    pub thresholds: Vec<f64>,
}

/// `[quick]` (`--quick`): the same code path on a few photos and iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealQuick {
    /// At most this many photos of each annotation source and of the rooms.
    pub max_images: usize,
    pub hidden_sizes: Vec<usize>,
    pub max_iterations: usize,
}

impl RealDetectorExperiment {
    /// The built-in `experiments/real_detector.toml`.
    pub fn builtin() -> crate::Result<Self> {
        parse(REAL_DETECTOR, "experiments/real_detector.toml")
    }

    /// Applies the `[quick]` overrides.
    pub fn quick(mut self) -> Self {
        self.network.hidden_sizes = self.quick.hidden_sizes.clone();
        for o in self.network.stages_mut() {
            o.max_iterations = self.quick.max_iterations;
        }
        if let Some(b) = &mut self.borrowed_network {
            for o in b.stages_mut() {
                o.max_iterations = o.max_iterations.min(self.quick.max_iterations);
            }
        }
        if let Some(c) = &mut self.calibration {
            c.max_iterations = c.max_iterations.min(self.quick.max_iterations);
        }
        if self.features.from.is_none() {
            // Borrowed features are the directory's, whatever the mode.
            self.features = self.features.quick();
        }
        if let Some(m) = &mut self.mining {
            m.iterations = m.iterations.min(self.quick.max_iterations);
        }
        self
    }

    /// The class map as [`Annotations::rename_classes`] takes it.
    fn class_map(&self) -> ClassMap {
        ClassMap(self.class_map.clone())
    }

    /// Borrows the features of the features directory `dir` (`--features-from`): `[features]`
    /// becomes the directory's, with `from = dir`.
    pub fn borrow_features(&mut self, dir: &Path) -> crate::Result<()> {
        let pool_grid = self.features.pool_grid;
        self.features = FeaturesConfig {
            pool_grid,
            ..borrowed_config(dir)?.0
        };
        Ok(())
    }

    /// The front end set by `front_end` (after [`Self::quick`] when `quick`: features it puts
    /// in place are shrunk the same way); fine-tuning through the features applies to both
    /// networks.
    pub fn apply_front_end(&mut self, front_end: &FrontEnd, quick: bool) -> crate::Result<()> {
        front_end.apply(&mut self.features, &mut self.decoder)?;
        front_end.finetune(&mut self.network);
        if let Some(b) = &mut self.borrowed_network {
            front_end.finetune(b);
        }
        if quick {
            self.features = self.features.clone().quick();
        }
        Ok(())
    }

    /// The network trained: `[borrowed_network]` when the features are borrowed and it is
    /// given, else `[network]`; with `decoder`.
    pub fn trained_network(&self) -> TrainConfig {
        let mut network = match (&self.features.from, &self.borrowed_network) {
            (Some(_), Some(b)) => b.clone(),
            _ => self.network.clone(),
        };
        if let Some(d) = self.decoder {
            network.decoder = d;
        }
        network
    }
}

impl Experiment for RealDetectorExperiment {
    fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        if self.classes.is_empty() {
            return bad("classes must name at least one class".into());
        }
        let mut seen = std::collections::BTreeSet::new();
        for c in &self.classes {
            if !seen.insert(norm(c)) || c == super::localizer::BACKGROUND {
                return bad(format!(
                    "classes: {c:?} is named twice or is the background"
                ));
            }
        }
        for (from, to) in &self.class_map {
            if !self.classes.iter().any(|c| norm(c) == norm(to)) {
                return bad(format!(
                    "class_map.{} = {} is not one of `classes`",
                    excerpt(from),
                    excerpt(to)
                ));
            }
        }
        let q = &self.quick;
        check_quick_sizes(
            &[
                ("max_images", q.max_images),
                ("max_iterations", q.max_iterations),
            ],
            &q.hidden_sizes,
        )?;
        match (self.data.val.is_empty(), self.data.val_share) {
            (true, None) => {
                return bad(
                    "data: give [[data.val]] photos or a val_share of the training ones".into(),
                )
            }
            (false, Some(_)) => {
                return bad("data.val_share and [[data.val]] exclude each other".into())
            }
            (_, Some(s)) if !(s > 0.0 && s < 1.0) => {
                return bad(format!("data.val_share must lie in (0, 1), got {s}"))
            }
            _ => {}
        }
        if self.color && self.features.is_dense() {
            return bad(
                "color = true needs convolutional features ([features] kind = \"conv\" or from)"
                    .into(),
            );
        }
        if self.color && (self.data.products.is_some() || self.data.rooms.is_some()) {
            return bad(
                "color = true reads the annotated photos only: [data] products and rooms are gray"
                    .into(),
            );
        }
        if self.input_side < 8 || self.input_side > 256 {
            return bad(format!(
                "input_side must be 8 to 256, got {}",
                self.input_side
            ));
        }
        if self.data.train.is_empty() {
            return bad("data.train must name at least one annotation file".into());
        }
        if self.choose.thresholds.is_empty()
            || self
                .choose
                .thresholds
                .iter()
                .any(|t| !(0.0..=1.0).contains(t))
        {
            return bad("choose.thresholds must be a non-empty list of values in [0, 1]".into());
        }
        if self.aspect_ratios > 16 {
            return bad(format!(
                "aspect_ratios must be 0 to 16, got {}",
                self.aspect_ratios
            ));
        }
        let s = &self.sampling;
        if !(0.0..=1.0).contains(&s.max_background_iou) || !(0.0..0.9).contains(&s.crop_jitter) {
            return bad("sampling: max_background_iou in [0, 1], crop_jitter in [0, 0.9)".into());
        }
        let (lo, hi) = s.near_miss_scale;
        if !(0.01..=10.0).contains(&lo) || !(lo..=10.0).contains(&hi) {
            return bad(format!(
                "sampling.near_miss_scale must be 0.01 <= low <= high <= 10, got ({lo}, {hi})"
            ));
        }
        if !(0.0..=10.0).contains(&s.near_miss_offset) {
            return bad(format!(
                "sampling.near_miss_offset must be 0 to 10, got {}",
                s.near_miss_offset
            ));
        }
        for (name, exp) in [("", self.clone()), ("quick: ", self.clone().quick())] {
            exp.network
                .validate()
                .map_err(|e| Error::InvalidParameter(format!("{name}network: {e}")))?;
            if !exp.features.is_dense() {
                exp.features
                    .validate()
                    .map_err(|e| Error::InvalidParameter(format!("{name}{e}")))?;
            }
        }
        if let Some(m) = &self.mining {
            m.validate()?;
        }
        if let Some(b) = &self.borrowed_network {
            b.validate()
                .map_err(|e| Error::InvalidParameter(format!("borrowed_network: {e}")))?;
        }
        if let Some(a) = &self.augment {
            if !(0.0..0.9).contains(&a.crop_fraction) || a.crops > 64 {
                return bad(format!(
                    "augment: crop_fraction must be in [0, 0.9) and crops at most 64, got {} and {}",
                    a.crop_fraction, a.crops
                ));
            }
        }
        if let Some(g) = &self.grid {
            g.validate()?;
        }
        if let Some(c) = &self.calibration {
            if !(c.photos > 0.0 && c.photos < 1.0 && c.l2.is_finite() && c.l2 >= 0.0) {
                return bad(format!(
                    "calibration: photos must be in (0, 1) and l2 finite and >= 0, got {} and {}",
                    c.photos, c.l2
                ));
            }
            if c.max_iterations == 0 {
                return bad("calibration.max_iterations must be at least 1".into());
            }
        }
        self.localizer.validate()
    }
}

/// A class name compared with spaces and underscores alike.
fn norm(name: &str) -> String {
    name.replace(' ', "_")
}

/// What `detector` writes into `report.json` (besides the model and the validation reports).
#[derive(Serialize)]
pub struct RealDetectorReport {
    pub classes: Vec<String>,
    /// Training images: product photos, crops and blocks of each kind, by class.
    pub training_images: BTreeMap<String, usize>,
    pub train_photos: usize,
    pub negative_rooms: usize,
    /// Training photos without a box of the classes (`background_per_negative_photo`).
    pub negative_photos: usize,
    /// Training photos held out for the calibration.
    pub calibration_photos: usize,
    pub mined: usize,
    /// The calibration fitted on their blocks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// Where borrowed features came from (`{path, sha256}`, as the model records).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub features_from: Option<serde_json::Value>,
    /// The localizer's block shapes (width / height), from the training boxes.
    pub aspect_ratios: Vec<f64>,
    /// The grid of the every-object search (`[grid]`), its shapes per class.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grid: Option<GridSearch>,
    /// Each threshold tried and its search rate over every validation search.
    pub thresholds: Vec<ThresholdRate>,
    pub chosen_threshold: f64,
    /// One line per validation source at the chosen threshold.
    pub val: Vec<ValSummary>,
    /// The test photos (`--test`), scored once at the chosen threshold.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test: Option<TestSummary>,
    pub seconds: f64,
}

/// What `report.json` says of the test photos (`detector --test`): VOC AP@0.5 per class
/// (difficult objects ignored), its mean and the search rate; the whole report is
/// `test.json`, its precision-recall curves `test_pr.png`.
#[derive(Serialize)]
pub struct TestSummary {
    pub annotations: String,
    pub images: usize,
    /// mAP@0.5: the mean AP of the classes with ground truth.
    pub map: Option<f64>,
    /// AP@0.5 of each detector class (`null` without ground truth).
    pub ap: BTreeMap<String, Option<f64>>,
    pub search_rate: Option<f64>,
    /// Median milliseconds of finding every object of one photo (the AP pass).
    pub median_ms_per_photo: Option<f64>,
    pub summary: String,
}

#[derive(Serialize)]
pub struct ThresholdRate {
    pub threshold: f64,
    pub searches: usize,
    pub search_rate: Option<f64>,
}

#[derive(Serialize)]
pub struct ValSummary {
    pub annotations: String,
    /// The file with the whole report (`val_<i>.json`) and its PR figure (`val_<i>_pr.png`).
    pub report: String,
    pub searches: usize,
    pub search_rate: Option<f64>,
    pub mean_ap50: Option<f64>,
    pub median_ms: Option<f64>,
    pub summary: String,
}

/// A training photo decoded: gray, or in colour with `color = true`.
enum Pixels {
    Gray(GrayImage),
    Rgb(image::RgbImage),
}

impl Pixels {
    fn scene(&self) -> Scene<'_> {
        match self {
            Pixels::Gray(g) => Scene::Gray(g),
            Pixels::Rgb(c) => Scene::Rgb(c),
        }
    }
}

/// One annotation source read, renamed to the detector's classes and decoded (gray, or in
/// colour).
struct Photos {
    annotations: Annotations,
    pixels: Vec<Pixels>,
}

fn read_source(
    root: &Path,
    src: &AnnotationSource,
    exp: &RealDetectorExperiment,
    max_images: Option<usize>,
    origin: &Path,
) -> Result<Photos> {
    let ann_path = inside(root, &src.annotations, origin)?;
    let images = match &src.images {
        Some(i) => Some(inside(root, i, origin)?),
        None => None,
    };
    let mut annotations = match &src.split {
        Some(split) => read_voc_split(&ann_path, images.as_deref(), Some(split))?,
        None => read_annotations(&ann_path, images.as_deref())?,
    };
    annotations.rename_classes(&exp.class_map());
    if let Some(n) = max_images {
        annotations.images.truncate(n);
    }
    let pixels = (annotations.images.iter())
        .map(|img| decode(img, exp.color))
        .collect::<Result<Vec<_>>>()?;
    Ok(Photos {
        annotations,
        pixels,
    })
}

fn decode(img: &AnnotatedImage, colour: bool) -> Result<Pixels> {
    let decoded = super::annotated::decode_checked(img)?;
    Ok(match colour {
        true => Pixels::Rgb(decoded.to_rgb8()),
        false => Pixels::Gray(decoded.to_luma8()),
    })
}

/// A box in whole pixels, inside the `w×h` image (at least one pixel).
fn pixel_box(b: &crate::data::annotations::LabeledBox, w: u32, h: u32) -> BlockBox {
    let x = (b.x.round().max(0.0) as u32).min(w - 1);
    let y = (b.y.round().max(0.0) as u32).min(h - 1);
    BlockBox {
        x,
        y,
        w: (b.w.round().max(1.0) as u32).min(w - x),
        h: (b.h.round().max(1.0) as u32).min(h - y),
    }
}

/// The photo's boxes of the detector's classes: positives (class index) and boxes only to
/// keep clear of (too small, crowd).
fn labelled<'a>(
    img: &AnnotatedImage,
    pixels: &'a Pixels,
    classes: &[String],
    min_side: u32,
) -> LabelledScene<'a> {
    let image = pixels.scene();
    let (w, h) = image.dimensions();
    let (mut objects, mut avoid) = (vec![], vec![]);
    for b in &img.boxes {
        let Some(class) = classes.iter().position(|c| norm(c) == norm(&b.class)) else {
            continue;
        };
        let pb = pixel_box(b, w, h);
        if b.ignore || pb.w.min(pb.h) < min_side {
            avoid.push(pb);
        } else {
            objects.push((pb, class));
        }
    }
    LabelledScene {
        image,
        objects,
        avoid,
    }
}

/// The rooms of `r` whose items name none of `r.exclude`, decoded to gray.
fn negative_rooms(
    root: &Path,
    r: &RoomNegatives,
    max_images: Option<usize>,
    origin: &Path,
) -> Result<Vec<GrayImage>> {
    let index = inside(root, &r.index, origin)?;
    let folder = inside(root, &r.folder, origin)?;
    let rooms: UniqueEntries<serde_json::Value> =
        serde_json::from_str(&crate::io::read_text(&index)?).map_err(|e| {
            Error::format(&index, format!("not an object of rooms, each once: {e}"))
        })?;
    // In the order of their names, as a data set's photos are.
    let mut rooms = rooms.0;
    rooms.sort_by(|a, b| a.0.cmp(&b.0));
    let mut out = vec![];
    for (name, room) in &rooms {
        let items = room
            .get("items")
            .and_then(|v| v.as_array())
            .ok_or_else(|| {
                Error::format(&index, format!("room {}: no `items` list", excerpt(name)))
            })?;
        let names = items.iter().filter_map(|v| v.as_str());
        if names
            .clone()
            .any(|i| r.exclude.iter().any(|x| i.contains(x.as_str())))
        {
            continue;
        }
        if max_images.is_some_and(|n| out.len() >= n) {
            break;
        }
        let file = inside(&folder, name, &index)?;
        out.push(crate::data::decode_image(&file)?.to_luma8());
    }
    Ok(out)
}

/// The product photos of the classes that have a folder, labelled in the detector's classes.
fn products(
    root: &Path,
    dir: &str,
    exp: &RealDetectorExperiment,
    origin: &Path,
) -> Result<Dataset<f32>> {
    let dir = inside(root, dir, origin)?;
    let present: Vec<String> = (exp.classes.iter())
        .filter(|c| dir.join(c).is_dir())
        .cloned()
        .collect();
    let side = exp.input_side;
    if present.is_empty() {
        return Ok(empty_objects(exp));
    }
    let d = crate::data::load_image_folder_classes::<f32>(&dir, &present, side)?;
    let to_model: Vec<usize> = (present.iter())
        .map(|c| {
            exp.classes
                .iter()
                .position(|m| m == c)
                .expect("a class of the list")
        })
        .collect();
    Ok(Dataset {
        labels: d.labels.iter().map(|&l| to_model[l]).collect(),
        class_names: exp.classes.clone(),
        ..d
    })
}

fn empty_objects(exp: &RealDetectorExperiment) -> Dataset<f32> {
    let side = exp.input_side;
    Dataset {
        inputs: Array2::zeros((0, side * side)),
        labels: vec![],
        class_names: exp.classes.clone(),
        image_size: Some((side, side)),
    }
}

/// What one `detector` run produced.
pub struct RealDetectorSummary {
    pub report: RealDetectorReport,
    pub val: Vec<AnnotatedReport>,
}

/// Trains the detector of `exp` on the photos under `data` into `opts.out` (`model/`,
/// `report.json`, `val_<i>.json` and `val_<i>_pr.png`).
pub fn run(
    exp: &RealDetectorExperiment,
    data: &Path,
    test: Option<&Path>,
    config_origin: &Path,
    opts: &RunOptions,
    obs: &mut dyn Observer,
) -> Result<RealDetectorSummary> {
    let start = Instant::now();
    // `[features] from` in a config: the other `[features]` fields become the directory's.
    let borrowed;
    let exp = match &exp.features.from {
        Some(dir) => {
            let mut e = exp.clone();
            e.borrow_features(dir)?;
            borrowed = e;
            &borrowed
        }
        None => exp,
    };
    let out = opts.out.as_path();
    let model_dirs = dirs(out, &["model"]);
    opts.checkpoints.check(&model_dirs)?;
    if !data.is_dir() {
        bail!("{}: the data folder does not exist", data.display());
    }
    check_paths(exp, data, config_origin)?;
    super::check_run_mode(out, opts.quick)?;
    // Written aside and swapped in whole: never a new model beside an earlier report.json.
    let summary = super::staged_results(out, |out| {
        run_into(
            exp,
            data,
            test,
            config_origin,
            opts,
            out,
            &model_dirs,
            obs,
            start,
        )
    })?;
    opts.checkpoints.finish(&model_dirs)?;
    Ok(summary)
}

/// [`run`] into the staged folder `out`; the checkpoints in `model_dirs` (of `opts.out`).
#[allow(clippy::too_many_arguments)]
fn run_into(
    exp: &RealDetectorExperiment,
    data: &Path,
    test: Option<&Path>,
    config_origin: &Path,
    opts: &RunOptions,
    out: &Path,
    model_dirs: &[std::path::PathBuf],
    obs: &mut dyn Observer,
    start: Instant,
) -> Result<RealDetectorSummary> {
    super::write_resolved_config(out, opts, exp)?;
    let max_images = opts.quick.then_some(exp.quick.max_images);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (crop_seed, train_seed, mine_seed, bench_seed): (u64, u64, u64, u64) =
        (rng.random(), rng.random(), rng.random(), rng.random());
    // Drawn after the others, so that a run without these options draws as before.
    let (augment_seed, calibration_seed): (u64, u64) = (rng.random(), rng.random());
    let val_seed: u64 = rng.random();

    let train: Vec<Photos> = (exp.data.train.iter())
        .map(|s| read_source(data, s, exp, max_images, config_origin))
        .collect::<Result<_>>()?;
    let (train, val_photos) = match exp.data.val_share {
        Some(share) => {
            let (kept, held) = hold_out(train, share, val_seed);
            (kept, vec![held])
        }
        None => {
            let val =
                (exp.data.val.iter()).map(|s| read_source(data, s, exp, max_images, config_origin));
            (
                train,
                val.map(|p| p.map(|p| p.annotations))
                    .collect::<Result<_>>()?,
            )
        }
    };
    let rooms = match &exp.data.rooms {
        Some(r) => negative_rooms(data, r, max_images, config_origin)?,
        None => vec![],
    };
    let objects = match &exp.data.products {
        Some(p) => products(data, p, exp, config_origin)?,
        None => empty_objects(exp),
    };
    let mut localizer = exp.localizer.clone();
    localizer.aspect_ratios = aspect_ratios(&train, exp);
    let all_scenes: Vec<LabelledScene> = (train.iter())
        .flat_map(|p| p.annotations.images.iter().zip(&p.pixels))
        .map(|(img, g)| labelled(img, g, &exp.classes, exp.min_object_side))
        .collect();
    localizer.grid = exp
        .grid
        .as_ref()
        .map(|g| grid_of(g, &all_scenes, exp.classes.len()));
    let (scenes, calibration_scenes) = split_for_calibration(all_scenes, exp, calibration_seed);
    check_blocks_memory(exp, &scenes, objects.len(), rooms.len(), config_origin)?;
    let mut data_set = training_set(exp, &objects, &scenes, &rooms, &localizer, crop_seed)?;
    if let Some(a) = &exp.augment {
        augment_positives(&mut data_set, a, augment_seed)?;
    }
    let counts = class_counts(&data_set);
    super::check_training_classes(
        &data_set,
        &format!("{}: the detector's training set", config_origin.display()),
        obs,
    )?;
    let negative_photos = scenes.iter().filter(|s| is_negative(s)).count();
    obs.note(&format!(
        "detector: {} training images from {} photos ({negative_photos} without the objects), \
         {} product photos and {} rooms; {} photos held out for the calibration",
        data_set.len(),
        scenes.len(),
        objects.len(),
        rooms.len(),
        calibration_scenes.len()
    ));
    let features = Prepared::load(&exp.features)?;
    let channels = features.borrowed_channels().unwrap_or(scene_channels(exp));
    if channels != scene_channels(exp) && exp.color {
        bail!(
            "{}: color = true needs RGB features; the borrowed ones read {channels} channel(s)",
            config_origin.display()
        );
    }
    let mut data_set = with_channels(data_set, channels);
    let network = exp.trained_network();
    let ck = NetworkCheckpoints {
        args: &opts.checkpoints,
        dir: Some(model_dirs[0].clone()),
        network: "detector".into(),
    };
    obs.network("detector:");
    let mut trained =
        train_and_evaluate_with(&data_set, None, &network, &features, train_seed, obs, &ck)?;
    let mined = match &exp.mining {
        Some(m) => {
            let mut rng = ChaCha8Rng::seed_from_u64(mine_seed);
            let room_scenes = match &exp.data.rooms {
                Some(r) if r.mine => empty_scenes(&rooms),
                _ => vec![],
            };
            let mut mining_scenes: Vec<LabelledScene> = scenes.iter().map(same_scene).collect();
            mining_scenes.extend(room_scenes);
            mining_rounds(
                &mut trained,
                &mut data_set,
                &mining_scenes,
                &localizer,
                m,
                &network,
                &mut rng,
                obs,
            )?
        }
        None => 0,
    };
    let calibration = match &exp.calibration {
        Some(c) => {
            let (fitted, thin) = calibrate_detector(
                &mut trained.model,
                exp,
                c,
                &calibration_scenes,
                &localizer,
                calibration_seed,
            )?;
            if let Some(w) = thin {
                obs.warning(&w);
            }
            obs.note(&format!(
                "detector: calibrated on {} blocks of {} photos: NLL {:.3} → {:.3}, ECE {:.3} → {:.3}",
                fitted.examples,
                calibration_scenes.len(),
                fitted.nll_before,
                fitted.nll_after,
                fitted.ece_before,
                fitted.ece_after
            ));
            trained.model.training["calibration"] = serde_json::to_value(&fitted)?;
            Some(fitted)
        }
        None => None,
    };
    if let Some(g) = &localizer.grid {
        trained.model.training["grid"] = serde_json::to_value(g)?;
    }
    // What `localize --all` and `localize-bench` default to on this model.
    trained.model.training[SUPPRESSION] = serde_json::to_value(&exp.ap_settings().all)?;
    if exp.color {
        trained.model.training[SCENE_COLOR] = true.into();
    }
    save_trained(&trained, &out.join("model"), "detector")?;
    let (thresholds, chosen, val) = choose_and_report(
        exp,
        &val_photos,
        &trained.model,
        &localizer,
        bench_seed,
        obs,
    )?;
    // An earlier run of more validation sets wrote val_<i> files for i past this run's.
    for i in val.len().. {
        let (json, pr) = (
            out.join(format!("val_{i}.json")),
            out.join(format!("val_{i}_pr.png")),
        );
        if !json.exists() && !pr.exists() {
            break;
        }
        crate::io::remove_stale(&json)?;
        crate::io::remove_stale(&pr)?;
    }
    let mut summaries = vec![];
    for (i, r) in val.iter().enumerate() {
        let json = out.join(format!("val_{i}.json"));
        write_annotated_bench(r, Some(&json), Some(&out.join(format!("val_{i}_pr.png"))))?;
        summaries.push(ValSummary {
            annotations: r.annotations.clone(),
            report: format!("val_{i}.json"),
            searches: r.searches,
            search_rate: r.search_rate,
            mean_ap50: r.mean_ap50,
            median_ms: r.time_ms_all.as_ref().map(|s| s.median),
            summary: annotated_summary(r),
        });
    }
    let test = match test {
        Some(path) => Some(score_test(
            exp,
            path,
            &trained.model,
            &localizer,
            chosen,
            bench_seed,
            out,
        )?),
        None => {
            // No test photos this time: an earlier run's scores are not this model's.
            crate::io::remove_stale(&out.join("test.json"))?;
            crate::io::remove_stale(&out.join("test_pr.png"))?;
            None
        }
    };
    let report = RealDetectorReport {
        test,
        classes: exp.classes.clone(),
        training_images: counts,
        train_photos: scenes.len(),
        negative_rooms: rooms.len(),
        negative_photos,
        calibration_photos: calibration_scenes.len(),
        mined,
        calibration,
        features_from: trained.model.training.get("features_from").cloned(),
        aspect_ratios: localizer.aspect_ratios.clone(),
        grid: localizer.grid.clone(),
        thresholds,
        chosen_threshold: chosen,
        val: summaries,
        seconds: start.elapsed().as_secs_f64(),
    };
    write_json(&out.join("report.json"), &report)?;
    Ok(RealDetectorSummary { report, val })
}

/// Scores `model` on the test photos `path` (a VOC set or annotation folder: its `test` split
/// when `ImageSets/Main/test.txt` is there, else every image; or any annotation file
/// `localize-bench` reads) at the chosen threshold; writes `test.json` and `test_pr.png`.
fn score_test(
    exp: &RealDetectorExperiment,
    path: &Path,
    model: &crate::data::model_io::Model<f32>,
    localizer: &LocalizerConfig,
    threshold: f64,
    seed: u64,
    out: &Path,
) -> Result<TestSummary> {
    let voc = path.join("Annotations");
    let lists = match voc.is_dir() {
        true => path.join("ImageSets/Main/test.txt"),
        false => path
            .parent()
            .unwrap_or(path)
            .join("ImageSets/Main/test.txt"),
    };
    let mut ann = match (
        path.is_dir() && !path.join(synth::SCENES_FILE).exists(),
        lists.is_file(),
    ) {
        (true, true) => read_voc_split(path, None, Some("test"))?,
        _ => read_annotations(path, None)?,
    };
    ann.rename_classes(&exp.class_map());
    let cfg = LocalizerConfig {
        threshold,
        ..localizer.clone()
    };
    let r = bench_annotations(model, &ann, &cfg, &exp.ap_settings(), seed, None)
        .context("scoring the detector on the test photos")?;
    write_annotated_bench(
        &r,
        Some(&out.join("test.json")),
        Some(&out.join("test_pr.png")),
    )?;
    let ap = (exp.classes.iter())
        .map(|c| {
            let found = r.per_class.iter().find(|p| norm(&p.class) == norm(c));
            (c.clone(), found.and_then(|p| p.ap50))
        })
        .collect();
    Ok(TestSummary {
        annotations: path.display().to_string(),
        images: r.images,
        map: r.mean_ap50,
        ap,
        search_rate: r.search_rate,
        median_ms_per_photo: r.all_time_ms.as_ref().map(|s| s.median),
        summary: annotated_summary(&r),
    })
}

/// Refuses, before any work, a `[data]` path that would leave `data`.
fn check_paths(exp: &RealDetectorExperiment, data: &Path, origin: &Path) -> Result<()> {
    let d = &exp.data;
    let sources = d.train.iter().chain(&d.val);
    let mut names: Vec<&String> = sources
        .flat_map(|s| std::iter::once(&s.annotations).chain(&s.images))
        .collect();
    names.extend(&d.products);
    if let Some(r) = &d.rooms {
        names.extend([&r.index, &r.folder]);
    }
    for n in names {
        inside(data, n, origin)?;
    }
    Ok(())
}

/// The localizer's aspect ratios: `exp.aspect_ratios` quantiles of the training boxes of
/// the detector's classes (none: squares).
fn aspect_ratios(train: &[Photos], exp: &RealDetectorExperiment) -> Vec<f64> {
    if exp.aspect_ratios == 0 {
        return vec![];
    }
    let images = (train.iter().flat_map(|p| p.annotations.images.iter()))
        .map(|img| AnnotatedImage {
            boxes: (img.boxes.iter())
                .filter(|b| exp.classes.iter().any(|c| norm(c) == norm(&b.class)))
                .cloned()
                .collect(),
            ..img.clone()
        })
        .collect();
    let ann = Annotations {
        source: PathBuf::new(),
        images,
    };
    ann.aspect_quantiles(exp.aspect_ratios)
}

/// The grid of `g` over the positives of `scenes`: each class' shapes from its boxes, none for
/// the background (class `classes`).
fn grid_of(g: &GridConfig, scenes: &[LabelledScene], classes: usize) -> GridSearch {
    let mut boxes: Vec<Vec<(f64, f64)>> = vec![vec![]; classes + 1];
    for (b, c) in scenes.iter().flat_map(|s| &s.objects) {
        boxes[*c].push((f64::from(b.w), f64::from(b.h)));
    }
    GridSearch {
        shapes: (boxes.iter())
            .map(|b| class_shapes(b, g.sizes, g.aspects))
            .collect(),
        stride: g.stride,
    }
}

/// The blocks of the photos and the rooms, and the product photos.
fn training_set(
    exp: &RealDetectorExperiment,
    objects: &Dataset<f32>,
    scenes: &[LabelledScene],
    rooms: &[GrayImage],
    localizer: &LocalizerConfig,
    seed: u64,
) -> Result<Dataset<f32>> {
    let sampling = exp.sampling.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = exp.input_side;
    let c = scene_channels(exp);
    let mut set = detector_dataset(
        objects, true, scenes, &sampling, localizer, side, c, &mut rng,
    )?;
    // More background blocks (no product photos) of `extra` scenes, appended to the set.
    let append_background = |set: &mut Dataset<f32>,
                             extra: &[LabelledScene],
                             sampling: &BlockSampling,
                             rng: &mut ChaCha8Rng|
     -> Result<()> {
        let more = detector_dataset(objects, false, extra, sampling, localizer, side, c, rng)?;
        set.inputs.append(Axis(0), more.inputs.view())?;
        set.labels.extend(more.labels);
        Ok(())
    };
    if let Some(r) = &exp.data.rooms {
        let room_scenes = empty_scenes(rooms);
        let room_sampling = BlockSampling {
            background_per_scene: r.blocks_per_room,
            ..sampling
        };
        append_background(&mut set, &room_scenes, &room_sampling, &mut rng)?;
    }
    let extra_per_photo = exp.data.background_per_negative_photo;
    if extra_per_photo > 0 {
        let negatives: Vec<LabelledScene> = (scenes.iter())
            .filter(|s| is_negative(s))
            .map(same_scene)
            .collect();
        let negative_sampling = BlockSampling {
            background_per_scene: extra_per_photo,
            ..exp.sampling.clone()
        };
        append_background(&mut set, &negatives, &negative_sampling, &mut rng)?;
    }
    Ok(set)
}

/// Refuses, before any block is cut, a training set whose blocks would exceed the memory
/// limit: the `[sampling]` blocks of every photo, the product photos, their `[augment]`
/// views, the `[data.rooms]` blocks, the `background_per_negative_photo` blocks and the
/// blocks the `[mining]` rounds add, each `input_side²` f32 per channel (3 for borrowed
/// features, which may be RGB) and held twice (the rows and the network's inputs), with the
/// `[mining] blocks_per_scene` blocks of one photo classified at a time.
fn check_blocks_memory(
    exp: &RealDetectorExperiment,
    scenes: &[LabelledScene],
    products: usize,
    rooms: usize,
    origin: &Path,
) -> Result<()> {
    let n = |v: usize| v as u64;
    let s = &exp.sampling;
    let objects: u64 = scenes.iter().map(|sc| n(sc.objects.len())).sum();
    let negatives = n(scenes.iter().filter(|sc| is_negative(sc)).count());
    let positives = objects
        .saturating_mul(n(s.crops_per_object))
        .saturating_add(n(products));
    let views = exp
        .augment
        .as_ref()
        .map_or(0, |a| u64::from(a.flips).saturating_add(n(a.crops)));
    let room_blocks = exp
        .data
        .rooms
        .as_ref()
        .map_or(0, |r| n(rooms).saturating_mul(n(r.blocks_per_room)));
    let mining_scenes = n(scenes.len()).saturating_add(match &exp.data.rooms {
        Some(r) if r.mine => n(rooms),
        _ => 0,
    });
    let (mined, classified) = exp.mining.as_ref().map_or((0, 0), |m| {
        let mined = n(m.rounds)
            .saturating_mul(mining_scenes)
            .saturating_mul(n(m.per_scene))
            .saturating_mul(2);
        (mined, n(m.blocks_per_scene))
    });
    let parts = [
        (
            "[sampling]",
            objects
                .saturating_mul(n(s.crops_per_object).saturating_add(n(s.near_misses_per_object)))
                .saturating_add(n(scenes.len()).saturating_mul(n(s.background_per_scene)))
                .saturating_add(n(products)),
        ),
        ("[augment]", positives.saturating_mul(views)),
        ("[data.rooms] blocks_per_room", room_blocks),
        (
            "[data] background_per_negative_photo",
            negatives.saturating_mul(n(exp.data.background_per_negative_photo)),
        ),
        ("[mining]", mined),
    ];
    let rows = parts.iter().fold(0u64, |a, (_, r)| a.saturating_add(*r));
    let channels = if exp.features.from.is_some() {
        3
    } else {
        scene_channels(exp) as u64
    };
    let row_bytes = n(exp.input_side)
        .saturating_mul(n(exp.input_side))
        .saturating_mul(channels * 4);
    let bytes = rows
        .saturating_add(classified)
        .saturating_mul(row_bytes)
        .saturating_mul(2);
    let (most, _) = parts
        .iter()
        .max_by_key(|(_, r)| *r)
        .copied()
        .unwrap_or_default();
    let classified = match classified {
        0 => String::new(),
        c => format!(" and {c} [mining] blocks_per_scene"),
    };
    crate::io::check_memory(
        &format!(
            "{}: the detector's {rows} training blocks (the most from {most}){classified}",
            origin.display()
        ),
        bytes,
    )?;
    Ok(())
}

/// A photo holding no box of the classes, not even one to keep clear of.
fn is_negative(scene: &LabelledScene) -> bool {
    scene.objects.is_empty() && scene.avoid.is_empty()
}

/// A copy of the scene's description (the image borrowed).
fn same_scene<'a>(s: &LabelledScene<'a>) -> LabelledScene<'a> {
    LabelledScene {
        image: s.image,
        objects: s.objects.clone(),
        avoid: s.avoid.clone(),
    }
}

/// The rooms as scenes without objects.
fn empty_scenes(rooms: &[GrayImage]) -> Vec<LabelledScene<'_>> {
    (rooms.iter())
        .map(|image| LabelledScene {
            image: Scene::Gray(image),
            objects: vec![],
            avoid: vec![],
        })
        .collect()
}

/// The training photos less a `share` of them drawn with `seed` (at least one, never all),
/// and those held out, as one annotation set (`[data] val_share`).
fn hold_out(train: Vec<Photos>, share: f64, seed: u64) -> (Vec<Photos>, Annotations) {
    let n: usize = train.iter().map(|p| p.pixels.len()).sum();
    let held = ((share * n as f64).round() as usize).clamp(1, n.saturating_sub(1).max(1));
    let mut order: Vec<usize> = (0..n).collect();
    rand::seq::SliceRandom::shuffle(&mut order[..], &mut ChaCha8Rng::seed_from_u64(seed));
    let mut out = vec![false; n];
    for &i in &order[..held] {
        out[i] = true;
    }
    let source = train
        .first()
        .map(|p| p.annotations.source.clone())
        .unwrap_or_default();
    let mut val = Annotations {
        source,
        images: vec![],
    };
    let mut flags = out.into_iter();
    let kept = (train.into_iter())
        .map(|p| {
            let (mut images, mut pixels) = (vec![], vec![]);
            for (img, g) in p.annotations.images.into_iter().zip(p.pixels) {
                match flags.next() == Some(true) {
                    true => val.images.push(img),
                    false => {
                        images.push(img);
                        pixels.push(g);
                    }
                }
            }
            let annotations = Annotations {
                images,
                ..p.annotations
            };
            Photos {
                annotations,
                pixels,
            }
        })
        .collect();
    (kept, val)
}

/// The training photos, and the `[calibration] photos` share of them drawn with `seed` and
/// held out (in their order; none without `[calibration]`).
fn split_for_calibration<'a>(
    scenes: Vec<LabelledScene<'a>>,
    exp: &RealDetectorExperiment,
    seed: u64,
) -> (Vec<LabelledScene<'a>>, Vec<LabelledScene<'a>>) {
    let Some(c) = &exp.calibration else {
        return (scenes, vec![]);
    };
    let n = scenes.len();
    let held = ((c.photos * n as f64).round() as usize).min(n.saturating_sub(1));
    let mut order: Vec<usize> = (0..n).collect();
    rand::seq::SliceRandom::shuffle(&mut order[..], &mut ChaCha8Rng::seed_from_u64(seed));
    let mut out = vec![false; n];
    for &i in &order[..held] {
        out[i] = true;
    }
    let (mut kept, mut calibration) = (vec![], vec![]);
    for (s, o) in scenes.into_iter().zip(out) {
        if o {
            calibration.push(s);
        } else {
            kept.push(s);
        }
    }
    (kept, calibration)
}

/// The channels of the training blocks as cut from the photos: 3 with `color`, else 1.
fn scene_channels(exp: &RealDetectorExperiment) -> usize {
    if exp.color {
        3
    } else {
        1
    }
}

/// The gray `data` with each pixel given to `channels` channels (channels last); `data`
/// itself when it has them.
fn with_channels(data: Dataset<f32>, channels: usize) -> Dataset<f32> {
    if data.channels() == channels {
        return data;
    }
    Dataset {
        inputs: Array2::from_shape_vec(
            (data.len(), data.n_features() * channels),
            channels_last(
                &[data.inputs.as_slice().expect("a standard matrix")],
                channels,
            ),
        )
        .expect("the gray rows' size times the channels"),
        ..data
    }
}

fn class_counts(set: &Dataset<f32>) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for &l in &set.labels {
        *counts.entry(set.class_names[l].clone()).or_insert(0) += 1;
    }
    counts
}

/// Appends the `[augment]` views of every positive (every row not of the last class,
/// background) of the `side×side` `set` (every channel alike): its mirror image, then `a.crops` random
/// crops, image after image; draws from `seed`.
fn augment_positives(set: &mut Dataset<f32>, a: &Augmentation, seed: u64) -> Result<()> {
    let (side, _) = set.image_size.context("the detector's rows are images")?;
    let channels = set.channels();
    let background = set.n_classes() - 1;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut rows, mut labels) = (Vec::new(), Vec::new());
    for (row, &label) in set.inputs.rows().into_iter().zip(&set.labels) {
        if label == background {
            continue;
        }
        let planes = (0..channels)
            .map(|k| {
                let pixels = row.iter().skip(k).step_by(channels);
                let bytes = pixels.map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8);
                GrayImage::from_vec(side as u32, side as u32, bytes.collect())
                    .context("a positive's row")
            })
            .collect::<Result<Vec<_>>>()?;
        let blocks: Vec<BlockBox> = (0..a.crops)
            .map(|_| random_crop(side as u32, a.crop_fraction, &mut rng))
            .collect();
        let mut views = vec![vec![]; channels];
        for (plane, views) in planes.iter().zip(&mut views) {
            if a.flips {
                let flipped = image::imageops::flip_horizontal(plane);
                let v = flipped.as_raw().iter().map(|&v| f32::from(v) / 255.0);
                views.push(Array2::from_shape_vec((1, side * side), v.collect())?);
            }
            views.push(extract_blocks::<f32>(plane, &blocks, side, Resample::Area)?);
        }
        let views = (views.iter())
            .map(|v| ndarray::concatenate(Axis(0), &v.iter().map(|m| m.view()).collect::<Vec<_>>()))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let n = views[0].nrows();
        let views: Vec<&[f32]> = views
            .iter()
            .map(|v| v.as_slice().expect("a standard matrix"))
            .collect();
        rows.extend(channels_last(&views, channels));
        labels.extend(std::iter::repeat_n(label, n));
    }
    let extra = Array2::from_shape_vec((labels.len(), side * side * channels), rows)?;
    set.inputs.append(Axis(0), extra.view())?;
    set.labels.extend(labels);
    Ok(())
}

/// A square of side `(1 − u·fraction)·side` (u uniform in [0, 1], at least 1 pixel) at a
/// uniform position inside the `side×side` image.
fn random_crop(side: u32, fraction: f64, rng: &mut impl Rng) -> BlockBox {
    let u: f64 = rng.random_range(0.0..=1.0);
    let c = ((1.0 - u * fraction) * f64::from(side)).round().max(1.0) as u32;
    let c = c.min(side);
    BlockBox {
        x: rng.random_range(0..=side - c),
        y: rng.random_range(0..=side - c),
        w: c,
        h: c,
    }
}

/// Fits `[calibration]` on the blocks of the held-out photos (cut as the training blocks
/// are, `[sampling]`, without augmentation) and folds it into the model's head.
fn calibrate_detector(
    model: &mut crate::data::model_io::Model<f32>,
    exp: &RealDetectorExperiment,
    c: &CalibrationConfig,
    scenes: &[LabelledScene],
    localizer: &LocalizerConfig,
    seed: u64,
) -> Result<(Calibration, Option<String>)> {
    if scenes.is_empty() {
        bail!("calibration: no training photo held out (too few photos for `photos`)");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xCA11);
    let no_objects = empty_objects(exp);
    let set = detector_dataset(
        &no_objects,
        false,
        scenes,
        &exp.sampling,
        localizer,
        exp.input_side,
        scene_channels(exp),
        &mut rng,
    )?;
    let set = with_channels(set, model.preprocessing.channels());
    let thin = thin_calibration(&set)?;
    let inputs = model.inputs(set.inputs.view()).into_owned();
    let optimizer = crate::optim::OptimizerConfig {
        max_iterations: c.max_iterations,
        ..Default::default()
    };
    let fitted = calibrate(
        &mut model.network,
        inputs.view(),
        &set.labels,
        c.l2,
        &optimizer,
    )?;
    Ok((fitted, thin))
}

/// The fewest calibration blocks of a class below which the fitted map is said to be thin.
pub const MIN_CALIBRATION_BLOCKS: usize = 10;

/// Refuses a calibration set with fewer blocks than the map has parameters (2 per class:
/// fitted on one block, it only memorizes that block's label, and the map folded into the
/// head would skew every search); returns the warning for a class under
/// [`MIN_CALIBRATION_BLOCKS`] blocks.
fn thin_calibration(set: &Dataset<f32>) -> Result<Option<String>> {
    let classes = set.class_names.len();
    let n = set.labels.len();
    if n < 2 * classes {
        bail!(
            "calibration: {n} blocks from the held-out photos, fewer than the {} parameters \
             of the map (2 per class); hold out more photos ([calibration] photos) or drop \
             [calibration]",
            2 * classes
        );
    }
    let mut counts = vec![0usize; classes];
    for &l in &set.labels {
        counts[l] += 1;
    }
    let (fewest, class) = counts
        .iter()
        .zip(&set.class_names)
        .min_by_key(|(c, _)| **c)
        .map(|(c, name)| (*c, name.clone()))
        .unwrap_or_default();
    Ok((fewest < MIN_CALIBRATION_BLOCKS).then(|| {
        format!(
            "warning: calibration: class {class} has {fewest} of the {n} held-out blocks \
             (fewer than {MIN_CALIBRATION_BLOCKS}): the map folded into the head may over-fit \
             them; hold out more photos ([calibration] photos)"
        )
    }))
}

/// Benches the detector on every validation source at each threshold of `[choose]`, keeps
/// the best search rate over all their searches (ties: the higher threshold), and returns
/// the rates, the choice and the reports at it.
#[allow(clippy::too_many_arguments)]
fn choose_and_report(
    exp: &RealDetectorExperiment,
    val: &[Annotations],
    model: &crate::data::model_io::Model<f32>,
    localizer: &LocalizerConfig,
    seed: u64,
    obs: &mut dyn Observer,
) -> Result<(Vec<ThresholdRate>, f64, Vec<AnnotatedReport>)> {
    let mut thresholds: Vec<f64> = exp.choose.thresholds.clone();
    thresholds.sort_by(|a, b| b.total_cmp(a));
    // (search rate, threshold) of the best threshold so far. Only the searches depend on the
    // threshold (the AP pass keeps every box from its own), so they alone are run for each.
    let mut best: Option<(f64, f64)> = None;
    let mut rates = vec![];
    // runs[source][threshold]: every threshold's searches of a photo share its pyramid.
    obs.note(&format!(
        "detector: searching the validation photos at {} thresholds",
        thresholds.len()
    ));
    let runs = (val.iter())
        .map(|a| annotated_searches(model, a, localizer, &thresholds, seed))
        .collect::<Result<Vec<_>>>()
        .context("searching the validation photos")?;
    for (k, &t) in thresholds.iter().enumerate() {
        let runs: Vec<&Vec<_>> = runs.iter().map(|r| &r[k]).collect();
        let searches: usize = runs.iter().map(|r| r.len()).sum();
        let correct = runs
            .iter()
            .flat_map(|r| r.iter())
            .filter(|r| r.correct)
            .count();
        let rate = (searches > 0).then(|| correct as f64 / searches as f64);
        obs.note(&format!(
            "detector: threshold {t}: search rate {} over {searches} validation searches",
            rate.map_or("n/a".into(), |r| format!("{:.1}%", 100.0 * r))
        ));
        rates.push(ThresholdRate {
            threshold: t,
            searches,
            search_rate: rate,
        });
        let r = rate.unwrap_or(0.0);
        if best.as_ref().is_none_or(|(b, _)| r > *b) {
            best = Some((r, t));
        }
    }
    let (_, chosen) = best.expect("at least one threshold");
    let cfg = LocalizerConfig {
        threshold: chosen,
        ..localizer.clone()
    };
    let reports = (val.iter())
        .map(|a| bench_annotations(model, a, &cfg, &exp.ap_settings(), seed, None))
        .collect::<Result<Vec<_>>>()
        .context("benching the detector on the validation photos")?;
    Ok((rates, chosen, reports))
}
