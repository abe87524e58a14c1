//! A scene as the localizer reads it: the one gray plane of the thesis' scenes, or the three
//! planes of a colour photo; and its blocks resized to `S×S` by the localizer's resampling,
//! channels last (the layout of [`crate::data::rgb_image_to_input`]: channel `k` of pixel
//! `(i, j)` at `(i·S + j)·c + k`).
//!
//! A model of `c` channels reads a scene of `p` planes as ([`Scene::planes`]):
//! - `c = p`: plane by plane, each plane's blocks cut as [`extract_blocks`] cuts a gray scene;
//! - `c = 3`, `p = 1`: the gray value in every channel (R = G = B: models of borrowed RGB
//!   features searching gray scenes);
//! - `c = 1`, `p = 3`: the photo's luma (the `image` crate's Rec. 709 weights, as
//!   `DynamicImage::to_luma8`).

use crate::error::{Error, Result};
use crate::vision::block::BlockBox;
use crate::vision::localize::{extract_blocks, Resample};
use image::{GrayImage, RgbImage};
use ndarray::Array2;
use std::borrow::Cow;

/// A scene, borrowed: gray or RGB.
#[derive(Clone, Copy, Debug)]
pub enum Scene<'a> {
    Gray(&'a GrayImage),
    Rgb(&'a RgbImage),
}

impl<'a> Scene<'a> {
    /// `(width, height)` in pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        match self {
            Scene::Gray(g) => g.dimensions(),
            Scene::Rgb(c) => c.dimensions(),
        }
    }

    /// The gray scene, or the colour photo's luma.
    pub fn gray(&self) -> Cow<'a, GrayImage> {
        match *self {
            Scene::Gray(g) => Cow::Borrowed(g),
            Scene::Rgb(c) => Cow::Owned(image::DynamicImage::ImageRgb8(c.clone()).to_luma8()),
        }
    }

    /// The planes a model of `channels` channels (1 or 3) reads (see the [module
    /// docs](self)): one, given to every channel, or one a channel.
    pub fn planes(&self, channels: usize) -> Result<Vec<Cow<'a, GrayImage>>> {
        match (*self, channels) {
            (_, 1) | (Scene::Gray(_), 3) => Ok(vec![self.gray()]),
            (Scene::Rgb(c), 3) => Ok((0..3).map(|k| Cow::Owned(plane(c, k))).collect()),
            _ => Err(Error::InvalidParameter(format!(
                "a scene is read by models of 1 or 3 channels, not {channels}"
            ))),
        }
    }
}

/// Channel `k` of `img` as a gray image.
fn plane(img: &RgbImage, k: usize) -> GrayImage {
    let (w, h) = img.dimensions();
    let raw: Vec<u8> = img.as_raw().iter().skip(k).step_by(3).copied().collect();
    GrayImage::from_raw(w, h, raw).expect("one byte a pixel")
}

/// Each block of `scene` resized to `side×side` by `resample`, in `channels` channels
/// (channels last): one row a block, values in [0, 1].  (blocks, side²·channels)
///
/// Errors as [`extract_blocks`], or on `channels` other than 1 and 3.
pub fn scene_blocks(
    scene: Scene<'_>,
    blocks: &[BlockBox],
    side: usize,
    channels: usize,
    resample: Resample,
) -> Result<Array2<f32>> {
    let planes = scene.planes(channels)?;
    let cut = (planes.iter())
        .map(|p| extract_blocks::<f32>(p, blocks, side, resample))
        .collect::<Result<Vec<_>>>()?;
    if channels == 1 {
        return Ok(cut.into_iter().next().expect("one plane"));
    }
    let flat: Vec<&[f32]> = cut
        .iter()
        .map(|m| m.as_slice().expect("a standard matrix"))
        .collect();
    let rows = channels_last(&flat, channels);
    Array2::from_shape_vec((blocks.len(), side * side * channels), rows)
        .map_err(|e| Error::Shape(format!("blocks of {channels} channels: {e}")))
}

/// The values of `channels` channels, channels last, from one plane a channel (or a single
/// plane given to every channel): `out[i·c + k] = planes[k][i]`. Planes of rows `(n, S²)`,
/// row-major, give rows `(n, S²·c)`.
pub fn channels_last(planes: &[&[f32]], channels: usize) -> Vec<f32> {
    if channels == 1 {
        return planes[0].to_vec();
    }
    let mut out = vec![0.0f32; planes[0].len() * channels];
    for (i, values) in out.chunks_exact_mut(channels).enumerate() {
        for (k, v) in values.iter_mut().enumerate() {
            *v = planes[k.min(planes.len() - 1)][i];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};

    #[test]
    fn colour_blocks_hold_each_planes_blocks_channels_last() {
        let rgb = RgbImage::from_fn(40, 30, |x, y| {
            Rgb([(x * 5) as u8, (y * 7) as u8, ((x + y) * 3) as u8])
        });
        let blocks = [
            BlockBox {
                x: 3,
                y: 2,
                w: 20,
                h: 16,
            },
            BlockBox {
                x: 10,
                y: 9,
                w: 8,
                h: 8,
            },
        ];
        let colour = scene_blocks(Scene::Rgb(&rgb), &blocks, 8, 3, Resample::Area).unwrap();
        assert_eq!(colour.dim(), (2, 8 * 8 * 3));
        for k in 0..3 {
            let p = extract_blocks::<f32>(&plane(&rgb, k), &blocks, 8, Resample::Area).unwrap();
            for r in 0..2 {
                for px in 0..64 {
                    assert_eq!(
                        colour[(r, px * 3 + k)],
                        p[(r, px)],
                        "block {r} pixel {px} channel {k}"
                    );
                }
            }
        }
        // A gray scene in three channels: R = G = B, each its gray block.
        let gray = GrayImage::from_fn(40, 30, |x, y| Luma([(x * y) as u8]));
        let g3 = scene_blocks(Scene::Gray(&gray), &blocks, 8, 3, Resample::Area).unwrap();
        let g1 = scene_blocks(Scene::Gray(&gray), &blocks, 8, 1, Resample::Area).unwrap();
        for px in 0..64 {
            assert!((0..3).all(|k| g3[(1, px * 3 + k)] == g1[(1, px)]));
        }
        // A gray model reads the colour photo's luma, as the decoder's to_luma8.
        let luma = image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
        let l1 = scene_blocks(Scene::Rgb(&rgb), &blocks, 8, 1, Resample::Area).unwrap();
        assert_eq!(
            l1,
            extract_blocks::<f32>(&luma, &blocks, 8, Resample::Area).unwrap()
        );
        assert!(scene_blocks(Scene::Rgb(&rgb), &blocks, 8, 2, Resample::Area).is_err());
    }
}
