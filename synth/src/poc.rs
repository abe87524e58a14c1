//! The proof-of-concept data set of the thesis (section 4.1): noisy shapes (Figure 5) and
//! the corresponding noisy patterns (Figure 6) for training, and the same with "excessive"
//! noise for testing (Figures 7 and 8).
//!
//! Generation is serial and deterministic: the caller's RNG draws one seed per set (shapes
//! train, shapes test, patterns train, patterns test, in that order), each set's seed drives
//! a ChaCha8 stream that draws one seed per sample, and each sample is drawn from its own
//! ChaCha8 stream (jitter first, then noise). So the same master seed always gives the same
//! bytes, a sample's content does not depend on how many samples come after it, and changing
//! the training counts leaves the test sets unchanged. Any later parallelisation can keep
//! the per-sample seeds and so the bytes.

use crate::canvas::Canvas;
use crate::error::{Result, SynthError};
use crate::jitter::{JitterConfig, Transform};
use crate::noise::NoiseConfig;
use crate::patterns::render_pattern;
use crate::shapes::Shape;
use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Everything that defines a proof-of-concept data set (apart from the seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PocConfig {
    /// Training samples per class (for shapes and for patterns alike).
    pub train_per_class: usize,
    /// Test samples per class.
    pub test_per_class: usize,
    /// Side of the square images; the thesis' auto-encoders take 2500 inputs, i.e. 50 × 50.
    pub size: u32,
    /// Noise on the training sets (Figures 5 and 6).
    pub train_noise: NoiseConfig,
    /// Noise on the test sets (Figures 7 and 8).
    pub test_noise: NoiseConfig,
    /// Geometric variation, the same for every set.
    pub jitter: JitterConfig,
}

impl Default for PocConfig {
    /// 100 training and 30 test images per class, 50 × 50, [`NoiseConfig::TRAIN`] and
    /// [`NoiseConfig::TEST`], default jitter. The thesis does not state its counts.
    fn default() -> Self {
        PocConfig {
            train_per_class: 100,
            test_per_class: 30,
            size: 50,
            train_noise: NoiseConfig::TRAIN,
            test_noise: NoiseConfig::TEST,
            jitter: JitterConfig::default(),
        }
    }
}

impl PocConfig {
    /// Checks every field; the message names the one that is wrong.
    pub fn validate(&self) -> Result<()> {
        // Nine boxes of at least 3 px each, so that a pattern is more than a dot.
        if self.size < 9 {
            return Err(SynthError::InvalidConfig(format!(
                "size = {} must be at least 9",
                self.size
            )));
        }
        self.train_noise.validate("train_noise")?;
        self.test_noise.validate("test_noise")?;
        self.jitter.validate()
    }
}

/// One image and its class index (0..9, see [`Shape::ALL`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub image: GrayImage,
    pub label: usize,
}

impl Sample {
    /// The pixels as `f32` in [0, 1], row-major (byte / 255).
    pub fn pixels_f32(&self) -> Vec<f32> {
        self.image
            .as_raw()
            .iter()
            .map(|&b| f32::from(b) / 255.0)
            .collect()
    }
}

/// Which of the two proof-of-concept modalities.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A shape filling the canvas (Figure 5).
    Shapes,
    /// A shape in its box of the 3 × 3 grid (Figure 6).
    Patterns,
}

impl Kind {
    /// The folder name: `shapes` or `patterns`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Shapes => "shapes",
            Kind::Patterns => "patterns",
        }
    }
}

/// The four sets of the proof of concept, each ordered class by class (class 0's samples
/// first). Sample `i` of class `k` in `shapes_*` and in `patterns_*` share the label `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct PocData {
    pub config: PocConfig,
    /// The master seed, when the data came from [`generate_poc_seeded`].
    pub seed: Option<u64>,
    pub shapes_train: Vec<Sample>,
    pub shapes_test: Vec<Sample>,
    pub patterns_train: Vec<Sample>,
    pub patterns_test: Vec<Sample>,
}

impl PocData {
    /// The four sets with their kind and split name, in writing order.
    pub fn sets(&self) -> [(Kind, &'static str, &[Sample]); 4] {
        [
            (Kind::Shapes, "train", &self.shapes_train),
            (Kind::Shapes, "test", &self.shapes_test),
            (Kind::Patterns, "train", &self.patterns_train),
            (Kind::Patterns, "test", &self.patterns_test),
        ]
    }
}

/// Generates the four sets from `rng` (see the module header for the order of draws).
pub fn generate_poc(cfg: &PocConfig, rng: &mut impl Rng) -> Result<PocData> {
    cfg.validate()?;
    let seeds: [u64; 4] = [rng.random(), rng.random(), rng.random(), rng.random()];
    let set = |kind, per_class, noise, seed| generate_set(cfg, kind, per_class, noise, seed);
    Ok(PocData {
        config: cfg.clone(),
        seed: None,
        shapes_train: set(
            Kind::Shapes,
            cfg.train_per_class,
            &cfg.train_noise,
            seeds[0],
        ),
        shapes_test: set(Kind::Shapes, cfg.test_per_class, &cfg.test_noise, seeds[1]),
        patterns_train: set(
            Kind::Patterns,
            cfg.train_per_class,
            &cfg.train_noise,
            seeds[2],
        ),
        patterns_test: set(
            Kind::Patterns,
            cfg.test_per_class,
            &cfg.test_noise,
            seeds[3],
        ),
    })
}

/// [`generate_poc`] from a ChaCha8 RNG seeded with `seed`; the seed is kept in the result
/// (and written to `synth.json`).
pub fn generate_poc_seeded(cfg: &PocConfig, seed: u64) -> Result<PocData> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = generate_poc(cfg, &mut rng)?;
    data.seed = Some(seed);
    Ok(data)
}

/// `per_class` samples of each of the nine classes, class by class.
fn generate_set(
    cfg: &PocConfig,
    kind: Kind,
    per_class: usize,
    noise: &NoiseConfig,
    seed: u64,
) -> Vec<Sample> {
    let mut set_rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(9 * per_class);
    for shape in Shape::ALL {
        for _ in 0..per_class {
            let mut rng = ChaCha8Rng::seed_from_u64(set_rng.random());
            let t = cfg.jitter.sample(&mut rng);
            let mut canvas = draw(kind, shape, cfg.size, &t);
            noise.apply(&mut canvas, &mut rng);
            out.push(Sample {
                image: canvas.to_gray(),
                label: shape.index(),
            });
        }
    }
    out
}

/// The noiseless drawing of `shape` for `kind`, transformed by `t`.
pub fn draw(kind: Kind, shape: Shape, size: u32, t: &Transform) -> Canvas {
    match kind {
        Kind::Shapes => {
            let mut c = Canvas::black(size, size);
            let all = c.bounds();
            shape.render(&mut c, all, t);
            c
        }
        Kind::Patterns => render_pattern(size, shape.index(), t),
    }
}
