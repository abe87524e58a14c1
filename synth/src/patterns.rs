//! The nine patterns of the thesis' proof of concept (section 4.1, Figure 6): the canvas is
//! seen as a 3 × 3 grid of boxes, numbered row-major from the top left (box 0 .. box 8), and
//! pattern `k` is shape `k` of Figure 5 drawn inside box `k`, the rest of the canvas black.
//!
//! Pattern `k` and shape `k` share the class index `k`: the proof of concept associates them.
//! The shape is drawn with the same renderer as the shapes ([`Shape::render`]), which never
//! paints outside its rectangle, so a pattern's white pixels always lie in its box (before
//! noise).

use crate::canvas::{Canvas, Rect};
use crate::jitter::Transform;
use crate::shapes::Shape;

/// Box `k` (0..9, row-major) of a `size × size` canvas. Box edges are at
/// `floor(i * size / 3)`, so the nine boxes tile the canvas exactly (for 50 px the sides are
/// 16, 17 and 17).
///
/// # Panics
/// If `k >= 9`.
pub fn grid_box(size: u32, k: usize) -> Rect {
    assert!(k < 9, "box index {k} out of 0..9");
    let edge = |i: u32| i * size / 3;
    let (row, col) = ((k / 3) as u32, (k % 3) as u32);
    Rect::new(
        edge(col),
        edge(row),
        edge(col + 1) - edge(col),
        edge(row + 1) - edge(row),
    )
}

/// Draws pattern `k` (shape `k` in box `k`, transformed by `t`) on a black canvas.
///
/// # Panics
/// If `k >= 9`.
pub fn render_pattern(size: u32, k: usize, t: &Transform) -> Canvas {
    let shape = Shape::from_index(k).expect("pattern index out of 0..9");
    let mut c = Canvas::black(size, size);
    shape.render(&mut c, grid_box(size, k), t);
    c
}

/// The clean pattern `k` (Figure 6 without noise).
pub fn clean_pattern(size: u32, k: usize) -> Canvas {
    render_pattern(size, k, &Transform::IDENTITY)
}
