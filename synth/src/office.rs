//! The office-object data set standing in for the thesis' 250–300 Google images per class
//! (section 4.2, Figure 12, Table 1): eight classes — sink, stairs, printer, fridge, sofa,
//! chair, table, monitor, in that order (class indices 0..8) — drawn procedurally as grey
//! objects on 50 × 50 images for the 2500-300-300-8 classifier.
//!
//! # What varies
//!
//! Each sample draws, from its own ChaCha8 stream (see below), in this order:
//!
//! 1. **Background** (training images only): a uniform grey level 0.75 ± 0.15·v, then clutter
//!    of strength `clutter` ([`paint_clutter`]: a gradient of up to 0.3·clutter
//!    peak-to-peak and up to 8 faint rectangles / lines).
//! 2. **Shape proportions**: the class' parameters (see [`crate::objects`] for the ranges:
//!    fridge height/width, sofa back and arm heights, table legs and height, monitor aspect
//!    and stand, step count, printer tray, chair back, sink basin and tap, …) and variants
//!    (side / front / office chair, pedestal / cabinet / wall sink, …).
//! 3. **Pose** ([`Pose`]): mirrored left-right with probability 0.5·v, horizontal shear
//!    ±0.25·v, rotation ±4°·v, horizontal squeeze 1 ± 0.2·v, size (the larger side of the
//!    posed object fills 0.825 ± 0.125·v of the box) and position (at 0.5 ± 0.2·v of the
//!    slack left by the size along each axis: mostly centred, as in product photos).
//! 4. **Look** ([`Style`]): body tone = local background mean ∓ 0.25–0.6 (darker, except
//!    lighter with probability 0.2·v; flipped if it would leave [0, 1]), detail tone = body ± 0.15–0.45
//!    (either way), outlined instead of filled with probability 0.3·v, outline 1–3 px on a
//!    50-px box (scaled with the box).
//! 5. **Noise** ([`NoiseConfig`], training images only), after everything else.
//!
//! `v` is [`OfficeConfig::variation`]: 0 gives every class' canonical drawing (centred,
//! upright, filled, darker than the background), 1 the full ranges.
//!
//! At the defaults a Euclidean nearest-class-mean classifier scores about 0.45 (chance is
//! 0.125) and a linear softmax on the raw pixels about 0.72: separable, not trivially.
//!
//! # Determinism
//!
//! [`generate_office`] draws eight class seeds from the caller's RNG; each class seed drives
//! a ChaCha8 stream that draws one seed per sample, and each sample is drawn from its own
//! ChaCha8 stream. So the same seed gives the same bytes, and sample `i` of a class does not
//! depend on `per_class` or on the other classes.

use crate::canvas::{Canvas, Rect};
pub use crate::class::OfficeClass;
use crate::clutter::{fill, paint_clutter};
use crate::error::{Result, SynthError};
use crate::noise::NoiseConfig;
use crate::objects::{strokes, Vary};
use crate::poc::Sample;
use crate::sketch::{paint, Placement, Pose, Style};
use crate::write::{remove_if_present, write_json, write_png};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Everything that defines an office data set (apart from the seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OfficeConfig {
    /// Samples per class; the thesis had 274–279 (Table 1), so 280 by default.
    pub per_class: usize,
    /// Side of the square images; 50 for the thesis' 2500 inputs.
    pub size: u32,
    /// Pixel noise, applied last.
    pub noise: NoiseConfig,
    /// Background clutter strength in [0, 1].
    pub clutter: f64,
    /// Shape / pose / look variation strength in [0, 1] (see the module header).
    pub variation: f64,
}

impl OfficeConfig {
    /// Mild noise for the office images: σ = 0.05 and 1 % salt and pepper. The thesis' images
    /// were photographs, not noisy drawings; a little noise keeps flat regions from being
    /// exactly flat.
    pub const NOISE: NoiseConfig = NoiseConfig {
        salt_pepper: 0.01,
        gaussian_sigma: 0.05,
    };

    /// Checks every field; the message names the one that is wrong.
    pub fn validate(&self) -> Result<()> {
        // Below 16 px the thinnest parts (legs, seams) vanish.
        if self.size < 16 {
            return Err(invalid(format!("size = {} must be at least 16", self.size)));
        }
        unit("clutter", self.clutter)?;
        unit("variation", self.variation)?;
        self.noise.validate("noise")
    }
}

impl Default for OfficeConfig {
    /// 280 per class, 50 × 50, [`OfficeConfig::NOISE`], clutter 0.5, full variation.
    fn default() -> Self {
        OfficeConfig {
            per_class: 280,
            size: 50,
            noise: OfficeConfig::NOISE,
            clutter: 0.5,
            variation: 1.0,
        }
    }
}

pub(crate) fn invalid(msg: String) -> SynthError {
    SynthError::InvalidConfig(msg)
}

/// Checks that `v` is finite and in [0, 1].
pub(crate) fn unit(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(format!("{name} = {v} must lie in [0, 1]")))
    }
}

/// Draws one `class` object into `rect` of `canvas` over whatever is there, with proportions,
/// pose and look drawn from `rng` at variation strength `variation`. Only pixels of `rect`
/// change. Tones are chosen against the mean of `rect` as it is before drawing.
pub fn draw_object(
    canvas: &mut Canvas,
    rect: Rect,
    class: OfficeClass,
    variation: f64,
    rng: &mut impl Rng,
) {
    let mut r = Vary {
        rng,
        v: variation.clamp(0.0, 1.0),
    };
    let parts = strokes(class, &mut r);
    let pose = sample_pose(&mut r);
    let style = sample_style(mean(canvas, rect), rect, &mut r);
    let place = Placement::fit(&parts, &pose, rect);
    paint(canvas, rect, &parts, &place, &style);
}

/// One training image of `class`: background, clutter, object filling the whole canvas,
/// noise (in that order, from `rng`).
pub fn render_object(class: OfficeClass, cfg: &OfficeConfig, rng: &mut impl Rng) -> Canvas {
    let mut c = Canvas::black(cfg.size, cfg.size);
    let all = c.bounds();
    let bg = Vary {
        rng: &mut *rng,
        v: cfg.variation,
    }
    .range(BG_LO, BG_HI) as f32;
    fill(&mut c, all, bg);
    paint_clutter(&mut c, all, cfg.clutter, rng);
    draw_object(&mut c, all, class, cfg.variation, rng);
    cfg.noise.apply(&mut c, rng);
    c
}

// The calibration below was measured with a Euclidean nearest-class-mean classifier (40
// training / 20 test samples per class, training seeds 1..3 with test seeds 101..103): with a
// background anywhere in 0.15..0.85, polarity 50/50 and the object anywhere in its slack, it
// scored 0.14-0.28, near chance; position was the largest factor. With these values it
// scores 0.38-0.53 (0.42 with the seeds of `tests/office.rs`) and a
// linear softmax on the raw pixels (250 / 25 per class) about 0.72, close to the thesis'
// 71.5-77 % (Table 1).

/// Training backgrounds are light, like the product photos of Figure 12.
const BG_LO: f64 = 0.6;
const BG_HI: f64 = 0.9;
/// Objects are darker than their background except with this probability (times v).
const LIGHTER_P: f64 = 0.2;
/// The object's place in its slack is 0.5 ± (0.5 - AT_LO)·v: mostly centred, as in photos.
const AT_LO: f64 = 0.3;

fn sample_pose<R: Rng>(r: &mut Vary<R>) -> Pose {
    Pose {
        mirror: r.chance(0.5),
        shear: r.range(-0.25, 0.25),
        rotation: r.range(-4.0, 4.0).to_radians(),
        squeeze: r.range(0.8, 1.2),
        fill: r.range(0.7, 0.95),
        at: (r.range(AT_LO, 1.0 - AT_LO), r.range(AT_LO, 1.0 - AT_LO)),
    }
}

fn sample_style<R: Rng>(bg: f32, rect: Rect, r: &mut Vary<R>) -> Style {
    let contrast = r.range(0.25, 0.6) as f32;
    let lighter = r.chance(LIGHTER_P);
    let body = offset_tone(bg, contrast, !lighter);
    let (dc, dsign) = (r.range(0.15, 0.45) as f32, r.rng.random::<bool>());
    // At v = 0 the detail is darker than the body (screens, slots, seams).
    let detail = offset_tone(body, dc, r.v == 0.0 || dsign);
    let outline = r.chance(0.3);
    let width = r.range(1.0, 3.0) * f64::from(rect.w.min(rect.h)) / 50.0;
    Style {
        body,
        detail,
        outline_px: outline.then_some(width.max(1.0)),
        alpha: 1.0,
    }
}

/// `base ∓ amount` (minus when `down`), flipped to the other side if it would leave [0, 1].
fn offset_tone(base: f32, amount: f32, down: bool) -> f32 {
    let (lo, hi) = (base - amount, base + amount);
    let v = if down {
        if lo >= 0.0 {
            lo
        } else {
            hi
        }
    } else if hi <= 1.0 {
        hi
    } else {
        lo
    };
    v.clamp(0.0, 1.0)
}

/// The mean pixel of `rect` (0.5 for an empty rectangle).
fn mean(canvas: &Canvas, rect: Rect) -> f32 {
    let r = crate::sketch::intersect(rect, canvas.bounds());
    let n = r.w as usize * r.h as usize;
    if n == 0 {
        return 0.5;
    }
    let mut sum = 0.0f64;
    for py in r.y..r.y + r.h {
        for px in r.x..r.x + r.w {
            sum += f64::from(canvas.get(px, py));
        }
    }
    (sum / n as f64) as f32
}

/// `per_class` samples of each class, class by class (see the module header for the draws).
pub fn generate_office(cfg: &OfficeConfig, rng: &mut impl Rng) -> Result<Vec<Sample>> {
    cfg.validate()?;
    let class_seeds: [u64; 8] = std::array::from_fn(|_| rng.random());
    let mut out = Vec::with_capacity(8 * cfg.per_class);
    for (class, seed) in OfficeClass::ALL.into_iter().zip(class_seeds) {
        let mut class_rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..cfg.per_class {
            let mut rng = ChaCha8Rng::seed_from_u64(class_rng.random());
            out.push(Sample {
                image: render_object(class, cfg, &mut rng).to_gray(),
                label: class.index(),
            });
        }
    }
    Ok(out)
}

/// [`generate_office`] from a ChaCha8 RNG seeded with `seed`.
pub fn generate_office_seeded(cfg: &OfficeConfig, seed: u64) -> Result<Vec<Sample>> {
    generate_office(cfg, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// The name of the metadata file at the root of an office tree.
pub const OFFICE_META_FILE: &str = "office.json";

/// What `office.json` holds.
#[derive(Serialize)]
struct OfficeMeta<'a> {
    generator: &'static str,
    version: &'static str,
    reference: &'static str,
    seed: Option<u64>,
    classes: Vec<&'static str>,
    counts: Vec<usize>,
    config: &'a OfficeConfig,
}

/// Writes `samples` as `<out>/<class>/<index:04>.png` (numbered within each class) and then
/// `<out>/office.json` (config, seed, class names, counts per class). Every file is written
/// to a temporary and renamed into place; `office.json` is removed first and written last, so
/// its presence marks a complete tree. Returns the number of PNGs written.
pub fn write_office(
    out: &Path,
    cfg: &OfficeConfig,
    seed: Option<u64>,
    samples: &[Sample],
) -> Result<usize> {
    let meta_path = out.join(OFFICE_META_FILE);
    remove_if_present(&meta_path)?;
    let mut counts = vec![0usize; 8];
    for s in samples {
        let class = OfficeClass::from_index(s.label)
            .ok_or_else(|| invalid(format!("sample label {} out of 0..8", s.label)))?;
        let path = out
            .join(class.name())
            .join(format!("{:04}.png", counts[s.label]));
        counts[s.label] += 1;
        write_png(&path, &s.image)?;
    }
    let meta = OfficeMeta {
        generator: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        reference: "Modelling of a Bidirectional Network (2017), section 4.2, Figure 12",
        seed,
        classes: OfficeClass::ALL.iter().map(|c| c.name()).collect(),
        counts,
        config: cfg,
    };
    write_json(&meta_path, &meta)?;
    Ok(samples.len())
}
