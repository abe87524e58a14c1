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
//! 3. `background_per_scene` random localizer blocks ([`sample_blocks`]: blocks of the grid
//!    for a grid search) whose IoU with every
//!    object stays below `max_background_iou`, labelled background. A scene without objects
//!    (a room known to hold none of the classes) gives background blocks only.

use crate::data::model_io::Model;
use crate::data::Dataset;
use crate::experiments::config::{at_least_one, in_range};
use crate::vision::localize::{extract_blocks, sample_blocks, BlockBox, LocalizerConfig, Resample};
use crate::vision::scene::{channels_last, scene_blocks as cut_blocks, Scene};
use anyhow::{Context, Result};
use image::GrayImage;
use ndarray::{Array2, Axis};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A training scene and the boxes and classes of the objects it holds.
pub struct LabelledScene<'a> {
    /// Gray, or in colour for a detector of colour scenes.
    pub image: Scene<'a>,
    pub objects: Vec<(BlockBox, usize)>,
    /// Boxes that are no positives (objects too small to learn from, crowd regions) but
    /// that background blocks must stay clear of as of the objects.
    pub avoid: Vec<BlockBox>,
}

/// How many blocks of each kind are cut from each scene (see the [module docs](self); the
/// `[sampling]` table of `experiments/real_detector.toml`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSampling {
    pub crops_per_object: usize,
    pub crop_jitter: f64,
    pub near_misses_per_object: usize,
    pub near_miss_offset: f64,
    pub near_miss_scale: (f64, f64),
    pub background_per_scene: usize,
    pub max_background_iou: f64,
}

/// A block around `t` of its shape: its sides times one factor uniform in `scale`, its
/// centre shifted by up to `offset` of the side in x and y (of the width in x and the height
/// in y for a rectangle), kept inside the `w`×`h` scene (at least 8 pixels a side where the
/// scene allows). A square `t` gives a square block.
pub fn block_around(
    t: &BlockBox,
    scale: (f64, f64),
    offset: f64,
    w: u32,
    h: u32,
    rng: &mut impl Rng,
) -> BlockBox {
    let (tw, th) = (f64::from(t.w), f64::from(t.h));
    let f = rng.random_range(scale.0..=scale.1);
    let fit = |s0: f64, limit: u32| (s0 * f).round().max(8.0).min(f64::from(limit));
    let (bw, bh) = if t.w == t.h {
        let side = fit(tw, w.min(h));
        (side, side)
    } else {
        (fit(tw, w), fit(th, h))
    };
    let cx = f64::from(t.x) + tw / 2.0 + tw * rng.random_range(-offset..=offset);
    let cy = f64::from(t.y) + th / 2.0 + th * rng.random_range(-offset..=offset);
    let x = (cx - bw / 2.0).round().clamp(0.0, f64::from(w) - bw);
    let y = (cy - bh / 2.0).round().clamp(0.0, f64::from(h) - bh);
    BlockBox {
        x: x as u32,
        y: y as u32,
        w: bw as u32,
        h: bh as u32,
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
        (scene.objects.iter().map(|(t, _)| t))
            .chain(&scene.avoid)
            .all(|t| b.iou(t) < s.max_background_iou)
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
        let Some(&b) = sample_blocks(w, h, localizer, 1, rng)?.first() else {
            break;
        };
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

/// The detector's training set at `side×side` in `channels` channels (1, or 3 channels last,
/// [`crate::vision::scene`]: a colour scene's planes, a gray one's value in each): `objects`
/// (gray images of the object classes, unless `with_objects` is false) + the blocks of every
/// scene, with one more class, [`super::localizer::BACKGROUND`], after the object classes.
#[allow(clippy::too_many_arguments)]
pub fn detector_dataset(
    objects: &Dataset<f32>,
    with_objects: bool,
    scenes: &[LabelledScene],
    sampling: &BlockSampling,
    localizer: &LocalizerConfig,
    side: usize,
    channels: usize,
    rng: &mut impl Rng,
) -> Result<Dataset<f32>> {
    let background = objects.n_classes();
    let (mut rows, mut labels) = if with_objects {
        let gray = resized_objects(objects, side)?;
        (channels_last(&[&gray], channels), objects.labels.clone())
    } else {
        (Vec::new(), Vec::new())
    };
    for scene in scenes {
        let (blocks, block_labels) = scene_blocks(scene, sampling, localizer, background, rng)?;
        let cut = cut_blocks(scene.image, &blocks, side, channels, Resample::Area)?;
        // Room for them reserved fallibly: past a --max-memory above the machine's memory,
        // an error, not an abort.
        rows.try_reserve(cut.len()).map_err(|_| {
            crate::Error::InvalidParameter(format!(
                "the detector's training blocks: cannot allocate {} MiB more",
                (cut.len() * 4) >> 20
            ))
        })?;
        rows.extend(cut.iter().copied());
        labels.extend(block_labels);
    }
    let mut class_names = objects.class_names.clone();
    class_names.push(super::localizer::BACKGROUND.to_string());
    let n = labels.len();
    Ok(Dataset {
        inputs: Array2::from_shape_vec((n, side * side * channels), rows)
            .context("detector rows")?,
        labels,
        class_names,
        image_size: Some((side, side)),
    })
}

/// One round of hard-example mining: `cfg.blocks_per_scene` localizer blocks of every scene
/// are classified by `network`, and of those
/// - whose IoU with every object is below `cfg.max_negative_iou` but whose most probable
///   object class reaches `cfg.threshold` (false positives), labelled background, and
/// - whose IoU with an object is at least `cfg.min_positive_iou` but whose probability for
///   that object's class is below `cfg.threshold` (missed positives), labelled with it,
///
/// the `cfg.per_scene` most confident mistakes of each kind are returned, as rows of
/// `side×side` inputs (in the detector's channels: a colour scene's planes, or a gray block
/// given to each channel for an RGB model) with their labels and the network's inputs for them. `background` is the
/// background class; the scenes' blocks are drawn from `rng` scene after scene. A detector
/// with convolutional features classifies the blocks' features.
pub fn mine_hard_blocks(
    detector: &Model<f32>,
    scenes: &[LabelledScene],
    localizer: &LocalizerConfig,
    cfg: &MiningConfig,
    side: usize,
    background: usize,
    rng: &mut impl Rng,
) -> Result<MinedBlocks> {
    let channels = detector.preprocessing.channels();
    let (mut rows, mut labels) = (Vec::new(), Vec::new());
    let mut encoded: Vec<f32> = Vec::new();
    let width = detector.network.input_size();
    for scene in scenes {
        let (w, h) = scene.image.dimensions();
        let blocks = sample_blocks(w, h, localizer, cfg.blocks_per_scene, rng)?;
        let x = cut_blocks(scene.image, &blocks, side, channels, Resample::Area)?;
        let inputs = detector.inputs(x.view());
        let p = detector.network.predict_proba(inputs.view());
        let (mut negatives, mut positives) = (Vec::new(), Vec::new());
        for (i, (b, pi)) in blocks.iter().zip(p.axis_iter(Axis(0))).enumerate() {
            let best = scene
                .objects
                .iter()
                .map(|(t, c)| (b.iou(t), *c))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            if scene.avoid.iter().any(|t| b.iou(t) >= cfg.max_negative_iou) {
                continue; // on a box that is neither a positive nor background
            }
            match best {
                Some((iou, class)) if iou >= cfg.min_positive_iou => {
                    let pc = pi[class] as f64;
                    if pc < cfg.threshold {
                        positives.push((pc, i, class));
                    }
                }
                Some((iou, _)) if iou >= cfg.max_negative_iou => {}
                _ => {
                    let (pmax, _) = (0..background)
                        .map(|c| (pi[c] as f64, c))
                        .fold((0.0, 0), |a, v| if v.0 > a.0 { v } else { a });
                    if pmax >= cfg.threshold {
                        negatives.push((-pmax, i, background));
                    }
                }
            }
        }
        for mut found in [negatives, positives] {
            // The most confident mistakes first (lowest p for a missed positive, highest for
            // a false positive); ties by draw order.
            found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(_, i, label) in found.iter().take(cfg.per_scene) {
                rows.extend(x.row(i).iter().copied());
                encoded.extend(inputs.row(i).iter().copied());
                labels.push(label);
            }
        }
    }
    let n = labels.len();
    Ok(MinedBlocks {
        rows: Array2::from_shape_vec((n, side * side * channels), rows)?,
        inputs: Array2::from_shape_vec((n, width), encoded)?,
        labels,
    })
}

/// What [`mine_hard_blocks`] found.
pub struct MinedBlocks {
    /// The blocks as the detector's raw inputs.  (n, S²·channels)
    pub rows: Array2<f32>,
    /// The network's inputs for them (the rows themselves, or their features).  (n, inputs)
    pub inputs: Array2<f32>,
    pub labels: Vec<usize>,
}

/// `m.rounds` rounds of hard examples ([`mine_hard_blocks`] on `scenes`), each added to
/// `data` (raw rows in the detector's channels, as it was trained on) and followed by
/// `m.iterations` of fine-tuning of `trained`'s network (otherwise as `network`) on all of
/// `data`; draws from `rng`. The network's inputs for `data` are computed once and the mined
/// blocks' appended (the features are fixed while the network is fine-tuned, and each row's
/// features depend on that row only). Returns the number of blocks mined.
#[allow(clippy::too_many_arguments)]
pub fn mining_rounds(
    trained: &mut super::trained::Trained,
    data: &mut Dataset<f32>,
    scenes: &[LabelledScene],
    localizer: &LocalizerConfig,
    m: &MiningConfig,
    network: &crate::training::train::TrainConfig,
    rng: &mut impl Rng,
    obs: &mut dyn super::Observer,
) -> Result<usize> {
    let mut tune = network.clone();
    tune.finetune.max_iterations = m.iterations;
    let (side, _) = data.image_size.context("the detector's rows are images")?;
    let background = data.n_classes() - 1;
    let mut total = 0;
    let mut inputs: Option<Array2<f32>> = None;
    for round in 1..=m.rounds {
        let mined = mine_hard_blocks(&trained.model, scenes, localizer, m, side, background, rng)?;
        let labels = mined.labels;
        let negatives = labels.iter().filter(|&&l| l == background).count();
        obs.note(&format!(
            "detector: mining round {round}: {negatives} false positives and {} missed \
             positives join {} training images",
            labels.len() - negatives,
            data.len()
        ));
        total += labels.len();
        let inputs = match &mut inputs {
            Some(x) => x,
            None => inputs.insert(trained.model.inputs(data.inputs.view()).into_owned()),
        };
        inputs.append(Axis(0), mined.inputs.view())?;
        data.inputs.append(Axis(0), mined.rows.view())?;
        data.labels.extend(labels);
        let report = crate::training::train::finetune(
            &mut trained.model.network,
            inputs.view(),
            &data.labels,
            &tune,
            rng,
            obs,
        )?;
        trained.report.stages.push(report);
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::activation::Transfer;
    use crate::network::autoencoder::SparseAutoencoder;
    use crate::network::softmax::Softmax;
    use crate::vision::localize::random_blocks;
    use ndarray::{Array1, Array2};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A 2-class + background detector on `side²` inputs that ignores its input and gives
    /// the probabilities `softmax(logits)` to every block.
    fn constant_network(
        side: usize,
        logits: [f32; 3],
    ) -> crate::network::stack::StackedNetwork<f32> {
        let visible = side * side;
        let ae = SparseAutoencoder {
            w1: Array2::zeros((1, visible)),
            b1: Array1::zeros(1),
            w2: Array2::zeros((visible, 1)),
            b2: Array1::zeros(visible),
            decoder: Transfer::Logsig,
        };
        let head = Softmax {
            w: Array2::zeros((3, 1)),
            b: Array1::from(logits.to_vec()),
        };
        crate::network::stack::StackedNetwork::new(vec![ae], head).unwrap()
    }

    fn mine(logits: [f32; 3], per_scene: usize) -> (Vec<f32>, Vec<usize>, Vec<BlockBox>) {
        let image = GrayImage::from_pixel(100, 100, image::Luma([128]));
        let object = BlockBox {
            x: 20,
            y: 20,
            w: 50,
            h: 50,
        };
        let scene = LabelledScene {
            image: Scene::Gray(&image),
            objects: vec![(object, 1)],
            avoid: vec![],
        };
        let localizer = LocalizerConfig {
            min_block: 0.2,
            max_block: 0.9,
            ..Default::default()
        };
        let cfg = MiningConfig {
            rounds: 1,
            blocks_per_scene: 400,
            threshold: 0.9,
            max_negative_iou: 0.3,
            min_positive_iou: 0.6,
            per_scene,
            iterations: 1,
        };
        let side = 4;
        let net = constant_network(side, logits);
        let seed = 7;
        let model = Model {
            network: net,
            class_names: vec!["a".into(), "b".into(), "background".into()],
            preprocessing: crate::data::model_io::Preprocessing::image(side, side, "catmull-rom"),
            training: serde_json::json!({}),
            features: None,
        };
        let mined = mine_hard_blocks(
            &model,
            &[scene],
            &localizer,
            &cfg,
            side,
            2,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
        .unwrap();
        let (rows, labels) = (mined.rows.iter().copied().collect::<Vec<_>>(), mined.labels);
        assert_eq!(
            mined.inputs, mined.rows,
            "a dense detector's inputs are its rows"
        );
        let blocks = random_blocks(
            100,
            100,
            &localizer,
            400,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
        .unwrap();
        assert_eq!(rows.len(), labels.len() * side * side);
        (rows, labels, blocks)
    }

    #[test]
    fn a_detector_sure_of_the_wrong_class_yields_both_kinds_of_mistakes() {
        // p(class 0) ≈ 1 everywhere: every block clear of the object is a false positive,
        // every tight block a missed positive of class 1.
        let (_, labels, blocks) = mine([10.0, 0.0, 0.0], 5);
        let object = BlockBox {
            x: 20,
            y: 20,
            w: 50,
            h: 50,
        };
        let clear = blocks.iter().filter(|b| b.iou(&object) < 0.3).count();
        let tight = blocks.iter().filter(|b| b.iou(&object) >= 0.6).count();
        assert!(
            clear >= 5 && tight >= 5,
            "{clear} clear, {tight} tight blocks"
        );
        assert_eq!(labels.iter().filter(|&&l| l == 2).count(), 5);
        assert_eq!(labels.iter().filter(|&&l| l == 1).count(), 5);
        assert_eq!(labels.len(), 10);
    }

    #[test]
    fn blocks_around_a_rectangle_keep_its_shape_and_stay_inside() {
        let t = BlockBox {
            x: 40,
            y: 30,
            w: 60,
            h: 20,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let b = block_around(&t, (0.8, 1.2), 0.3, 160, 120, &mut rng);
            assert!(b.x + b.w <= 160 && b.y + b.h <= 120, "{b:?}");
            let ratio = f64::from(b.w) / f64::from(b.h);
            assert!((ratio - 3.0).abs() < 0.35, "{b:?}");
        }
        // A square stays a square, however close to the border.
        let sq = BlockBox {
            x: 0,
            y: 0,
            w: 50,
            h: 50,
        };
        let b = block_around(&sq, (1.5, 2.0), 0.7, 160, 120, &mut rng);
        assert_eq!(b.w, b.h);
    }

    #[test]
    fn each_kind_of_mistake_is_mined_on_its_own() {
        // Background everywhere: right clear of the object, a miss on the tight blocks.
        let (_, labels, _) = mine([0.0, 0.0, 10.0], 5);
        assert_eq!(labels, vec![1; 5], "tight blocks missed, nothing else");
        // Class 1 everywhere: right on the tight blocks, false positives clear of it.
        let (_, labels, _) = mine([0.0, 10.0, 0.0], 3);
        assert_eq!(
            labels,
            vec![2; 3],
            "clear blocks called class 1, nothing else"
        );
    }
}

/// Hard-example mining ("bootstrapping": K.-K. Sung, T. Poggio, *Example-based learning for
/// view-based human face detection*, IEEE PAMI 20(1), 1998; N. Dalal, B. Triggs, *Histograms
/// of oriented gradients for human detection*, CVPR 2005): the trained detector runs over
/// the training scenes, and the blocks it gets wrong join its training set before it is
/// fine-tuned again.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MiningConfig {
    /// Mining rounds, each followed by `iterations` of fine-tuning.
    pub rounds: usize,
    /// Localizer blocks classified per training scene and round.
    pub blocks_per_scene: usize,
    /// A block with IoU below `max_negative_iou` with every object that the detector gives
    /// an object class at least this probability is a false positive.
    pub threshold: f64,
    pub max_negative_iou: f64,
    /// A block with IoU at least `min_positive_iou` with an object whose probability for
    /// that object's class is below `threshold` is a missed positive.
    pub min_positive_iou: f64,
    /// At most this many false positives and this many missed positives per scene and
    /// round (the most confident mistakes first).
    pub per_scene: usize,
    /// Fine-tuning iterations after each round.
    pub iterations: usize,
}

pub(crate) fn yes() -> bool {
    true
}

impl MiningConfig {
    /// Checks every range.
    pub fn validate(&self) -> crate::Result<()> {
        at_least_one("detector.mining.blocks_per_scene", self.blocks_per_scene)?;
        at_least_one("detector.mining.per_scene", self.per_scene)?;
        at_least_one("detector.mining.iterations", self.iterations)?;
        in_range("detector.mining.threshold", self.threshold, 0.0, 1.0)?;
        in_range(
            "detector.mining.max_negative_iou",
            self.max_negative_iou,
            0.0,
            1.0,
        )?;
        in_range(
            "detector.mining.min_positive_iou",
            self.min_positive_iou,
            self.max_negative_iou,
            1.0,
        )
    }
}
