//! Detection scores as detection people compute them: per-class average precision at one IoU
//! threshold (AP@0.5), recall, and the precision-recall curve.
//!
//! # Matching (the Pascal VOC devkit's `VOCevaldet`)
//!
//! The detections of a class, over all images, are taken in decreasing score (ties in the
//! given order). Each is compared with the ground-truth boxes of its class in its image; `o` is
//! its largest IoU and `g` that box. If `o ≥ iou_threshold`: `g` ignored (COCO crowd, VOC
//! difficult) → the detection is skipped; `g` not yet matched → true positive, `g` matched;
//! `g` already matched → false positive (a duplicate). If `o < iou_threshold`: false positive.
//!
//! # Average precision (all-point interpolation, VOC 2010 onwards)
//!
//! With `N` the non-ignored ground-truth boxes, after the `k`-th kept detection
//! `recall_k = TP_k / N`, `precision_k = TP_k / (TP_k + FP_k)`. The precision envelope is
//! `p̂_k = max_{j ≥ k} precision_j`, and
//!
//! `AP = Σ_k (recall_k − recall_{k−1}) · p̂_k`  (with `recall_0 = 0`),
//!
//! the area under the monotone envelope of the PR curve. pycocotools' AP50 samples the same
//! envelope at 101 recall points (`0, 0.01, …, 1`) instead of every step; the two differ by
//! under one point of AP on curves with more than a handful of positives. A class without
//! ground truth has no AP (`None`), whatever it detected.
//!
//! Reference: M. Everingham et al., *The PASCAL Visual Object Classes (VOC) Challenge*,
//! IJCV 2010, section 4.2; the devkit's `VOCap.m`.

use serde::Serialize;

/// A rectangle in pixels: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Rect {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

impl Rect {
    /// Intersection over union `|A ∩ B| / |A ∪ B|`, in `[0, 1]`; 0 when both are empty.
    pub fn iou(&self, o: &Rect) -> f64 {
        let ix = ((self.x + self.w).min(o.x + o.w) - self.x.max(o.x)).max(0.0);
        let iy = ((self.y + self.h).min(o.y + o.h) - self.y.max(o.y)).max(0.0);
        let inter = ix * iy;
        let union = self.w * self.h + o.w * o.h - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// A ground-truth object of one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthBox {
    pub class: usize,
    pub rect: Rect,
    /// Neither a positive nor a false positive (COCO crowd, VOC difficult).
    pub ignore: bool,
}

/// A detection of one image: class, confidence and box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct ScoredBox {
    pub class: usize,
    pub score: f64,
    pub rect: Rect,
}

/// The scores of one class.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassScore {
    pub class: usize,
    /// Non-ignored ground-truth boxes (`N`).
    pub ground_truth: usize,
    /// Detections of the class, all images.
    pub detections: usize,
    pub true_positives: usize,
    /// AP at the IoU threshold; `None` without ground truth.
    pub average_precision: Option<f64>,
    /// `TP / N` over all detections; `None` without ground truth.
    pub recall: Option<f64>,
    /// `(recall_k, precision_k)` after each kept detection, in decreasing score.
    pub curve: Vec<(f64, f64)>,
}

/// Per-class scores and their mean over the classes with ground truth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionScores {
    pub iou_threshold: f64,
    pub per_class: Vec<ClassScore>,
    /// Mean AP over the classes that have ground truth (`None`: none has).
    pub mean_average_precision: Option<f64>,
}

/// Scores `detections[i]` against `truths[i]` (image `i`) for classes `0..num_classes`.
///
/// # Panics
/// If `truths` and `detections` differ in length (a caller's bug).
pub fn evaluate(
    truths: &[Vec<TruthBox>],
    detections: &[Vec<ScoredBox>],
    num_classes: usize,
    iou_threshold: f64,
) -> DetectionScores {
    assert_eq!(
        truths.len(),
        detections.len(),
        "one detection list per image"
    );
    let per_class: Vec<ClassScore> = (0..num_classes)
        .map(|c| class_score(truths, detections, c, iou_threshold))
        .collect();
    let aps: Vec<f64> = per_class
        .iter()
        .filter_map(|s| s.average_precision)
        .collect();
    DetectionScores {
        iou_threshold,
        mean_average_precision: (!aps.is_empty())
            .then(|| aps.iter().sum::<f64>() / aps.len() as f64),
        per_class,
    }
}

/// Whether each detection of `class` (in decreasing score) is a true positive; skipped
/// detections (on an ignored box) are left out.
fn match_class(
    truths: &[Vec<TruthBox>],
    detections: &[Vec<ScoredBox>],
    class: usize,
    iou_threshold: f64,
) -> Vec<bool> {
    let mut dets: Vec<(usize, &ScoredBox)> = (detections.iter().enumerate())
        .flat_map(|(i, d)| d.iter().filter(|d| d.class == class).map(move |d| (i, d)))
        .collect();
    dets.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
    let mut matched: Vec<Vec<bool>> = truths.iter().map(|t| vec![false; t.len()]).collect();
    let mut out = Vec::with_capacity(dets.len());
    for (i, d) in dets {
        let best = (truths[i].iter().enumerate())
            .filter(|(_, t)| t.class == class)
            .map(|(k, t)| (k, t.rect.iou(&d.rect)))
            .fold(None, |acc: Option<(usize, f64)>, (k, o)| match acc {
                Some((_, bo)) if bo >= o => acc,
                _ => Some((k, o)),
            });
        match best {
            Some((k, o)) if o >= iou_threshold => {
                if truths[i][k].ignore {
                    continue;
                }
                out.push(!matched[i][k]);
                matched[i][k] = true;
            }
            _ => out.push(false),
        }
    }
    out
}

/// The PR points after each kept detection of a class with `positives` ground-truth boxes.
fn pr_curve(hits: &[bool], positives: usize) -> Vec<(f64, f64)> {
    let (mut tp, mut fp) = (0usize, 0usize);
    hits.iter()
        .map(|&h| {
            if h {
                tp += 1;
            } else {
                fp += 1;
            }
            (tp as f64 / positives as f64, tp as f64 / (tp + fp) as f64)
        })
        .collect()
}

/// All-point interpolated AP of a PR curve (see the module documentation).
pub fn all_point_ap(curve: &[(f64, f64)]) -> f64 {
    let mut envelope: Vec<f64> = curve.iter().map(|p| p.1).collect();
    for k in (0..envelope.len().saturating_sub(1)).rev() {
        envelope[k] = envelope[k].max(envelope[k + 1]);
    }
    let mut previous = 0.0;
    let mut ap = 0.0;
    for (&(recall, _), p) in curve.iter().zip(envelope) {
        ap += (recall - previous) * p;
        previous = recall;
    }
    ap
}

fn class_score(
    truths: &[Vec<TruthBox>],
    detections: &[Vec<ScoredBox>],
    class: usize,
    iou_threshold: f64,
) -> ClassScore {
    let positives = (truths.iter().flatten())
        .filter(|t| t.class == class && !t.ignore)
        .count();
    let detections_n = detections
        .iter()
        .flatten()
        .filter(|d| d.class == class)
        .count();
    let hits = match_class(truths, detections, class, iou_threshold);
    let tp = hits.iter().filter(|&&h| h).count();
    let curve = if positives > 0 {
        pr_curve(&hits, positives)
    } else {
        Vec::new()
    };
    ClassScore {
        class,
        ground_truth: positives,
        detections: detections_n,
        true_positives: tp,
        average_precision: (positives > 0).then(|| all_point_ap(&curve)),
        recall: (positives > 0).then(|| tp as f64 / positives as f64),
        curve,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(x: f64, y: f64, w: f64, h: f64) -> Rect {
        Rect { x, y, w, h }
    }
    fn det(score: f64, rect: Rect) -> ScoredBox {
        ScoredBox {
            class: 0,
            score,
            rect,
        }
    }
    fn truth(rect: Rect, ignore: bool) -> TruthBox {
        TruthBox {
            class: 0,
            rect,
            ignore,
        }
    }

    #[test]
    fn rectangle_iou_by_hand() {
        // 20×10 and 10×20 boxes crossing in a 10×10 square: 100 / (200 + 200 − 100) = 1/3.
        let a = r(0.0, 5.0, 20.0, 10.0);
        let b = r(5.0, 0.0, 10.0, 20.0);
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
        // Half-pixel shift of a 4×2 box: overlap 3.5×2 = 7, union 8 + 8 − 7 = 9.
        assert!((r(0.0, 0.0, 4.0, 2.0).iou(&r(0.5, 0.0, 4.0, 2.0)) - 7.0 / 9.0).abs() < 1e-12);
        assert_eq!(a.iou(&r(20.0, 5.0, 3.0, 3.0)), 0.0);
        assert_eq!(r(0.0, 0.0, 0.0, 0.0).iou(&r(0.0, 0.0, 0.0, 0.0)), 0.0);
    }

    /// Worked by hand. Class 0; image A holds g1 = (0,0,10,10) and g2 = (50,50,10,10); image B
    /// holds g3 = (0,0,10,10) and an ignored g4 = (30,30,10,10): N = 3 positives.
    /// Detections, by score:
    ///
    /// | det | score | image | best IoU with | outcome | TP | FP | recall | precision |
    /// |---|---|---|---|---|---|---|---|---|
    /// | d1 | 0.9 | A | g1 (1.0) | TP | 1 | 0 | 1/3 | 1 |
    /// | d2 | 0.8 | A | g1 (90/100 = 0.9) | FP (g1 taken) | 1 | 1 | 1/3 | 1/2 |
    /// | d3 | 0.7 | B | g4 (1.0) | skipped (ignored) | | | | |
    /// | d4 | 0.6 | B | g3 (1.0) | TP | 2 | 1 | 2/3 | 2/3 |
    /// | d5 | 0.5 | A | g2 (25/175 = 1/7 < 0.5) | FP | 2 | 2 | 2/3 | 1/2 |
    /// | d6 | 0.4 | A | g2 (1.0) | TP | 3 | 2 | 1 | 3/5 |
    ///
    /// Envelope p̂ = [1, 2/3, 2/3, 3/5, 3/5] (max of the precisions at or after each point).
    /// AP = (1/3 − 0)·1 + (2/3 − 1/3)·2/3 + (1 − 2/3)·3/5 = 1/3 + 2/9 + 1/5 = 34/45 ≈ 0.7556
    /// (the steps without a recall change add nothing). Recall = 3/3 = 1.
    #[test]
    fn average_precision_of_a_hand_worked_example() {
        let truths = vec![
            vec![
                truth(r(0.0, 0.0, 10.0, 10.0), false),
                truth(r(50.0, 50.0, 10.0, 10.0), false),
            ],
            vec![
                truth(r(0.0, 0.0, 10.0, 10.0), false),
                truth(r(30.0, 30.0, 10.0, 10.0), true),
            ],
        ];
        let dets = vec![
            vec![
                det(0.9, r(0.0, 0.0, 10.0, 10.0)),
                det(0.8, r(1.0, 0.0, 9.0, 10.0)), // IoU 90/100 = 0.9 with g1
                det(0.5, r(55.0, 55.0, 10.0, 10.0)), // IoU 25/175 with g2
                det(0.4, r(50.0, 50.0, 10.0, 10.0)),
            ],
            vec![
                det(0.7, r(30.0, 30.0, 10.0, 10.0)),
                det(0.6, r(0.0, 0.0, 10.0, 10.0)),
            ],
        ];
        let s = evaluate(&truths, &dets, 2, 0.5);
        let c = &s.per_class[0];
        assert_eq!((c.ground_truth, c.detections, c.true_positives), (3, 6, 3));
        assert!((c.average_precision.unwrap() - 34.0 / 45.0).abs() < 1e-12);
        assert_eq!(c.recall, Some(1.0));
        let expected = [
            (1.0 / 3.0, 1.0),
            (1.0 / 3.0, 0.5),
            (2.0 / 3.0, 2.0 / 3.0),
            (2.0 / 3.0, 0.5),
            (1.0, 0.6),
        ];
        assert_eq!(c.curve.len(), expected.len());
        for (got, want) in c.curve.iter().zip(expected) {
            assert!(
                (got.0 - want.0).abs() < 1e-12 && (got.1 - want.1).abs() < 1e-12,
                "{got:?} vs {want:?}"
            );
        }
        // Class 1 has no ground truth: no AP, and the mean is class 0's alone.
        assert_eq!(s.per_class[1].average_precision, None);
        assert_eq!(s.mean_average_precision, c.average_precision);
    }

    #[test]
    fn perfect_none_and_order_dependence() {
        let truths = vec![vec![truth(r(0.0, 0.0, 10.0, 10.0), false)]];
        // A perfect detection first: AP 1; a false positive ranked above it: precision 1/2
        // at recall 1, AP 1/2; no detection: AP 0, recall 0.
        let good = det(0.9, r(0.0, 0.0, 10.0, 10.0));
        let bad = det(0.95, r(40.0, 40.0, 10.0, 10.0));
        assert_eq!(
            evaluate(&truths, &[vec![good]], 1, 0.5).per_class[0].average_precision,
            Some(1.0)
        );
        let s = evaluate(&truths, &[vec![good, bad]], 1, 0.5);
        assert_eq!(s.per_class[0].average_precision, Some(0.5));
        let s = evaluate(&truths, &[vec![]], 1, 0.5);
        assert_eq!(
            (s.per_class[0].average_precision, s.per_class[0].recall),
            (Some(0.0), Some(0.0))
        );
        // Below the IoU threshold (0.25 IoU at threshold 0.5) is a miss.
        let half = det(0.9, r(0.0, 0.0, 10.0, 2.5));
        assert_eq!(
            evaluate(&truths, &[vec![half]], 1, 0.5).per_class[0].true_positives,
            0
        );
    }
}
