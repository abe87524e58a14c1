//! The randomized block localizer over scenes with ground truth (`bidirnet localize-bench`,
//! and the last stage of `office`): one search per object of every scene, looking for that
//! object's class, timed (the thesis: 1 to 13 s per object, section 4.2, Figure 14); and the
//! helpers the localizer's front ends share (the model's input side, class names, scenes).

use crate::data::model_io::Model;
use crate::figures::histogram_png;
use crate::io::{write_json, write_png};
use crate::vision::conv_blocks::{localize_all_conv, localize_conv};
use crate::vision::detect::{localize_all, AllConfig, AllDetections};
use crate::vision::localize::{annotate, localize, BlockBox, Detection, LocalizerConfig};
use crate::vision::scene::Scene;
use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;

/// The side S of the square gray images a model reads, from its own description (its
/// preprocessing, and for a model with convolutional features their geometry), never guessed
/// from the number of inputs: a model of vectors, of non-square images or of colour pixels cannot be
/// searched by the randomized block localizer and is refused, naming `path`. A dense model
/// is searched by [`localize`], one with features through [`crate::vision::conv_blocks`].
pub fn any_input_side(model: &Model<f32>, path: &Path) -> Result<usize> {
    let p = &model.preprocessing;
    let (h, w) = match (p.kind.as_str(), p.image_height, p.image_width) {
        ("image", Some(h), Some(w)) => (h, w),
        _ => bail!(
            "{}: the model reads {:?} inputs, not images; the localizer searches images",
            path.display(),
            p.kind
        ),
    };
    if h != w {
        bail!(
            "{}: the model reads {h} × {w} images; the localizer searches square blocks, so it \
             takes models of square images",
            path.display()
        );
    }
    // A model of RGB convolutional features reads the gray scene as R = G = B
    // (crate::vision::conv_blocks); a dense one would need colour blocks.
    let colour_conv = p.channels() == 3 && model.features.is_some();
    if p.channels() != 1 && !colour_conv {
        bail!(
            "{}: the model reads images of {} channels; the localizer searches gray scenes \
             (with pixels: RGB models of convolutional features read them as R = G = B)",
            path.display(),
            p.channels()
        );
    }
    let (raw, what) = match &model.features {
        Some(f) => (
            (f.geometry.image_height, f.geometry.image_width),
            "its features read",
        ),
        None => {
            let n = model.network.input_size();
            ((n / w.max(1), w), "its network reads")
        }
    };
    if raw != (h, w) || model.raw_input_len() != h * w * p.channels() {
        bail!(
            "{}: the model's preprocessing gives {h} × {w} images, {what} {} × {}",
            path.display(),
            raw.0,
            raw.1
        );
    }
    Ok(w)
}

/// Whether `model` searches scenes in colour: a detector trained on the colour photos of its
/// scenes (`detector`'s `color = true`, recorded as `training.scene_color`). Every other
/// model reads them gray (an RGB model of borrowed features as R = G = B).
pub fn reads_colour_scenes(model: &Model<f32>) -> bool {
    model.training.get(SCENE_COLOR).and_then(|v| v.as_bool()) == Some(true)
}

/// The key of `training` that marks a model of colour scenes ([`reads_colour_scenes`]).
pub const SCENE_COLOR: &str = "scene_color";

/// The key of `training` where a `detector` model records its AP pass' suppression
/// ([`recorded_suppression`]).
pub const SUPPRESSION: &str = "suppression";

/// The every-object suppression `model` was scored with (`training.suppression`, recorded by
/// `detector`); `None` for a model without the record.
pub fn recorded_suppression(model: &Model<f32>) -> Result<Option<AllConfig>> {
    let Some(v) = model.training.get(SUPPRESSION) else {
        return Ok(None);
    };
    let all: AllConfig =
        serde_json::from_value(v.clone()).context("the model's training.suppression")?;
    all.validate().context("the model's training.suppression")?;
    Ok(Some(all))
}

/// The scene `model` searches in a photo decoded as `gray` and, when it was, `rgb`.
pub fn model_scene<'a>(
    model: &Model<f32>,
    gray: &'a image::GrayImage,
    rgb: Option<&'a image::RgbImage>,
) -> Scene<'a> {
    match rgb {
        Some(c) if reads_colour_scenes(model) => Scene::Rgb(c),
        _ => Scene::Gray(gray),
    }
}

/// [`localize`] for a dense model (on the scene's gray), [`localize_conv`] for one with
/// convolutional features.
pub fn model_localize(
    model: &Model<f32>,
    scene: Scene<'_>,
    side: usize,
    cfg: &LocalizerConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Detection> {
    Ok(match &model.features {
        Some(f) => localize_conv(&model.network, f, scene, cfg, rng)?,
        None => localize(&model.network, &scene.gray(), side, cfg, rng)?,
    })
}

/// [`localize_all`] for a dense model (on the scene's gray), [`localize_all_conv`] for one
/// with convolutional features.
pub fn model_localize_all(
    model: &Model<f32>,
    scene: Scene<'_>,
    side: usize,
    cfg: &LocalizerConfig,
    all: &AllConfig,
    rng: &mut ChaCha8Rng,
) -> Result<AllDetections> {
    Ok(match &model.features {
        Some(f) => localize_all_conv(&model.network, f, scene, cfg, all, rng)?,
        None => localize_all(&model.network, &scene.gray(), side, cfg, all, rng)?,
    })
}

/// The ground-truth box of a scene object.
pub fn object_box(o: &synth::SceneObject) -> BlockBox {
    BlockBox {
        x: o.x,
        y: o.y,
        w: o.w,
        h: o.h,
    }
}

/// A detector model's "background" class, which is never an answer.
pub fn background_class(model: &Model<f32>) -> Option<usize> {
    model.class_names.iter().position(|c| c == BACKGROUND)
}

/// The warning for a model without a [`BACKGROUND`] class: every block is then one of the
/// objects, and the localizer's answer is the most confident of them.
pub fn background_warning(model: &Model<f32>, path: &Path) -> Option<String> {
    background_class(model).is_none().then(|| {
        format!(
            "warning: {}: the model has no \"{BACKGROUND}\" class; every block counts as an object",
            path.display()
        )
    })
}

/// The name of a detector's background class.
pub const BACKGROUND: &str = "background";

pub fn class_index(model: &Model<f32>, name: &str) -> Result<usize> {
    model
        .class_names
        .iter()
        .position(|c| c == name)
        .with_context(|| {
            format!(
                "unknown class '{name}'; the model knows {:?}",
                model.class_names
            )
        })
}

/// A scene as grayscale, decoded under the image-folder limits (a huge scene is refused).
pub fn load_scene(path: &Path) -> Result<image::GrayImage> {
    Ok(crate::data::decode_image(path)?.to_luma8())
}

/// One search: a scene, the object looked for, and what was found.
#[derive(Serialize, Clone)]
pub struct BenchRun {
    pub scene: String,
    pub target: String,
    pub truth: BlockBox,
    pub found: bool,
    pub correct: bool,
    pub iou: f64,
    pub blocks_tried: usize,
    pub elapsed_ms: f64,
}

/// min / median / 90th percentile / max.
#[derive(Serialize, Clone)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

/// The spread of `v`; `None` (JSON `null`) over no values at all.
pub fn spread(mut v: Vec<f64>) -> Option<Spread> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    Some(Spread {
        min: v[0],
        median: at(0.5),
        p90: at(0.9),
        max: v[v.len() - 1],
    })
}

/// The thesis' range of seconds per object (section 4.2).
#[derive(Serialize, Clone)]
pub struct SecondsRange {
    pub min: f64,
    pub max: f64,
}

/// What `localize-bench --json` writes.
#[derive(Serialize, Clone)]
pub struct BenchReport {
    pub scenes: usize,
    pub searches: usize,
    /// Searches whose answer has the right class and IoU ≥ 0.5 with the true box, over all
    /// searches (`None`: no search).
    pub detection_rate: Option<f64>,
    /// Time to find the object, over the correct detections (`None`: no correct detection).
    pub time_ms: Option<Spread>,
    /// Time of every search, found or not (`None`: no search).
    pub time_ms_all: Option<Spread>,
    /// Blocks tried by every search (`None`: no search).
    pub blocks_tried: Option<Spread>,
    pub thesis_seconds_per_object: SecondsRange,
    pub config: LocalizerConfig,
    /// The borrowed features the model ran with (`localize-bench` sets it; absent for a model
    /// without borrowed features).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub features: Option<super::self_taught::FeaturesUsed>,
    pub runs: Vec<BenchRun>,
}

/// Runs the localizer for every object of every scene of `dir` (target = the object's class),
/// with `base` for everything but the target and the background class.
pub fn bench_scenes(
    model: &Model<f32>,
    dir: &Path,
    base: &LocalizerConfig,
    seed: u64,
    annotated: Option<&Path>,
) -> Result<BenchReport> {
    let index_path = dir.join(synth::SCENES_FILE);
    let index = synth::read_scenes_json(&index_path)?;
    if index.scenes.iter().all(|s| s.objects.is_empty()) {
        bail!(
            "{}: no object to search for ({} scenes, none with an object)",
            index_path.display(),
            index.scenes.len()
        );
    }
    let side = any_input_side(model, dir)?;
    let background = background_class(model);
    let mut runs = Vec::new();
    for (s, entry) in index.scenes.iter().enumerate() {
        let scene = load_scene(&dir.join(&entry.file))?;
        for (o, obj) in entry.objects.iter().enumerate() {
            let target = class_index(model, obj.class.name())?;
            let cfg = LocalizerConfig {
                target: Some(target),
                background,
                ..base.clone()
            };
            cfg.validate()?;
            // One seed per search, fixed by the run's seed and the search's position.
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ ((s as u64) << 8 | o as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let det = model_localize(model, Scene::Gray(&scene), side, &cfg, &mut rng)?;
            let truth = object_box(obj);
            let iou = det.block.as_ref().map_or(0.0, |b| b.iou(&truth));
            if let Some(dir) = annotated {
                let name = crate::io::fitted_name(
                    entry.file.trim_end_matches(".png"),
                    &format!("_{}.png", obj.class.name()),
                );
                write_png(&dir.join(name), &annotate(&scene, &det, &model.class_names))?;
            }
            runs.push(BenchRun {
                scene: entry.file.clone(),
                target: obj.class.name().to_string(),
                truth,
                found: det.found,
                correct: det.found && det.class == Some(target) && iou >= 0.5,
                iou,
                blocks_tried: det.blocks_tried,
                elapsed_ms: det.elapsed_ms,
            });
        }
    }
    let correct: Vec<&BenchRun> = runs.iter().filter(|r| r.correct).collect();
    Ok(BenchReport {
        scenes: index.scenes.len(),
        searches: runs.len(),
        detection_rate: (!runs.is_empty()).then(|| correct.len() as f64 / runs.len() as f64),
        time_ms: spread(correct.iter().map(|r| r.elapsed_ms).collect()),
        time_ms_all: spread(runs.iter().map(|r| r.elapsed_ms).collect()),
        blocks_tried: spread(runs.iter().map(|r| r.blocks_tried as f64).collect()),
        thesis_seconds_per_object: SecondsRange {
            min: 1.0,
            max: 13.0,
        },
        config: LocalizerConfig {
            background,
            ..base.clone()
        },
        features: None,
        runs,
    })
}

/// One line: detection rate and the spread of the time to find an object (over the
/// correct detections; every search is counted in the rate).
pub fn bench_summary(r: &BenchReport) -> String {
    let rate = r
        .detection_rate
        .map_or("n/a".to_string(), |d| format!("{:.1}%", 100.0 * d));
    let time = match &r.time_ms {
        Some(t) => format!(
            "min {:.1} ms, median {:.1} ms, p90 {:.1} ms, max {:.1} ms",
            t.min, t.median, t.p90, t.max
        ),
        None => "n/a (no correct detection)".to_string(),
    };
    format!(
        "{} searches in {} scenes: detection rate {rate} (right class, IoU >= 0.5); time to find: {time} (the thesis: 1 to 13 s)",
        r.searches, r.scenes
    )
}

/// Writes the report JSON and the histogram of search times.
pub fn write_bench(r: &BenchReport, json: Option<&Path>, histogram: Option<&Path>) -> Result<()> {
    if let Some(p) = json {
        write_json(p, r)?;
    }
    if let Some(p) = histogram {
        let times: Vec<f64> = r.runs.iter().map(|r| r.elapsed_ms).collect();
        let title = format!("localizer: time of every search ({})", r.searches);
        let caption = histogram_caption(r);
        histogram_png(&times, 20, &title, "milliseconds", &caption, p)?;
    }
    Ok(())
}

/// Says which searches the histogram counts, and which the report's spreads count.
fn histogram_caption(r: &BenchReport) -> String {
    let correct = r.runs.iter().filter(|r| r.correct).count();
    format!(
        "Counts all {} searches, found or not, right or wrong (the report's time_ms_all). \
         The report's time_ms (min, median, p90, max) counts only the {correct} correct \
         detections (right class, IoU >= 0.5).",
        r.searches
    )
}
