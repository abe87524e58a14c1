//! `bidirnet localize` and `bidirnet localize-bench`: the thesis' randomized block localizer
//! (section 4.2, Figure 14) on one scene, and its timing over a folder of scenes with ground
//! truth (the thesis: 1 to 13 s per object).

use super::Common;
use anyhow::Result;
use bidirnet::data::model_io::Model;
use bidirnet::experiments::localizer::{
    background_class, background_warning, bench_scenes, bench_summary, class_index, input_side,
    load_scene, write_bench,
};
use bidirnet::io::{write_json, write_png};
use bidirnet::vision::localize::{
    annotate, localize, BlockBox, Detection, LocalizerConfig, Resample,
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

/// Refuses a `--batch` whose blocks and activations (`min(batch, max_blocks)` rows of the
/// raw input and of every layer, f32, twice for the products' outputs) exceed the memory
/// limit.
fn check_batch_memory(model: &Model<f32>, cfg: &LocalizerConfig) -> Result<()> {
    let rows = cfg.batch.min(cfg.max_blocks) as u64;
    let widths = model.network.layer_sizes().iter().sum::<usize>() + model.raw_input_len();
    let bytes = rows.saturating_mul(widths as u64).saturating_mul(2 * 4);
    bidirnet::io::check_memory(&format!("--batch {}", cfg.batch), bytes)?;
    Ok(())
}

pub fn run_localize(a: LocalizeArgs) -> Result<()> {
    a.common.apply_threads()?;
    for p in a.out.iter().chain(&a.json) {
        bidirnet::io::prepare_out_file(p, &[&a.model, &a.image])?;
    }
    let model = Model::<f32>::load(&a.model)?;
    let side = input_side(&model, &a.model)?;
    let target = a
        .target
        .as_deref()
        .map(|t| class_index(&model, t))
        .transpose()?;
    let cfg = a.localizer.config(target, background_class(&model))?;
    check_batch_memory(&model, &cfg)?;
    let scene = load_scene(&a.image)?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.common.seed_or(1));
    let det = localize(&model.network, &scene, side, &cfg, &mut rng)?;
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

#[derive(Args, Debug)]
pub struct LocalizeBenchArgs {
    /// Model directory.
    #[arg(long)]
    model: PathBuf,
    /// Folder with scenes.json and its scene images (`bidirnet synth --what scenes`).
    #[arg(long)]
    scenes: PathBuf,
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
    #[command(flatten)]
    common: Common,
}

pub fn run_bench(a: LocalizeBenchArgs) -> Result<()> {
    a.common.apply_threads()?;
    let model = Model::<f32>::load(&a.model)?;
    let base = a.localizer.config(None, None)?;
    check_batch_memory(&model, &base)?;
    if let Some(dir) = &a.annotated {
        bidirnet::io::prepare_out(dir, &[&a.scenes])?;
    }
    for p in a.json.iter().chain(&a.histogram) {
        bidirnet::io::prepare_out_file(p, &[&a.model, &a.scenes])?;
    }
    let report = bench_scenes(
        &model,
        &a.scenes,
        &base,
        a.common.seed_or(1),
        a.annotated.as_deref(),
    )?;
    if let Some(w) = background_warning(&model, &a.model) {
        eprintln!("{w}");
    }
    println!("{}", bench_summary(&report));
    write_bench(&report, a.json.as_deref(), a.histogram.as_deref())
}
