//! Text in the figures: DejaVu Sans (regular), embedded from the `dejavu` crate and rasterized
//! with anti-aliasing by `ab_glyph`. It covers Latin, Greek, Cyrillic and more, so class names
//! such as "größe" or "стул" are drawn as written; a character the font lacks is drawn as its
//! "missing glyph" box, never replaced by `?`.
//!
//! Sizes are in pixels: `size` is the line height (ascent + descent), so a line of text at
//! `(x, y)` occupies the rows `y .. y + size`. [`text_width`] measures the advance width and
//! the ink, whichever is wider, so a box of `text_width × size` holds everything drawn.
//! Layout helpers pick a size that fits a width ([`fit_size`]) or wrap text onto lines
//! ([`wrap`]); figures use them instead of cutting text.

use ab_glyph::{point, Font, FontRef, Glyph, OutlinedGlyph, PxScale, ScaleFont};
use image::{Rgb, RgbImage};
use std::sync::OnceLock;

/// The smallest size text is shrunk to before it is wrapped instead (still legible).
pub const MIN_SIZE: f32 = 9.0;

/// The embedded font, parsed once.
fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        // The bytes are a constant of the `dejavu` crate, tested by
        // `font_parses_and_covers_unicode_names`.
        FontRef::try_from_slice(dejavu::sans::regular()).expect("embedded DejaVu Sans parses")
    })
}

/// The glyphs of `text` laid out on one line, the top of the line at y = 0, x from 0, with
/// kerning; the second value is the caret position after the last glyph.
fn layout(text: &str, size: f32) -> (Vec<Glyph>, f32) {
    let f = font().as_scaled(PxScale::from(size.max(1.0)));
    let mut caret = 0.0;
    let mut prev = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for c in text.chars().filter(|c| !c.is_control()) {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            caret += f.kern(p, id);
        }
        glyphs.push(id.with_scale_and_position(f.scale(), point(caret, f.ascent())));
        caret += f.h_advance(id);
        prev = Some(id);
    }
    (glyphs, caret)
}

fn outlines(text: &str, size: f32) -> (Vec<OutlinedGlyph>, f32) {
    let (glyphs, caret) = layout(text, size);
    let outlined = glyphs
        .into_iter()
        .filter_map(|g| font().outline_glyph(g))
        .collect();
    (outlined, caret)
}

/// The width in pixels of `text` at `size`: the advance, or the ink's right edge where a
/// glyph overhangs it. Its height is `size`.
pub fn text_width(text: &str, size: f32) -> u32 {
    let (outlined, caret) = outlines(text, size);
    let ink = outlined
        .iter()
        .map(|g| g.px_bounds().max.x)
        .fold(caret, f32::max);
    ink.ceil().max(0.0) as u32
}

/// The line height of `size`, in whole pixels.
pub fn text_height(size: f32) -> u32 {
    size.ceil() as u32
}

/// Whether the font has a glyph for every character of `text` (spaces and controls aside).
pub fn has_glyphs(text: &str) -> bool {
    text.chars()
        .filter(|c| !c.is_whitespace() && !c.is_control())
        .all(|c| font().glyph_id(c).0 != 0)
}

/// Blends `color` over pixel `(x, y)` with coverage `c` in `[0, 1]`; outside the image,
/// nothing.
fn blend(img: &mut RgbImage, x: i64, y: i64, color: Rgb<u8>, c: f32) {
    if x < 0 || y < 0 || x >= i64::from(img.width()) || y >= i64::from(img.height()) {
        return;
    }
    let c = c.clamp(0.0, 1.0);
    let p = img.get_pixel_mut(x as u32, y as u32);
    for i in 0..3 {
        let (bg, fg) = (f32::from(p[i]), f32::from(color[i]));
        p[i] = (bg + (fg - bg) * c).round() as u8;
    }
}

/// Calls `put(u, v, coverage)` for every inked pixel of `text` at `size`, `(u, v)` counted
/// from the line's top-left corner.
fn rasterize(text: &str, size: f32, mut put: impl FnMut(i64, i64, f32)) {
    for g in outlines(text, size).0 {
        let b = g.px_bounds();
        let (x0, y0) = (b.min.x as i64, b.min.y as i64);
        g.draw(|gx, gy, c| put(x0 + i64::from(gx), y0 + i64::from(gy), c));
    }
}

/// Draws `text` with the top-left corner of its line at `(x, y)`; clipped at the borders.
pub fn draw_text(img: &mut RgbImage, x: i32, y: i32, text: &str, size: f32, color: Rgb<u8>) {
    let (x, y) = (i64::from(x), i64::from(y));
    rasterize(text, size, |u, v, c| blend(img, x + u, y + v, color, c));
}

/// Draws `text` rotated 90° counter-clockwise (reading bottom to top), the bottom-left corner
/// of its line at `(x, y)`: the text occupies columns `x .. x + size` and rows up from `y`.
pub fn draw_text_up(img: &mut RgbImage, x: i32, y: i32, text: &str, size: f32, color: Rgb<u8>) {
    let (x, y) = (i64::from(x), i64::from(y));
    rasterize(text, size, |u, v, c| blend(img, x + v, y - 1 - u, color, c));
}

/// Draws `text` horizontally centred on `cx`.
pub fn draw_text_centered(
    img: &mut RgbImage,
    cx: i32,
    y: i32,
    text: &str,
    size: f32,
    color: Rgb<u8>,
) {
    let x = cx - text_width(text, size) as i32 / 2;
    draw_text(img, x, y, text, size, color);
}

/// The largest size, at most `size` and in steps of ½ px, at which `text` is at most `max_w`
/// pixels wide; [`MIN_SIZE`] (or `size`, if smaller) when none is.
pub fn fit_size(text: &str, size: f32, max_w: u32) -> f32 {
    let floor = MIN_SIZE.min(size);
    let mut s = size;
    while s > floor && text_width(text, s) > max_w {
        s = (s - 0.5).max(floor);
    }
    s
}

/// The pieces a line may break between: words, split again after `_` and `-`
/// (`"vertical_slabs"` → `"vertical_"`, `"slabs"`), each with whether a space came before it.
fn pieces(text: &str) -> Vec<(&str, bool)> {
    let mut out = Vec::new();
    for word in text.split(' ').filter(|w| !w.is_empty()) {
        let mut rest = word;
        let mut spaced = true;
        while let Some(i) = rest.find(['_', '-']).filter(|&i| i + 1 < rest.len()) {
            out.push((&rest[..=i], spaced));
            rest = &rest[i + 1..];
            spaced = false;
        }
        out.push((rest, spaced));
    }
    out
}

/// `text` broken into lines at most `max_w` pixels wide at `size`: at spaces, or after `_`
/// and `-`, where it can; inside a piece only when the piece alone is too wide. Every
/// character but repeated spaces is kept, in order.
pub fn wrap(text: &str, size: f32, max_w: u32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for (piece, spaced) in pieces(text) {
        let glue = if spaced && !line.is_empty() { " " } else { "" };
        let joined = format!("{line}{glue}{piece}");
        if text_width(&joined, size) <= max_w {
            line = joined;
            continue;
        }
        if !line.is_empty() {
            lines.push(std::mem::take(&mut line));
        }
        line = break_word(piece, size, max_w, &mut lines);
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

/// Pushes the full-width pieces of `word` onto `lines` and returns the last, shorter piece.
fn break_word(word: &str, size: f32, max_w: u32, lines: &mut Vec<String>) -> String {
    let mut piece = String::new();
    for c in word.chars() {
        piece.push(c);
        if text_width(&piece, size) > max_w && piece.chars().count() > 1 {
            piece.pop();
            lines.push(std::mem::take(&mut piece));
            piece.push(c);
        }
    }
    piece
}

/// Text laid out to fit a width: the size, then the lines.
#[derive(Clone, Debug, PartialEq)]
pub struct Fitted {
    pub size: f32,
    pub lines: Vec<String>,
}

impl Fitted {
    /// `text` at `size`, shrunk towards [`MIN_SIZE`] and then wrapped until every line is at
    /// most `max_w` pixels wide.
    pub fn new(text: &str, size: f32, max_w: u32) -> Fitted {
        let size = fit_size(text, size, max_w);
        Fitted {
            size,
            lines: wrap(text, size, max_w),
        }
    }

    /// `text` wrapped at `size` into lines at most `max_w` pixels wide, shrunk (towards
    /// [`MIN_SIZE`]) only as far as its widest piece (see [`wrap`]) needs: for captions, which may take
    /// several lines but should stay as legible as the rest.
    pub fn wrapped(text: &str, size: f32, max_w: u32) -> Fitted {
        let size = (pieces(text).into_iter())
            .map(|(piece, _)| fit_size(piece, size, max_w))
            .fold(size, f32::min);
        Fitted {
            size,
            lines: wrap(text, size, max_w),
        }
    }

    /// The height of the lines, in pixels.
    pub fn height(&self) -> u32 {
        self.lines.len() as u32 * text_height(self.size)
    }

    /// The width of the widest line, in pixels.
    pub fn width(&self) -> u32 {
        self.lines
            .iter()
            .map(|l| text_width(l, self.size))
            .max()
            .unwrap_or(0)
    }
}

/// One piece of text drawn on a [`Canvas`] and the box it occupies.
#[derive(Clone, Debug, PartialEq)]
pub struct Placed {
    pub text: String,
    pub x: i32,
    pub y: i32,
    pub w: u32,
    pub h: u32,
}

/// An image and the boxes of every text drawn on it, so that a test can check that each text
/// is whole and inside the image.
pub struct Canvas {
    pub img: RgbImage,
    pub texts: Vec<Placed>,
}

impl Canvas {
    /// A `width×height` canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: Rgb<u8>) -> Canvas {
        Canvas {
            img: RgbImage::from_pixel(width, height, background),
            texts: Vec::new(),
        }
    }

    fn record(&mut self, text: &str, x: i32, y: i32, w: u32, h: u32) {
        let text = text.to_string();
        self.texts.push(Placed { text, x, y, w, h });
    }

    /// [`draw_text`], recorded.
    pub fn text(&mut self, x: i32, y: i32, text: &str, size: f32, color: Rgb<u8>) {
        draw_text(&mut self.img, x, y, text, size, color);
        self.record(text, x, y, text_width(text, size), text_height(size));
    }

    /// `text` horizontally centred on `cx`, recorded.
    pub fn text_centered(&mut self, cx: i32, y: i32, text: &str, size: f32, color: Rgb<u8>) {
        let x = cx - text_width(text, size) as i32 / 2;
        self.text(x, y, text, size, color);
    }

    /// [`draw_text_up`], recorded.
    pub fn text_up(&mut self, x: i32, y: i32, text: &str, size: f32, color: Rgb<u8>) {
        draw_text_up(&mut self.img, x, y, text, size, color);
        let w = text_width(text, size);
        self.record(text, x, y - w as i32, text_height(size), w);
    }

    /// The lines of `f`, left-aligned at `x` (`cx = None`) or each centred on `cx`, the first
    /// one's top at `y`.
    pub fn fitted(&mut self, f: &Fitted, x: i32, cx: Option<i32>, y: i32, color: Rgb<u8>) {
        let line_h = text_height(f.size) as i32;
        for (i, line) in f.lines.iter().enumerate() {
            let ly = y + i as i32 * line_h;
            match cx {
                Some(cx) => self.text_centered(cx, ly, line, f.size, color),
                None => self.text(x, ly, line, f.size, color),
            }
        }
    }

    /// The texts whose box does not lie wholly inside the image.
    pub fn outside(&self) -> Vec<&Placed> {
        let (w, h) = (i64::from(self.img.width()), i64::from(self.img.height()));
        self.texts
            .iter()
            .filter(|p| {
                p.x < 0
                    || p.y < 0
                    || i64::from(p.x) + i64::from(p.w) > w
                    || i64::from(p.y) + i64::from(p.h) > h
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
    const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

    /// The bounding box `(x0, y0, x1, y1)` (exclusive ends) of the non-white pixels.
    fn ink_box(img: &RgbImage) -> Option<(u32, u32, u32, u32)> {
        let inked = img.enumerate_pixels().filter(|(_, _, p)| p.0 != [255; 3]);
        inked.fold(None, |acc, (x, y, _)| {
            let (a, b, c, d) = acc.unwrap_or((x, y, x + 1, y + 1));
            Some((a.min(x), b.min(y), c.max(x + 1), d.max(y + 1)))
        })
    }

    fn render(text: &str, size: f32) -> RgbImage {
        let w = text_width(text, size) + 8;
        let mut img = RgbImage::from_pixel(w, text_height(size) + 8, WHITE);
        draw_text(&mut img, 4, 4, text, size, BLACK);
        img
    }

    #[test]
    fn font_parses_and_covers_unicode_names() {
        assert!(font().glyph_id('A').0 != 0);
        for name in ["größe", "стул", "Ελλάδα", "dining_table"] {
            assert!(has_glyphs(name), "{name}");
        }
    }

    #[test]
    fn drawn_text_lies_inside_its_measured_box() {
        for (text, size) in [("Ag|jy", 16.0), ("ÉÅÇ größe стул", 11.0), ("100.0%", 9.0)] {
            let img = render(text, size);
            let (x0, y0, x1, y1) = ink_box(&img).expect("something is drawn");
            assert!(x0 >= 4 && y0 >= 4, "{text}: ink starts at ({x0}, {y0})");
            let (w, h) = (text_width(text, size), text_height(size));
            assert!(
                x1 <= 4 + w && y1 <= 4 + h,
                "{text}: ink ends at ({x1}, {y1})"
            );
        }
    }

    #[test]
    fn non_ascii_is_drawn_as_itself_not_as_question_marks() {
        assert_ne!(render("größe", 16.0), render("gr??e", 16.0));
        assert_ne!(render("стул", 16.0), render("????", 16.0));
        // The same text twice gives the same pixels (the figures are deterministic).
        assert_eq!(render("стул", 16.0), render("стул", 16.0));
    }

    #[test]
    fn rotated_text_occupies_a_column() {
        let mut img = RgbImage::from_pixel(40, 120, WHITE);
        let w = text_width("vertical", 14.0);
        draw_text_up(&mut img, 10, 110, "vertical", 14.0, BLACK);
        let (x0, y0, x1, y1) = ink_box(&img).unwrap();
        assert!(
            x0 >= 10 && x1 <= 10 + text_height(14.0),
            "columns {x0}..{x1}"
        );
        assert!(y1 <= 110 && y0 >= 110 - w, "rows {y0}..{y1}");
        // Drawing partly off the image is clipped, not a panic.
        draw_text(&mut img, -30, 110, "éxyz стул", 30.0, BLACK);
    }

    #[test]
    fn fitting_shrinks_then_wraps_and_keeps_every_character() {
        let long = "a rather long caption that cannot fit in one narrow line";
        let s = fit_size("hourglass", 16.0, 48);
        assert!(s < 16.0 && text_width("hourglass", s) <= 48, "size {s}");
        let fitted = Fitted::new(long, 12.0, 100);
        assert_eq!(fitted.size, MIN_SIZE);
        assert!(fitted.lines.len() > 1);
        assert!(fitted.width() <= 100);
        assert_eq!(fitted.lines.join(" "), long);
        let caption = Fitted::wrapped(long, 12.0, 100);
        assert_eq!(caption.size, 12.0);
        assert!(caption.lines.len() > fitted.lines.len() && caption.width() <= 100);
        // Long names break after '_' first, inside a piece only when they must.
        assert_eq!(wrap("vertical_slabs", 12.0, 60), vec!["vertical_", "slabs"]);
        let broken = wrap("monitor_stand_extra", 12.0, 30);
        assert!(
            broken.iter().all(|p| text_width(p, 12.0) <= 30),
            "{broken:?}"
        );
        assert_eq!(broken.concat(), "monitor_stand_extra");
    }
}
