//! PNG figures: confusion matrices (like MATLAB's `plotconfusion`), image grids of inputs or
//! learned features (like UFLDL's `display_network`), line charts (loss curves) and
//! histograms.
//!
//! Text is drawn in DejaVu Sans, embedded in the binary ([`text`]: Unicode class names are
//! drawn as written). Text is never cut: margins grow to hold labels, and text that cannot
//! grow the figure is shrunk, then wrapped. Every figure is written through
//! [`crate::io::write_png`] (atomic).

pub mod text;

pub use text::{draw_text, draw_text_up, text_width};

use crate::error::{Error, Result};
use crate::eval::metrics::ConfusionMatrix;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use std::path::Path;
use text::{fit_size, text_height, wrap, Canvas, Fitted};

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
/// The "high" end of the confusion colour map (a MATLAB-like blue).
const BLUE: Rgb<u8> = Rgb([0, 84, 166]);
/// MATLAB's default line colours (`lines` colormap, R2014b+), cycled over series.
const PALETTE: [Rgb<u8>; 7] = [
    Rgb([0, 114, 189]),
    Rgb([217, 83, 25]),
    Rgb([237, 177, 32]),
    Rgb([126, 47, 142]),
    Rgb([119, 172, 48]),
    Rgb([77, 190, 238]),
    Rgb([162, 20, 47]),
];

fn fill(img: &mut RgbImage, x: i32, y: i32, w: u32, h: u32, color: Rgb<u8>) {
    if w > 0 && h > 0 {
        draw_filled_rect_mut(img, Rect::at(x, y).of_size(w, h), color);
    }
}

/// Linear interpolation between two colours, `t` in `[0, 1]`.
fn lerp(a: Rgb<u8>, b: Rgb<u8>, t: f64) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    Rgb(std::array::from_fn(|i| {
        (f64::from(a[i]) + (f64::from(b[i]) - f64::from(a[i])) * t).round() as u8
    }))
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

// ---------------------------------------------------------------------------------------------
// Confusion matrix
// ---------------------------------------------------------------------------------------------

/// Text sizes (line heights, px): titles, labels, and small print (ticks, percentages).
const TITLE: f32 = 20.0;
const LABEL: f32 = 18.0;
const SMALL: f32 = 13.0;
/// The widest the class labels of a confusion matrix may grow before they are shrunk.
const MAX_LABEL_W: u32 = 360;

/// Writes a labelled heat map of `cm` (rows = true class, columns = predicted), like MATLAB's
/// `plotconfusion`: each cell shows its count and its share of the row, coloured white → blue
/// by that share; an extra column gives each class' sensitivity (recall), an extra row each
/// class' precision, and the corner the overall accuracy (also in the title). Rows are
/// labelled `i name` with the whole name (the margin grows to hold it), columns by the index
/// `i`.
pub fn confusion_png(cm: &ConfusionMatrix, title: &str, path: &Path) -> Result<()> {
    write_figure(path, &confusion_canvas(cm, title)?.img)
}

/// The figure of [`confusion_png`], with the boxes of its texts.
pub fn confusion_canvas(cm: &ConfusionMatrix, title: &str) -> Result<Canvas> {
    let k = cm.classes().len();
    if k == 0 {
        return Err(Error::InvalidParameter(
            "confusion matrix without classes".into(),
        ));
    }
    // 80 px cells for up to 8 classes, shrinking to 48 px; text needs ~48 px ("100.0%").
    let cell = (720 / (k as u32 + 1)).clamp(48, 80);
    let labels: Vec<String> = (cm.classes().iter().enumerate())
        .map(|(i, c)| format!("{} {c}", i + 1))
        .collect();
    // One size for every row label: the largest at which each fits MAX_LABEL_W, never cut.
    let label_size = (labels.iter())
        .map(|l| fit_size(l, LABEL, MAX_LABEL_W))
        .fold(LABEL, f32::min);
    let label_w = (labels.iter())
        .map(|l| text_width(l, label_size))
        .chain([text_width("precision", SMALL)])
        .max()
        .unwrap_or(0);
    let (left, top) = (40 + label_w + 12, 96);
    let grid = cell * (k as u32 + 1);
    let title = format!("{title} (accuracy {:.2}%)", 100.0 * cm.accuracy());
    let width = (left + grid + 20)
        .max(text_width(&title, TITLE) + 40)
        .max(400);
    let mut fig = Canvas::new(width, top + grid + 30, WHITE);

    fig.text_centered(width as i32 / 2, 10, &title, TITLE, BLACK);
    let grid_cx = (left + grid / 2) as i32;
    fig.text_centered(grid_cx, 44, "Predicted class", LABEL, BLACK);
    let up_w = text_width("True class", LABEL);
    fig.text_up(
        12,
        (top + grid / 2 + up_w / 2) as i32,
        "True class",
        LABEL,
        BLACK,
    );
    for c in 0..=k {
        let (head, size) = if c < k {
            ((c + 1).to_string(), LABEL)
        } else {
            ("recall".to_string(), SMALL)
        };
        let cx = (left + c as u32 * cell + cell / 2) as i32;
        let size = fit_size(&head, size, cell - 4);
        fig.text_centered(cx, (top - 6 - text_height(size)) as i32, &head, size, BLACK);
    }
    let middle = |r: u32, size: f32| (top + r * cell + cell / 2 - text_height(size) / 2) as i32;
    for (r, label) in labels.iter().enumerate() {
        fig.text(40, middle(r as u32, label_size), label, label_size, BLACK);
    }
    fig.text(40, middle(k as u32, SMALL), "precision", SMALL, BLACK);
    draw_confusion_cells(&mut fig, cm, left, top, cell);
    Ok(fig)
}

fn draw_confusion_cells(fig: &mut Canvas, cm: &ConfusionMatrix, left: u32, top: u32, cell: u32) {
    let k = cm.classes().len();
    let per_class = cm.per_class();
    let at = |r: usize, c: usize| {
        (
            (left + c as u32 * cell) as i32,
            (top + r as u32 * cell) as i32,
        )
    };
    let (big, small) = (
        fit_size("0000", LABEL, cell - 6),
        fit_size("100.0%", SMALL, cell - 6),
    );
    let mid = cell as i32 / 2;
    for (r, row) in cm.counts().iter().enumerate() {
        let row_sum: u64 = row.iter().sum();
        for (c, &n) in row.iter().enumerate() {
            let share = if row_sum == 0 {
                0.0
            } else {
                n as f64 / row_sum as f64
            };
            let bg = lerp(WHITE, BLUE, share);
            let fg = if share > 0.5 { WHITE } else { BLACK };
            let (x, y) = at(r, c);
            fill(&mut fig.img, x, y, cell, cell, bg);
            let count = n.to_string();
            let size = fit_size(&count, big, cell - 6);
            fig.text_centered(
                x + mid,
                y + mid - text_height(size) as i32,
                &count,
                size,
                fg,
            );
            fig.text_centered(x + mid, y + mid + 2, &pct(share), small, fg);
        }
    }
    // Summary cells on a light grey: sensitivity per row, precision per column, accuracy.
    let summary = Rgb([235, 235, 235]);
    let mut summary_cell = |r: usize, c: usize, value: f64| {
        let (x, y) = at(r, c);
        fill(&mut fig.img, x, y, cell, cell, summary);
        let ty = y + mid - text_height(small) as i32 / 2;
        fig.text_centered(x + mid, ty, &pct(value), small, BLACK);
    };
    for (i, m) in per_class.iter().enumerate() {
        summary_cell(i, k, m.sensitivity);
        summary_cell(k, i, m.precision);
    }
    summary_cell(k, k, cm.accuracy());
    for i in 0..=k as u32 + 1 {
        let p = (i * cell) as f32;
        let (l, t, g) = (left as f32, top as f32, (cell * (k as u32 + 1)) as f32);
        let line = Rgb([160, 160, 160]);
        draw_line_segment_mut(&mut fig.img, (l + p, t), (l + p, t + g), line);
        draw_line_segment_mut(&mut fig.img, (l, t + p), (l + g, t + p), line);
    }
}

fn write_figure(path: &Path, img: &RgbImage) -> Result<()> {
    crate::io::write_png(path, img)
}

// ---------------------------------------------------------------------------------------------
// Image grid
// ---------------------------------------------------------------------------------------------

/// The integer magnification that makes a tile's longer side at least ~64 px (50×50 stays 1×,
/// 28×28 MNIST digits 2×, 8×8 UFLDL patches 8×).
fn tile_zoom(tile_h: usize, tile_w: usize) -> u32 {
    (64 / tile_h.max(tile_w).max(1) as u32).max(1)
}

/// Maps tile values to grey levels in `[0, 1]`: min–max per tile (`normalize_each`, a constant
/// tile becomes mid-grey) or clamped as they are (inputs already in `[0, 1]`). NaN stays NaN.
fn tile_levels(tile: &[f32], normalize_each: bool) -> Vec<f32> {
    if !normalize_each {
        return tile
            .iter()
            .map(|v| if v.is_nan() { *v } else { v.clamp(0.0, 1.0) })
            .collect();
    }
    let finite = tile.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    tile.iter()
        .map(|&v| match v {
            v if !v.is_finite() => f32::NAN,
            _ if hi <= lo => 0.5,
            v => (v - lo) / (hi - lo),
        })
        .collect()
}

/// Writes `tiles` (each `tile_h×tile_w`, row-major) as a grid of `cols` columns with 2 px black
/// borders, as UFLDL's `display_network` shows learned features. Small tiles are magnified by
/// an integer factor (longer side ≥ ~64 px); non-finite values are drawn red so they cannot hide.
/// With `labels`, each tile gets its caption below it, whole (see [`grid_labels`]).
///
/// # Errors
/// [`Error::InvalidParameter`] for no tile, a zero size or `cols == 0`; [`Error::Shape`] if a
/// tile or the label list has the wrong length.
pub fn image_grid_png(
    tiles: &[Vec<f32>],
    tile_h: usize,
    tile_w: usize,
    cols: usize,
    normalize_each: bool,
    labels: Option<&[String]>,
    path: &Path,
) -> Result<()> {
    image_grid_png_channels(
        tiles,
        (tile_h, tile_w, 1),
        cols,
        normalize_each,
        labels,
        path,
    )
}

/// [`image_grid_png`] for tiles of `channels` 1 (gray) or 3 (RGB, channels last: each tile
/// `tile_h·tile_w·3` values, normalized over all three channels together, as UFLDL's
/// `displayColorNetwork` shows colour features).
///
/// # Errors
/// Those of [`image_grid_png`]; [`Error::InvalidParameter`] for `channels` other than 1 or 3.
pub fn image_grid_png_channels(
    tiles: &[Vec<f32>],
    (tile_h, tile_w, channels): (usize, usize, usize),
    cols: usize,
    normalize_each: bool,
    labels: Option<&[String]>,
    path: &Path,
) -> Result<()> {
    if tiles.is_empty() || tile_h == 0 || tile_w == 0 || cols == 0 {
        return Err(Error::InvalidParameter(
            "an image grid needs tiles, a positive tile size and at least one column".into(),
        ));
    }
    if channels != 1 && channels != 3 {
        return Err(Error::InvalidParameter(format!(
            "image tiles have 1 or 3 channels, not {channels}"
        )));
    }
    if let Some(i) = tiles
        .iter()
        .position(|t| t.len() != tile_h * tile_w * channels)
    {
        return Err(Error::Shape(format!(
            "tile {i} has {} values, expected {tile_h}x{tile_w}x{channels}",
            tiles[i].len()
        )));
    }
    if labels.is_some_and(|l| l.len() != tiles.len()) {
        return Err(Error::Shape(format!(
            "{} tiles but a different number of labels",
            tiles.len()
        )));
    }
    let zoom = tile_zoom(tile_h, tile_w);
    let (th, tw) = (tile_h as u32 * zoom, tile_w as u32 * zoom);
    let fitted = labels.map(|l| grid_labels(l, tw));
    let label_h = fitted
        .as_ref()
        .map_or(0, |f| f.iter().map(Fitted::height).max().unwrap_or(0) + 4);
    let cols = cols.min(tiles.len()) as u32;
    let rows = (tiles.len() as u32).div_ceil(cols);
    let border = 2;
    let (cell_w, cell_h) = (tw + border, th + label_h + border);
    let mut fig = Canvas::new(border + cols * cell_w, border + rows * cell_h, BLACK);
    for (i, tile) in tiles.iter().enumerate() {
        let (x0, y0) = (
            border + (i as u32 % cols) * cell_w,
            border + (i as u32 / cols) * cell_h,
        );
        let levels = tile_levels(tile, normalize_each);
        draw_tile(&mut fig.img, &levels, (tile_w, channels), x0, y0, zoom);
        if let Some(f) = &fitted {
            let cx = Some((x0 + tw / 2) as i32);
            fig.fitted(&f[i], x0 as i32, cx, (y0 + th + 2) as i32, WHITE);
        }
    }
    write_figure(path, &fig.img)
}

/// The tile captions, whole: one size for all, the largest (at most [`SMALL`]) at which every
/// word fits the tile width, then wrapped at spaces or after `_` (see [`text::wrap`]).
fn grid_labels(labels: &[String], width: u32) -> Vec<Fitted> {
    let size = (labels.iter())
        .map(|l| Fitted::wrapped(l, SMALL, width).size)
        .fold(SMALL, f32::min);
    (labels.iter())
        .map(|l| Fitted {
            size,
            lines: wrap(l, size, width),
        })
        .collect()
}

/// Draws one tile of levels in [0, 1] (NaN for a non-finite value), `channels` per pixel.
fn draw_tile(
    img: &mut RgbImage,
    levels: &[f32],
    (tile_w, channels): (usize, usize),
    x0: u32,
    y0: u32,
    zoom: u32,
) {
    let byte = |v: f32| (v * 255.0).round() as u8;
    for (j, px) in levels.chunks(channels).enumerate() {
        let color = if px.iter().any(|v| v.is_nan()) {
            Rgb([255, 0, 0])
        } else if let [r, g, b] = *px {
            Rgb([byte(r), byte(g), byte(b)])
        } else {
            let g = byte(px[0]);
            Rgb([g, g, g])
        };
        let (tx, ty) = ((j % tile_w) as u32, (j / tile_w) as u32);
        fill(
            img,
            (x0 + tx * zoom) as i32,
            (y0 + ty * zoom) as i32,
            zoom,
            zoom,
            color,
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Axes shared by the line chart and the histogram
// ---------------------------------------------------------------------------------------------

const CHART_W: u32 = 800;
const CHART_H: u32 = 500;
const MARGIN_LEFT: u32 = 90;
const MARGIN_RIGHT: u32 = 24;
const MARGIN_TOP: u32 = 44;
const MARGIN_BOTTOM: u32 = 60;

/// A data rectangle `[x0, x1] × [y0, y1]` mapped onto the plot area (y up). With `log_y`, the
/// y values given to [`Axes::py`] are already `log10`.
struct Axes {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    log_y: bool,
    /// Counts: only whole-number ticks on the y axis.
    integer_y: bool,
}

impl Axes {
    fn plot_w() -> f64 {
        f64::from(CHART_W - MARGIN_LEFT - MARGIN_RIGHT)
    }
    fn plot_h() -> f64 {
        f64::from(CHART_H - MARGIN_TOP - MARGIN_BOTTOM)
    }
    fn px(&self, x: f64) -> f32 {
        (f64::from(MARGIN_LEFT) + (x - self.x0) / (self.x1 - self.x0) * Self::plot_w()) as f32
    }
    fn py(&self, y: f64) -> f32 {
        (f64::from(MARGIN_TOP) + (self.y1 - y) / (self.y1 - self.y0) * Self::plot_h()) as f32
    }

    /// Draws the frame, grid lines, ticks with labels, the title (shrunk, then wrapped, to
    /// fit the width) and the axis labels.
    fn draw(&self, fig: &mut Canvas, title: &str, x_label: &str, y_label: &str) {
        let (l, t) = (MARGIN_LEFT as f32, MARGIN_TOP as f32);
        let (r, b) = (l + Self::plot_w() as f32, t + Self::plot_h() as f32);
        for x in nice_ticks(self.x0, self.x1) {
            let p = self.px(x);
            draw_line_segment_mut(&mut fig.img, (p, t), (p, b), GRID);
            draw_line_segment_mut(&mut fig.img, (p, b), (p, b + 5.0), BLACK);
            fig.text_centered(p as i32, b as i32 + 8, &format_tick(x), SMALL, BLACK);
        }
        for (y, label) in self.y_ticks() {
            let p = self.py(y);
            draw_line_segment_mut(&mut fig.img, (l, p), (r, p), GRID);
            draw_line_segment_mut(&mut fig.img, (l - 5.0, p), (l, p), BLACK);
            let x = l as i32 - 8 - text_width(&label, SMALL) as i32;
            let y = p as i32 - text_height(SMALL) as i32 / 2;
            fig.text(x, y, &label, SMALL, BLACK);
        }
        let frame = Rect::at(l as i32, t as i32).of_size((r - l) as u32 + 1, (b - t) as u32 + 1);
        draw_hollow_rect_mut(&mut fig.img, frame, BLACK);
        let heading = Fitted::new(title, TITLE, CHART_W - 20);
        let top = (MARGIN_TOP.saturating_sub(heading.height()) / 2) as i32;
        fig.fitted(&heading, 0, Some(CHART_W as i32 / 2), top, BLACK);
        let cx = ((l + r) / 2.0) as i32;
        fig.text_centered(cx, CHART_H as i32 - 26, x_label, SMALL, BLACK);
        let y_mid = ((t + b) / 2.0) as i32 + text_width(y_label, SMALL) as i32 / 2;
        fig.text_up(12, y_mid, y_label, SMALL, BLACK);
    }

    /// Tick positions (in axis units) and labels: decades on a log axis when there are at
    /// least two, else "nice" 1–2–5 steps.
    fn y_ticks(&self) -> Vec<(f64, String)> {
        if self.log_y {
            let decades: Vec<f64> = (self.y0.ceil() as i64..=self.y1.floor() as i64)
                .map(|e| e as f64)
                .collect();
            let ticks = if decades.len() >= 2 {
                decades
            } else {
                nice_ticks(self.y0, self.y1)
            };
            return ticks
                .into_iter()
                .map(|e| (e, format_tick(10f64.powf(e))))
                .collect();
        }
        nice_ticks(self.y0, self.y1)
            .into_iter()
            .filter(|y| !self.integer_y || y.fract() == 0.0)
            .map(|y| (y, format_tick(y)))
            .collect()
    }
}

/// About 6 ticks on `[lo, hi]` at multiples of 1, 2 or 5 × 10ᵏ (Heckbert's "nice numbers").
fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if !span.is_finite() || span <= 0.0 {
        return vec![lo];
    }
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A short tick label: plain decimals for ordinary magnitudes, `1e-5` style otherwise.
fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// `[lo, hi]` of the finite values, widened when empty or degenerate.
fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        (0.0, 1.0)
    } else if lo == hi {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

// ---------------------------------------------------------------------------------------------
// Line chart and histogram
// ---------------------------------------------------------------------------------------------

/// Writes a line chart: point `i` of each series is drawn at `x = i` (the iteration or
/// epoch index), one colour per series with a legend. With `log_y`, non-positive values are
/// skipped (the line breaks there); non-finite values always break the line.
pub fn line_chart_png(
    series: &[(String, Vec<f64>)],
    title: &str,
    x_label: &str,
    y_label: &str,
    log_y: bool,
    path: &Path,
) -> Result<()> {
    let to_axis = |v: f64| {
        if log_y {
            if v > 0.0 {
                v.log10()
            } else {
                f64::NAN
            }
        } else {
            v
        }
    };
    let n_max = series.iter().map(|(_, s)| s.len()).max().unwrap_or(0);
    let (y0, y1) = finite_range(
        series
            .iter()
            .flat_map(|(_, s)| s.iter().map(|&v| to_axis(v))),
    );
    let pad = 0.04 * (y1 - y0);
    let axes = Axes {
        x0: 0.0,
        x1: (n_max.max(2) - 1) as f64,
        y0: y0 - pad,
        y1: y1 + pad,
        log_y,
        integer_y: false,
    };
    let mut fig = Canvas::new(CHART_W, CHART_H, WHITE);
    axes.draw(&mut fig, title, x_label, y_label);
    for (k, (_, values)) in series.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let points: Vec<Option<(f32, f32)>> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                Some(to_axis(v))
                    .filter(|y| y.is_finite())
                    .map(|y| (axes.px(i as f64), axes.py(y)))
            })
            .collect();
        draw_polyline(&mut fig.img, &points, color);
    }
    draw_legend(&mut fig, series);
    write_figure(path, &fig.img)
}

/// Writes precision-recall curves, one per series of `(recall, precision)` points, on
/// `[0, 1] × [0, 1]`; each curve joins its points in order, from `(0, p₁)` (a series
/// without points draws nothing but its legend entry).
pub fn pr_curve_png(series: &[(String, Vec<(f64, f64)>)], title: &str, path: &Path) -> Result<()> {
    let axes = Axes {
        x0: 0.0,
        x1: 1.0,
        y0: 0.0,
        y1: 1.04,
        log_y: false,
        integer_y: false,
    };
    let mut fig = Canvas::new(CHART_W, CHART_H, WHITE);
    axes.draw(&mut fig, title, "recall", "precision");
    for (k, (_, curve)) in series.iter().enumerate() {
        let start = curve.first().map(|&(_, p)| (0.0, p));
        let points: Vec<Option<(f32, f32)>> = (start.iter().chain(curve))
            .map(|&(r, p)| Some((axes.px(r), axes.py(p))))
            .collect();
        draw_polyline(&mut fig.img, &points, PALETTE[k % PALETTE.len()]);
    }
    let names: Vec<(String, Vec<f64>)> = series
        .iter()
        .map(|(n, _)| (n.clone(), Vec::new()))
        .collect();
    draw_legend(&mut fig, &names);
    write_figure(path, &fig.img)
}

/// Joins consecutive present points with 2 px lines; an isolated point gets a small square.
fn draw_polyline(img: &mut RgbImage, points: &[Option<(f32, f32)>], color: Rgb<u8>) {
    for (i, p) in points.iter().enumerate() {
        let Some((x, y)) = *p else { continue };
        let prev = i.checked_sub(1).and_then(|j| points[j]);
        let next = points.get(i + 1).copied().flatten();
        if let Some((px, py)) = prev {
            draw_line_segment_mut(img, (px, py), (x, y), color);
            draw_line_segment_mut(img, (px, py + 1.0), (x, y + 1.0), color);
        } else if next.is_none() {
            fill(img, x as i32 - 2, y as i32 - 2, 5, 5, color);
        }
    }
}

/// The series names, whole, in a box at the top right of the plot (shrunk to fit it).
fn draw_legend(fig: &mut Canvas, series: &[(String, Vec<f64>)]) {
    if series.is_empty() {
        return;
    }
    let max_w = CHART_W - MARGIN_LEFT - MARGIN_RIGHT - 60;
    let size = (series.iter())
        .map(|(n, _)| fit_size(n, SMALL, max_w))
        .fold(SMALL, f32::min);
    let row = text_height(size) + 2;
    let widest = series.iter().map(|(n, _)| text_width(n, size)).max();
    let w = widest.unwrap_or(0) + 40;
    let h = series.len() as u32 * row + 8;
    let x = (CHART_W - MARGIN_RIGHT - w - 8) as i32;
    let y = (MARGIN_TOP + 8) as i32;
    fill(&mut fig.img, x, y, w, h, WHITE);
    let edge = Rgb([120, 120, 120]);
    draw_hollow_rect_mut(&mut fig.img, Rect::at(x, y).of_size(w, h), edge);
    for (k, (name, _)) in series.iter().enumerate() {
        let row_y = y + 4 + (k as u32 * row) as i32;
        let colour = PALETTE[k % PALETTE.len()];
        fill(
            &mut fig.img,
            x + 6,
            row_y + row as i32 / 2 - 1,
            22,
            3,
            colour,
        );
        fig.text(x + 34, row_y, name, size, BLACK);
    }
}

/// Writes a histogram of the finite `values` in `bins` equal-width bins over their range
/// (non-finite values are left out; the title notes how many), with `caption` (say what was
/// counted) wrapped under the chart when it is not empty.
///
/// # Errors
/// [`Error::InvalidParameter`] if `bins == 0`.
pub fn histogram_png(
    values: &[f64],
    bins: usize,
    title: &str,
    x_label: &str,
    caption: &str,
    path: &Path,
) -> Result<()> {
    write_figure(
        path,
        &histogram_canvas(values, bins, title, x_label, caption)?.img,
    )
}

/// The figure of [`histogram_png`], with the boxes of its texts.
pub fn histogram_canvas(
    values: &[f64],
    bins: usize,
    title: &str,
    x_label: &str,
    caption: &str,
) -> Result<Canvas> {
    if bins == 0 {
        return Err(Error::InvalidParameter(
            "a histogram needs at least one bin".into(),
        ));
    }
    let (lo, hi) = finite_range(values.iter().copied());
    let counts = bin_counts(values, bins, lo, hi);
    let dropped = values.iter().filter(|v| !v.is_finite()).count();
    let title = if dropped > 0 {
        format!("{title} ({dropped} non-finite left out)")
    } else {
        title.to_string()
    };
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let axes = Axes {
        x0: lo,
        x1: hi,
        y0: 0.0,
        y1: top * 1.05,
        log_y: false,
        integer_y: true,
    };
    let caption = (!caption.is_empty()).then(|| Fitted::wrapped(caption, SMALL, CHART_W - 40));
    let caption_h = caption.as_ref().map_or(0, |c| c.height() + 10);
    let mut fig = Canvas::new(CHART_W, CHART_H + caption_h, WHITE);
    axes.draw(&mut fig, &title, x_label, "count");
    if let Some(c) = &caption {
        fig.fitted(c, 20, None, CHART_H as i32, BLACK);
    }
    let width = (hi - lo) / bins as f64;
    for (i, &c) in counts.iter().enumerate().filter(|(_, &c)| c > 0) {
        let (xa, xb) = (
            axes.px(lo + i as f64 * width),
            axes.px(lo + (i + 1) as f64 * width),
        );
        let (ya, yb) = (axes.py(c as f64), axes.py(0.0));
        let (x, y) = (xa.round() as i32, ya.round() as i32);
        let (w, h) = (
            ((xb - xa).round() as u32).max(1),
            ((yb - ya).round() as u32).max(1),
        );
        fill(&mut fig.img, x, y, w, h, PALETTE[0]);
        let edge = Rgb([0, 60, 110]);
        draw_hollow_rect_mut(&mut fig.img, Rect::at(x, y).of_size(w, h), edge);
    }
    Ok(fig)
}

/// Counts of the finite values per bin of `[lo, hi]`; the maximum goes in the last bin.
fn bin_counts(values: &[f64], bins: usize, lo: f64, hi: f64) -> Vec<usize> {
    let mut counts = vec![0; bins];
    for &v in values.iter().filter(|v| v.is_finite()) {
        let b = ((v - lo) / (hi - lo) * bins as f64).floor() as usize;
        counts[b.min(bins - 1)] += 1;
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    /// Reloads `path`, checks its size, and returns its number of distinct colours.
    fn reload(path: &Path, min_w: u32, min_h: u32) -> usize {
        let img = image::open(path).unwrap().to_rgb8();
        assert!(
            img.width() >= min_w && img.height() >= min_h,
            "{:?}",
            img.dimensions()
        );
        let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(
            non_white > 100,
            "almost blank: {non_white} non-white pixels"
        );
        colours.len()
    }

    #[test]
    fn confusion_figure_for_nine_classes() {
        let classes: Vec<String> = [
            "chair",
            "couch",
            "dining_table",
            "bed",
            "lamp",
            "desk",
            "rug",
            "shelf",
            "tv",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut cm = ConfusionMatrix::new(classes);
        for t in 0..9 {
            for p in 0..9 {
                (0..if t == p { 20 } else { (t + p) % 3 }).for_each(|_| cm.add(t, p));
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cm.png");
        confusion_png(&cm, "Test set", &path).unwrap();
        // Readability target of the brief: at least 600 px wide for 9 classes.
        assert!(reload(&path, 600, 600) > 5);
        // Every label whole ("3 dining_table", not "3 dining_ta~") and inside the figure.
        let fig = confusion_canvas(&cm, "Test set").unwrap();
        assert!(fig.texts.iter().any(|t| t.text == "3 dining_table"));
        assert!(fig.outside().is_empty(), "{:?}", fig.outside());
    }

    #[test]
    fn image_grid_with_labels_and_nan() {
        // Four 8×8 tiles (UFLDL patch size) → magnified 8× to 64×64.
        let tiles: Vec<Vec<f32>> = (0..4)
            .map(|k| (0..64).map(|i| ((i * (k + 1)) % 17) as f32 - 8.0).collect())
            .collect();
        let mut with_nan = tiles.clone();
        with_nan[3][5] = f32::NAN;
        let labels: Vec<String> = (0..4).map(|i| format!("feature {i}")).collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grid.png");
        image_grid_png(&with_nan, 8, 8, 3, true, Some(&labels), &path).unwrap();
        // 3 columns: 2 + 3·(64 + 2) = 200 wide; 2 rows of a tile and one caption line
        // ("feature 0" fits 64 px at the small size): 2 + 2·(64 + line + 4 + 2) high.
        let img = image::open(&path).unwrap().to_rgb8();
        let high = 2 + 2 * (64 + text_height(SMALL) + 4 + 2);
        assert_eq!(img.dimensions(), (200, high));
        assert!(reload(&path, 200, high) > 10);
        assert!(
            img.pixels().any(|p| p.0 == [255, 0, 0]),
            "NaN should be red"
        );
        // 50×50 tiles are kept 1:1; raw [0,1] values; errors for a wrong tile length.
        let big = vec![
            (0..2500)
                .map(|i| (i % 50) as f32 / 49.0)
                .collect::<Vec<f32>>();
            2
        ];
        image_grid_png(&big, 50, 50, 2, false, None, &path).unwrap();
        assert_eq!(
            image::open(&path).unwrap().to_rgb8().dimensions(),
            (2 + 2 * 52, 2 + 52)
        );
        assert!(matches!(
            image_grid_png(&[vec![0.0; 3]], 2, 2, 1, true, None, &path),
            Err(Error::Shape(_))
        ));
    }

    #[test]
    fn color_tiles_keep_their_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("color.png");
        // One 2×2 tile: red, green / blue, white (channels last), drawn as raw [0, 1].
        let tile = vec![1., 0., 0., 0., 1., 0., 0., 0., 1., 1., 1., 1.];
        image_grid_png_channels(&[tile], (2, 2, 3), 1, false, None, &path).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let zoom = tile_zoom(2, 2);
        let at = |tx: u32, ty: u32| img.get_pixel(2 + tx * zoom, 2 + ty * zoom).0;
        assert_eq!(
            [at(0, 0), at(1, 0), at(0, 1), at(1, 1)],
            [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]
        );
        assert!(matches!(
            image_grid_png_channels(&[vec![0.0; 4]], (2, 2, 3), 1, true, None, &path),
            Err(Error::Shape(_))
        ));
        assert!(image_grid_png_channels(&[vec![0.0; 8]], (2, 2, 2), 1, true, None, &path).is_err());
    }

    #[test]
    fn line_chart_linear_and_log() {
        let loss: Vec<f64> = (0..200)
            .map(|i| 10.0 * (-0.03 * i as f64).exp() + 0.01)
            .collect();
        let acc: Vec<f64> = (0..150)
            .map(|i| 1.0 - 0.5 * (-0.05 * i as f64).exp())
            .collect();
        let series = vec![("loss".to_string(), loss), ("accuracy".to_string(), acc)];
        let dir = tempfile::tempdir().unwrap();
        for log_y in [false, true] {
            let path = dir.path().join(format!("line{log_y}.png"));
            line_chart_png(&series, "Training", "iteration", "value", log_y, &path).unwrap();
            assert!(reload(&path, CHART_W, CHART_H) > 5);
        }
        // Degenerate inputs still give a figure.
        let odd = vec![("one".to_string(), vec![f64::NAN, 3.0, -1.0])];
        line_chart_png(&odd, "t", "x", "y", true, &dir.path().join("odd.png")).unwrap();
    }

    #[test]
    fn histogram_and_its_bins() {
        // 0..=9 in 5 bins of width 1.8: two values per bin, 9 (= max) in the last.
        let v: Vec<f64> = (0..10).map(f64::from).collect();
        assert_eq!(bin_counts(&v, 5, 0.0, 9.0), vec![2, 2, 2, 2, 2]);
        let mut values: Vec<f64> = (0..1000).map(|i| ((i * 37) % 101) as f64 / 100.0).collect();
        values.push(f64::NAN);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hist.png");
        histogram_png(&values, 20, "Weights", "w", "", &path).unwrap();
        assert!(reload(&path, CHART_W, CHART_H) >= 4);
        assert!(histogram_png(&values, 0, "t", "x", "", &path).is_err());
        // A caption is wrapped under the chart, which grows to hold it.
        let caption = "Counts every search, found or not. ".repeat(6);
        let fig = histogram_canvas(&values, 20, "Weights", "w", &caption).unwrap();
        assert!(fig.img.height() > CHART_H + 2 * text_height(SMALL));
        assert!(fig.outside().is_empty(), "{:?}", fig.outside());
    }

    #[test]
    fn grid_captions_are_whole_and_fit_their_tile() {
        let labels: Vec<String> = ["hourglass", "recon. monitor", "a_very_long_class_name"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let fitted = grid_labels(&labels, 50);
        for (f, l) in fitted.iter().zip(&labels) {
            assert!(f.width() <= 50, "{l}: {:?}", f.lines);
            assert_eq!(f.lines.concat().replace(' ', ""), l.replace(' ', ""));
        }
        assert_eq!(fitted[0].lines, vec!["hourglass"]);
        assert_eq!(fitted[1].lines, vec!["recon.", "monitor"]);
        assert_eq!(fitted[2].lines, vec!["a_very_", "long_", "class_", "name"]);
    }

    #[test]
    fn ticks_are_nice() {
        assert_eq!(nice_ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(format_tick(0.25), "0.25");
        assert_eq!(format_tick(1e-5), "1e-5");
        assert_eq!(format_tick(200.0), "200");
    }
}
