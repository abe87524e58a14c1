//! Every object of a scene (`bidirnet localize --all`): the localizer's random blocks
//! ([`crate::vision::localize`], the same draws for the same seed), all `max_blocks` of them
//! classified, every block whose probability for a class (not background; the target only,
//! when there is one) reaches `threshold` kept, then **greedy non-maximum suppression** per
//! class: in decreasing score, a box is kept unless its IoU with a box of its class already
//! kept exceeds `nms_iou`. The kept boxes, in decreasing score, are cut to `max_detections`
//! (COCO's evaluators read at most 100 per image).
//!
//! Two options ([`AllConfig`]):
//! - **linear Soft-NMS** (`suppression = "linear"`): an overlapping box is not dropped but
//!   its score decayed, `s_i ← s_i·(1 − IoU(b_i, M))` when `IoU(b_i, M) > nms_iou`, each time
//!   a box `M` of its class is kept, the next kept the best decayed score; a box whose score
//!   falls below the threshold goes (Bodla et al., *Soft-NMS*, ICCV 2017);
//! - **box voting** (`vote_iou = v`): each kept box is moved to the score-weighted mean
//!   `Σ s_j·b_j / Σ s_j` of the candidates of its class (suppressed ones too, with their
//!   scores before any decay) whose IoU with it is at least `v`, rounded to pixels (Gidaris &
//!   Komodakis, *Object detection via a multi-region & semantic segmentation-aware CNN
//!   model*, ICCV 2015). Its score stays its own.
//!
//! With a grid ([`LocalizerConfig::grid`], [`crate::vision::grid`]) the blocks are those of
//! the grid instead, each scored for the class of its shape alone, and `max_blocks` is unused.
//!
//! Reference: the greedy NMS of P. Felzenszwalb et al., *Object Detection with
//! Discriminatively Trained Part-Based Models*, TPAMI 2010 (as in R-CNN and every evaluator
//! since); N. Bodla et al., *Soft-NMS: Improving Object Detection With One Line of Code*,
//! ICCV 2017; S. Gidaris, N. Komodakis, ICCV 2015 (box voting).

use super::grid::GridSearch;
use super::localize::{
    check_search, draw_block, label_at, pixel_inputs, side_range, BlockBox, BlockInputs,
    LocalizerConfig,
};
use crate::error::{Error, Result};
use crate::eval::detection::{Rect, ScoredBox};
use crate::figures::text::Canvas;
use crate::kernels::real::Real;
use crate::network::stack::StackedNetwork;
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::draw_hollow_rect_mut;
use imageproc::rect::Rect as DrawRect;
use ndarray::Axis;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The settings of [`localize_all`] beyond the [`LocalizerConfig`] (whose `threshold` is
/// the lowest score kept).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AllConfig {
    /// A box whose IoU with a better-scored box of its class exceeds this is dropped (or,
    /// under linear Soft-NMS, its score decayed).
    pub nms_iou: f64,
    /// The most boxes returned.
    pub max_detections: usize,
    /// What an overlap above `nms_iou` does to a box.
    pub suppression: Suppression,
    /// Box voting: each kept box moved to the score-weighted mean of its class' candidates
    /// overlapping it by at least this IoU, in (0, 1]; `None`: boxes stay as found.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vote_iou: Option<f64>,
}

impl Default for AllConfig {
    fn default() -> Self {
        Self {
            nms_iou: 0.5,
            max_detections: 100,
            suppression: Suppression::Greedy,
            vote_iou: None,
        }
    }
}

/// The settings of an every-object search as a user gives them (`localize --all`,
/// `localize-bench --annotations`): each one left out is the model's recorded one (a
/// `detector` model's AP pass), else [`AllConfig::default`]'s.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AllChoices {
    pub nms_iou: Option<f64>,
    pub max_detections: Option<usize>,
    pub suppression: Option<Suppression>,
    pub vote_iou: Option<f64>,
    /// No box voting, even where the model's record has it.
    pub no_vote: bool,
}

impl AllChoices {
    /// The settings given, the others from `recorded` or the defaults.
    pub fn resolve(&self, recorded: Option<&AllConfig>) -> AllConfig {
        let base = recorded.cloned().unwrap_or_default();
        AllConfig {
            nms_iou: self.nms_iou.unwrap_or(base.nms_iou),
            max_detections: self.max_detections.unwrap_or(base.max_detections),
            suppression: self.suppression.unwrap_or(base.suppression),
            vote_iou: match self.no_vote {
                true => None,
                false => self.vote_iou.or(base.vote_iou),
            },
        }
    }
}

/// What an overlap with a kept box does to a box of its class (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Suppression {
    /// Dropped (greedy NMS).
    #[default]
    Greedy,
    /// Its score times `1 − IoU` (linear Soft-NMS).
    Linear,
}

impl AllConfig {
    /// Checks `nms_iou ∈ [0, 1]` and `max_detections ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.nms_iou) {
            return Err(Error::InvalidParameter(format!(
                "the NMS IoU must be in [0, 1], got {}",
                self.nms_iou
            )));
        }
        if self.max_detections == 0 {
            return Err(Error::InvalidParameter("max_detections must be ≥ 1".into()));
        }
        if let Some(v) = self.vote_iou.filter(|v| !(*v > 0.0 && *v <= 1.0)) {
            return Err(Error::InvalidParameter(format!(
                "the box voting IoU must be in (0, 1], got {v}"
            )));
        }
        Ok(())
    }
}

/// A block and its score for one class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxScore {
    pub block: BlockBox,
    pub class: usize,
    pub score: f64,
}

impl BoxScore {
    /// As the evaluator's detection.
    pub fn scored(&self) -> ScoredBox {
        ScoredBox {
            class: self.class,
            score: self.score,
            rect: rect_of(&self.block),
        }
    }
}

/// A block as a real rectangle.
pub fn rect_of(b: &BlockBox) -> Rect {
    Rect {
        x: b.x.into(),
        y: b.y.into(),
        w: b.w.into(),
        h: b.h.into(),
    }
}

/// The outcome of [`localize_all`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AllDetections {
    /// The kept boxes, in decreasing score.
    pub boxes: Vec<BoxScore>,
    /// Boxes above the threshold before suppression.
    pub candidates: usize,
    pub blocks_tried: usize,
    /// Wall-clock time, integral image, classification and suppression included.
    pub elapsed_ms: f64,
}

/// Greedy per-class non-maximum suppression (see the [module docs](self)): the kept boxes in
/// decreasing score (ties in the given order), at most `max`.
pub fn non_maximum_suppression(
    mut boxes: Vec<BoxScore>,
    nms_iou: f64,
    max: usize,
) -> Vec<BoxScore> {
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<BoxScore> = Vec::new();
    for b in boxes {
        if kept.len() == max {
            break;
        }
        let overlaps = |k: &BoxScore| k.class == b.class && k.block.iou(&b.block) > nms_iou;
        if !kept.iter().any(overlaps) {
            kept.push(b);
        }
    }
    kept
}

impl std::str::FromStr for Suppression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "greedy" => Ok(Self::Greedy),
            "linear" => Ok(Self::Linear),
            _ => Err(format!(
                "unknown suppression '{s}' (expected greedy or linear)"
            )),
        }
    }
}

/// The boxes kept of `candidates` under `all` (see the [module docs](self)), in decreasing
/// score, at most `all.max_detections`; under linear Soft-NMS a box whose decayed score falls
/// below `floor` goes.
pub fn suppress(mut candidates: Vec<BoxScore>, all: &AllConfig, floor: f64) -> Vec<BoxScore> {
    if all.suppression == Suppression::Greedy && all.vote_iou.is_none() {
        return non_maximum_suppression(candidates, all.nms_iou, all.max_detections);
    }
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = match all.suppression {
        Suppression::Greedy => {
            non_maximum_suppression(candidates.clone(), all.nms_iou, all.max_detections)
        }
        Suppression::Linear => {
            soft_suppression(&candidates, all.nms_iou, all.max_detections, floor)
        }
    };
    if let Some(v) = all.vote_iou {
        for k in &mut kept {
            k.block = voted_block(&candidates, k, v);
        }
    }
    kept
}

/// Linear Soft-NMS over `sorted` (in decreasing score), class by class; each class yields
/// its boxes in decreasing decayed score, so its first `max` are all the cut can keep.
fn soft_suppression(sorted: &[BoxScore], nms_iou: f64, max: usize, floor: f64) -> Vec<BoxScore> {
    let classes = sorted.iter().map(|b| b.class + 1).max().unwrap_or(0);
    let mut kept = vec![];
    for class in 0..classes {
        let mut left: Vec<BoxScore> = sorted
            .iter()
            .filter(|b| b.class == class)
            .copied()
            .collect();
        for _ in 0..max {
            // The best decayed score; ties to the earlier (better original) box.
            let best = (0..left.len()).fold(None, |best: Option<usize>, i| match best {
                Some(j) if left[j].score >= left[i].score => Some(j),
                _ => Some(i),
            });
            let Some(m) = best.filter(|&m| left[m].score >= floor) else {
                break;
            };
            let top = left.remove(m);
            for b in &mut left {
                let iou = b.block.iou(&top.block);
                if iou > nms_iou {
                    b.score *= 1.0 - iou;
                }
            }
            kept.push(top);
        }
    }
    kept.sort_by(|a, b| b.score.total_cmp(&a.score));
    kept.truncate(max);
    kept
}

/// The score-weighted mean of the candidates of `k`'s class overlapping its block by at
/// least `vote_iou` (`k`'s own candidate among them), rounded to pixels.
fn voted_block(candidates: &[BoxScore], k: &BoxScore, vote_iou: f64) -> BlockBox {
    let (mut total, mut sum) = (0.0, [0.0f64; 4]);
    for c in candidates.iter().filter(|c| c.class == k.class) {
        if c.block.iou(&k.block) >= vote_iou {
            let b = &c.block;
            let coords = [b.x, b.y, b.w, b.h].map(f64::from);
            for (s, v) in sum.iter_mut().zip(coords) {
                *s += c.score * v;
            }
            total += c.score;
        }
    }
    if total <= 0.0 {
        return k.block;
    }
    let [x, y, w, h] = sum.map(|s| (s / total).round().max(0.0) as u32);
    BlockBox {
        x,
        y,
        w: w.max(1),
        h: h.max(1),
    }
}

/// Every object of `scene` (see the [module docs](self)). Errors as [`super::localize::localize`].
pub fn localize_all<F: Real>(
    net: &StackedNetwork<F>,
    scene: &GrayImage,
    input_side: usize,
    cfg: &LocalizerConfig,
    all: &AllConfig,
    rng: &mut impl Rng,
) -> Result<AllDetections> {
    let start = Instant::now();
    check_search(net, input_side, cfg)?;
    let mut inputs = pixel_inputs(scene, input_side, cfg)?;
    search_all(net, scene.dimensions(), cfg, all, &mut inputs, start, rng)
}

/// The most candidates a search of `localize_all` can keep: each of the `max_blocks` blocks
/// gives one box per class reaching the threshold t, and probabilities summing to 1, at most
/// ⌊1/t⌋ classes reach it (1 with a target).
pub fn most_candidates(cfg: &LocalizerConfig, classes: usize) -> u64 {
    let per_block = match cfg.target {
        Some(_) => 1,
        None => classes.min((1.0 / cfg.threshold).floor().max(1.0) as usize),
    };
    (cfg.max_blocks as u64).saturating_mul(per_block as u64)
}

/// The bytes of [`most_candidates`] boxes.
pub fn candidate_bytes(cfg: &LocalizerConfig, classes: usize) -> u64 {
    most_candidates(cfg, classes).saturating_mul(std::mem::size_of::<BoxScore>() as u64)
}

/// The search of [`localize_all`] over blocks whose inputs `inputs` computes.
pub(super) fn search_all<F: Real>(
    net: &StackedNetwork<F>,
    (w, h): (u32, u32),
    cfg: &LocalizerConfig,
    all: &AllConfig,
    inputs: &mut BlockInputs<'_, F>,
    start: Instant,
    rng: &mut impl Rng,
) -> Result<AllDetections> {
    all.validate()?;
    if let Some(grid) = &cfg.grid {
        return search_grid(net, (w, h), cfg, grid, all, inputs, start);
    }
    let classes = net.num_classes();
    crate::io::check_memory(
        &format!(
            "keeping the blocks above the threshold (up to {} of {} blocks)",
            most_candidates(cfg, classes),
            cfg.max_blocks
        ),
        candidate_bytes(cfg, classes),
    )?;
    let range = side_range(w, h, cfg)?;
    let mut candidates = Vec::new();
    let mut tried = 0;
    while tried < cfg.max_blocks {
        let n = cfg.batch.min(cfg.max_blocks - tried);
        let blocks: Vec<BlockBox> = (0..n)
            .map(|_| draw_block(w, h, range, &cfg.aspect_ratios, rng))
            .collect();
        let p = net.predict_proba(inputs(&blocks)?.view());
        for (row, b) in p.axis_iter(Axis(0)).zip(&blocks) {
            for (class, v) in row.iter().enumerate() {
                let wanted = cfg.target.is_none_or(|t| t == class) && cfg.background != Some(class);
                if wanted && v.as_f64() >= cfg.threshold {
                    candidates.push(BoxScore {
                        block: *b,
                        class,
                        score: v.as_f64(),
                    });
                }
            }
        }
        tried += n;
    }
    let count = candidates.len();
    let boxes = suppress(candidates, all, cfg.threshold);
    Ok(AllDetections {
        boxes,
        candidates: count,
        blocks_tried: tried,
        elapsed_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}

/// The fewest blocks of a grid classified per matrix product (a grid holds thousands of
/// blocks; one product of many rows costs less than many of few).
const GRID_BATCH: usize = 1024;

/// [`search_all`] over the blocks of `grid` ([`crate::vision::grid`]), each scored for the
/// class of its shape only (never the target's other classes nor the background).
fn search_grid<F: Real>(
    net: &StackedNetwork<F>,
    (w, h): (u32, u32),
    cfg: &LocalizerConfig,
    grid: &GridSearch,
    all: &AllConfig,
    inputs: &mut BlockInputs<'_, F>,
    start: Instant,
) -> Result<AllDetections> {
    let blocks = grid.blocks(w, h);
    let bytes = (blocks.len() as u64).saturating_mul(std::mem::size_of::<BoxScore>() as u64);
    crate::io::check_memory(&format!("the {} blocks of the grid", blocks.len()), bytes)?;
    let classes = net.num_classes();
    let wanted =
        |c: usize| c < classes && cfg.target.is_none_or(|t| t == c) && cfg.background != Some(c);
    let mut candidates = Vec::new();
    for chunk in blocks.chunks(cfg.batch.max(GRID_BATCH)) {
        let boxes: Vec<BlockBox> = chunk.iter().map(|(b, _)| *b).collect();
        let p = net.predict_proba(inputs(&boxes)?.view());
        for (row, &(block, class)) in p.axis_iter(Axis(0)).zip(chunk) {
            let score = row.get(class).map_or(0.0, |v| v.as_f64());
            if wanted(class) && score >= cfg.threshold {
                candidates.push(BoxScore {
                    block,
                    class,
                    score,
                });
            }
        }
    }
    let count = candidates.len();
    Ok(AllDetections {
        boxes: suppress(candidates, all, cfg.threshold),
        candidates: count,
        blocks_tried: blocks.len(),
        elapsed_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}

/// One colour per class (MATLAB's line colours).
const COLOURS: [Rgb<u8>; 7] = [
    Rgb([230, 30, 30]),
    Rgb([0, 114, 189]),
    Rgb([237, 177, 32]),
    Rgb([126, 47, 142]),
    Rgb([119, 172, 48]),
    Rgb([77, 190, 238]),
    Rgb([217, 83, 25]),
];

/// The scene in colour with every box drawn (a colour per class) and labelled
/// `"chair 0.93"`; ground-truth boxes, when given, in thin white under them.
pub fn annotate_all(
    scene: &RgbImage,
    found: &[BoxScore],
    truth: &[BlockBox],
    class_names: &[String],
) -> RgbImage {
    let mut fig = Canvas {
        img: scene.clone(),
        texts: Vec::new(),
    };
    for t in truth {
        frame(&mut fig.img, t, 1, Rgb([255, 255, 255]));
    }
    let size = if scene.width() >= 480 { 18.0 } else { 12.0 };
    for b in found.iter().rev() {
        let colour = COLOURS[b.class % COLOURS.len()];
        frame(&mut fig.img, &b.block, 3, colour);
        let name = class_names
            .get(b.class)
            .cloned()
            .unwrap_or_else(|| format!("class {}", b.class));
        let label = format!("{name} {:.2}", b.score);
        label_at(&mut fig, (b.block.x, b.block.y), &label, size, colour);
    }
    fig.img
}

/// A frame `thickness` pixels wide inside `b` (clipped at the borders).
fn frame(img: &mut RgbImage, b: &BlockBox, thickness: u32, colour: Rgb<u8>) {
    for t in 0..thickness {
        if b.w > 2 * t && b.h > 2 * t {
            let r =
                DrawRect::at((b.x + t) as i32, (b.y + t) as i32).of_size(b.w - 2 * t, b.h - 2 * t);
            draw_hollow_rect_mut(img, r, colour);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bs(x: u32, class: usize, score: f64) -> BoxScore {
        BoxScore {
            block: BlockBox {
                x,
                y: 0,
                w: 10,
                h: 10,
            },
            class,
            score,
        }
    }

    #[test]
    fn nms_keeps_the_best_of_each_overlapping_group_per_class() {
        // x = 0 (0.9) and x = 2 (0.8): IoU 80/120 = 2/3 > 0.5, the second goes; x = 6: IoU
        // with x = 0 is 40/160 = 1/4, kept; x = 2 of class 1 overlaps only class 0: kept.
        let kept = non_maximum_suppression(
            vec![bs(2, 0, 0.8), bs(0, 0, 0.9), bs(6, 0, 0.7), bs(2, 1, 0.6)],
            0.5,
            100,
        );
        assert_eq!(kept, vec![bs(0, 0, 0.9), bs(6, 0, 0.7), bs(2, 1, 0.6)]);
        // The cap, in decreasing score.
        assert_eq!(
            non_maximum_suppression(vec![bs(0, 0, 0.2), bs(50, 0, 0.9)], 0.5, 1),
            vec![bs(50, 0, 0.9)]
        );
        // nms_iou = 1: nothing suppressed but identical boxes are still distinct entries.
        assert_eq!(
            non_maximum_suppression(vec![bs(0, 0, 0.9), bs(2, 0, 0.8)], 1.0, 10).len(),
            2
        );
        assert!(AllConfig {
            nms_iou: 1.5,
            ..AllConfig::default()
        }
        .validate()
        .is_err());
        assert!(AllConfig {
            max_detections: 0,
            ..AllConfig::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn linear_soft_nms_decays_overlapping_scores_instead_of_dropping_them() {
        let all = AllConfig {
            nms_iou: 0.3,
            suppression: Suppression::Linear,
            ..AllConfig::default()
        };
        // x = 2 overlaps x = 0 by IoU 2/3: 0.8·(1 − 2/3) = 0.2667, below x = 6 (IoU 1/4
        // ≤ 0.3 with x = 0: undecayed 0.7), which decays it again; class 1 is untouched.
        let kept = suppress(
            vec![bs(2, 0, 0.8), bs(0, 0, 0.9), bs(6, 0, 0.7), bs(2, 1, 0.6)],
            &all,
            0.05,
        );
        let got: Vec<(u32, usize, f64)> =
            kept.iter().map(|b| (b.block.x, b.class, b.score)).collect();
        assert_eq!(got.len(), 4);
        assert_eq!((got[0].0, got[1].0, got[2].0), (0, 6, 2));
        assert_eq!(got[2].1, 1);
        // x = 2 of class 0: decayed by x = 0 (IoU 2/3), then by x = 6 (IoU 60/140 = 3/7).
        let decayed = 0.8 * (1.0 - 2.0 / 3.0) * (1.0 - 3.0 / 7.0);
        assert!((got[3].2 - decayed).abs() < 1e-12, "{got:?}");
        // Decayed below the floor: gone.
        assert_eq!(
            suppress(vec![bs(0, 0, 0.9), bs(2, 0, 0.8)], &all, 0.3).len(),
            1
        );
        // Greedy drops x = 2 (IoU 2/3 > 0.3) but keeps x = 6 (1/4).
        let greedy = AllConfig {
            suppression: Suppression::Greedy,
            ..all.clone()
        };
        let xs: Vec<u32> = suppress(
            vec![bs(0, 0, 0.9), bs(2, 0, 0.8), bs(6, 0, 0.7)],
            &greedy,
            0.05,
        )
        .iter()
        .map(|b| b.block.x)
        .collect();
        assert_eq!(xs, vec![0, 6]);
    }

    #[test]
    fn box_voting_moves_a_kept_box_to_the_weighted_mean_of_its_neighbours() {
        let all = AllConfig {
            nms_iou: 0.3,
            vote_iou: Some(0.5),
            ..AllConfig::default()
        };
        // x = 0 (0.9) and x = 3 (0.3) overlap by IoU 7/13 ≥ 0.5: the kept box moves to
        // x = (0.9·0 + 0.3·3)/1.2 = 0.75 → 1; x = 9 (IoU 1/19 with x = 0) and class 1 do not vote.
        let kept = suppress(
            vec![bs(0, 0, 0.9), bs(3, 0, 0.3), bs(9, 0, 0.2), bs(1, 1, 0.6)],
            &all,
            0.05,
        );
        let got: Vec<(u32, usize, f64)> =
            kept.iter().map(|b| (b.block.x, b.class, b.score)).collect();
        assert_eq!(got, vec![(1, 0, 0.9), (1, 1, 0.6), (9, 0, 0.2)]);
        assert!(AllConfig {
            vote_iou: Some(0.0),
            ..AllConfig::default()
        }
        .validate()
        .is_err());
    }
}
