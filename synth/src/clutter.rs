//! Cluttered backgrounds: the stand-in for the busy surroundings of the thesis' Google
//! images (section 4.2, Figure 12) and for the room of the localizer's scenes (Figure 14).
//!
//! - [`paint_clutter`]: a linear gradient plus faint rectangles (filled or outlined) and
//!   lines, all scaled by a strength in [0, 1] (0 leaves the canvas untouched and draws no
//!   random numbers);
//! - [`paint_room`]: a wall and a floor at different grey levels, a few wall fixtures
//!   (windows, doors, pictures, shelves), floor lines receding to a vanishing point, then
//!   [`paint_clutter`] on top.

use crate::canvas::{Canvas, Rect};
use crate::sketch::{paint, Part, Placement, Stroke, Style};
use rand::Rng;

/// Adds clutter of `strength` (0..1) to `rect` of `canvas`.
pub fn paint_clutter(canvas: &mut Canvas, rect: Rect, strength: f64, rng: &mut impl Rng) {
    if strength <= 0.0 {
        return;
    }
    add_gradient(canvas, rect, 0.3 * strength, rng);
    // Up to 8 items at full strength: enough to break up the background of a 50-px image
    // without hiding the object (each is faint: at most 40 % opacity).
    let items = (8.0 * strength).round() as usize;
    for _ in 0..items {
        let part = random_part(rect, rng);
        let style = Style {
            body: rng.random(),
            detail: 0.0,
            outline_px: rng.random_bool(0.5).then(|| rng.random_range(1.0..2.5)),
            alpha: (strength * rng.random_range(0.15..0.4)) as f32,
        };
        paint(
            canvas,
            rect,
            &[Stroke::body(part)],
            &Placement::identity(),
            &style,
        );
    }
}

/// A room: wall above a horizon, floor below, fixtures, receding floor lines, then clutter.
pub fn paint_room(canvas: &mut Canvas, clutter: f64, rng: &mut impl Rng) {
    let all = canvas.bounds();
    let (w, h) = (f64::from(all.w), f64::from(all.h));
    let wall: f32 = rng.random_range(0.3..0.75);
    let floor = (wall + rng.random_range(0.1..0.3) * if rng.random() { 1.0 } else { -1.0 })
        .clamp(0.05, 0.95);
    let horizon = h * rng.random_range(0.55..0.8);
    fill(canvas, all, wall);
    let floor_rect = Rect::new(0, horizon as u32, all.w, all.h - horizon as u32);
    fill(canvas, floor_rect, floor);
    let fixtures = rng.random_range(2..=5);
    for _ in 0..fixtures {
        paint_fixture(canvas, w, horizon, wall, clutter, rng);
    }
    let vanish = (w * rng.random_range(0.2..0.8), horizon - h * 0.3);
    for _ in 0..rng.random_range(2..=5) {
        let x = rng.random_range(-0.5 * w..1.5 * w);
        let t = (horizon - vanish.1) / (h - vanish.1);
        let start = (vanish.0 + (x - vanish.0) * t, horizon);
        let line = Part::Seg(start, (x, h), rng.random_range(1.0..2.0));
        let style = plain(floor + 0.15 * sign(rng), 0.5 + 0.4 * clutter as f32);
        paint(
            canvas,
            all,
            &[Stroke::body(line)],
            &Placement::identity(),
            &style,
        );
    }
    paint_clutter(canvas, all, clutter, rng);
}

/// A window, door, picture or shelf on the wall: a rectangle above the horizon, filled or
/// framed, lighter or darker than the wall.
fn paint_fixture(
    c: &mut Canvas,
    w: f64,
    horizon: f64,
    wall: f32,
    clutter: f64,
    rng: &mut impl Rng,
) {
    let (fw, fh) = (
        w * rng.random_range(0.05..0.3),
        horizon * rng.random_range(0.1..0.6),
    );
    let x = rng.random_range(0.0..(w - fw).max(1.0));
    let y = rng.random_range(0.0..(horizon - fh).max(1.0));
    let tone = (wall + rng.random_range(0.1..0.35) * sign(rng)).clamp(0.0, 1.0);
    let mut style = plain(tone, (0.5 + 0.5 * clutter) as f32);
    style.outline_px = rng.random_bool(0.5).then(|| rng.random_range(1.5..4.0));
    let part = Part::Rect(x, y, x + fw, y + fh);
    let all = c.bounds();
    paint(
        c,
        all,
        &[Stroke::body(part)],
        &Placement::identity(),
        &style,
    );
}

/// A random rectangle or line segment roughly inside `rect` (pixel coordinates).
fn random_part(rect: Rect, rng: &mut impl Rng) -> Part {
    let (x0, y0) = (f64::from(rect.x), f64::from(rect.y));
    let (w, h) = (f64::from(rect.w), f64::from(rect.h));
    let mut pt = || (x0 + w * rng.random::<f64>(), y0 + h * rng.random::<f64>());
    let (a, b) = (pt(), pt());
    if rng.random_bool(0.5) {
        Part::Rect(a.0.min(b.0), a.1.min(b.1), a.0.max(b.0), a.1.max(b.1))
    } else {
        Part::Seg(a, b, rng.random_range(1.0..2.5))
    }
}

/// Adds a linear ramp of peak-to-peak `amplitude` in a random direction.
fn add_gradient(canvas: &mut Canvas, rect: Rect, amplitude: f64, rng: &mut impl Rng) {
    let angle = rng.random_range(0.0..std::f64::consts::TAU);
    let (dx, dy) = (angle.cos(), angle.sin());
    let scale = amplitude / f64::from(rect.w.max(rect.h)).max(1.0);
    let (cx, cy) = (
        f64::from(rect.x) + f64::from(rect.w) / 2.0,
        f64::from(rect.y) + f64::from(rect.h) / 2.0,
    );
    for py in rect.y..rect.y + rect.h {
        for px in rect.x..rect.x + rect.w {
            let t = (f64::from(px) - cx) * dx + (f64::from(py) - cy) * dy;
            let v = f64::from(canvas.get(px, py)) + t * scale;
            canvas.set(px, py, v.clamp(0.0, 1.0) as f32);
        }
    }
}

/// Sets every pixel of `rect` to `v`.
pub fn fill(canvas: &mut Canvas, rect: Rect, v: f32) {
    let r = crate::sketch::intersect(rect, canvas.bounds());
    for py in r.y..r.y + r.h {
        for px in r.x..r.x + r.w {
            canvas.set(px, py, v);
        }
    }
}

fn plain(tone: f32, alpha: f32) -> Style {
    Style {
        body: tone.clamp(0.0, 1.0),
        detail: 0.0,
        outline_px: None,
        alpha,
    }
}

fn sign(rng: &mut impl Rng) -> f32 {
    if rng.random() {
        1.0
    } else {
        -1.0
    }
}
