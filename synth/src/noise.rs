//! Pixel noise of the thesis' proof of concept (section 4.1): "salt and pepper and Gaussian
//! noise", moderate for the training images (Figures 5 and 6) and "excessive" for the test
//! images (Figures 7 and 8).
//!
//! Gaussian noise is added first and the result clipped to [0, 1]; salt-and-pepper is applied
//! last, so its pixels are exactly 0 or 1 (as with MATLAB's `imnoise`, which the thesis'
//! figures resemble). Densities and σ are in the [0, 1] intensity scale.

use crate::canvas::Canvas;
use crate::error::{Result, SynthError};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How much noise to add to one image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Fraction of pixels replaced by black or white (half each, on average).
    pub salt_pepper: f64,
    /// Standard deviation of the additive zero-mean Gaussian noise.
    pub gaussian_sigma: f64,
}

impl Default for NoiseConfig {
    /// The training noise, [`NoiseConfig::TRAIN`].
    fn default() -> Self {
        NoiseConfig::TRAIN
    }
}

impl NoiseConfig {
    /// No noise.
    pub const NONE: NoiseConfig = NoiseConfig {
        salt_pepper: 0.0,
        gaussian_sigma: 0.0,
    };

    /// Training noise: the defaults of MATLAB's `imnoise` (salt & pepper density 0.05,
    /// Gaussian variance 0.01, i.e. σ = 0.1). The thesis does not state its values; these are
    /// what a 2017 MATLAB reproduction most plausibly used, and Figure 5's shapes remain
    /// clearly visible under them.
    pub const TRAIN: NoiseConfig = NoiseConfig {
        salt_pepper: 0.05,
        gaussian_sigma: 0.1,
    };

    /// Test ("excessive") noise: 80 % of the pixels replaced by salt or pepper, σ = 0.3 on
    /// the rest. Chosen so that a nearest-clean-template classifier (correlation with the nine
    /// clean shapes, `tests/classify.rs`) errs visibly while staying far above chance: with
    /// the default jitter it scores ≈ 0.85 on shapes and 0.88–0.95 on patterns (seeds 1 and
    /// 2017), against ≈ 0.97 and 1.0 under [`NoiseConfig::TRAIN`]. Template matching averages i.i.d. noise over
    /// 2500 pixels so well that a density of 0.3 (σ 0.25) costs it nothing measurable; a
    /// learned classifier will be more fragile, so tune this per experiment.
    pub const TEST: NoiseConfig = NoiseConfig {
        salt_pepper: 0.8,
        gaussian_sigma: 0.3,
    };

    /// Checks the ranges: density in [0, 1], σ finite and non-negative.
    pub fn validate(&self, what: &str) -> Result<()> {
        if !(self.salt_pepper.is_finite() && (0.0..=1.0).contains(&self.salt_pepper)) {
            return Err(SynthError::InvalidConfig(format!(
                "{what}.salt_pepper = {} must lie in [0, 1]",
                self.salt_pepper
            )));
        }
        if !(self.gaussian_sigma.is_finite() && self.gaussian_sigma >= 0.0) {
            return Err(SynthError::InvalidConfig(format!(
                "{what}.gaussian_sigma = {} must be finite and >= 0",
                self.gaussian_sigma
            )));
        }
        Ok(())
    }

    /// Adds Gaussian then salt-and-pepper noise to `canvas` in place. Outputs lie in [0, 1].
    /// A zero σ or density draws no random numbers for that stage.
    pub fn apply(&self, canvas: &mut Canvas, rng: &mut impl Rng) {
        add_gaussian(canvas, self.gaussian_sigma, rng);
        add_salt_pepper(canvas, self.salt_pepper, rng);
    }
}

/// Adds zero-mean Gaussian noise of standard deviation `sigma`, clipping to [0, 1].
pub fn add_gaussian(canvas: &mut Canvas, sigma: f64, rng: &mut impl Rng) {
    if sigma <= 0.0 {
        return;
    }
    let normal = Normal::new(0.0, sigma).expect("sigma validated finite and positive");
    for p in &mut canvas.pixels {
        let v = f64::from(*p) + normal.sample(rng);
        *p = v.clamp(0.0, 1.0) as f32;
    }
}

/// Replaces each pixel, with probability `density`, by 0 or 1 (equally likely).
pub fn add_salt_pepper(canvas: &mut Canvas, density: f64, rng: &mut impl Rng) {
    if density <= 0.0 {
        return;
    }
    for p in &mut canvas.pixels {
        if rng.random::<f64>() < density {
            *p = if rng.random::<bool>() { 1.0 } else { 0.0 };
        }
    }
}
