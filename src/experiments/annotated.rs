//! The localizer scored on annotated photos (`bidirnet localize-bench --annotations FILE`):
//! COCO JSON, YOLO, Pascal VOC or the built-in `scenes.json` ([`crate::data::annotations`]).
//!
//! Two measures, on the same photos and model:
//! 1. **the thesis' search rate**: one search per (image, class of the model present in it),
//!    target = that class; a search is correct when it stops on a block of that class whose
//!    IoU with some (non-ignored) box of that class is ≥ 0.5;
//! 2. **average precision**: every image (those without any of the model's classes too, as
//!    negatives) is searched for all its objects ([`localize_all`]: all `max_blocks` blocks,
//!    boxes scoring at least `ap_threshold`, greedy NMS), and the boxes are scored per class
//!    at IoU 0.5 ([`crate::eval::detection`]: VOC all-point AP, recall, the PR curve).
//!
//! Class names are matched to the model's after the `--class-map` renaming, with spaces and
//! underscores taken as equal (`dining table` is the model's `dining_table`); the model's
//! `background` class is never a target. Boxes of other classes are left out (and listed in
//! the report's `classes_left_out`).

use crate::data::annotations::{AnnotatedImage, Annotations};
use crate::data::model_io::Model;
use crate::eval::detection::{evaluate, ClassScore, Rect, TruthBox};
use crate::experiments::localizer::{
    any_input_side, background_class, model_localize, model_localize_all, model_scene,
    reads_colour_scenes, spread, Spread,
};
use crate::figures::pr_curve_png;
use crate::io::{write_json, write_png};
use crate::vision::conv_blocks::{localize_in_pyramid, scene_pyramid};
use crate::vision::detect::{annotate_all, rect_of, AllConfig, BoxScore};
use crate::vision::localize::{check_threshold, BlockBox, Detection, LocalizerConfig};
use anyhow::{bail, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::Path;

/// The settings of the AP pass.
#[derive(Clone, Debug, Serialize)]
pub struct ApSettings {
    /// The lowest score a box needs to be kept (the PR curve's far end).
    pub threshold: f64,
    pub all: AllConfig,
}

impl Default for ApSettings {
    fn default() -> Self {
        Self {
            threshold: 0.05,
            all: AllConfig::default(),
        }
    }
}

/// One search of the thesis' measure.
#[derive(Serialize, Clone)]
pub struct Search {
    pub image: String,
    pub target: String,
    /// The target class' (non-ignored) boxes in the image.
    pub objects: usize,
    pub found: bool,
    pub block: Option<BlockBox>,
    pub correct: bool,
    /// The answer's best IoU with a box of the target class (0 without an answer).
    pub iou: f64,
    pub blocks_tried: usize,
    pub elapsed_ms: f64,
}

/// One class' detection scores, named.
#[derive(Serialize, Clone)]
pub struct ClassAp {
    pub class: String,
    pub ground_truth: usize,
    pub detections: usize,
    pub true_positives: usize,
    /// AP at IoU 0.5 (VOC all-point); `null` without ground truth.
    pub ap50: Option<f64>,
    pub recall: Option<f64>,
}

/// What `localize-bench --annotations … --json` writes.
#[derive(Serialize, Clone)]
pub struct AnnotatedReport {
    pub annotations: String,
    pub images: usize,
    /// Images with none of the model's classes.
    pub negatives: usize,
    /// Classes of the annotation that the model does not have (their boxes left out).
    pub classes_left_out: Vec<String>,
    pub searches: usize,
    /// Correct searches over all searches (`null`: none).
    pub search_rate: Option<f64>,
    /// Time to find the object, over the correct searches.
    pub time_ms: Option<Spread>,
    /// Time of every search.
    pub time_ms_all: Option<Spread>,
    pub per_class: Vec<ClassAp>,
    /// Mean AP@0.5 over the classes with ground truth.
    pub mean_ap50: Option<f64>,
    /// Time of each image's every-object search.
    pub all_time_ms: Option<Spread>,
    pub config: LocalizerConfig,
    pub ap: ApSettings,
    /// The borrowed features the model ran with (`localize-bench` sets it; absent for a model
    /// without borrowed features).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub features: Option<super::self_taught::FeaturesUsed>,
    pub runs: Vec<Search>,
    /// Each class' PR curve `(recall, precision)`, for the figure (not in the JSON: a point
    /// per detection).
    #[serde(skip)]
    pub curves: Vec<(String, Vec<(f64, f64)>)>,
}

/// Spaces and underscores alike: `dining table` = `dining_table`.
fn same_name(a: &str, b: &str) -> bool {
    a.replace(' ', "_") == b.replace(' ', "_")
}

/// The model's index of an annotation class (never background).
fn model_class(model: &Model<f32>, name: &str, background: Option<usize>) -> Option<usize> {
    (model.class_names.iter().enumerate())
        .position(|(i, c)| Some(i) != background && same_name(c, name))
}

/// The ground truth of one image in model classes.
fn truths(model: &Model<f32>, img: &AnnotatedImage, background: Option<usize>) -> Vec<TruthBox> {
    img.boxes
        .iter()
        .filter_map(|b| {
            model_class(model, &b.class, background).map(|class| TruthBox {
                class,
                rect: Rect {
                    x: b.x,
                    y: b.y,
                    w: b.w,
                    h: b.h,
                },
                ignore: b.ignore,
            })
        })
        .collect()
}

/// The photo of `img` decoded, its size checked against the annotation.
pub(super) fn decode_checked(img: &AnnotatedImage) -> Result<image::DynamicImage> {
    let decoded = crate::data::decode_image(&img.file)?;
    if (decoded.width(), decoded.height()) != (img.width, img.height) {
        bail!(
            "{}: the image is {}×{}, the annotation says {}×{}",
            img.file.display(),
            decoded.width(),
            decoded.height(),
            img.width,
            img.height
        );
    }
    Ok(decoded)
}

/// The scene in grayscale (and in colour when it is to be drawn or the model reads colour),
/// its size checked against the annotation.
fn load(img: &AnnotatedImage, colour: bool) -> Result<(image::GrayImage, Option<image::RgbImage>)> {
    let decoded = decode_checked(img)?;
    Ok((decoded.to_luma8(), colour.then(|| decoded.to_rgb8())))
}

/// A search's own seed, fixed by the run's seed, the image and the class (or `u64::MAX`
/// for the every-object search).
fn search_rng(seed: u64, image: usize, class: u64) -> ChaCha8Rng {
    let key = ((image as u64) << 20) ^ class.wrapping_add(1);
    ChaCha8Rng::seed_from_u64(seed ^ key.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Runs both measures over `ann` (see the [module docs](self)); `annotated`: a folder for
/// each image drawn with its every-object boxes and its ground truth.
pub fn bench_annotations(
    model: &Model<f32>,
    ann: &Annotations,
    base: &LocalizerConfig,
    ap: &ApSettings,
    seed: u64,
    annotated: Option<&Path>,
) -> Result<AnnotatedReport> {
    let side = any_input_side(model, &ann.source)?;
    let background = background_class(model);
    ap.all.validate()?;
    check_threshold("the AP pass's threshold (--ap-threshold)", ap.threshold)?;
    let all_cfg = LocalizerConfig {
        target: None,
        threshold: ap.threshold,
        background,
        ..base.clone()
    };
    all_cfg.validate()?;
    let (mut runs, mut truth_lists, mut found_lists, mut all_times) =
        (vec![], vec![], vec![], vec![]);
    for (i, img) in ann.images.iter().enumerate() {
        let (gray, rgb) = load(img, annotated.is_some() || reads_colour_scenes(model))?;
        let pixels = model_scene(model, &gray, rgb.as_ref());
        let truth = truths(model, img, background);
        runs.extend(image_searches(
            model, img, i, pixels, &truth, base, side, background, seed,
        )?);
        let all = model_localize_all(
            model,
            pixels,
            side,
            &all_cfg,
            &ap.all,
            &mut search_rng(seed, i, u64::MAX),
        )?;
        all_times.push(all.elapsed_ms);
        if let (Some(dir), Some(rgb)) = (annotated, rgb) {
            write_annotated(dir, i, img, &rgb, &all.boxes, &truth, &model.class_names)?;
        }
        found_lists.push(all.boxes.iter().map(BoxScore::scored).collect());
        truth_lists.push(truth);
    }
    let scores = evaluate(&truth_lists, &found_lists, model.class_names.len(), 0.5);
    Ok(report(
        model,
        ann,
        base,
        ap,
        background,
        runs,
        &truth_lists,
        scores,
        all_times,
    ))
}

/// The thesis' searches of image `i` (one per class of the model present in it).
#[allow(clippy::too_many_arguments)]
fn image_searches(
    model: &Model<f32>,
    img: &AnnotatedImage,
    i: usize,
    pixels: crate::vision::scene::Scene<'_>,
    truth: &[TruthBox],
    base: &LocalizerConfig,
    side: usize,
    background: Option<usize>,
    seed: u64,
) -> Result<Vec<Search>> {
    let mut find =
        |c: &LocalizerConfig, rng: &mut ChaCha8Rng| model_localize(model, pixels, side, c, rng);
    let scene = Scene { img, i, truth };
    class_searches(model, &scene, base, background, seed, &mut find)
}

/// Image `i` of an annotation set and its ground truth.
struct Scene<'a> {
    img: &'a AnnotatedImage,
    i: usize,
    truth: &'a [TruthBox],
}

/// One search a class of the model present in the scene, each by `find` (the localizer of
/// the scene under a configuration, with the search's own generator).
fn class_searches(
    model: &Model<f32>,
    scene: &Scene<'_>,
    base: &LocalizerConfig,
    background: Option<usize>,
    seed: u64,
    find: &mut dyn FnMut(&LocalizerConfig, &mut ChaCha8Rng) -> Result<Detection>,
) -> Result<Vec<Search>> {
    let Scene { img, i, truth } = *scene;
    let classes: BTreeSet<usize> = truth
        .iter()
        .filter(|t| !t.ignore)
        .map(|t| t.class)
        .collect();
    let mut runs = vec![];
    for &c in &classes {
        let cfg = LocalizerConfig {
            target: Some(c),
            background,
            ..base.clone()
        };
        let det = find(&cfg, &mut search_rng(seed, i, c as u64))?;
        let iou = det.block.map_or(0.0, |b| {
            (truth.iter().filter(|t| t.class == c && !t.ignore))
                .map(|t| t.rect.iou(&rect_of(&b)))
                .fold(0.0, f64::max)
        });
        runs.push(Search {
            image: img.name.clone(),
            target: model.class_names[c].clone(),
            objects: truth.iter().filter(|t| t.class == c && !t.ignore).count(),
            found: det.found,
            block: det.block,
            correct: det.found && iou >= 0.5,
            iou,
            blocks_tried: det.blocks_tried,
            elapsed_ms: det.elapsed_ms,
        });
    }
    Ok(runs)
}

/// The thesis' searches of [`bench_annotations`] alone, at each of `thresholds` (the same
/// searches, the same answers for the same seed), without the AP pass: one list of searches
/// a threshold. The photos holding none of the model's classes are not even read, and a
/// convolutional model's pyramid of a photo is built once for all its searches (their
/// times leave it out). For choosing a threshold.
pub fn annotated_searches(
    model: &Model<f32>,
    ann: &Annotations,
    base: &LocalizerConfig,
    thresholds: &[f64],
    seed: u64,
) -> Result<Vec<Vec<Search>>> {
    let side = any_input_side(model, &ann.source)?;
    let background = background_class(model);
    let mut runs = vec![vec![]; thresholds.len()];
    for (i, img) in ann.images.iter().enumerate() {
        let truth = truths(model, img, background);
        if truth.iter().all(|t| t.ignore) {
            continue;
        }
        let (gray, rgb) = load(img, reads_colour_scenes(model))?;
        let pixels = model_scene(model, &gray, rgb.as_ref());
        let pyramid = match &model.features {
            Some(f) => Some(scene_pyramid(f, pixels, base)?),
            None => None,
        };
        for (t, runs) in thresholds.iter().zip(&mut runs) {
            let cfg = LocalizerConfig {
                threshold: *t,
                ..base.clone()
            };
            let mut find = |c: &LocalizerConfig, rng: &mut ChaCha8Rng| match &pyramid {
                Some(p) => localize_in_pyramid(&model.network, p, gray.dimensions(), c, rng)
                    .map_err(anyhow::Error::from),
                None => model_localize(model, pixels, side, c, rng),
            };
            let scene = Scene {
                img,
                i,
                truth: &truth,
            };
            runs.extend(class_searches(
                model, &scene, &cfg, background, seed, &mut find,
            )?);
        }
    }
    Ok(runs)
}

fn write_annotated(
    dir: &Path,
    i: usize,
    img: &AnnotatedImage,
    rgb: &image::RgbImage,
    found: &[BoxScore],
    truth: &[TruthBox],
    names: &[String],
) -> Result<()> {
    let to_block = |r: &Rect| BlockBox {
        x: r.x.round() as u32,
        y: r.y.round() as u32,
        w: (r.w.round() as u32).max(1),
        h: (r.h.round() as u32).max(1),
    };
    let boxes: Vec<BlockBox> = truth.iter().map(|t| to_block(&t.rect)).collect();
    let stem = Path::new(&img.name)
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy();
    let path = dir.join(crate::io::fitted_name(&format!("{i:04}_{stem}"), ".png"));
    Ok(write_png(&path, &annotate_all(rgb, found, &boxes, names))?)
}

#[allow(clippy::too_many_arguments)]
fn report(
    model: &Model<f32>,
    ann: &Annotations,
    base: &LocalizerConfig,
    ap: &ApSettings,
    background: Option<usize>,
    runs: Vec<Search>,
    truth_lists: &[Vec<TruthBox>],
    scores: crate::eval::detection::DetectionScores,
    all_times: Vec<f64>,
) -> AnnotatedReport {
    let left_out: Vec<String> = (ann.class_names().into_iter())
        .filter(|c| model_class(model, c, background).is_none())
        .collect();
    let scored = |s: &ClassScore| s.ground_truth > 0 || s.detections > 0;
    let per_class = (scores.per_class.iter())
        .filter(|s| Some(s.class) != background && scored(s))
        .map(|s| ClassAp {
            class: model.class_names[s.class].clone(),
            ground_truth: s.ground_truth,
            detections: s.detections,
            true_positives: s.true_positives,
            ap50: s.average_precision,
            recall: s.recall,
        })
        .collect();
    let curves = (scores.per_class.iter())
        .filter(|s| Some(s.class) != background && s.ground_truth > 0)
        .map(|s| (model.class_names[s.class].clone(), s.curve.clone()))
        .collect();
    let correct: Vec<f64> = runs
        .iter()
        .filter(|r| r.correct)
        .map(|r| r.elapsed_ms)
        .collect();
    AnnotatedReport {
        annotations: ann.source.display().to_string(),
        images: ann.images.len(),
        negatives: truth_lists
            .iter()
            .filter(|t| t.iter().all(|b| b.ignore))
            .count(),
        classes_left_out: left_out,
        searches: runs.len(),
        search_rate: (!runs.is_empty()).then(|| correct.len() as f64 / runs.len() as f64),
        time_ms: spread(correct),
        time_ms_all: spread(runs.iter().map(|r| r.elapsed_ms).collect()),
        per_class,
        mean_ap50: scores.mean_average_precision,
        all_time_ms: spread(all_times),
        config: LocalizerConfig {
            background,
            ..base.clone()
        },
        ap: ap.clone(),
        features: None,
        runs,
        curves,
    }
}

/// One line: search rate, mean AP@0.5 and each class' AP and recall.
pub fn annotated_summary(r: &AnnotatedReport) -> String {
    let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{:.1}%", 100.0 * v));
    let frac = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
    let classes: Vec<String> = (r.per_class.iter())
        .map(|c| {
            format!(
                "{} AP {} recall {} ({} boxes)",
                c.class,
                frac(c.ap50),
                pct(c.recall),
                c.ground_truth
            )
        })
        .collect();
    let time = r
        .time_ms
        .as_ref()
        .map_or("n/a".into(), |t| format!("{:.1} ms", t.median));
    format!(
        "{} images ({} negatives), {} searches: search rate {} (right class, IoU >= 0.5), median time to find {time}; mean AP@0.5 {}; {}",
        r.images,
        r.negatives,
        r.searches,
        pct(r.search_rate),
        frac(r.mean_ap50),
        classes.join("; ")
    )
}

/// Writes the report JSON and the precision-recall figure.
pub fn write_annotated_bench(
    r: &AnnotatedReport,
    json: Option<&Path>,
    pr_curve: Option<&Path>,
) -> Result<()> {
    if let Some(p) = json {
        write_json(p, r)?;
    }
    if let Some(p) = pr_curve {
        let series: Vec<(String, Vec<(f64, f64)>)> = (r.curves.iter())
            .map(|(name, curve)| {
                let ap = r
                    .per_class
                    .iter()
                    .find(|c| &c.class == name)
                    .and_then(|c| c.ap50);
                (
                    format!("{name} (AP {:.2})", ap.unwrap_or(0.0)),
                    curve.clone(),
                )
            })
            .collect();
        let title = format!("precision-recall at IoU 0.5, {} images", r.images);
        pr_curve_png(&series, &title, p)?;
    }
    Ok(())
}
