//! The training set of the localizer's classifier (the "detector"): whole-object images plus
//! blocks cut from training scenes the way the localizer cuts them, with one more class,
//! "background" (thesis section 4.2, Figure 14: a classifier trained on whole objects calls
//! almost any block of a cluttered scene some object, so the blocks that hold none must be
//! shown to it as such).
//!
//! For each scene, in this order (the draws of the `rng`, scene after scene):
//! 1. `crops_per_object` tight crops of every object, jittered by ± `crop_jitter` of its side
//!    in position and size, labelled with the object's class;
//! 2. `near_misses_per_object` blocks around every object (centre shifted by up to
//!    `near_miss_offset` of its side, side scaled by `near_miss_scale`) whose IoU with every
//!    object stays below `max_background_iou`, labelled background;
//! 3. `background_per_scene` random localizer blocks ([`random_blocks`]) whose IoU with every
//!    object stays below `max_background_iou`, labelled background. A scene without objects
//!    (a room known to hold none of the classes) gives background blocks only.

use anyhow::{Context, Result};
use bidirnet::data::Dataset;
use bidirnet::localize::{extract_blocks, random_blocks, BlockBox, LocalizerConfig, Resample};
use image::GrayImage;
use ndarray::Array2;
use rand::Rng;

/// A training scene and the boxes and classes of the objects it holds.
pub struct LabelledScene<'a> {
    pub image: &'a GrayImage,
    pub objects: Vec<(BlockBox, usize)>,
}

/// How many blocks of each kind are cut from each scene (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct BlockSampling {
    pub crops_per_object: usize,
    pub crop_jitter: f64,
    pub near_misses_per_object: usize,
    pub near_miss_offset: f64,
    pub near_miss_scale: (f64, f64),
    pub background_per_scene: usize,
    pub max_background_iou: f64,
}

/// A square block around `t`: its side `t.w` times a factor uniform in `scale`, its centre
/// shifted by up to `offset` of the side in x and y, kept inside the `w`×`h` scene.
pub fn block_around(
    t: &BlockBox,
    scale: (f64, f64),
    offset: f64,
    w: u32,
    h: u32,
    rng: &mut impl Rng,
) -> BlockBox {
    let s0 = t.w as f64;
    let side = (s0 * rng.random_range(scale.0..=scale.1))
        .round()
        .clamp(8.0, w.min(h) as f64);
    let cx = t.x as f64 + s0 / 2.0 + s0 * rng.random_range(-offset..=offset);
    let cy = t.y as f64 + s0 / 2.0 + s0 * rng.random_range(-offset..=offset);
    let x = (cx - side / 2.0).round().clamp(0.0, w as f64 - side);
    let y = (cy - side / 2.0).round().clamp(0.0, h as f64 - side);
    BlockBox {
        x: x as u32,
        y: y as u32,
        w: side as u32,
        h: side as u32,
    }
}

/// The blocks of one scene and their labels (`background` for steps 2 and 3).
fn scene_blocks(
    scene: &LabelledScene,
    s: &BlockSampling,
    localizer: &LocalizerConfig,
    background: usize,
    rng: &mut impl Rng,
) -> Result<(Vec<BlockBox>, Vec<usize>)> {
    let (w, h) = scene.image.dimensions();
    let (mut blocks, mut labels) = (Vec::new(), Vec::new());
    let jitter = (1.0 - s.crop_jitter, 1.0 + s.crop_jitter);
    for (b, label) in &scene.objects {
        for _ in 0..s.crops_per_object {
            blocks.push(block_around(b, jitter, s.crop_jitter, w, h, rng));
            labels.push(*label);
        }
    }
    let clear = |b: &BlockBox| {
        scene
            .objects
            .iter()
            .all(|(t, _)| b.iou(t) < s.max_background_iou)
    };
    for (t, _) in &scene.objects {
        let mut misses = 0;
        for _ in 0..100 * s.near_misses_per_object {
            if misses == s.near_misses_per_object {
                break;
            }
            let b = block_around(t, s.near_miss_scale, s.near_miss_offset, w, h, rng);
            if clear(&b) {
                blocks.push(b);
                labels.push(background);
                misses += 1;
            }
        }
    }
    let (mut found, mut tries) = (0, 0);
    while found < s.background_per_scene && tries < 100 * s.background_per_scene.max(1) {
        tries += 1;
        let b = random_blocks(w, h, localizer, 1, rng)?[0];
        if clear(&b) {
            blocks.push(b);
            labels.push(background);
            found += 1;
        }
    }
    Ok((blocks, labels))
}

/// The images of `objects` resized to `side×side`: each row back to 8 bits, then the
/// localizer's area resampling, so that object images and scene blocks meet the same filter.
fn resized_objects(objects: &Dataset<f32>, side: usize) -> Result<Vec<f32>> {
    let (h, w) = objects
        .image_size
        .context("the detector's object data must be images")?;
    if (h, w) == (side, side) {
        return Ok(objects.inputs.iter().copied().collect());
    }
    let whole = [BlockBox {
        x: 0,
        y: 0,
        w: w as u32,
        h: h as u32,
    }];
    let mut rows = Vec::with_capacity(objects.len() * side * side);
    for row in objects.inputs.rows() {
        let pixels = row
            .iter()
            .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8);
        let img = GrayImage::from_vec(w as u32, h as u32, pixels.collect())
            .context("an object image row")?;
        rows.extend(extract_blocks::<f32>(&img, &whole, side, Resample::Area)?.iter());
    }
    Ok(rows)
}

/// The detector's training set at `side×side`: `objects` (images of the object classes, unless
/// `with_objects` is false) + the blocks of every scene, with one more class,
/// [`super::localize::BACKGROUND`], after the object classes.
pub fn detector_dataset(
    objects: &Dataset<f32>,
    with_objects: bool,
    scenes: &[LabelledScene],
    sampling: &BlockSampling,
    localizer: &LocalizerConfig,
    side: usize,
    rng: &mut impl Rng,
) -> Result<Dataset<f32>> {
    let background = objects.n_classes();
    let (mut rows, mut labels) = if with_objects {
        (resized_objects(objects, side)?, objects.labels.clone())
    } else {
        (Vec::new(), Vec::new())
    };
    for scene in scenes {
        let (blocks, block_labels) = scene_blocks(scene, sampling, localizer, background, rng)?;
        rows.extend(
            extract_blocks::<f32>(scene.image, &blocks, side, Resample::Area)?
                .iter()
                .copied(),
        );
        labels.extend(block_labels);
    }
    let mut class_names = objects.class_names.clone();
    class_names.push(super::localize::BACKGROUND.to_string());
    let n = labels.len();
    Ok(Dataset {
        inputs: Array2::from_shape_vec((n, side * side), rows).context("detector rows")?,
        labels,
        class_names,
        image_size: Some((side, side)),
    })
}
