//! A grey-level canvas of `f32` pixels in [0, 1] (0 = black, 1 = white), row-major, and the
//! axis-aligned rectangles that the shape renderer draws into: the drawing surface of the
//! proof-of-concept images (thesis section 4.1, Figures 5–8).
//!
//! Drawing and noise work in `f32` so that Gaussian noise is added before quantisation; the
//! result is quantised once to an 8-bit [`image::GrayImage`], which is what is stored and
//! written (so the bytes on disk are exactly the samples seen in memory).

use image::{GrayImage, Luma};

/// An axis-aligned rectangle of pixels: columns `x..x+w`, rows `y..y+h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

impl Rect {
    /// The rectangle at `(x, y)` of size `w × h`.
    pub fn new(x: u32, y: u32, w: u32, h: u32) -> Self {
        Rect { x, y, w, h }
    }

    /// Whether pixel `(px, py)` lies inside.
    pub fn contains(&self, px: u32, py: u32) -> bool {
        px >= self.x && px < self.x + self.w && py >= self.y && py < self.y + self.h
    }
}

/// A `width × height` grey canvas, pixels in [0, 1], row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<f32>,
}

impl Canvas {
    /// An all-black canvas.
    pub fn black(width: u32, height: u32) -> Self {
        Canvas {
            width,
            height,
            pixels: vec![0.0; (width * height) as usize],
        }
    }

    /// The whole canvas as a rectangle.
    pub fn bounds(&self) -> Rect {
        Rect::new(0, 0, self.width, self.height)
    }

    /// Sets pixel `(x, y)` to `v`.
    pub fn set(&mut self, x: u32, y: u32, v: f32) {
        let i = (y * self.width + x) as usize;
        self.pixels[i] = v;
    }

    /// Pixel `(x, y)`.
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.pixels[(y * self.width + x) as usize]
    }

    /// Quantises to 8 bits (round to nearest, after clipping to [0, 1]).
    pub fn to_gray(&self) -> GrayImage {
        GrayImage::from_fn(self.width, self.height, |x, y| {
            let v = self.get(x, y).clamp(0.0, 1.0);
            Luma([(v * 255.0).round() as u8])
        })
    }
}
