//! The nine geometric shapes of the thesis' proof of concept (section 4.1, Figure 5):
//! hourglass, vertical slabs, triangle, trapezoid, pentagon, horizontal slabs, square, circle
//! and star, in that order (class indices 0..9).
//!
//! Each shape is defined once, in a unit frame (centre 0, half side 1, y pointing down), as a
//! union of filled primitives (polygons, rectangles, discs). Rendering is our own scan
//! conversion: every pixel of the target rectangle is mapped back through the sample's
//! [`Transform`] to the unit frame and painted white if its centre falls inside a primitive.
//! This makes rotation and scaling exact for every shape and confines the drawing to the
//! rectangle by construction (which the patterns of Figure 6 rely on).

use crate::canvas::{Canvas, Rect};
use crate::jitter::Transform;
use std::f64::consts::PI;

/// One of the nine shapes; the discriminant is the class index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Shape {
    Hourglass = 0,
    VerticalSlabs = 1,
    Triangle = 2,
    Trapezoid = 3,
    Pentagon = 4,
    HorizontalSlabs = 5,
    Square = 6,
    Circle = 7,
    Star = 8,
}

/// A filled region of the unit frame.
#[derive(Debug, Clone)]
enum Primitive {
    /// A simple polygon (convex or not), vertices in order; filled by the even-odd rule.
    Polygon(Vec<(f64, f64)>),
    /// The rectangle `[x0, x1] × [y0, y1]`.
    Rect(f64, f64, f64, f64),
    /// The disc of this radius centred at the origin.
    Disc(f64),
}

impl Shape {
    /// The nine shapes in class order (Figure 5, left to right).
    pub const ALL: [Shape; 9] = [
        Shape::Hourglass,
        Shape::VerticalSlabs,
        Shape::Triangle,
        Shape::Trapezoid,
        Shape::Pentagon,
        Shape::HorizontalSlabs,
        Shape::Square,
        Shape::Circle,
        Shape::Star,
    ];

    /// The class index (0..9).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The shape of class `index`, if `index < 9`.
    pub fn from_index(index: usize) -> Option<Shape> {
        Shape::ALL.get(index).copied()
    }

    /// The snake_case name, used for folder names.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Hourglass => "hourglass",
            Shape::VerticalSlabs => "vertical_slabs",
            Shape::Triangle => "triangle",
            Shape::Trapezoid => "trapezoid",
            Shape::Pentagon => "pentagon",
            Shape::HorizontalSlabs => "horizontal_slabs",
            Shape::Square => "square",
            Shape::Circle => "circle",
            Shape::Star => "star",
        }
    }

    /// The geometry in the unit frame. Extents stay within about ±0.9 so that the ±10 % scale
    /// jitter rarely reaches the box edge.
    fn primitives(self) -> Vec<Primitive> {
        use Primitive::{Disc, Polygon, Rect};
        match self {
            // Two triangles whose tips overlap slightly, so that the waist survives
            // rasterisation in a 16-px box.
            Shape::Hourglass => vec![
                Polygon(vec![(-0.8, -0.85), (0.8, -0.85), (0.0, 0.1)]),
                Polygon(vec![(-0.8, 0.85), (0.8, 0.85), (0.0, -0.1)]),
            ],
            // Three bars 0.4 wide with gaps of 0.25: at 16 px that is about 3 px of bar and
            // 2 px of gap, still three separate bars.
            Shape::VerticalSlabs => slabs(false),
            Shape::HorizontalSlabs => slabs(true),
            Shape::Triangle => vec![Polygon(vec![(0.0, -0.85), (0.9, 0.75), (-0.9, 0.75)])],
            Shape::Trapezoid => vec![Polygon(vec![
                (-0.45, -0.6),
                (0.45, -0.6),
                (0.9, 0.6),
                (-0.9, 0.6),
            ])],
            Shape::Pentagon => vec![Polygon(regular_polygon(5, 0.9))],
            Shape::Square => vec![Rect(-0.7, -0.7, 0.7, 0.7)],
            Shape::Circle => vec![Disc(0.85)],
            // Inner radius 0.4 of the outer: thick enough arms to survive at 16 px.
            Shape::Star => vec![Polygon(star(5, 0.95, 0.4))],
        }
    }

    /// Whether the point `(x, y)` of the unit frame is inside the shape.
    pub fn contains(self, x: f64, y: f64) -> bool {
        self.primitives().iter().any(|p| p.contains(x, y))
    }

    /// Paints the shape white (1.0), transformed by `t`, into `rect` of `canvas`; pixels of
    /// `rect` outside the shape and everything outside `rect` are left untouched.
    ///
    /// The unit frame is mapped onto the largest centred square of `rect`.
    pub fn render(self, canvas: &mut Canvas, rect: Rect, t: &Transform) {
        let prims = self.primitives();
        let half = f64::from(rect.w.min(rect.h)) / 2.0;
        let cx = f64::from(rect.x) + f64::from(rect.w) / 2.0;
        let cy = f64::from(rect.y) + f64::from(rect.h) / 2.0;
        let clip = rect_intersection(rect, canvas.bounds());
        for py in clip.y..clip.y + clip.h {
            for px in clip.x..clip.x + clip.w {
                // Sample at the pixel centre.
                let bx = (f64::from(px) + 0.5 - cx) / half;
                let by = (f64::from(py) + 0.5 - cy) / half;
                let (ux, uy) = t.inverse_apply(bx, by);
                if prims.iter().any(|p| p.contains(ux, uy)) {
                    canvas.set(px, py, 1.0);
                }
            }
        }
    }

    /// The clean `size × size` drawing of this shape (Figure 5 without noise).
    pub fn clean(self, size: u32) -> Canvas {
        let mut c = Canvas::black(size, size);
        let all = c.bounds();
        self.render(&mut c, all, &Transform::IDENTITY);
        c
    }
}

/// Three bars of width 0.4 separated by 0.25, 1.7 long; horizontal if `horizontal`.
fn slabs(horizontal: bool) -> Vec<Primitive> {
    [(-0.85, -0.45), (-0.2, 0.2), (0.45, 0.85)]
        .into_iter()
        .map(|(a, b)| {
            if horizontal {
                Primitive::Rect(-0.85, a, 0.85, b)
            } else {
                Primitive::Rect(a, -0.85, b, 0.85)
            }
        })
        .collect()
}

/// The `k` vertices at radii `radius(i)`, evenly spaced in angle, the first straight up.
/// The ring is then moved down so that its bounding box is vertically centred (an odd
/// polygon with a vertex up reaches higher above its centre than below it).
fn ring(k: usize, radius: impl Fn(usize) -> f64) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = (0..k)
        .map(|i| {
            // y points down, so "up" is angle -π/2.
            let a = -PI / 2.0 + 2.0 * PI * i as f64 / k as f64;
            (radius(i) * a.cos(), radius(i) * a.sin())
        })
        .collect();
    let top = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let bottom = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let dy = -(top + bottom) / 2.0;
    pts.into_iter().map(|(x, y)| (x, y + dy)).collect()
}

/// A regular `n`-gon of circumradius `r`, one vertex up.
fn regular_polygon(n: usize, r: f64) -> Vec<(f64, f64)> {
    ring(n, |_| r)
}

/// An `n`-pointed star: `2n` vertices alternating between `outer` and `inner` radii.
fn star(n: usize, outer: f64, inner: f64) -> Vec<(f64, f64)> {
    ring(2 * n, |i| if i % 2 == 0 { outer } else { inner })
}

/// The overlap of two rectangles (empty, at `a`'s corner, if they do not overlap).
fn rect_intersection(a: Rect, b: Rect) -> Rect {
    let x0 = a.x.max(b.x);
    let y0 = a.y.max(b.y);
    let x1 = (a.x + a.w).min(b.x + b.w).max(x0);
    let y1 = (a.y + a.h).min(b.y + b.h).max(y0);
    Rect::new(x0, y0, x1 - x0, y1 - y0)
}

impl Primitive {
    fn contains(&self, x: f64, y: f64) -> bool {
        match self {
            Primitive::Polygon(v) => polygon_contains(v, x, y),
            Primitive::Rect(x0, y0, x1, y1) => x >= *x0 && x <= *x1 && y >= *y0 && y <= *y1,
            Primitive::Disc(r) => x * x + y * y <= r * r,
        }
    }
}

/// Even-odd crossing test: count the edges crossed by a ray to +x.
fn polygon_contains(v: &[(f64, f64)], x: f64, y: f64) -> bool {
    let mut inside = false;
    let mut j = v.len() - 1;
    for i in 0..v.len() {
        let (xi, yi) = v[i];
        let (xj, yj) = v[j];
        if (yi > y) != (yj > y) && x < xi + (y - yi) * (xj - xi) / (yj - yi) {
            inside = !inside;
        }
        j = i;
    }
    inside
}
