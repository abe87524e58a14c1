//! The every-object search on a **dense grid at each class' scale** (issue #33): instead of
//! the localizer's random blocks, every class `c` has a few block shapes `(w, h)` read from
//! its training boxes, and each shape is laid on the scene at every grid position, `stride`
//! of its width (height) apart; a block of class `c`'s shapes is scored for `c` alone, then
//! greedy NMS per class ([`crate::vision::detect`]).
//!
//! **Shapes.** Of the training boxes of class `c`, with `size = √(w·h)` and
//! `aspect = w / h`: the `sizes` quantiles of the sizes and the `aspects` quantiles of the
//! aspects, at the probabilities `(k + ½)/n` (as [`crate::data::annotations::Annotations::aspect_quantiles`]),
//! and every pair of them gives the shape `w = size·√aspect`, `h = size/√aspect` (rounded,
//! at least 1 pixel): `sizes × aspects` shapes a class.
//!
//! **Grid.** A shape `(w, h)` in a `W×H` scene (`w ≤ W`, `h ≤ H`; a larger shape is cut to
//! the scene) sits at `n_x = ⌈(W − w)/s_x⌉ + 1` columns, `s_x = max(1, stride·w)`, evenly
//! spread from `x = 0` to `x = W − w`: `x_i = round(i·(W − w)/(n_x − 1))` (likewise rows), so
//! the grid touches both borders and neighbouring blocks are at most `stride` of the block
//! apart. A box is then within `stride/2` of a block of the nearest shape in each direction.
//!
//! The grid draws nothing: the search is a function of the scene and the model alone.
//!
//! Reference: the sliding-window detectors, e.g. N. Dalal, B. Triggs, *Histograms of Oriented
//! Gradients for Human Detection*, CVPR 2005 (a window stride of a fraction of the window).

use crate::error::{Error, Result};
use crate::vision::localize::BlockBox;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A dense grid of blocks at each class' scale (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSearch {
    /// The block shapes `(w, h)` in pixels of each class, by class index (a class with
    /// none, the background, is not searched for).
    pub shapes: Vec<Vec<(u32, u32)>>,
    /// The step between neighbouring blocks, as a fraction of the block's width (along x)
    /// and height (along y), in `(0, 1]`.
    pub stride: f64,
}

impl GridSearch {
    /// Checks `stride ∈ (0, 1]`, shapes of at least one pixel a side, at least one shape.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        if !(self.stride > 0.0 && self.stride <= 1.0) {
            return bad(format!(
                "the grid stride must be in (0, 1], got {}",
                self.stride
            ));
        }
        if self.shapes.iter().flatten().any(|&(w, h)| w == 0 || h == 0) {
            return bad("a grid block shape must be at least 1 pixel a side".into());
        }
        if self.shapes.iter().all(Vec::is_empty) {
            return bad("the grid has no block shape".into());
        }
        Ok(())
    }

    /// Every block of a `w×h` scene with the class it is scored for, class after class,
    /// shape after shape, row after row.
    pub fn blocks(&self, w: u32, h: u32) -> Vec<(BlockBox, usize)> {
        let mut out = vec![];
        for (class, shapes) in self.shapes.iter().enumerate() {
            for &(bw, bh) in shapes {
                let (bw, bh) = (bw.min(w).max(1), bh.min(h).max(1));
                let xs = positions(w, bw, self.stride);
                for y in positions(h, bh, self.stride) {
                    out.extend(xs.iter().map(|&x| {
                        let b = BlockBox { x, y, w: bw, h: bh };
                        (b, class)
                    }));
                }
            }
        }
        out
    }

    /// The blocks a `w×h` scene has ([`Self::blocks`]' length, without building them).
    pub fn count(&self, w: u32, h: u32) -> usize {
        let shapes = self.shapes.iter().flatten();
        shapes
            .map(|&(bw, bh)| {
                let (bw, bh) = (bw.min(w).max(1), bh.min(h).max(1));
                positions(w, bw, self.stride).len() * positions(h, bh, self.stride).len()
            })
            .sum()
    }

    /// The sides `√(w·h)` of every shape, in pixels (the pyramid's scales follow them).
    pub fn sides(&self) -> Vec<f64> {
        let shapes = self.shapes.iter().flatten();
        shapes
            .map(|&(w, h)| (f64::from(w) * f64::from(h)).sqrt())
            .collect()
    }

    /// `n` blocks drawn uniformly (with replacement) from the grid of a `w×h` scene, without
    /// their classes: the background and the mined blocks of a grid detector's training.
    pub fn sample(&self, w: u32, h: u32, n: usize, rng: &mut impl Rng) -> Vec<BlockBox> {
        let all = self.blocks(w, h);
        if all.is_empty() {
            return vec![];
        }
        (0..n)
            .map(|_| all[rng.random_range(0..all.len())].0)
            .collect()
    }
}

/// The left edges of a block of side `side` along a scene side `length`: `⌈(length −
/// side)/step⌉ + 1` of them, `step = max(1, stride·side)`, evenly from 0 to `length − side`.
fn positions(length: u32, side: u32, stride: f64) -> Vec<u32> {
    let room = length.saturating_sub(side);
    let step = (stride * f64::from(side)).max(1.0);
    let n = (f64::from(room) / step).ceil() as u32 + 1;
    if n == 1 {
        return vec![0];
    }
    (0..n)
        .map(|i| (f64::from(i) * f64::from(room) / f64::from(n - 1)).round() as u32)
        .collect()
}

/// The `n` quantiles of `values` at `(k + ½)/n` (empty for no values).
fn quantiles(values: &mut [f64], n: usize) -> Vec<f64> {
    if values.is_empty() {
        return vec![];
    }
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((q * values.len() as f64) as usize).min(values.len() - 1)];
    (0..n).map(|k| at((k as f64 + 0.5) / n as f64)).collect()
}

/// A class' block shapes from its training boxes `(w, h)` (see the [module docs](self)):
/// `sizes × aspects` of them, size-major (empty without boxes).
pub fn class_shapes(boxes: &[(f64, f64)], sizes: usize, aspects: usize) -> Vec<(u32, u32)> {
    let ok = boxes.iter().filter(|(w, h)| *w > 0.0 && *h > 0.0);
    let mut side: Vec<f64> = ok.clone().map(|(w, h)| (w * h).sqrt()).collect();
    let mut aspect: Vec<f64> = ok.map(|(w, h)| w / h).collect();
    let (side, aspect) = (quantiles(&mut side, sizes), quantiles(&mut aspect, aspects));
    let mut out = vec![];
    for s in &side {
        for a in &aspect {
            let w = (s * a.sqrt()).round().max(1.0) as u32;
            let h = (s / a.sqrt()).round().max(1.0) as u32;
            if !out.contains(&(w, h)) {
                out.push((w, h));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn positions_span_the_side_at_most_a_stride_apart() {
        // 640 px, block 40, stride 0.25: step 10, ⌈600/10⌉ + 1 = 61 edges 0, 10, …, 600.
        let p = positions(640, 40, 0.25);
        assert_eq!((p.len(), p[0], p[1], p[60]), (61, 0, 10, 600));
        // 100 px, block 30, stride 0.5: step 15, ⌈70/15⌉ + 1 = 6 edges, 70/5 = 14 apart.
        assert_eq!(positions(100, 30, 0.5), vec![0, 14, 28, 42, 56, 70]);
        // A block as long as the side (or longer): one edge.
        assert_eq!(positions(50, 50, 0.25), vec![0]);
        assert_eq!(positions(50, 80, 0.25), vec![0]);
    }

    #[test]
    fn blocks_are_scored_for_the_class_of_their_shape() {
        let g = GridSearch {
            shapes: vec![vec![(40, 20)], vec![], vec![(100, 100), (120, 90)]],
            stride: 0.5,
        };
        g.validate().unwrap();
        let b = g.blocks(200, 100);
        // (40, 20): ⌈160/20⌉ + 1 = 9 columns, ⌈80/10⌉ + 1 = 9 rows; (100, 100): 3 × 1;
        // (120, 90): ⌈80/60⌉ + 1 = 3 columns, ⌈10/45⌉ + 1 = 2 rows.
        assert_eq!(b.len(), 81 + 3 + 6);
        assert_eq!(g.count(200, 100), b.len());
        assert!(b[..81]
            .iter()
            .all(|(bb, c)| *c == 0 && (bb.w, bb.h) == (40, 20)));
        assert!(b[81..].iter().all(|(_, c)| *c == 2));
        assert!(b
            .iter()
            .all(|(bb, _)| bb.x + bb.w <= 200 && bb.y + bb.h <= 100));
        assert_eq!(g.sides().len(), 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let s = g.sample(200, 100, 5, &mut rng);
        assert!(s.len() == 5 && s.iter().all(|x| b.iter().any(|(y, _)| y == x)));
        for bad in [0.0, 1.5, f64::NAN] {
            assert!(GridSearch {
                stride: bad,
                ..g.clone()
            }
            .validate()
            .is_err());
        }
        let none = GridSearch {
            shapes: vec![vec![]],
            stride: 0.5,
        };
        assert!(none.validate().is_err());
    }

    #[test]
    fn class_shapes_are_the_quantiles_of_size_and_aspect() {
        // Sizes √(w·h): 10, 20, 28.28, 42.43; aspects w/h: 1, 1, 2, 2.
        let boxes = [(10.0, 10.0), (20.0, 20.0), (40.0, 20.0), (60.0, 30.0)];
        // One of each: q = ½ → index ⌊0.5·4⌋ = 2: size 28.28, aspect 2 → w = 28.28·√2 = 40,
        // h = 28.28/√2 = 20.
        assert_eq!(class_shapes(&boxes, 1, 1), vec![(40, 20)]);
        // Two of each: q = ¼, ¾ → indices 1, 3: sizes 20, 42.43 and aspects 1, 2.
        assert_eq!(
            class_shapes(&boxes, 2, 2),
            vec![(20, 20), (28, 14), (42, 42), (60, 30)]
        );
        assert!(class_shapes(&[], 2, 2).is_empty());
        assert!(class_shapes(&[(0.0, 5.0)], 2, 2).is_empty());
    }
}
