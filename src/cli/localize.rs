//! `bidirnet localize` and `bidirnet localize-bench`: the thesis' randomized block localizer
//! (section 4.2, Figure 14) on one scene, and its timing over a folder of scenes with ground
//! truth (the thesis: 1 to 13 s per object); the work is [`bidirnet::experiments::search`].

use super::progress::Bars;
use super::Common;
use anyhow::Result;
use bidirnet::data::annotations::ClassMap;
use bidirnet::experiments::search::{self, Bench, GroundTruth, PhotoSearch};
use bidirnet::vision::detect::{AllChoices, Suppression};
use bidirnet::vision::grid::GridSearch;
use bidirnet::vision::localize::{LocalizerConfig, Resample, Stop};
use clap::Args;
use std::path::PathBuf;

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
    /// When a search stops: first (the first block reaching the threshold, the thesis) or
    /// best (the most probable of all --max-blocks blocks, if it reaches the threshold).
    #[arg(long, default_value = "first")]
    stop: Stop,
    /// Every object (--all, the AP pass) on the model's dense grid of per-class block shapes
    /// (a `detector` model with [grid]), blocks this fraction of their side apart (default:
    /// the model's stride; a model without a grid searches random blocks).
    #[arg(long, value_name = "FRACTION")]
    grid_stride: Option<f64>,
}

impl LocalizerArgs {
    /// The search these options set (its target and background are the model's).
    fn config(&self) -> LocalizerConfig {
        LocalizerConfig {
            target: None,
            threshold: self.threshold,
            max_blocks: self.max_blocks,
            min_block: self.min_block,
            max_block: self.max_block,
            batch: self.batch,
            resample: self.resample,
            background: None,
            aspect_ratios: self.aspect_ratios.clone(),
            refine: self.refine,
            refine_vote: self.refine_vote,
            stop: self.stop,
            grid: (self.grid_stride).map(|stride| GridSearch {
                shapes: vec![],
                stride,
            }),
        }
    }
}

/// How the every-object search keeps its boxes; each one left out is the model's (a
/// `detector` model records its AP pass'), else the default.
#[derive(Args, Debug)]
pub struct SuppressionArgs {
    /// A box overlapping a better one of its class by more than this IoU is dropped (or its
    /// score decayed) (default: the model's, else 0.5).
    #[arg(long)]
    nms_iou: Option<f64>,
    /// The most boxes kept after the suppression, best first (COCO's evaluators read 100)
    /// (default: the model's, else 100).
    #[arg(long)]
    max_detections: Option<usize>,
    /// What an overlap above the NMS IoU does: greedy (the box goes) or linear (Soft-NMS:
    /// its score times 1 − IoU) (default: the model's, else greedy).
    #[arg(long)]
    suppression: Option<Suppression>,
    /// Box voting: each kept box moved to the score-weighted mean of its class' candidates
    /// overlapping it by at least this IoU (default: the model's, else none).
    #[arg(long, value_name = "IOU", conflicts_with = "no_vote")]
    vote_iou: Option<f64>,
    /// No box voting, even where the model's record has it.
    #[arg(long)]
    no_vote: bool,
}

impl SuppressionArgs {
    /// The settings given.
    fn choices(&self) -> AllChoices {
        AllChoices {
            nms_iou: self.nms_iou,
            max_detections: self.max_detections,
            suppression: self.suppression,
            vote_iou: self.vote_iou,
            no_vote: self.no_vote,
        }
    }
}

#[derive(Args, Debug)]
pub struct LocalizeArgs {
    /// Model directory (its input must be a square image).
    #[arg(long)]
    model: PathBuf,
    /// The scene image (any format; converted to grayscale, or read in colour by a model of colour scenes).
    #[arg(long)]
    image: PathBuf,
    /// The class to look for (default: any class).
    #[arg(long)]
    target: Option<String>,
    #[command(flatten)]
    localizer: LocalizerArgs,
    /// Every object: classify all --max-blocks blocks (or the model's grid), keep those
    /// reaching --threshold, suppress overlaps per class (non-maximum suppression).
    #[arg(long)]
    all: bool,
    #[command(flatten)]
    suppression: SuppressionArgs,
    /// Draw the box and the time on the scene into this PNG (Figure 14).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the detection as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

pub fn run_localize(a: LocalizeArgs) -> Result<()> {
    a.common.apply_threads()?;
    let photo = PhotoSearch {
        model: a.model,
        image: a.image,
        target: a.target,
        localizer: a.localizer.config(),
        all: a.all.then(|| a.suppression.choices()),
        seed: a.common.seed_or(1),
        out: a.out,
        json: a.json,
    };
    let text = search::localize_photo(&photo, &mut Bars::new(a.common.quiet, ""))?;
    outln!("{text}");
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
    /// The image folder of --annotations (default: the folder of a COCO or scenes file,
    /// JPEGImages/ beside a VOC folder, or the val: split of a data.yaml).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Class synonyms of --annotations, annotation name = model name: couch=sofa,tv=monitor.
    #[arg(long)]
    class_map: Option<ClassMap>,
    /// Lowest score of a box in the AP pass (every object of every image).
    #[arg(long, default_value_t = 0.05)]
    ap_threshold: f64,
    #[command(flatten)]
    suppression: SuppressionArgs,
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

pub fn run_bench(a: LocalizeBenchArgs) -> Result<()> {
    a.common.apply_threads()?;
    let truth = match (a.scenes, a.annotations) {
        (Some(scenes), None) => {
            if a.images.is_some() || a.class_map.is_some() || a.pr_curve.is_some() {
                anyhow::bail!(
                    "--images, --class-map and --pr-curve go with --annotations, not --scenes"
                );
            }
            GroundTruth::Scenes(scenes)
        }
        (_, Some(path)) => GroundTruth::Annotations {
            path,
            images: a.images,
            class_map: a.class_map,
            ap_threshold: a.ap_threshold,
            all: a.suppression.choices(),
        },
        (None, None) => unreachable!("clap requires --scenes or --annotations"),
    };
    let bench = Bench {
        model: a.model,
        truth,
        localizer: a.localizer.config(),
        seed: a.common.seed_or(1),
        features_from: a.features_from,
        json: a.json,
        histogram: a.histogram,
        pr_curve: a.pr_curve,
        annotated: a.annotated,
    };
    let summary = search::bench(&bench, &mut Bars::new(a.common.quiet, ""))?;
    outln!("{summary}");
    Ok(())
}
