//! The labelled data set (a matrix of examples, one row per example, with integer class
//! labels), its per-class split, and the one image preprocessing every reader uses:
//! grayscale (or RGB), resize to `S×S`, scale to `[0, 1]`, flatten row-major — an RGB image
//! with its channels last (`R G B` of pixel (0, 0), then of pixel (0, 1), …), the layout of
//! the convolutional front end's p×p×c patches ([`crate::network::conv`]).

use crate::error::{Error, Result};
use crate::kernels::real::Real;
use ndarray::{Array2, Axis};

/// A labelled data set: `inputs` has one row per example.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset<F: Real> {
    /// `(n_examples, n_features)`; rows are examples, values in `[0, 1]` for images.
    pub inputs: Array2<F>,
    /// The class index of every example, `< class_names.len()`.
    pub labels: Vec<usize>,
    /// The name of every class, indexed by label.
    pub class_names: Vec<String>,
    /// `(height, width)` of the images the rows came from, if they are images. A row holds
    /// `height × width × channels` values (see [`Dataset::channels`]).
    pub image_size: Option<(usize, usize)>,
}

impl<F: Real> Dataset<F> {
    /// The number of examples.
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }

    /// Whether the data set has no example.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The number of features (columns) of every example.
    pub fn n_features(&self) -> usize {
        self.inputs.ncols()
    }

    /// The number of classes (the length of `class_names`).
    pub fn n_classes(&self) -> usize {
        self.class_names.len()
    }

    /// Colour channels of image rows: `n_features / (height × width)`, 1 (gray) or 3 (RGB,
    /// channels last); 1 for rows that are not images.
    pub fn channels(&self) -> usize {
        match self.image_size {
            Some((h, w)) if h * w > 0 => self.n_features() / (h * w),
            _ => 1,
        }
    }

    /// The examples at `rows` (in that order, repetitions allowed), same classes.
    ///
    /// # Panics
    /// If a row index is `>= self.len()`.
    pub fn subset(&self, rows: &[usize]) -> Self {
        Dataset {
            inputs: self.inputs.select(Axis(0), rows),
            labels: rows.iter().map(|&r| self.labels[r]).collect(),
            class_names: self.class_names.clone(),
            image_size: self.image_size,
        }
    }

    /// The examples followed by their mirror images (each row of pixels reversed, the channels
    /// of a pixel kept in order), with the same labels: the horizontal-flip augmentation of a
    /// small training set.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the rows are not images.
    pub fn with_mirror_images(&self) -> Result<Self> {
        let (h, w) = self.image_size.ok_or_else(|| {
            Error::InvalidParameter("mirror images need images, not feature vectors".into())
        })?;
        let c = self.channels();
        let mut mirrored = Array2::zeros(self.inputs.raw_dim());
        for (src, mut dst) in self.inputs.rows().into_iter().zip(mirrored.rows_mut()) {
            for y in 0..h {
                for x in 0..w {
                    let (from, to) = ((y * w + x) * c, (y * w + w - 1 - x) * c);
                    for k in 0..c {
                        dst[to + k] = src[from + k];
                    }
                }
            }
        }
        let inputs = ndarray::concatenate(Axis(0), &[self.inputs.view(), mirrored.view()])
            .map_err(|e| Error::Shape(e.to_string()))?;
        Ok(Dataset {
            inputs,
            labels: [self.labels.as_slice(), self.labels.as_slice()].concat(),
            class_names: self.class_names.clone(),
            image_size: self.image_size,
        })
    }

    /// How many examples each class has (indexed by label).
    pub fn class_counts(&self) -> Vec<usize> {
        let mut counts = vec![0; self.n_classes()];
        for &l in &self.labels {
            if let Some(c) = counts.get_mut(l) {
                *c += 1;
            }
        }
        counts
    }

    /// Checks the invariants: one label per row, labels in range, at least one class, finite
    /// inputs, and `image_size` consistent with `n_features`.
    pub fn validate(&self) -> Result<()> {
        if self.labels.len() != self.len() {
            return Err(Error::Shape(format!(
                "{} labels for {} examples",
                self.labels.len(),
                self.len()
            )));
        }
        if self.class_names.is_empty() {
            return Err(Error::Shape("a data set needs at least one class".into()));
        }
        if let Some((i, &l)) = self
            .labels
            .iter()
            .enumerate()
            .find(|(_, &l)| l >= self.n_classes())
        {
            return Err(Error::Shape(format!(
                "label {l} of example {i} is not below the number of classes {}",
                self.n_classes()
            )));
        }
        if let Some((h, w)) = self.image_size {
            let gray = h.checked_mul(w);
            if gray != Some(self.n_features())
                && gray.and_then(|g| g.checked_mul(3)) != Some(self.n_features())
            {
                return Err(Error::Shape(format!(
                    "image size {h}x{w} (gray or RGB) does not match {} features",
                    self.n_features()
                )));
            }
        }
        if self.inputs.iter().any(|v| !v.is_finite()) {
            return Err(Error::Shape(
                "the inputs contain NaN or infinite values".into(),
            ));
        }
        Ok(())
    }
}

/// Splits a data set into (train, test) with `test_per_class` examples of every class in the
/// test part, drawn at random (seeded) within each class; the rest is training data. Row order
/// inside each part follows the original order, so the split is the same for the same seed.
///
/// # Errors
/// [`Error::InvalidParameter`] if a class has `test_per_class` examples or fewer (it would
/// leave nothing to train on).
pub fn split_per_class<F: Real>(
    data: &Dataset<F>,
    test_per_class: usize,
    rng: &mut impl rand::Rng,
) -> Result<(Dataset<F>, Dataset<F>)> {
    use rand::seq::SliceRandom;
    let mut is_test = vec![false; data.len()];
    for class in 0..data.n_classes() {
        let mut rows: Vec<usize> = (0..data.len())
            .filter(|&i| data.labels[i] == class)
            .collect();
        if rows.len() <= test_per_class {
            return Err(Error::InvalidParameter(format!(
                "class '{}' has {} examples, not enough for {test_per_class} test examples and a training set",
                data.class_names[class],
                rows.len()
            )));
        }
        rows.shuffle(rng);
        rows[..test_per_class]
            .iter()
            .for_each(|&i| is_test[i] = true);
    }
    let (test, train): (Vec<usize>, Vec<usize>) = (0..data.len()).partition(|&i| is_test[i]);
    Ok((data.subset(&train), data.subset(&test)))
}

/// The resampling filter of [`image_to_input`], as recorded in `model.json`.
pub const RESIZE_FILTER_NAME: &str = "catmull-rom";

/// The one preprocessing of the toolkit: resize `img` to `size×size` and scale to `[0, 1]`.
///
/// The filter is Catmull-Rom, i.e. the Keys cubic with `a = -0.5`, which is MATLAB's
/// `imresize` default `'bicubic'`; like MATLAB (`'Antialiasing', true`), `image`'s resampler
/// widens the kernel by the shrink factor when down-sampling, so shrinking a 500×500 photo to
/// 50×50 averages instead of aliasing. Output is row-major.
pub fn image_to_input<F: Real>(img: &image::GrayImage, size: usize) -> Vec<F> {
    resized_unit(img, size)
}

/// `img` resized to `size×size` (Catmull-Rom, each channel alike), its bytes scaled to
/// `[0, 1]` in the buffer's order.
fn resized_unit<F: Real, P: image::Pixel<Subpixel = u8> + 'static>(
    img: &image::ImageBuffer<P, Vec<u8>>,
    size: usize,
) -> Vec<F> {
    let side = u32::try_from(size).unwrap_or(u32::MAX);
    let resized;
    // Resampling an image to its own size is the identity; skip the work.
    let pixels = if img.dimensions() == (side, side) {
        img
    } else {
        resized = image::imageops::resize(img, side, side, image::imageops::FilterType::CatmullRom);
        &resized
    };
    pixels
        .as_raw()
        .iter()
        .map(|&p| F::lit(f64::from(p) / 255.0))
        .collect()
}

/// [`image_to_input`] for an RGB image: the three channels resized with the same filter;
/// `3·size²` values in `[0, 1]`, row-major with the channels last (`R G B R G B …`).
pub fn rgb_image_to_input<F: Real>(img: &image::RgbImage, size: usize) -> Vec<F> {
    resized_unit(img, size)
}

/// [`image_to_input`] for any decoded image: converted to 8-bit luma first (`to_luma8`
/// handles RGB, RGBA — alpha is dropped — and 16-bit images).
pub fn preprocess_dynamic<F: Real>(img: &image::DynamicImage, size: usize) -> Vec<F> {
    image_to_input(&img.to_luma8(), size)
}

/// [`preprocess_dynamic`] with `channels` 1 (gray) or 3 (RGB through `to_rgb8`, channels
/// last: [`rgb_image_to_input`]). A gray photo read as RGB has three equal channels.
pub fn preprocess_channels<F: Real>(
    img: &image::DynamicImage,
    size: usize,
    channels: usize,
) -> Vec<F> {
    if channels == 3 {
        rgb_image_to_input(&img.to_rgb8(), size)
    } else {
        preprocess_dynamic(img, size)
    }
}

#[cfg(test)]
mod split_tests {
    use super::*;
    use rand::SeedableRng;

    fn toy() -> Dataset<f64> {
        // Class 0 has 5 rows, class 1 has 4; the value of a row is its index.
        let labels = vec![0, 1, 0, 1, 0, 1, 0, 1, 0];
        Dataset {
            inputs: Array2::from_shape_fn((9, 1), |(i, _)| i as f64),
            labels,
            class_names: vec!["a".into(), "b".into()],
            image_size: None,
        }
    }

    #[test]
    fn split_takes_n_per_class_and_is_seeded() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (train, test) = split_per_class(&toy(), 2, &mut rng).unwrap();
        assert_eq!(test.class_counts(), vec![2, 2]);
        assert_eq!(train.class_counts(), vec![3, 2]);
        // Every row lands in exactly one part.
        let mut all: Vec<f64> = train
            .inputs
            .iter()
            .chain(test.inputs.iter())
            .copied()
            .collect();
        all.sort_by(f64::total_cmp);
        assert_eq!(all, (0..9).map(|i| i as f64).collect::<Vec<_>>());
        let again =
            split_per_class(&toy(), 2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)).unwrap();
        assert_eq!(again.1.inputs, test.inputs);
    }

    #[test]
    fn split_refuses_a_class_too_small() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let e = split_per_class(&toy(), 4, &mut rng)
            .unwrap_err()
            .to_string();
        assert!(e.contains("'b'") && e.contains("4 examples"), "{e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn tiny() -> Dataset<f64> {
        Dataset {
            inputs: array![[0.0, 0.1], [1.0, 1.1], [2.0, 2.1]],
            labels: vec![0, 1, 1],
            class_names: vec!["a".into(), "b".into()],
            image_size: Some((1, 2)),
        }
    }

    #[test]
    fn accessors_and_subset() {
        let d = tiny();
        assert_eq!((d.len(), d.n_features(), d.n_classes()), (3, 2, 2));
        assert_eq!(d.class_counts(), vec![1, 2]);
        let s = d.subset(&[2, 0]);
        assert_eq!(s.labels, vec![1, 0]);
        assert_eq!(s.inputs, array![[2.0, 2.1], [0.0, 0.1]]);
        assert!(s.validate().is_ok());
    }

    #[test]
    fn mirror_images_reverse_each_row_of_pixels_and_keep_the_channels() {
        // 2x3 RGB: pixel (y, x) holds (10y + x, 100 + 10y + x, 200 + 10y + x).
        let pixel = |y: usize, x: usize| {
            let v = (10 * y + x) as f64;
            [v, 100.0 + v, 200.0 + v]
        };
        let row: Vec<f64> = (0..2)
            .flat_map(|y| (0..3).flat_map(move |x| pixel(y, x)))
            .collect();
        let d = Dataset {
            inputs: Array2::from_shape_vec((1, 18), row.clone()).unwrap(),
            labels: vec![1],
            class_names: vec!["a".into(), "b".into()],
            image_size: Some((2, 3)),
        };
        let m = d.with_mirror_images().unwrap();
        assert_eq!((m.len(), m.labels.clone()), (2, vec![1, 1]));
        assert_eq!(m.inputs.row(0).to_vec(), row);
        let expected: Vec<f64> = (0..2)
            .flat_map(|y| (0..3).rev().flat_map(move |x| pixel(y, x)))
            .collect();
        assert_eq!(m.inputs.row(1).to_vec(), expected);
        let twice = m.subset(&[1]).with_mirror_images().unwrap();
        assert_eq!(twice.inputs.row(1).to_vec(), row);
        let vectors = Dataset {
            image_size: None,
            ..tiny()
        };
        assert!(matches!(
            vectors.with_mirror_images(),
            Err(Error::InvalidParameter(_))
        ));
    }

    #[test]
    fn validate_catches_broken_invariants() {
        let mut d = tiny();
        d.labels[0] = 2;
        assert!(matches!(d.validate(), Err(Error::Shape(_))));
        let mut d = tiny();
        d.labels.pop();
        assert!(d.validate().is_err());
        let mut d = tiny();
        d.image_size = Some((2, 2));
        assert!(d.validate().is_err());
        let mut d = tiny();
        d.inputs[[0, 0]] = f64::NAN;
        assert!(d.validate().is_err());
    }

    #[test]
    fn image_to_input_scales_and_resizes() {
        // A constant image stays constant under any normalised resampling kernel.
        let img = image::GrayImage::from_pixel(7, 5, image::Luma([51]));
        let v: Vec<f32> = image_to_input(&img, 4);
        assert_eq!(v.len(), 16);
        // 51/255 = 0.2 exactly in decimal.
        assert!(v.iter().all(|&x| (x - 0.2).abs() < 1e-6));
        // Same size: identity, row-major.
        let img = image::GrayImage::from_fn(2, 2, |x, y| image::Luma([(y * 2 + x) as u8 * 85]));
        let v: Vec<f64> = image_to_input(&img, 2);
        assert_eq!(v, vec![0.0, 85.0 / 255.0, 170.0 / 255.0, 1.0]);
    }

    #[test]
    fn rgb_rows_have_channels_last() {
        // Pixel (x, y) = (10x + y, 100 + x, 200 + y), row-major, R G B for each pixel.
        let img = image::RgbImage::from_fn(2, 2, |x, y| {
            image::Rgb([(10 * x + y) as u8, (100 + x) as u8, (200 + y) as u8])
        });
        let v: Vec<f64> = rgb_image_to_input(&img, 2);
        let expect: Vec<f64> = [0, 100, 200, 10, 101, 200, 1, 100, 201, 11, 101, 201]
            .iter()
            .map(|&p| f64::from(p) / 255.0)
            .collect();
        assert_eq!(v, expect);
        // Each channel is resized like a gray image of that channel.
        let img =
            image::RgbImage::from_fn(9, 7, |x, y| image::Rgb([(x * 20) as u8, (y * 30) as u8, 7]));
        let v: Vec<f32> = rgb_image_to_input(&img, 4);
        let red = image::GrayImage::from_fn(9, 7, |x, _| image::Luma([(x * 20) as u8]));
        let reds: Vec<f32> = v.iter().step_by(3).copied().collect();
        assert_eq!(reds, image_to_input::<f32>(&red, 4));
        let d = Dataset {
            inputs: Array2::from_shape_vec((1, 48), v).unwrap(),
            labels: vec![0],
            class_names: vec!["a".into()],
            image_size: Some((4, 4)),
        };
        assert_eq!(d.channels(), 3);
        assert!(d.validate().is_ok());
    }
}
