//! Per-sample geometric variation: a small shift, a scale change and an optional small
//! rotation, drawn from the caller's RNG for each sample.
//!
//! The thesis (section 4.1, Figures 5–8) shows the same nine drawings with noise only; a
//! little geometric jitter is added here so that the training set is not nine images repeated
//! with different noise (and so that a classifier cannot memorise exact pixels). It can be
//! switched off with [`JitterConfig::none`].

use crate::error::{Result, SynthError};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How much a sample's geometry may vary. All ranges are symmetric and uniform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JitterConfig {
    /// Largest shift along each axis, as a fraction of the box side (0.04 is 2 px on a
    /// 50-px canvas and 0.7 px in the 16-px box of a pattern).
    pub max_shift: f64,
    /// Largest relative scale change: the scale is drawn in `[1 - s, 1 + s]`.
    pub max_scale: f64,
    /// Largest rotation, in degrees, either way.
    pub max_rotation_deg: f64,
}

impl Default for JitterConfig {
    /// 2 px of shift, ±10 % scale and ±5° of rotation on a 50-px canvas: small enough that
    /// every shape stays recognisable (vertical slabs never look horizontal) and that a
    /// nearest-clean-template classifier stays near perfect under the training noise (≈ 0.97
    /// on the shapes; with 3 px of shift it drops to ≈ 0.93, square and circle drifting
    /// towards pentagon), large enough that no two samples are the same drawing.
    fn default() -> Self {
        JitterConfig {
            max_shift: 0.04,
            max_scale: 0.10,
            max_rotation_deg: 5.0,
        }
    }
}

impl JitterConfig {
    /// No variation at all: every sample is the clean drawing.
    pub fn none() -> Self {
        JitterConfig {
            max_shift: 0.0,
            max_scale: 0.0,
            max_rotation_deg: 0.0,
        }
    }

    /// Checks the ranges (finite, non-negative, scale below 1 so the shape keeps its size).
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("jitter.max_shift", self.max_shift, 0.5),
            ("jitter.max_scale", self.max_scale, 0.9),
            ("jitter.max_rotation_deg", self.max_rotation_deg, 180.0),
        ];
        for (name, v, hi) in fields {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return Err(SynthError::InvalidConfig(format!(
                    "{name} = {v} must lie in [0, {hi}]"
                )));
            }
        }
        Ok(())
    }

    /// Draws one transform. Always draws the same number of random values (three), whatever
    /// the ranges, so that changing one range does not shift the rest of the random stream.
    pub fn sample(&self, rng: &mut impl Rng) -> Transform {
        let mut sym = |m: f64| m * (2.0 * rng.random::<f64>() - 1.0);
        let (dx, dy) = (sym(self.max_shift), sym(self.max_shift));
        let scale = 1.0 + sym(self.max_scale);
        let rotation = sym(self.max_rotation_deg).to_radians();
        Transform {
            dx,
            dy,
            scale,
            rotation,
        }
    }
}

/// A similarity transform of the unit drawing frame: scale, rotate, then shift. Shifts are
/// fractions of the box side; the rotation is in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub dx: f64,
    pub dy: f64,
    pub scale: f64,
    pub rotation: f64,
}

impl Transform {
    /// The identity: the clean drawing.
    pub const IDENTITY: Transform = Transform {
        dx: 0.0,
        dy: 0.0,
        scale: 1.0,
        rotation: 0.0,
    };

    /// Maps a point of the box frame (box centre at 0, half side 1) back to the shape's own
    /// frame, so that the renderer can ask "is this pixel inside the shape?".
    pub fn inverse_apply(&self, bx: f64, by: f64) -> (f64, f64) {
        let (x, y) = (bx - 2.0 * self.dx, by - 2.0 * self.dy);
        let (s, c) = (-self.rotation).sin_cos();
        ((c * x - s * y) / self.scale, (s * x + c * y) / self.scale)
    }
}
