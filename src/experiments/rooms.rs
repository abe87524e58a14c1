//! `bidirnet rooms`: the thesis' Table 2 (chapter 5: place classifier alone, Case 1, Case 2)
//! on the real IKEA room photos, in stratified K-fold cross-validation.
//!
//! For each fold `f` (training rooms `T_f`, test rooms `V_f`):
//! 1. Algorithm 1 builds `M` from the `(place, object set)` labels of `T_f` (products mapped
//!    to object classes by `experiments/rooms.toml`);
//! 2. a stacked sparse auto-encoder classifier learns the place from the whole photos of
//!    `T_f`; its softmax on `V_f` is `pred_s`;
//! 3. the object evidence `pred_o` of each test room is either the labelled products
//!    (**oracle**: 1 for each object class present, 0 otherwise) or what the randomized block
//!    localizer finds (**localizer**: for each object class `o` the detector knows, the
//!    highest probability `max_b P(o | b)` over the blocks `b` of its search for `o`, i.e.
//!    the hit's probability when one reached the threshold; 0 for the classes it cannot
//!    detect);
//! 4. [`crate::fusion::scores::evaluate`] scores the place classifier, Case 1
//!    (`argmax M·pred_o`) and Case 2 (Algorithm 2, top 3) into a Table 2.
//!
//! Then [`crate::fusion::scores::summarize_folds`] gives each figure's mean ± standard
//! deviation over the folds. Each fold's inputs are written in `bidirnet fuse`'s CSV formats.

mod mapping;

use super::checkpoints::NetworkCheckpoints;
use super::detector::{detector_dataset, BlockSampling, LabelledScene};
use super::front_end::{FrontEnd, Prepared};
use super::trained::{train_and_evaluate, train_and_evaluate_with};
use super::{Observer, RunOptions};
use crate::data::annotations::UniqueEntries;
use crate::data::{
    decode_image, image_to_input, load_image_folder_classes, preprocess_channels, Dataset,
};
use crate::eval::folds::{fold_split, stratified_folds};
use crate::fusion::bam::Association;
use crate::fusion::scores::{
    evaluate, summarize_folds, summary_markdown, training_labels_csv, FusionInputs, MethodSummary,
    Table2,
};
use crate::io::{write_atomic, write_json};
use crate::network::stack::StackedNetwork;
use crate::training::features::FeaturesConfig;
use crate::training::train::TrainConfig;
use crate::vision::localize::{localize, LocalizerConfig};
use anyhow::{bail, Context, Result};
use image::GrayImage;
use mapping::{ObjectRule, ProductMapping};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

const ROOMS: &str = include_str!("../../experiments/rooms.toml");

/// The thesis' Table 2 (Places205 and SSD): method, label, recall, precision, F1, accuracy.
pub const THESIS_TABLE2: [(&str, &str, f64, f64, f64, f64); 3] = [
    (
        "scene_classifier",
        "Places205",
        0.5286,
        0.9433,
        0.6775,
        0.948,
    ),
    (
        "case1",
        "SSD with Correlation Matrix",
        0.6714,
        0.8236,
        0.7398,
        0.953,
    ),
    (
        "case2",
        "SSD with Correlation Matrix and Places205",
        0.8561,
        0.9232,
        0.8890,
        0.9786,
    ),
];

/// The two sources of object evidence, in report order.
const EVIDENCE: [&str; 2] = ["oracle", "localizer"];

/// `experiments/rooms.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomsExperiment {
    pub name: String,
    pub reproduces: String,
    pub expects: String,
    pub seed: u64,
    pub folds: usize,
    pub top_k: usize,
    /// The room labels, relative to `--data`.
    pub rooms_file: String,
    /// The room photos, relative to `--data`.
    pub rooms_folder: String,
    /// The places kept (the scene classes, in this order); rooms of other places are dropped.
    pub places: Vec<String>,
    /// The object classes and the product names they take.
    pub objects: Vec<ObjectRule>,
    pub scene: SceneClassifierConfig,
    pub detector: RoomDetectorConfig,
    pub quick: RoomsQuick,
}

/// The place classifier.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneClassifierConfig {
    /// Room photos are resized to `image_size × image_size`.
    pub image_size: usize,
    /// Read the room photos in colour (RGB, channels last) instead of gray.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub color: bool,
    /// The front end between the photos and the network (`[scene.features]`; dense, the
    /// thesis' pixels, by default, and then not written to the resolved config).
    #[serde(default, skip_serializing_if = "FeaturesConfig::is_dense")]
    pub features: FeaturesConfig,
    pub network: TrainConfig,
}

impl SceneClassifierConfig {
    /// 3 for colour photos, else 1.
    pub fn channels(&self) -> usize {
        if self.color {
            3
        } else {
            1
        }
    }
}

/// A product-photo folder of the data and the object class its photos show.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProductClass {
    pub folder: String,
    pub object: String,
}

/// The object classifier searched for with the localizer.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomDetectorConfig {
    pub image_size: usize,
    pub products: Vec<ProductClass>,
    /// Background blocks cut from each training room whose labels hold no detectable class.
    pub background_per_room: usize,
    /// Rooms are shrunk to this width (aspect kept) before the search.
    pub room_width: u32,
    pub network: TrainConfig,
    /// `target` and `background` are set per search.
    pub localizer: LocalizerConfig,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomsQuick {
    pub hidden_sizes: Vec<usize>,
    pub max_iterations: usize,
    pub max_blocks: usize,
}

impl RoomsExperiment {
    pub fn builtin() -> crate::Result<Self> {
        crate::experiments::config::parse(ROOMS, "experiments/rooms.toml")
    }

    /// The place classifier's front end set by `front_end` (after [`Self::quick`] when
    /// `quick`: features it puts in place are shrunk the same way); borrowed features decide
    /// the photos' channels.
    pub fn apply_front_end(&mut self, front_end: &FrontEnd, quick: bool) -> Result<()> {
        let scene = &mut self.scene;
        let applied = front_end.apply_to_network(&mut scene.network, &mut scene.features)?;
        if let Some(c) = applied.channels {
            scene.color = c == 3;
        }
        if quick && !scene.features.is_dense() {
            scene.features = scene.features.clone().quick();
        }
        Ok(())
    }

    /// Both networks shrunk to `[quick]`'s sizes and iterations, shorter searches.
    pub fn quick(mut self) -> Self {
        for network in [&mut self.scene.network, &mut self.detector.network] {
            network.hidden_sizes = self.quick.hidden_sizes.clone();
            for o in network.stages_mut() {
                o.max_iterations = self.quick.max_iterations;
            }
        }
        if !self.scene.features.is_dense() {
            self.scene.features = self.scene.features.clone().quick();
        }
        self.detector.localizer.max_blocks = self.quick.max_blocks;
        self
    }

    /// The object index of each detector class (the order of `detector.products`).
    fn detectable(&self) -> Result<Vec<usize>> {
        self.detector
            .products
            .iter()
            .map(|p| {
                self.objects
                    .iter()
                    .position(|o| o.class == p.object)
                    .with_context(|| {
                        format!(
                            "detector product folder '{}' is the object '{}', which is not an \
                             [[objects]] class",
                            p.folder, p.object
                        )
                    })
            })
            .collect()
    }

    /// Checks what the networks and the localizer do not check themselves.
    pub fn check(&self) -> Result<()> {
        if self.folds < 2 {
            bail!("at least 2 folds are needed, got {}", self.folds);
        }
        if self.top_k == 0 {
            bail!("top_k must be at least 1");
        }
        if self.scene.image_size == 0 || self.detector.image_size == 0 {
            bail!("image sizes must be positive");
        }
        if self.detector.room_width < 8 {
            bail!("room_width must be at least 8 pixels");
        }
        if self.places.is_empty() {
            bail!("no places to classify");
        }
        let names = self
            .places
            .iter()
            .chain(self.objects.iter().map(|o| &o.class));
        for name in names {
            if name.is_empty() || name.contains([',', '"', ';']) || name.trim() != name {
                bail!("'{name}' cannot name a place or object class (it must be a CSV field)");
            }
        }
        for (i, p) in self.places.iter().enumerate() {
            if self.places[..i].contains(p) {
                bail!("place '{p}' is listed twice");
            }
        }
        if self.detector.products.is_empty() {
            bail!("[detector] needs at least one product folder");
        }
        let products = &self.detector.products;
        for (i, p) in products.iter().enumerate() {
            if let Some(q) =
                (products[..i].iter()).find(|q| q.folder == p.folder || q.object == p.object)
            {
                bail!(
                    "detector.products: '{}' ({}) and '{}' ({}) share a folder or an object",
                    q.folder,
                    q.object,
                    p.folder,
                    p.object
                );
            }
        }
        let names = [
            ("rooms_file", &self.rooms_file),
            ("rooms_folder", &self.rooms_folder),
        ]
        .into_iter()
        .chain(
            self.detector
                .products
                .iter()
                .map(|p| ("detector.products.folder", &p.folder)),
        );
        for (key, name) in names {
            crate::io::inside(Path::new("the --data folder"), name, Path::new(key))?;
        }
        self.detectable()?;
        self.scene.network.validate()?;
        if !self.scene.features.is_dense() {
            self.scene.features.validate()?;
            self.scene.features.geometry(
                self.scene.image_size,
                self.scene.image_size,
                self.scene.channels(),
            )?;
        }
        self.detector.network.validate()?;
        self.detector.localizer.validate()?;
        Ok(())
    }
}

/// Parsing checks the full run and its `[quick]` variant, as for the other experiments.
impl crate::experiments::config::Experiment for RoomsExperiment {
    fn validate(&self) -> crate::Result<()> {
        let q = &self.quick;
        crate::experiments::config::check_quick_sizes(
            &[
                ("max_iterations", q.max_iterations),
                ("max_blocks", q.max_blocks),
            ],
            &q.hidden_sizes,
        )?;
        self.check()
            .and_then(|()| self.clone().quick().check())
            .map_err(|e| crate::Error::InvalidParameter(format!("{e:#}")))
    }
}

/// One labelled room photo, ready for both classifiers.
struct Room {
    /// The file name (the id in the CSVs).
    id: String,
    place: usize,
    /// The distinct object classes of its mapped products, sorted.
    objects: Vec<usize>,
    /// The place classifier's input (`image_size²·channels`, row-major, `[0, 1]`).
    input: Vec<f32>,
    /// The photo in gray, `room_width` wide, for the localizer.
    search_image: GrayImage,
}

/// An entry of `room_scenes.json`.
#[derive(Deserialize)]
struct RoomLabel {
    place: String,
    items: Vec<String>,
}

/// The rooms kept and how their labels were read.
struct RoomSet {
    rooms: Vec<Room>,
    /// Rooms per dropped place.
    dropped_places: BTreeMap<String, usize>,
    /// For each object class, each product name it took and in how many kept rooms.
    mapped: BTreeMap<String, BTreeMap<String, usize>>,
    /// Product names no rule takes, with the number of kept rooms showing them.
    unmapped: BTreeMap<String, usize>,
}

/// Fails with a message saying what is needed when the IKEA data are absent.
fn check_data(data: &Path, exp: &RoomsExperiment) -> Result<()> {
    let mut missing: Vec<String> = Vec::new();
    if !data.join(&exp.rooms_file).is_file() {
        missing.push(exp.rooms_file.clone());
    }
    for dir in
        std::iter::once(&exp.rooms_folder).chain(exp.detector.products.iter().map(|p| &p.folder))
    {
        if !data.join(dir).is_dir() {
            missing.push(format!("{dir}/"));
        }
    }
    if !missing.is_empty() {
        bail!(
            "{}: the IKEA data are needed (missing {}); this experiment runs only on the IKEA \
             room scenes and product photos (see ../shared/data/ikea/README.md); give their \
             folder with --data DIR",
            data.display(),
            missing.join(", ")
        );
    }
    // Named by the config, they stay inside --data through symbolic links too.
    let named = std::iter::once(&exp.rooms_file)
        .chain(std::iter::once(&exp.rooms_folder))
        .chain(exp.detector.products.iter().map(|p| &p.folder));
    for name in named {
        crate::io::resolves_inside(data, &data.join(name))?;
    }
    Ok(())
}

/// The room labels by photo file; a photo listed twice is refused.
fn read_labels(path: &Path) -> Result<BTreeMap<String, RoomLabel>> {
    let text = crate::io::read_text(path)?;
    let entries: UniqueEntries<RoomLabel> = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected {{\"<photo file>\": {{\"place\": ..., \"items\": [...]}}, ...}}",
            path.display()
        )
    })?;
    Ok(entries.0.into_iter().collect())
}

/// The photo's two views: the place classifier's input (gray or RGB) and the localizer's
/// gray image.
fn load_photo(
    path: &Path,
    scene: &SceneClassifierConfig,
    width: u32,
) -> Result<(Vec<f32>, GrayImage)> {
    let photo = decode_image(path)?;
    let gray = photo.to_luma8();
    let (w, h) = gray.dimensions();
    let height = ((f64::from(h) * f64::from(width) / f64::from(w.max(1))).round() as u32).max(1);
    let search =
        image::imageops::resize(&gray, width, height, image::imageops::FilterType::Triangle);
    let input = if scene.color {
        preprocess_channels(&photo, scene.image_size, 3)
    } else {
        image_to_input(&gray, scene.image_size)
    };
    Ok((input, search))
}

/// Reads `room_scenes.json`, maps the products, keeps the configured places and decodes the
/// photos (in parallel; the order is the sorted file names).
fn load_rooms(data: &Path, exp: &RoomsExperiment, mapping: &ProductMapping) -> Result<RoomSet> {
    let labels = read_labels(&data.join(&exp.rooms_file))?;
    let mut set = RoomSet {
        rooms: Vec::new(),
        dropped_places: BTreeMap::new(),
        mapped: BTreeMap::new(),
        unmapped: BTreeMap::new(),
    };
    let mut kept = Vec::new();
    for (file, label) in &labels {
        let Some(place) = exp.places.iter().position(|p| *p == label.place) else {
            *set.dropped_places.entry(label.place.clone()).or_default() += 1;
            continue;
        };
        let mut items: Vec<&String> = label.items.iter().collect();
        items.sort();
        items.dedup();
        let mut objects = Vec::new();
        for item in items {
            match mapping.class_of(item) {
                Some(o) => {
                    objects.push(o);
                    let class = &exp.objects[o].class;
                    *set.mapped
                        .entry(class.clone())
                        .or_default()
                        .entry(item.clone())
                        .or_default() += 1;
                }
                None => *set.unmapped.entry(item.clone()).or_default() += 1,
            }
        }
        objects.sort_unstable();
        objects.dedup();
        kept.push((file, place, objects));
    }
    let folder = data.join(&exp.rooms_folder);
    let labels_file = data.join(&exp.rooms_file);
    // Each kept photo as the place classifier's input (f32) and the localizer's gray image
    // (room_width wide, taken at most 4 times as tall).
    let (side, width) = (
        exp.scene.image_size as u64,
        u64::from(exp.detector.room_width),
    );
    let per_photo = (side * side * 4).saturating_add(width.saturating_mul(width) * 4);
    crate::io::check_memory(
        &format!("{}: the {} room photos", labels_file.display(), kept.len()),
        per_photo.saturating_mul(kept.len() as u64),
    )?;
    let paths: Vec<PathBuf> = kept
        .iter()
        .map(|(file, _, _)| crate::io::inside(&folder, file, &labels_file))
        .collect::<crate::Result<_>>()?;
    let photos: Vec<(Vec<f32>, GrayImage)> = paths
        .par_iter()
        .map(|path| load_photo(path, &exp.scene, exp.detector.room_width))
        .collect::<Result<_>>()?;
    for ((file, place, objects), (input, search_image)) in kept.into_iter().zip(photos) {
        set.rooms.push(Room {
            id: file.clone(),
            place,
            objects,
            input,
            search_image,
        });
    }
    Ok(set)
}

/// Fails unless every place has at least `folds` rooms (else some test fold has none).
fn check_place_counts(rooms: &[Room], places: &[String], folds: usize) -> Result<()> {
    let mut counts = vec![0; places.len()];
    rooms.iter().for_each(|r| counts[r.place] += 1);
    let short: Vec<String> = places
        .iter()
        .zip(&counts)
        .filter(|(_, &n)| n < folds)
        .map(|(p, n)| format!("{p} ({n})"))
        .collect();
    if !short.is_empty() {
        bail!(
            "places with fewer rooms than the {folds} folds: {}; drop them from `places` or use \
             fewer folds",
            short.join(", ")
        );
    }
    Ok(())
}

/// The place classifier's data set over `rows` of `rooms`.
fn scene_dataset(rooms: &[Room], rows: &[usize], exp: &RoomsExperiment) -> Result<Dataset<f32>> {
    let side = exp.scene.image_size;
    let flat: Vec<f32> = rows
        .iter()
        .flat_map(|&r| rooms[r].input.iter().copied())
        .collect();
    let row_len = side * side * exp.scene.channels();
    Ok(Dataset {
        inputs: Array2::from_shape_vec((rows.len(), row_len), flat).context("room input rows")?,
        labels: rows.iter().map(|&r| rooms[r].place).collect(),
        class_names: exp.places.clone(),
        image_size: Some((side, side)),
    })
}

/// The product photos, labelled by detector class (the order of `detector.products`).
fn load_products(data: &Path, exp: &RoomsExperiment) -> Result<Dataset<f32>> {
    let folders: Vec<String> = exp
        .detector
        .products
        .iter()
        .map(|p| p.folder.clone())
        .collect();
    let mut products = load_image_folder_classes(data, &folders, exp.detector.image_size)?;
    products.class_names = exp
        .detector
        .products
        .iter()
        .map(|p| p.object.clone())
        .collect();
    Ok(products)
}

/// The oracle evidence: 1 for each object class a room's labels hold.
fn oracle_scores(rooms: &[Room], rows: &[usize], n_objects: usize) -> Array2<f64> {
    let mut scores = Array2::zeros((rows.len(), n_objects));
    for (i, &r) in rows.iter().enumerate() {
        rooms[r].objects.iter().for_each(|&o| scores[[i, o]] = 1.0);
    }
    scores
}

/// How the localizer's score of one detectable class compares in test rooms that hold it and
/// rooms that do not (by their labels).
#[derive(Clone, Debug, Serialize)]
pub struct DetectorCheck {
    pub object: String,
    pub rooms_with: usize,
    pub rooms_without: usize,
    /// Mean score over the rooms that hold the object.
    pub mean_score_with: f64,
    pub mean_score_without: f64,
    /// Fraction of searches that reached the threshold.
    pub found_rate_with: f64,
    pub found_rate_without: f64,
}

/// The localizer evidence of each test room (`rows`), and a check per detectable class.
fn localizer_scores(
    net: &StackedNetwork<f32>,
    rooms: &[Room],
    rows: &[usize],
    exp: &RoomsExperiment,
    detectable: &[usize],
    rng: &mut impl Rng,
) -> Result<(Array2<f64>, Vec<DetectorCheck>)> {
    let background = detectable.len();
    let mut scores = Array2::zeros((rows.len(), exp.objects.len()));
    let mut found = Array2::<f64>::zeros((rows.len(), detectable.len()));
    for (i, &r) in rows.iter().enumerate() {
        for (d, &o) in detectable.iter().enumerate() {
            let cfg = LocalizerConfig {
                target: Some(d),
                background: Some(background),
                ..exp.detector.localizer.clone()
            };
            let det = localize(
                net,
                &rooms[r].search_image,
                exp.detector.image_size,
                &cfg,
                rng,
            )
            .with_context(|| format!("localizer on {}", rooms[r].id))?;
            scores[[i, o]] = det.best.map_or(0.0, |(_, _, p)| p);
            found[[i, d]] = f64::from(u8::from(det.found));
        }
    }
    let checks = detectable
        .iter()
        .enumerate()
        .map(|(d, &o)| {
            let holds: Vec<bool> = rows
                .iter()
                .map(|&r| rooms[r].objects.contains(&o))
                .collect();
            let mean = |values: &dyn Fn(usize) -> f64, with: bool| {
                let picked: Vec<f64> = (0..rows.len())
                    .filter(|&i| holds[i] == with)
                    .map(values)
                    .collect();
                if picked.is_empty() {
                    0.0
                } else {
                    picked.iter().sum::<f64>() / picked.len() as f64
                }
            };
            let score = |i: usize| scores[[i, o]];
            let hit = |i: usize| found[[i, d]];
            DetectorCheck {
                object: exp.objects[o].class.clone(),
                rooms_with: holds.iter().filter(|&&h| h).count(),
                rooms_without: holds.iter().filter(|&&h| !h).count(),
                mean_score_with: mean(&score, true),
                mean_score_without: mean(&score, false),
                found_rate_with: mean(&hit, true),
                found_rate_without: mean(&hit, false),
            }
        })
        .collect();
    Ok((scores, checks))
}

/// Trains the fold's detector: the product photos plus background blocks from the training
/// rooms whose labels hold no detectable class.
fn train_detector(
    products: &Dataset<f32>,
    rooms: &[Room],
    train: &[usize],
    exp: &RoomsExperiment,
    detectable: &[usize],
    seeds: (u64, u64),
    obs: &mut dyn Observer,
) -> Result<(StackedNetwork<f32>, usize)> {
    let empty: Vec<LabelledScene> = train
        .iter()
        .filter(|&&r| !rooms[r].objects.iter().any(|o| detectable.contains(o)))
        .map(|&r| LabelledScene {
            image: crate::vision::scene::Scene::Gray(&rooms[r].search_image),
            objects: Vec::new(),
            avoid: Vec::new(),
        })
        .collect();
    let sampling = BlockSampling {
        crops_per_object: 0,
        crop_jitter: 0.0,
        near_misses_per_object: 0,
        near_miss_offset: 0.0,
        near_miss_scale: (1.0, 1.0),
        background_per_scene: exp.detector.background_per_room,
        max_background_iou: 1.0,
    };
    let (side, _) = products
        .image_size
        .context("the product photos must be images")?;
    let data = detector_dataset(
        products,
        true,
        &empty,
        &sampling,
        &exp.detector.localizer,
        side,
        1,
        &mut ChaCha8Rng::seed_from_u64(seeds.0),
    )?;
    let trained = train_and_evaluate(
        &data,
        None,
        &exp.detector.network,
        seeds.1,
        obs,
        &NetworkCheckpoints::none("detector"),
    )?;
    Ok((trained.model.network, empty.len()))
}

/// What one fold produced (`report.json`'s `per_fold`).
#[derive(Clone, Debug, Serialize)]
pub struct FoldReport {
    /// 1-based.
    pub fold: usize,
    pub train_rooms: usize,
    pub test_rooms: usize,
    /// Training rooms that gave the detector's background blocks.
    pub background_rooms: usize,
    /// The place classifier's accuracy on the test rooms before / after fine-tuning.
    pub scene_accuracy_before_finetune: Option<f64>,
    pub scene_accuracy_after_finetune: Option<f64>,
    /// Table 2 per evidence source (`oracle`, `localizer`).
    pub table2: BTreeMap<String, Table2>,
    pub detector: Vec<DetectorCheck>,
    pub seconds: f64,
}

/// Everything a fold needs besides its index.
struct FoldContext<'a> {
    exp: &'a RoomsExperiment,
    /// The place classifier's front end, read once for every fold.
    scene_features: &'a Prepared,
    rooms: &'a [Room],
    products: &'a Dataset<f32>,
    detectable: &'a [usize],
    object_names: Vec<String>,
    out: &'a Path,
}

fn run_fold(
    ctx: &FoldContext,
    fold: usize,
    fold_of: &[usize],
    seed: u64,
    obs: &mut dyn Observer,
) -> Result<FoldReport> {
    let start = Instant::now();
    let exp = ctx.exp;
    let (train, test) = fold_split(fold_of, fold);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let seeds: [u64; 4] = [rng.random(), rng.random(), rng.random(), rng.random()];
    let train_places: Vec<usize> = train.iter().map(|&r| ctx.rooms[r].place).collect();
    let train_objects: Vec<Vec<usize>> = train
        .iter()
        .map(|&r| ctx.rooms[r].objects.clone())
        .collect();
    let assoc = Association::from_labels(
        &train_places,
        &train_objects,
        exp.places.len(),
        exp.objects.len(),
    )?
    .with_names(exp.places.clone(), ctx.object_names.clone())?;
    let (train_set, test_set) = (
        scene_dataset(ctx.rooms, &train, exp)?,
        scene_dataset(ctx.rooms, &test, exp)?,
    );
    let label = format!("rooms fold {}:", fold + 1);
    obs.network(&format!("{label} places"));
    let scene = train_and_evaluate_with(
        &train_set,
        Some(&test_set),
        &exp.scene.network,
        ctx.scene_features,
        seeds[0],
        obs,
        &NetworkCheckpoints::none("places"),
    )?;
    let scene_inputs = scene.model.inputs(test_set.inputs.view());
    let pred_s = scene
        .model
        .network
        .predict_proba(scene_inputs.view())
        .mapv(f64::from);
    obs.network(&format!("{label} detector"));
    let (detector, background_rooms) = train_detector(
        ctx.products,
        ctx.rooms,
        &train,
        exp,
        ctx.detectable,
        (seeds[1], seeds[2]),
        obs,
    )?;
    let (localized, checks) = localizer_scores(
        &detector,
        ctx.rooms,
        &test,
        exp,
        ctx.detectable,
        &mut ChaCha8Rng::seed_from_u64(seeds[3]),
    )?;
    let evidence = [
        oracle_scores(ctx.rooms, &test, exp.objects.len()),
        localized,
    ];
    let dir = ctx.out.join(format!("fold_{}", fold + 1));
    let mut tables = BTreeMap::new();
    for (name, pred_o) in EVIDENCE.iter().zip(evidence) {
        let inputs = FusionInputs::new(
            test.iter().map(|&r| ctx.rooms[r].id.clone()).collect(),
            exp.places.clone(),
            ctx.object_names.clone(),
            test.iter().map(|&r| ctx.rooms[r].place).collect(),
            pred_s.clone(),
            pred_o,
        )?;
        let outcome = evaluate(&inputs, &assoc, exp.top_k)?;
        let csv = inputs.to_csv();
        write_atomic(&dir.join("scene_scores.csv"), csv.scene_scores.as_bytes())?;
        write_atomic(&dir.join("labels.csv"), csv.labels.as_bytes())?;
        write_atomic(
            &dir.join(format!("object_scores_{name}.csv")),
            csv.object_scores.as_bytes(),
        )?;
        write_atomic(
            &dir.join(format!("predictions_{name}.csv")),
            outcome.predictions_csv().as_bytes(),
        )?;
        tables.insert(name.to_string(), outcome.table2);
    }
    let train_ids: Vec<String> = train.iter().map(|&r| ctx.rooms[r].id.clone()).collect();
    let t_csv = training_labels_csv(
        &train_ids,
        &train_places,
        &train_objects,
        &exp.places,
        &ctx.object_names,
    )?;
    write_atomic(&dir.join("train_labels.csv"), t_csv.as_bytes())?;
    assoc.save_json(dir.join("association.json"))?;
    let accuracy = |e: &Option<crate::eval::metrics::EvalReport>| e.as_ref().map(|e| e.accuracy);
    Ok(FoldReport {
        fold: fold + 1,
        train_rooms: train.len(),
        test_rooms: test.len(),
        background_rooms,
        scene_accuracy_before_finetune: accuracy(&scene.report.before_finetune),
        scene_accuracy_after_finetune: accuracy(&scene.report.after_finetune),
        table2: tables,
        detector: checks,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// `report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct RoomsReport {
    pub experiment: String,
    pub reproduces: String,
    pub data: String,
    pub seed: u64,
    pub quick: bool,
    pub folds: usize,
    pub top_k: usize,
    pub places: Vec<String>,
    pub objects: Vec<String>,
    /// The object classes the localizer searches for (the others score 0 in its evidence).
    pub detectable_objects: Vec<String>,
    pub rooms: usize,
    pub rooms_per_place: BTreeMap<String, usize>,
    pub dropped_places: BTreeMap<String, usize>,
    /// Per object class, the product names mapped to it and the number of rooms showing each.
    pub product_mapping: BTreeMap<String, BTreeMap<String, usize>>,
    pub unmapped_products: BTreeMap<String, usize>,
    /// Per evidence source, each method's figures as mean ± std over the folds.
    pub summary: BTreeMap<String, Vec<MethodSummary>>,
    pub per_fold: Vec<FoldReport>,
    /// The thesis' Table 2 (Places205 + SSD), for comparison.
    pub thesis_table2: Vec<ThesisRow>,
    pub seconds: f64,
}

/// One row of the thesis' Table 2.
#[derive(Clone, Debug, Serialize)]
pub struct ThesisRow {
    pub method: String,
    pub label: String,
    pub recall: f64,
    pub precision: f64,
    pub f1: f64,
    pub accuracy: f64,
}

fn thesis_rows() -> Vec<ThesisRow> {
    THESIS_TABLE2
        .iter()
        .map(
            |&(method, label, recall, precision, f1, accuracy)| ThesisRow {
                method: method.into(),
                label: label.into(),
                recall,
                precision,
                f1,
                accuracy,
            },
        )
        .collect()
}

/// `TABLE2.md`: the thesis' table, then mean ± std over folds for each evidence source, then
/// the multi-class accuracy of every fold.
pub fn table2_markdown(r: &RoomsReport) -> String {
    let mut s = format!(
        "# Table 2 on the IKEA rooms ({} folds, seed {}{})\n\n{} rooms, {} places, {} object \
         classes, top-k = {}. Each fold's Table 2 is computed on its test rooms (recall, \
         precision, F1 and the first accuracy are unweighted means over places of the \
         one-vs-rest values of Appendix A); the figures below are mean ± sample standard \
         deviation over the folds.\n\n## Thesis (Places205 + SSD)\n\n| Method | Recall | \
         Precision | F1 | Accuracy |\n|---|---|---|---|---|\n",
        r.folds,
        r.seed,
        if r.quick { ", --quick" } else { "" },
        r.rooms,
        r.places.len(),
        r.objects.len(),
        r.top_k
    );
    for t in &r.thesis_table2 {
        let _ = writeln!(
            s,
            "| {} | {:.4} | {:.4} | {:.4} | {:.2}% |",
            t.label,
            t.recall,
            t.precision,
            t.f1,
            100.0 * t.accuracy
        );
    }
    let titles = [
        "Oracle objects (the labelled products, mapped)",
        "Localizer objects (chair, sofa, table found by the product-photo detector; other classes 0)",
    ];
    for (name, title) in EVIDENCE.iter().zip(titles) {
        if let Some(rows) = r.summary.get(*name) {
            let _ = write!(s, "\n## {title}\n\n{}", summary_markdown(rows));
        }
    }
    s.push_str("\n## Multi-class accuracy per fold\n\n| fold | test rooms | place classifier | Case 1 oracle | Case 2 oracle | Case 1 localizer | Case 2 localizer |\n|---|---|---|---|---|---|---|\n");
    for f in &r.per_fold {
        let acc = |source: &str, i: usize| {
            f.table2
                .get(source)
                .and_then(|t| t.methods.get(i))
                .map_or("-".to_string(), |m| {
                    format!("{:.1}%", 100.0 * m.multiclass_accuracy)
                })
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            f.fold,
            f.test_rooms,
            acc("oracle", 0),
            acc("oracle", 1),
            acc("oracle", 2),
            acc("localizer", 1),
            acc("localizer", 2)
        );
    }
    s
}

/// Runs the experiment on the IKEA data in `data` into `opts.out`: `report.json`,
/// `TABLE2.md`, `config.resolved.toml` and a `fold_<k>/` folder of `bidirnet fuse` inputs per
/// fold. `rooms` writes no checkpoints (its networks train in seconds).
pub fn run(
    exp: &RoomsExperiment,
    data: &Path,
    opts: &RunOptions,
    obs: &mut dyn Observer,
) -> Result<RoomsReport> {
    let (quick, out) = (opts.quick, opts.out.as_path());
    let start = Instant::now();
    exp.check()?;
    super::check_run_mode(out, quick)?;
    crate::io::prepare_out(out, &[data])?;
    crate::io::check_folder_kind(out, crate::io::FolderKind::Results)?;
    check_data(data, exp)?;
    let mapping = ProductMapping::new(&exp.objects)?;
    let detectable = exp.detectable()?;
    obs.network("rooms:");
    let set = load_rooms(data, exp, &mapping)?;
    check_place_counts(&set.rooms, &exp.places, exp.folds)?;
    let products = load_products(data, exp)?;
    obs.note(&format!(
        "{}: {} rooms ({} dropped), {} product photos, {} folds",
        exp.name,
        set.rooms.len(),
        set.dropped_places.values().sum::<usize>(),
        products.len(),
        exp.folds
    ));
    // Written aside and swapped in whole: never new folds beside an earlier report.json.
    super::staged_results(out, |out| {
        run_into(
            exp,
            data,
            opts,
            out,
            set,
            &products,
            &detectable,
            obs,
            start,
        )
    })
}

/// [`run`] into the staged folder `out`, once the data are read.
#[allow(clippy::too_many_arguments)]
fn run_into(
    exp: &RoomsExperiment,
    data: &Path,
    opts: &RunOptions,
    out: &Path,
    set: RoomSet,
    products: &Dataset<f32>,
    detectable: &[usize],
    obs: &mut dyn Observer,
    start: Instant,
) -> Result<RoomsReport> {
    let (seed, quick) = (opts.seed, opts.quick);
    super::write_resolved_config(out, opts, exp)?;
    let mut master = ChaCha8Rng::seed_from_u64(seed);
    let places: Vec<usize> = set.rooms.iter().map(|r| r.place).collect();
    let fold_of = stratified_folds(&places, exp.places.len(), exp.folds, &mut master)?;
    let scene_features = Prepared::load(&exp.scene.features)?;
    let ctx = FoldContext {
        exp,
        scene_features: &scene_features,
        rooms: &set.rooms,
        products,
        detectable,
        object_names: exp.objects.iter().map(|o| o.class.clone()).collect(),
        out,
    };
    let mut per_fold = Vec::with_capacity(exp.folds);
    for fold in 0..exp.folds {
        let fold_seed: u64 = master.random();
        per_fold.push(run_fold(&ctx, fold, &fold_of, fold_seed, obs)?);
    }
    let mut summary = BTreeMap::new();
    for name in EVIDENCE {
        let tables: Vec<Table2> = per_fold
            .iter()
            .filter_map(|f| f.table2.get(name).cloned())
            .collect();
        summary.insert(name.to_string(), summarize_folds(&tables)?);
    }
    let mut rooms_per_place = BTreeMap::new();
    for r in &set.rooms {
        *rooms_per_place
            .entry(exp.places[r.place].clone())
            .or_default() += 1;
    }
    let report = RoomsReport {
        experiment: exp.name.clone(),
        reproduces: exp.reproduces.clone(),
        data: data.display().to_string(),
        seed,
        quick,
        folds: exp.folds,
        top_k: exp.top_k,
        places: exp.places.clone(),
        objects: ctx.object_names.clone(),
        detectable_objects: detectable
            .iter()
            .map(|&o| exp.objects[o].class.clone())
            .collect(),
        rooms: set.rooms.len(),
        rooms_per_place,
        dropped_places: set.dropped_places,
        product_mapping: set.mapped,
        unmapped_products: set.unmapped,
        summary,
        per_fold,
        thesis_table2: thesis_rows(),
        seconds: start.elapsed().as_secs_f64(),
    };
    write_json(&out.join("report.json"), &report)?;
    write_atomic(&out.join("TABLE2.md"), table2_markdown(&report).as_bytes())?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_config_is_valid_and_maps_the_tricky_products() {
        let exp = RoomsExperiment::builtin().unwrap();
        exp.check().unwrap();
        exp.clone().quick().check().unwrap();
        assert_eq!(exp.detectable().unwrap().len(), 3);
        let mapping = ProductMapping::new(&exp.objects).unwrap();
        let class = |name: &str| {
            mapping
                .class_of(name)
                .map(|o| exp.objects[o].class.as_str())
        };
        for (product, expected) in [
            ("three-seat sofa-bed", "sofa"),
            ("table lamp", "lamp"),
            ("bedside table", "table"),
            ("coffee table", "table"),
            ("glass-door cabinet", "storage"),
            ("wine glass", "tableware"),
            ("chair, outdoor", "outdoor"),
            ("chair pad", "textile"),
            ("children's chair", "children"),
            ("door", "kitchen"),
        ] {
            assert_eq!(class(product), Some(expected), "{product}");
        }
        assert_eq!(class("cord set"), None);
    }

    #[test]
    fn a_config_naming_an_unknown_detector_object_is_refused() {
        let mut exp = RoomsExperiment::builtin().unwrap();
        exp.detector.products[1].object = "couch".into();
        let e = exp.check().unwrap_err().to_string();
        assert!(
            e.contains("'couch', which is not an [[objects]] class"),
            "{e}"
        );
        let mut exp = RoomsExperiment::builtin().unwrap();
        exp.places[1] = exp.places[0].clone();
        assert!(exp
            .check()
            .unwrap_err()
            .to_string()
            .contains("listed twice"));
    }
}
