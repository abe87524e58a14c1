//! Vector drawing for the office objects (thesis section 4.2, Figure 12) and the scene
//! backgrounds: filled or outlined parts (rectangles, polygons, thick segments, ellipses),
//! each evaluated as a signed distance and painted with one pixel of anti-aliasing.
//!
//! A drawing is a list of [`Part`]s in its own frame (any units, y pointing down). A
//! [`Placement`] maps that frame into a pixel [`Rect`] through an affine pose (mirror, shear,
//! rotation, squeeze), scaled so that the posed bounding box fits the rectangle: the drawing
//! therefore never leaves its rectangle, whatever the pose. Painting blends each part's
//! tone over what is already on the canvas, so parts later in the list cover earlier ones.

use crate::canvas::{Canvas, Rect};

/// A region of the drawing frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// The rectangle `[x0, x1] × [y0, y1]`.
    Rect(f64, f64, f64, f64),
    /// A simple polygon, vertices in order (filled by the even-odd rule).
    Poly(Vec<(f64, f64)>),
    /// The segment from `a` to `b`, `width` thick, with round caps.
    Seg((f64, f64), (f64, f64), f64),
    /// The ellipse centred at `(cx, cy)` with radii `(rx, ry)`.
    Ellipse(f64, f64, f64, f64),
}

impl Part {
    /// Signed distance (negative inside) from `(x, y)`; exact for rectangles, segments and
    /// polygons, a first-order approximation for ellipses (good enough for one pixel of
    /// anti-aliasing).
    pub fn sdf(&self, x: f64, y: f64) -> f64 {
        match self {
            Part::Rect(x0, y0, x1, y1) => rect_sdf(x, y, *x0, *y0, *x1, *y1),
            Part::Poly(v) => poly_sdf(v, x, y),
            Part::Seg(a, b, w) => seg_dist(x, y, *a, *b) - w / 2.0,
            Part::Ellipse(cx, cy, rx, ry) => {
                let k = (((x - cx) / rx).powi(2) + ((y - cy) / ry).powi(2)).sqrt();
                (k - 1.0) * rx.min(*ry)
            }
        }
    }

    /// Points whose convex hull contains the part (for bounding boxes).
    pub fn hull_points(&self) -> Vec<(f64, f64)> {
        match self {
            Part::Rect(x0, y0, x1, y1) => vec![(*x0, *y0), (*x1, *y0), (*x1, *y1), (*x0, *y1)],
            Part::Poly(v) => v.clone(),
            Part::Seg(a, b, w) => {
                let r = w / 2.0;
                let mut pts = Vec::with_capacity(8);
                for p in [a, b] {
                    pts.extend([(p.0 - r, p.1 - r), (p.0 + r, p.1 - r)]);
                    pts.extend([(p.0 - r, p.1 + r), (p.0 + r, p.1 + r)]);
                }
                pts
            }
            Part::Ellipse(cx, cy, rx, ry) => vec![
                (cx - rx, cy - ry),
                (cx + rx, cy - ry),
                (cx + rx, cy + ry),
                (cx - rx, cy + ry),
            ],
        }
    }

    /// The axis-aligned bounding box `(x0, y0, x1, y1)` in the drawing frame.
    fn bbox(&self) -> (f64, f64, f64, f64) {
        bbox_of(self.hull_points().into_iter())
    }
}

/// Which tone a part is painted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tone {
    /// The object's main tone.
    Body,
    /// The accent tone (screens, handles, slots, basins, seams).
    Detail,
}

/// A part with its tone; `thin` parts (legs, seams, rails) are always filled, even when the
/// drawing is outlined, because they are lines already.
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    pub part: Part,
    pub tone: Tone,
    pub thin: bool,
}

impl Stroke {
    /// A solid body part.
    pub fn body(part: Part) -> Self {
        Stroke {
            part,
            tone: Tone::Body,
            thin: false,
        }
    }

    /// A thin body part (always filled).
    pub fn line(part: Part) -> Self {
        Stroke {
            part,
            tone: Tone::Body,
            thin: true,
        }
    }

    /// A detail part (always filled: accents are small).
    pub fn detail(part: Part) -> Self {
        Stroke {
            part,
            tone: Tone::Detail,
            thin: true,
        }
    }
}

/// How a drawing looks: tones in [0, 1] and filled or outlined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Style {
    pub body: f32,
    pub detail: f32,
    /// `Some(width)`: non-thin parts are drawn as outlines this many pixels wide.
    pub outline_px: Option<f64>,
    /// Opacity of the whole drawing (1 = opaque; clutter uses less).
    pub alpha: f32,
}

/// The pose of a drawing: applied to the frame before it is fitted into the rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Mirror left-right.
    pub mirror: bool,
    /// Horizontal shear: `x += shear * y` (a cheap stand-in for a slanted viewpoint).
    pub shear: f64,
    /// Rotation in radians.
    pub rotation: f64,
    /// Horizontal squeeze (< 1) or stretch (> 1), as from a viewpoint off the front.
    pub squeeze: f64,
    /// Fraction of the rectangle that the posed drawing's larger side fills (0..1].
    pub fill: f64,
    /// Where the drawing sits in the slack left by `fill`: 0 = left/top, 1 = right/bottom.
    pub at: (f64, f64),
}

impl Pose {
    /// Upright, unmirrored, centred, filling 90 % of the rectangle.
    pub const FRONT: Pose = Pose {
        mirror: false,
        shear: 0.0,
        rotation: 0.0,
        squeeze: 1.0,
        fill: 0.9,
        at: (0.5, 0.5),
    };

    /// The 2 × 2 linear part: squeeze, mirror, shear, then rotate.
    fn linear(&self) -> [f64; 4] {
        let sx = if self.mirror {
            -self.squeeze
        } else {
            self.squeeze
        };
        let (s, c) = self.rotation.sin_cos();
        // M = R · [[1, shear], [0, 1]] · diag(sx, 1)
        let (a, b, cc, d) = (sx, self.shear, 0.0, 1.0);
        [c * a - s * cc, c * b - s * d, s * a + c * cc, s * b + c * d]
    }
}

/// A drawing's frame mapped into a pixel rectangle: `pixel = scale · L · p + offset`.
#[derive(Debug, Clone, Copy)]
pub struct Placement {
    lin: [f64; 4],
    inv: [f64; 4],
    scale: f64,
    offset: (f64, f64),
}

impl Placement {
    /// Fits `strokes` posed by `pose` into `rect`, keeping one pixel clear at each edge (for
    /// the anti-aliased fringe).
    pub fn fit(strokes: &[Stroke], pose: &Pose, rect: Rect) -> Placement {
        let lin = pose.linear();
        let posed = strokes
            .iter()
            .flat_map(|s| s.part.hull_points())
            .map(|p| apply(&lin, p));
        let (x0, y0, x1, y1) = bbox_of(posed);
        let (bw, bh) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        let (rw, rh) = (f64::from(rect.w) - 2.0, f64::from(rect.h) - 2.0);
        let scale = pose.fill.clamp(0.05, 1.0) * (rw / bw).min(rh / bh);
        let slack = ((rw - scale * bw).max(0.0), (rh - scale * bh).max(0.0));
        let offset = (
            f64::from(rect.x) + 1.0 + slack.0 * pose.at.0.clamp(0.0, 1.0) - scale * x0,
            f64::from(rect.y) + 1.0 + slack.1 * pose.at.1.clamp(0.0, 1.0) - scale * y0,
        );
        let det = lin[0] * lin[3] - lin[1] * lin[2];
        let inv = [lin[3] / det, -lin[1] / det, -lin[2] / det, lin[0] / det];
        Placement {
            lin,
            inv,
            scale,
            offset,
        }
    }

    /// Frame units are pixels (for clutter drawn straight onto a canvas).
    pub fn identity() -> Placement {
        Placement {
            lin: [1.0, 0.0, 0.0, 1.0],
            inv: [1.0, 0.0, 0.0, 1.0],
            scale: 1.0,
            offset: (0.0, 0.0),
        }
    }

    /// The pixel position of frame point `p`.
    pub fn pixel_at(&self, p: (f64, f64)) -> (f64, f64) {
        let (x, y) = apply(&self.lin, p);
        (
            self.scale * x + self.offset.0,
            self.scale * y + self.offset.1,
        )
    }

    /// The frame point at pixel position `(px, py)`.
    fn frame_at(&self, px: f64, py: f64) -> (f64, f64) {
        let x = (px - self.offset.0) / self.scale;
        let y = (py - self.offset.1) / self.scale;
        apply(&self.inv, (x, y))
    }

    /// The size of one pixel in frame units (for anti-aliasing and outline widths).
    fn pixel_in_frame(&self) -> f64 {
        // The geometric mean of the inverse's singular values = sqrt(|det|).
        let det = self.inv[0] * self.inv[3] - self.inv[1] * self.inv[2];
        det.abs().sqrt() / self.scale
    }
}

/// Paints `strokes` placed by `place` onto `canvas`, touching only pixels inside `clip`.
pub fn paint(canvas: &mut Canvas, clip: Rect, strokes: &[Stroke], place: &Placement, st: &Style) {
    let clip = intersect(clip, canvas.bounds());
    let pix = place.pixel_in_frame();
    for s in strokes {
        let bounds = pixel_bounds(&s.part, place, clip);
        let tone = match s.tone {
            Tone::Body => st.body,
            Tone::Detail => st.detail,
        };
        let ring = st.outline_px.filter(|_| !s.thin).map(|w| w * pix);
        for py in bounds.y..bounds.y + bounds.h {
            for px in bounds.x..bounds.x + bounds.w {
                let (x, y) = place.frame_at(f64::from(px) + 0.5, f64::from(py) + 0.5);
                let mut d = s.part.sdf(x, y);
                if let Some(w) = ring {
                    // The band of width `w` just inside the edge.
                    d = (d + w / 2.0).abs() - w / 2.0;
                }
                let cover = (0.5 - d / pix).clamp(0.0, 1.0) as f32 * st.alpha;
                if cover > 0.0 {
                    let v = canvas.get(px, py);
                    canvas.set(px, py, v + (tone - v) * cover);
                }
            }
        }
    }
}

/// The pixels of `clip` that `part` (placed) can touch, with a one-pixel fringe.
fn pixel_bounds(part: &Part, place: &Placement, clip: Rect) -> Rect {
    let (x0, y0, x1, y1) = part.bbox();
    let corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].map(|p| place.pixel_at(p));
    let (a, b, c, d) = bbox_of(corners.into_iter());
    let lo = |v: f64, min: u32| (v - 1.0).floor().max(f64::from(min)) as u32;
    let hi = |v: f64, max: u32| ((v + 2.0).ceil().max(0.0) as u32).min(max);
    let (cx1, cy1) = (clip.x + clip.w, clip.y + clip.h);
    let (px0, py0) = (lo(a, clip.x).min(cx1), lo(b, clip.y).min(cy1));
    let (px1, py1) = (hi(c, cx1).max(px0), hi(d, cy1).max(py0));
    Rect::new(px0, py0, px1 - px0, py1 - py0)
}

/// The overlap of two rectangles (empty, at `a`'s corner, if they do not overlap).
pub fn intersect(a: Rect, b: Rect) -> Rect {
    let x0 = a.x.max(b.x);
    let y0 = a.y.max(b.y);
    let x1 = (a.x + a.w).min(b.x + b.w).max(x0);
    let y1 = (a.y + a.h).min(b.y + b.h).max(y0);
    Rect::new(x0, y0, x1 - x0, y1 - y0)
}

fn apply(m: &[f64; 4], (x, y): (f64, f64)) -> (f64, f64) {
    (m[0] * x + m[1] * y, m[2] * x + m[3] * y)
}

fn bbox_of(pts: impl Iterator<Item = (f64, f64)>) -> (f64, f64, f64, f64) {
    pts.fold(
        (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), (x, y)| (a.min(x), b.min(y), c.max(x), d.max(y)),
    )
}

fn rect_sdf(x: f64, y: f64, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hx, hy) = ((x1 - x0).abs() / 2.0, (y1 - y0).abs() / 2.0);
    let (dx, dy) = ((x - cx).abs() - hx, (y - cy).abs() - hy);
    let outside = (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt();
    outside + dx.max(dy).min(0.0)
}

fn seg_dist(x: f64, y: f64, a: (f64, f64), b: (f64, f64)) -> f64 {
    let (vx, vy) = (b.0 - a.0, b.1 - a.1);
    let len2 = vx * vx + vy * vy;
    let t = if len2 > 0.0 {
        (((x - a.0) * vx + (y - a.1) * vy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((x - a.0 - t * vx).powi(2) + (y - a.1 - t * vy).powi(2)).sqrt()
}

fn poly_sdf(v: &[(f64, f64)], x: f64, y: f64) -> f64 {
    let mut inside = false;
    let mut dist = f64::INFINITY;
    let mut j = v.len() - 1;
    for i in 0..v.len() {
        let ((xi, yi), (xj, yj)) = (v[i], v[j]);
        dist = dist.min(seg_dist(x, y, v[i], v[j]));
        if (yi > y) != (yj > y) && x < xi + (y - yi) * (xj - xi) / (yj - yi) {
            inside = !inside;
        }
        j = i;
    }
    if inside {
        -dist
    } else {
        dist
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdf_signs() {
        let r = Part::Rect(0.0, 0.0, 2.0, 1.0);
        assert!(r.sdf(1.0, 0.5) < 0.0 && r.sdf(3.0, 0.5) > 0.0);
        assert!((r.sdf(3.0, 0.5) - 1.0).abs() < 1e-12);
        let p = Part::Poly(vec![(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]);
        assert!((p.sdf(1.0, 0.5) - r.sdf(1.0, 0.5)).abs() < 1e-12);
        let s = Part::Seg((0.0, 0.0), (1.0, 0.0), 0.2);
        assert!((s.sdf(0.5, 0.5) - 0.4).abs() < 1e-12);
    }

    #[test]
    fn fitted_drawing_stays_in_its_rect() {
        let strokes = [Stroke::body(Part::Rect(-5.0, -3.0, 9.0, 40.0))];
        let pose = Pose {
            mirror: true,
            shear: 0.3,
            rotation: 0.1,
            squeeze: 0.8,
            fill: 1.0,
            at: (1.0, 0.0),
        };
        let rect = Rect::new(10, 5, 30, 30);
        let place = Placement::fit(&strokes, &pose, rect);
        let mut c = Canvas::black(60, 50);
        let style = Style {
            body: 1.0,
            detail: 0.5,
            outline_px: None,
            alpha: 1.0,
        };
        let all = c.bounds();
        paint(&mut c, all, &strokes, &place, &style);
        for y in 0..c.height {
            for x in 0..c.width {
                if c.get(x, y) > 0.0 {
                    assert!(rect.contains(x, y), "pixel ({x}, {y}) outside {rect:?}");
                }
            }
        }
    }
}
