//! `bidirnet localize` and `bidirnet localize-bench`: the thesis' randomized block localizer
//! (section 4.2, Figure 14) on one scene, and its timing over a folder of scenes with ground
//! truth (the thesis: 1 to 13 s per object).

use super::Common;
use anyhow::Result;
use bidirnet::data::annotations::{read_annotations, ClassMap};
use bidirnet::data::model_io::Model;
use bidirnet::error::excerpt;
use bidirnet::experiments::annotated::{
    annotated_summary, bench_annotations, write_annotated_bench, ApSettings,
};
use bidirnet::experiments::localizer::{
    any_input_side, background_class, background_warning, bench_scenes, bench_summary, class_index,
    load_scene, model_localize, model_localize_all, write_bench, BACKGROUND,
};
use bidirnet::experiments::self_taught::{check_borrowed_from, features_used, FeaturesUsed};
use bidirnet::io::{write_json, write_png};
use bidirnet::training::self_taught::check_recorded;
use bidirnet::vision::detect::{annotate_all, candidate_bytes, most_candidates, AllConfig};
use bidirnet::vision::localize::{
    annotate, product_bytes, BlockBox, Detection, LocalizerConfig, Resample,
};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Localizer options shared by both commands.
#[derive(Args, Debug, Clone)]
pub struct LocalizerArgs {
    /// Probability a block must reach to be the answer.
    #[arg(long, default_value_t = 0.9)]
    threshold: f64,
    /// Most blocks tried before giving up.
    #[arg(long, default_value_t = 2000)]
    max_blocks: usize,
    /// Smallest block side, as a fraction of min(scene width, height).
    #[arg(long, default_value_t = 0.2)]
    min_block: f64,
    /// Largest block side, as a fraction of min(scene width, height).
    #[arg(long, default_value_t = 0.9)]
    max_block: f64,
    /// Blocks classified per matrix product; 1 = one at a time, as in the thesis.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Block resizing: area (fast box filter) or exact (the training preprocessing).
    #[arg(long, default_value = "area")]
    resample: Resample,
    /// Width/height ratios of the blocks, one drawn per block (e.g. 0.75,1,1.5: those of the
    /// training boxes); default: square blocks, as in the thesis.
    #[arg(long, value_delimiter = ',')]
    aspect_ratios: Vec<f64>,
    /// After a block reaches the threshold, classify this many blocks around it (shifted by
    /// up to 20%, scaled by up to 2^±¼) and answer the most probable; 0: the thesis' search.
    #[arg(long, default_value_t = 0)]
    refine: usize,
    /// With --refine: answer the mean box of the blocks around the hit that reach the
    /// threshold (box voting) instead of the most probable one.
    #[arg(long, requires = "refine")]
    refine_vote: bool,
}

impl LocalizerArgs {
    fn config(&self, target: Option<usize>, background: Option<usize>) -> Result<LocalizerConfig> {
        let cfg = LocalizerConfig {
            target,
            threshold: self.threshold,
            max_blocks: self.max_blocks,
            min_block: self.min_block,
            max_block: self.max_block,
            batch: self.batch,
            resample: self.resample,
            background,
            aspect_ratios: self.aspect_ratios.clone(),
            refine: self.refine,
            refine_vote: self.refine_vote,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

#[derive(Args, Debug)]
pub struct LocalizeArgs {
    /// Model directory (its input must be a square image).
    #[arg(long)]
    model: PathBuf,
    /// The scene image (any format; converted to grayscale).
    #[arg(long)]
    image: PathBuf,
    /// The class to look for (default: any class).
    #[arg(long)]
    target: Option<String>,
    #[command(flatten)]
    localizer: LocalizerArgs,
    /// Every object: classify all --max-blocks blocks, keep those reaching --threshold,
    /// suppress overlaps per class (non-maximum suppression).
    #[arg(long)]
    all: bool,
    /// With --all: a box overlapping a better one of its class by more than this IoU is dropped.
    #[arg(long, default_value_t = 0.5)]
    nms_iou: f64,
    /// Draw the box and the time on the scene into this PNG (Figure 14).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the detection as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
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
    best: Option<BestBlock<'a>>,
}

/// The most probable block a search saw ([`Detection::best`]), with named fields.
#[derive(Serialize)]
struct BestBlock<'a> {
    block: BlockBox,
    class: usize,
    class_name: &'a str,
    probability: f64,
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
            best: det.best.map(|(block, class, probability)| BestBlock {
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
/// products' outputs) exceed the memory limit, and with `--all` a `--max-blocks` whose
/// candidates (every block above the threshold is kept until the suppression) do.
fn check_batch_memory(model: &Model<f32>, cfg: &LocalizerConfig, all: bool) -> Result<()> {
    let layers = model.network.layer_sizes();
    let bytes = product_bytes(&layers, model.raw_input_len(), cfg, 4);
    let flag = match cfg.refine > cfg.batch.min(cfg.max_blocks) {
        true => format!("--refine {}", cfg.refine),
        false => format!("--batch {}", cfg.batch),
    };
    bidirnet::io::check_memory(&flag, bytes)?;
    if all {
        let classes = model.class_names.len();
        let what = format!(
            "--max-blocks {} with --all (up to {} boxes above the threshold kept)",
            cfg.max_blocks,
            most_candidates(cfg, classes)
        );
        bidirnet::io::check_memory(&what, candidate_bytes(cfg, classes))?;
    }
    Ok(())
}

pub fn run_localize(a: LocalizeArgs) -> Result<()> {
    a.common.apply_threads()?;
    let outputs: Vec<(&str, &Path)> = [("--out", &a.out), ("--json", &a.json)]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
        .collect();
    bidirnet::io::distinct_outputs(&outputs)?;
    for p in a.out.iter().chain(&a.json) {
        bidirnet::io::prepare_out_file(p, &[&a.model, &a.image])?;
    }
    let model = Model::<f32>::load(&a.model)?;
    let side = any_input_side(&model, &a.model)?;
    let target = a
        .target
        .as_deref()
        .map(|t| class_index(&model, t))
        .transpose()?;
    let background = background_class(&model);
    if let (Some(t), Some(name)) = (target, &a.target) {
        if Some(t) == background {
            anyhow::bail!(
                "--target {name}: the background class is never an answer; look for one of the \
                 objects {:?}",
                (model.class_names.iter())
                    .filter(|c| *c != name)
                    .collect::<Vec<_>>()
            );
        }
    }
    let cfg = a.localizer.config(target, background)?;
    check_batch_memory(&model, &cfg, a.all)?;
    if a.all {
        return run_localize_all(&a, &model, side, &cfg);
    }
    let scene = load_scene(&a.image)?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.common.seed_or(1));
    let det = model_localize(&model, &scene, side, &cfg, &mut rng)?;
    // Once the search has run: an error before it stays the one line on stderr.
    if let Some(w) = background_warning(&model, &a.model) {
        eprintln!("{w}");
    }
    let class_name = det.class.map(|c| model.class_names[c].as_str());
    match (&det.block, class_name) {
        (Some(b), Some(c)) => println!(
            "found {c} (p = {:.3}) at x={} y={} w={} h={} after {} blocks in {:.1} ms",
            det.probability, b.x, b.y, b.w, b.h, det.blocks_tried, det.elapsed_ms
        ),
        _ => println!(
            "not found after {} blocks in {:.1} ms",
            det.blocks_tried, det.elapsed_ms
        ),
    }
    if let Some(p) = &a.out {
        write_png(p, &annotate(&scene, &det, &model.class_names))?;
    }
    if let Some(p) = &a.json {
        let report = LocalizeReport::new(&a.image, a.target.as_deref(), &det, &model.class_names);
        write_json(p, &report)?;
    }
    Ok(())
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

#[derive(Serialize)]
struct NamedBox<'a> {
    block: BlockBox,
    class: usize,
    class_name: &'a str,
    probability: f64,
}

fn run_localize_all(
    a: &LocalizeArgs,
    model: &Model<f32>,
    side: usize,
    cfg: &LocalizerConfig,
) -> Result<()> {
    let all = AllConfig {
        nms_iou: a.nms_iou,
        ..AllConfig::default()
    };
    let decoded = bidirnet::data::decode_image(&a.image)?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.common.seed_or(1));
    let found = model_localize_all(model, &decoded.to_luma8(), side, cfg, &all, &mut rng)?;
    if let Some(w) = background_warning(model, &a.model) {
        eprintln!("{w}");
    }
    let names = &model.class_names;
    println!(
        "{} objects ({} blocks above the threshold) in {} blocks, {:.1} ms",
        found.boxes.len(),
        found.candidates,
        found.blocks_tried,
        found.elapsed_ms
    );
    const SHOWN: usize = 20;
    if found.boxes.len() > SHOWN {
        println!("  (the best {SHOWN}; --json lists them all)");
    }
    for b in found.boxes.iter().take(SHOWN) {
        let k = &b.block;
        println!(
            "  {} p = {:.3} at x={} y={} w={} h={}",
            names[b.class], b.score, k.x, k.y, k.w, k.h
        );
    }
    if let Some(p) = &a.out {
        write_png(
            p,
            &annotate_all(&decoded.to_rgb8(), &found.boxes, &[], names),
        )?;
    }
    if let Some(p) = &a.json {
        let objects = (found.boxes.iter())
            .map(|b| NamedBox {
                block: b.block,
                class: b.class,
                class_name: &names[b.class],
                probability: b.score,
            })
            .collect();
        let report = AllReport {
            image: a.image.display().to_string(),
            objects,
            candidates: found.candidates,
            blocks_tried: found.blocks_tried,
            elapsed_ms: found.elapsed_ms,
        };
        write_json(p, &report)?;
    }
    Ok(())
}

#[derive(Args, Debug)]
#[command(group = clap::ArgGroup::new("ground_truth").required(true).args(["scenes", "annotations"]))]
pub struct LocalizeBenchArgs {
    /// Model directory.
    #[arg(long)]
    model: PathBuf,
    /// Folder with scenes.json and its scene images (`bidirnet synth --what scenes`).
    #[arg(long)]
    scenes: Option<PathBuf>,
    /// Annotated photos: a COCO .json, a YOLO data.yaml, a folder of Pascal VOC .xml, or a
    /// scenes.json; reports the search rate and per-class AP@0.5.
    #[arg(long)]
    annotations: Option<PathBuf>,
    /// The image folder of --annotations (default: see the README).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Class synonyms of --annotations, annotation name = model name: couch=sofa,tv=monitor.
    #[arg(long)]
    class_map: Option<ClassMap>,
    /// Lowest score of a box in the AP pass (every object of every image).
    #[arg(long, default_value_t = 0.05)]
    ap_threshold: f64,
    /// IoU above which the AP pass suppresses a box overlapping a better one of its class.
    #[arg(long, default_value_t = 0.5)]
    nms_iou: f64,
    /// Draw the precision-recall curves of the AP pass into this PNG.
    #[arg(long)]
    pr_curve: Option<PathBuf>,
    #[command(flatten)]
    localizer: LocalizerArgs,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the histogram of search times into this PNG.
    #[arg(long)]
    histogram: Option<PathBuf>,
    /// Keep the annotated scenes in this folder.
    #[arg(long)]
    annotated: Option<PathBuf>,
    /// A features directory (`bidirnet features --out`): the model must have been trained on
    /// its borrowed features (`train`/`office --features-from` it); a model on other features,
    /// or on none borrowed, is refused before any search. The JSON records them.
    #[arg(long, value_name = "FEATURES_DIR")]
    features_from: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// The borrowed features the model runs with: checked against `--features-from` when given
/// (refused unless they are its), else from the model's record; says so on stderr as `eval`
/// does.
fn bench_features(a: &LocalizeBenchArgs, model: &Model<f32>) -> Result<Option<FeaturesUsed>> {
    let used = match &a.features_from {
        Some(dir) => Some(check_borrowed_from(model, &a.model, dir)?),
        None => features_used(&model.training),
    };
    if let Some(line) = check_recorded(&model.training) {
        eprintln!("{line}");
    }
    if let (Some(u), Some(dir)) = (&used, &a.features_from) {
        let short: String = u.sha256.chars().take(12).collect();
        eprintln!(
            "--features-from {}: the model's features (sha256 {short}…)",
            dir.display()
        );
    }
    Ok(used)
}

pub fn run_bench(a: LocalizeBenchArgs) -> Result<()> {
    a.common.apply_threads()?;
    let outputs: Vec<(&str, &Path)> = [
        ("--json", &a.json),
        ("--histogram", &a.histogram),
        ("--pr-curve", &a.pr_curve),
        ("--annotated", &a.annotated),
    ]
    .into_iter()
    .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
    .collect();
    bidirnet::io::distinct_outputs(&outputs)?;
    let model = Model::<f32>::load(&a.model)?;
    let features = bench_features(&a, &model)?;
    let base = a.localizer.config(None, None)?;
    check_batch_memory(&model, &base, false)?;
    if a.annotations.is_some() {
        // The AP pass keeps every box above --ap-threshold.
        let ap = LocalizerConfig {
            threshold: a.ap_threshold,
            ..base.clone()
        };
        check_batch_memory(&model, &ap, true)?;
    }
    let inputs: Vec<&std::path::Path> = [
        Some(a.model.as_path()),
        a.scenes.as_deref(),
        a.annotations.as_deref(),
        a.images.as_deref(),
    ]
    .into_iter()
    .flatten()
    .collect();
    for p in a.json.iter().chain(&a.histogram).chain(&a.pr_curve) {
        bidirnet::io::prepare_out_file(p, &inputs)?;
    }
    let Some(scenes) = &a.scenes else {
        return run_annotated_bench(&a, &model, &base, features);
    };
    if a.images.is_some() || a.class_map.is_some() || a.pr_curve.is_some() {
        anyhow::bail!("--images, --class-map and --pr-curve go with --annotations, not --scenes");
    }
    if let Some(dir) = &a.annotated {
        bidirnet::io::prepare_out(dir, &[scenes])?;
    }
    let mut report = bench_scenes(
        &model,
        scenes,
        &base,
        a.common.seed_or(1),
        a.annotated.as_deref(),
    )?;
    report.features = features;
    if let Some(w) = background_warning(&model, &a.model) {
        eprintln!("{w}");
    }
    println!("{}", bench_summary(&report));
    write_bench(&report, a.json.as_deref(), a.histogram.as_deref())
}

/// Refuses a `--class-map` that renames to a name the model has no class of (a typo, or the
/// background): those boxes would be left out without a word.
fn check_class_map_targets(map: &ClassMap, model: &Model<f32>, path: &Path) -> Result<()> {
    let classes: Vec<String> = (model.class_names.iter())
        .filter(|c| c.as_str() != BACKGROUND)
        .cloned()
        .collect();
    let outside = map.targets_outside(&classes);
    if !outside.is_empty() {
        anyhow::bail!(
            "--class-map: {} is no object class of the model {} (its classes: {})",
            outside.join(", "),
            path.display(),
            classes.join(", ")
        );
    }
    Ok(())
}

fn run_annotated_bench(
    a: &LocalizeBenchArgs,
    model: &Model<f32>,
    base: &LocalizerConfig,
    features: Option<FeaturesUsed>,
) -> Result<()> {
    let path = a
        .annotations
        .as_deref()
        .expect("clap requires --scenes or --annotations");
    if let Some(map) = &a.class_map {
        check_class_map_targets(map, model, &a.model)?;
    }
    let mut ann = read_annotations(path, a.images.as_deref())?;
    if let Some(map) = &a.class_map {
        let unused = map.unused(&ann.class_names());
        if !unused.is_empty() {
            eprintln!(
                "warning: --class-map: {} names no class of {}",
                unused.join(", "),
                path.display()
            );
        }
        ann.rename_classes(map);
    }
    // The image folders are known once the annotations are read (COCO's default is the
    // file's folder): no output goes inside them.
    let folders = ann.image_folders();
    let mut inputs = vec![path];
    inputs.extend(a.images.as_deref());
    inputs.extend(folders.iter().map(PathBuf::as_path));
    for p in a.json.iter().chain(&a.histogram).chain(&a.pr_curve) {
        bidirnet::io::prepare_out_file(p, &inputs)?;
    }
    if let Some(dir) = &a.annotated {
        bidirnet::io::prepare_out(dir, &inputs)?;
    }
    let ap = ApSettings {
        threshold: a.ap_threshold,
        all: AllConfig {
            nms_iou: a.nms_iou,
            ..AllConfig::default()
        },
    };
    let mut report = bench_annotations(
        model,
        &ann,
        base,
        &ap,
        a.common.seed_or(1),
        a.annotated.as_deref(),
    )?;
    report.features = features;
    if let Some(w) = background_warning(model, &a.model) {
        eprintln!("{w}");
    }
    if report.searches == 0 {
        let names = ann.class_names();
        let names = if names.is_empty() {
            "none".to_string()
        } else {
            excerpt(&names.join(", "))
        };
        eprintln!(
            "warning: {}: no box of the model's classes in any image (0 searches; classes              of the annotations: {})",
            path.display(),
            names
        );
    }
    println!("{}", annotated_summary(&report));
    write_annotated_bench(&report, a.json.as_deref(), a.pr_curve.as_deref())?;
    if let Some(p) = &a.histogram {
        let times: Vec<f64> = report.runs.iter().map(|r| r.elapsed_ms).collect();
        let title = format!("localizer: time of every search ({})", report.searches);
        let caption = "Counts every search of the search rate, found or not.";
        bidirnet::figures::histogram_png(&times, 20, &title, "milliseconds", caption, p)?;
    }
    Ok(())
}
