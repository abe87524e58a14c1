//! The localizer's two commands as library calls: [`localize_photo`] (`bidirnet localize`:
//! one photo searched for an object, or for every object with `--all`) and [`bench`]
//! (`bidirnet localize-bench`: every object of a folder of scenes with ground truth, or of an
//! annotation file, searched and timed, with the search rate and per-class AP@0.5).
//!
//! Both refuse, before the photo is read, a search whose blocks and activations would exceed
//! the memory limit; both write their outputs through [`crate::io`]'s atomic writes, never
//! over an input.

use super::annotated::{annotated_summary, bench_annotations, write_annotated_bench, ApSettings};
use super::localizer::{
    any_input_side, background_class, background_warning, bench_scenes, bench_summary, class_index,
    model_localize, model_localize_all, model_scene, reads_colour_scenes, recorded_suppression,
    write_bench, BACKGROUND,
};
use super::self_taught::{check_borrowed_from, features_used, FeaturesUsed};
use super::Observer;
use crate::data::annotations::{read_annotations, ClassMap};
use crate::data::model_io::Model;
use crate::error::excerpt;
use crate::io::{write_json, write_png};
use crate::training::self_taught::check_recorded;
use crate::vision::detect::{
    annotate_all, candidate_bytes, most_candidates, AllChoices, AllConfig,
};
use crate::vision::grid::GridSearch;
use crate::vision::localize::{annotate, product_bytes, BlockBox, Detection, LocalizerConfig};
use anyhow::{bail, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One photo to search (`bidirnet localize`).
#[derive(Clone, Debug)]
pub struct PhotoSearch {
    /// The model directory.
    pub model: PathBuf,
    /// The photo (any format; searched in gray).
    pub image: PathBuf,
    /// The class looked for (`None`: any class).
    pub target: Option<String>,
    /// The search; its `target` and `background` are the model's, set here.
    pub localizer: LocalizerConfig,
    /// Every object instead of the first block reaching the threshold (`--all`), with the
    /// suppression given (the rest the model's record, else the defaults).
    pub all: Option<AllChoices>,
    pub seed: u64,
    /// The photo with the boxes drawn.
    pub out: Option<PathBuf>,
    /// The detections as JSON.
    pub json: Option<PathBuf>,
}

/// What `localize --json` writes: the detection, with class names beside class indices.
#[derive(Serialize)]
struct LocalizeReport<'a> {
    image: String,
    target: Option<&'a str>,
    class_name: Option<&'a str>,
    found: bool,
    block: Option<BlockBox>,
    class: Option<usize>,
    probability: f64,
    blocks_tried: usize,
    elapsed_ms: f64,
    best: Option<NamedBox<'a>>,
}

/// A box with its class by index and by name (`localize --json`'s `best`, and every object
/// of `--all --json`).
#[derive(Serialize)]
struct NamedBox<'a> {
    block: BlockBox,
    class: usize,
    class_name: &'a str,
    probability: f64,
}

/// What `localize --all --json` writes.
#[derive(Serialize)]
struct AllReport<'a> {
    image: String,
    objects: Vec<NamedBox<'a>>,
    candidates: usize,
    blocks_tried: usize,
    elapsed_ms: f64,
}

impl<'a> LocalizeReport<'a> {
    fn new(image: &Path, target: Option<&'a str>, det: &Detection, names: &'a [String]) -> Self {
        let name = |c: usize| names.get(c).map_or("", String::as_str);
        LocalizeReport {
            image: image.display().to_string(),
            target,
            class_name: det.class.map(name),
            found: det.found,
            block: det.block,
            class: det.class,
            probability: det.probability,
            blocks_tried: det.blocks_tried,
            elapsed_ms: det.elapsed_ms,
            best: det.best.map(|(block, class, probability)| NamedBox {
                block,
                class,
                class_name: name(class),
                probability,
            }),
        }
    }
}

/// Refuses, before the scene is read, a `--batch` or a `--refine` whose blocks and
/// activations (that many rows of the raw input and of every layer, f32, twice for the
/// products' outputs) exceed the memory limit, and with `all` a `--max-blocks` whose
/// candidates (every block above the threshold is kept until the suppression) do.
fn check_batch_memory(model: &Model<f32>, cfg: &LocalizerConfig, all: bool) -> Result<()> {
    let layers = model.network.layer_sizes();
    let bytes = product_bytes(&layers, model.raw_input_len(), cfg, 4);
    let flag = match cfg.refine > cfg.batch.min(cfg.max_blocks) {
        true => format!("--refine {}", cfg.refine),
        false => format!("--batch {}", cfg.batch),
    };
    crate::io::check_memory(&flag, bytes)?;
    if all {
        let classes = model.class_names.len();
        let what = format!(
            "--max-blocks {} with --all (up to {} boxes above the threshold kept)",
            cfg.max_blocks,
            most_candidates(cfg, classes)
        );
        crate::io::check_memory(&what, candidate_bytes(cfg, classes))?;
    }
    Ok(())
}

/// The class index of `target` in `model`, refusing its background class.
fn target_class(model: &Model<f32>, target: Option<&str>) -> Result<Option<usize>> {
    let Some(name) = target else {
        return Ok(None);
    };
    let t = class_index(model, name)?;
    if Some(t) == background_class(model) {
        bail!(
            "--target {name}: the background class is never an answer; look for one of the \
             objects {:?}",
            (model.class_names.iter())
                .filter(|c| *c != name)
                .collect::<Vec<_>>()
        );
    }
    Ok(Some(t))
}

/// The model's grid of block shapes (`training.grid` of a `detector` model with `[grid]`),
/// at the stride of `cfg` (`--grid-stride`) when given, else at its own; `None` for a model
/// without one (and `--grid-stride` refused for it).
fn model_grid(model: &Model<f32>, cfg: &LocalizerConfig) -> Result<Option<GridSearch>> {
    let Some(recorded) = model.training.get("grid") else {
        if cfg.grid.is_some() {
            bail!("--grid-stride: the model has no grid (train it with `detector` and a [grid] table)");
        }
        return Ok(None);
    };
    let mut grid: GridSearch = serde_json::from_value(recorded.clone())
        .map_err(|e| anyhow::anyhow!("the model's grid: {e}"))?;
    if let Some(g) = &cfg.grid {
        grid.stride = g.stride;
    }
    Ok(Some(grid))
}

/// `bidirnet localize`: searches one photo and writes the annotated photo and the JSON
/// asked for; returns what the command prints.
pub fn localize_photo(s: &PhotoSearch, obs: &mut dyn Observer) -> Result<String> {
    let outputs: Vec<(&str, &Path)> = [("--out", &s.out), ("--json", &s.json)]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
        .collect();
    crate::io::distinct_outputs(&outputs)?;
    for p in s.out.iter().chain(&s.json) {
        crate::io::prepare_out_file(p, &[&s.model, &s.image])?;
    }
    let model = Model::<f32>::load(&s.model)?;
    let side = any_input_side(&model, &s.model)?;
    let cfg = LocalizerConfig {
        target: target_class(&model, s.target.as_deref())?,
        background: background_class(&model),
        grid: model_grid(&model, &s.localizer)?,
        ..s.localizer.clone()
    };
    cfg.validate()?;
    check_batch_memory(&model, &cfg, s.all.is_some())?;
    if let Some(choices) = &s.all {
        let all = choices.resolve(recorded_suppression(&model)?.as_ref());
        all.validate()?;
        return localize_every_object(s, &model, side, &cfg, &all, obs);
    }
    let decoded = crate::data::decode_image(&s.image)?;
    let (scene, rgb) = (decoded.to_luma8(), colour_of(&model, &decoded));
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let pixels = model_scene(&model, &scene, rgb.as_ref());
    let det = model_localize(&model, pixels, side, &cfg, &mut rng)?;
    // Once the search has run: an error before it stays the one line on stderr.
    if let Some(w) = background_warning(&model, &s.model) {
        obs.warning(&w);
    }
    let class_name = det.class.map(|c| model.class_names[c].as_str());
    let line = match (&det.block, class_name) {
        (Some(b), Some(c)) => format!(
            "found {c} (p = {:.3}) at x={} y={} w={} h={} after {} blocks in {:.1} ms",
            det.probability, b.x, b.y, b.w, b.h, det.blocks_tried, det.elapsed_ms
        ),
        _ => format!(
            "not found after {} blocks in {:.1} ms",
            det.blocks_tried, det.elapsed_ms
        ),
    };
    if let Some(p) = &s.out {
        write_png(p, &annotate(&scene, &det, &model.class_names))?;
    }
    if let Some(p) = &s.json {
        let report = LocalizeReport::new(&s.image, s.target.as_deref(), &det, &model.class_names);
        write_json(p, &report)?;
    }
    Ok(line)
}

/// The photo in colour, for a model that searches colour scenes.
fn colour_of(model: &Model<f32>, decoded: &image::DynamicImage) -> Option<image::RgbImage> {
    reads_colour_scenes(model).then(|| decoded.to_rgb8())
}

/// The boxes `localize --all` lists on standard output (`--json` has them all).
const SHOWN: usize = 20;

/// `localize --all`: every object of the photo, after non-maximum suppression.
fn localize_every_object(
    s: &PhotoSearch,
    model: &Model<f32>,
    side: usize,
    cfg: &LocalizerConfig,
    all: &AllConfig,
    obs: &mut dyn Observer,
) -> Result<String> {
    let decoded = crate::data::decode_image(&s.image)?;
    let (gray, rgb) = (decoded.to_luma8(), colour_of(model, &decoded));
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let pixels = model_scene(model, &gray, rgb.as_ref());
    let found = model_localize_all(model, pixels, side, cfg, all, &mut rng)?;
    if let Some(w) = background_warning(model, &s.model) {
        obs.warning(&w);
    }
    let names = &model.class_names;
    let mut text = format!(
        "{} objects ({} blocks above the threshold) in {} blocks, {:.1} ms",
        found.boxes.len(),
        found.candidates,
        found.blocks_tried,
        found.elapsed_ms
    );
    if found.boxes.len() > SHOWN {
        text.push_str(&format!("\n  (the best {SHOWN}; --json lists them all)"));
    }
    for b in found.boxes.iter().take(SHOWN) {
        let k = &b.block;
        let (name, p) = (&names[b.class], b.score);
        let _ = write!(
            text,
            "\n  {name} p = {p:.3} at x={} y={} w={} h={}",
            k.x, k.y, k.w, k.h
        );
    }
    if let Some(p) = &s.out {
        write_png(
            p,
            &annotate_all(&decoded.to_rgb8(), &found.boxes, &[], names),
        )?;
    }
    if let Some(p) = &s.json {
        let objects = (found.boxes.iter())
            .map(|b| NamedBox {
                block: b.block,
                class: b.class,
                class_name: &names[b.class],
                probability: b.score,
            })
            .collect();
        let report = AllReport {
            image: s.image.display().to_string(),
            objects,
            candidates: found.candidates,
            blocks_tried: found.blocks_tried,
            elapsed_ms: found.elapsed_ms,
        };
        write_json(p, &report)?;
    }
    Ok(text)
}

/// The ground truth of a `localize-bench` run: scenes, or an annotation file.
#[derive(Clone, Debug)]
pub enum GroundTruth {
    /// A folder with `scenes.json` and its scene images (`bidirnet synth --what scenes`).
    Scenes(PathBuf),
    /// Annotated photos: a COCO `.json`, a YOLO `data.yaml`, a folder of Pascal VOC `.xml`,
    /// or a `scenes.json`.
    Annotations {
        path: PathBuf,
        /// Their image folder (default: the reader's).
        images: Option<PathBuf>,
        /// Class synonyms, annotation name = model name.
        class_map: Option<ClassMap>,
        /// The AP pass: every box above this score, of every object of every image.
        ap_threshold: f64,
        /// The AP pass' suppression given (the rest the model's record, else the defaults).
        all: AllChoices,
    },
}

/// A `localize-bench` run.
#[derive(Clone, Debug)]
pub struct Bench {
    pub model: PathBuf,
    pub truth: GroundTruth,
    /// The search (its `target` is each object's class).
    pub localizer: LocalizerConfig,
    pub seed: u64,
    /// The features directory the model must have borrowed its features from.
    pub features_from: Option<PathBuf>,
    /// Outputs: the report, the histogram of search times, the PR curves (annotations
    /// only) and a folder of annotated scenes.
    pub json: Option<PathBuf>,
    pub histogram: Option<PathBuf>,
    pub pr_curve: Option<PathBuf>,
    pub annotated: Option<PathBuf>,
}

/// The borrowed features the model runs with: checked against `features_from` when given
/// (refused unless they are its), else from the model's record; says so as `eval` does.
fn bench_features(
    b: &Bench,
    model: &Model<f32>,
    obs: &mut dyn Observer,
) -> Result<Option<FeaturesUsed>> {
    let used = match &b.features_from {
        Some(dir) => Some(check_borrowed_from(model, &b.model, dir)?),
        None => features_used(&model.training),
    };
    if let Some(line) = check_recorded(&model.training) {
        obs.warning(&line);
    }
    if let (Some(u), Some(dir)) = (&used, &b.features_from) {
        let short: String = u.sha256.chars().take(12).collect();
        obs.warning(&format!(
            "--features-from {}: the model's features (sha256 {short}…)",
            dir.display()
        ));
    }
    Ok(used)
}

/// `bidirnet localize-bench`: every search timed, the reports and figures written; returns
/// the summary line the command prints.
pub fn bench(b: &Bench, obs: &mut dyn Observer) -> Result<String> {
    let outputs: Vec<(&str, &Path)> = [
        ("--json", &b.json),
        ("--histogram", &b.histogram),
        ("--pr-curve", &b.pr_curve),
        ("--annotated", &b.annotated),
    ]
    .into_iter()
    .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
    .collect();
    crate::io::distinct_outputs(&outputs)?;
    let model = Model::<f32>::load(&b.model)?;
    let features = bench_features(b, &model, obs)?;
    let base = LocalizerConfig {
        target: None,
        background: None,
        grid: model_grid(&model, &b.localizer)?,
        ..b.localizer.clone()
    };
    base.validate()?;
    check_batch_memory(&model, &base, false)?;
    let mut inputs: Vec<&Path> = vec![b.model.as_path()];
    let mut ap = None;
    match &b.truth {
        GroundTruth::Scenes(dir) => inputs.push(dir),
        GroundTruth::Annotations {
            path,
            images,
            ap_threshold,
            all,
            ..
        } => {
            ap = Some(ap_settings(&model, *ap_threshold, all)?);
            // The AP pass keeps every box above its threshold.
            let cfg = LocalizerConfig {
                threshold: *ap_threshold,
                ..base.clone()
            };
            check_batch_memory(&model, &cfg, true)?;
            inputs.push(path);
            inputs.extend(images.as_deref());
        }
    }
    for p in b.json.iter().chain(&b.histogram).chain(&b.pr_curve) {
        crate::io::prepare_out_file(p, &inputs)?;
    }
    if let Some(ap) = &ap {
        return bench_annotated(b, &model, &base, ap, features, obs);
    }
    let GroundTruth::Scenes(scenes) = &b.truth else {
        unreachable!("annotations have their AP settings")
    };
    if b.pr_curve.is_some() {
        bail!("--pr-curve goes with --annotations, not --scenes");
    }
    if let Some(dir) = &b.annotated {
        crate::io::prepare_out(dir, &[scenes])?;
    }
    let mut report = bench_scenes(&model, scenes, &base, b.seed, b.annotated.as_deref())?;
    report.features = features;
    if let Some(w) = background_warning(&model, &b.model) {
        obs.warning(&w);
    }
    write_bench(&report, b.json.as_deref(), b.histogram.as_deref())?;
    Ok(bench_summary(&report))
}

/// The AP pass' settings: the suppression given, the rest the model's record (else the
/// defaults), checked.
fn ap_settings(model: &Model<f32>, threshold: f64, all: &AllChoices) -> Result<ApSettings> {
    let all = all.resolve(recorded_suppression(model)?.as_ref());
    all.validate()?;
    Ok(ApSettings { threshold, all })
}

/// Refuses a class map that renames to a name the model has no class of (a typo, or the
/// background): those boxes would be left out without a word.
fn check_class_map_targets(map: &ClassMap, model: &Model<f32>, path: &Path) -> Result<()> {
    let classes: Vec<String> = (model.class_names.iter())
        .filter(|c| c.as_str() != BACKGROUND)
        .cloned()
        .collect();
    let outside = map.targets_outside(&classes);
    if !outside.is_empty() {
        bail!(
            "--class-map: {} is no object class of the model {} (its classes: {})",
            outside.join(", "),
            path.display(),
            classes.join(", ")
        );
    }
    Ok(())
}

/// [`bench`] on annotated photos: the search rate and the AP pass.
fn bench_annotated(
    b: &Bench,
    model: &Model<f32>,
    base: &LocalizerConfig,
    ap: &ApSettings,
    features: Option<FeaturesUsed>,
    obs: &mut dyn Observer,
) -> Result<String> {
    let GroundTruth::Annotations {
        path,
        images,
        class_map,
        ..
    } = &b.truth
    else {
        unreachable!("called on annotations only")
    };
    if let Some(map) = class_map {
        check_class_map_targets(map, model, &b.model)?;
    }
    let mut ann = read_annotations(path, images.as_deref())?;
    if let Some(map) = class_map {
        let unused = map.unused(&ann.class_names());
        if !unused.is_empty() {
            obs.warning(&format!(
                "warning: --class-map: {} names no class of {}",
                unused.join(", "),
                path.display()
            ));
        }
        ann.rename_classes(map);
    }
    // The image folders are known once the annotations are read (COCO's default is the
    // file's folder): no output goes inside them.
    let folders = ann.image_folders();
    let mut inputs = vec![path.as_path()];
    inputs.extend(images.as_deref());
    inputs.extend(folders.iter().map(PathBuf::as_path));
    for p in b.json.iter().chain(&b.histogram).chain(&b.pr_curve) {
        crate::io::prepare_out_file(p, &inputs)?;
    }
    if let Some(dir) = &b.annotated {
        crate::io::prepare_out(dir, &inputs)?;
    }
    let mut report = bench_annotations(model, &ann, base, ap, b.seed, b.annotated.as_deref())?;
    report.features = features;
    if let Some(w) = background_warning(model, &b.model) {
        obs.warning(&w);
    }
    if report.searches == 0 {
        let names = ann.class_names();
        let names = match names.is_empty() {
            true => "none".to_string(),
            false => excerpt(&names.join(", ")),
        };
        obs.warning(&format!(
            "warning: {}: no box of the model's classes in any image (0 searches; classes \
             of the annotations: {names})",
            path.display()
        ));
    }
    write_annotated_bench(&report, b.json.as_deref(), b.pr_curve.as_deref())?;
    if let Some(p) = &b.histogram {
        let times: Vec<f64> = report.runs.iter().map(|r| r.elapsed_ms).collect();
        let title = format!("localizer: time of every search ({})", report.searches);
        let caption = "Counts every search of the search rate, found or not.";
        crate::figures::histogram_png(&times, 20, &title, "milliseconds", caption, p)?;
    }
    Ok(annotated_summary(&report))
}
