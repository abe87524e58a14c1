//! # synth — synthetic data for bidirnet
//!
//! The proof-of-concept data of *Modelling of a Bidirectional Network* (2017), section 4.1:
//! nine geometric shapes (Figure 5) and nine corresponding patterns — each shape in its own box
//! of a 3 × 3 grid (Figure 6) — with moderate salt-and-pepper and Gaussian noise for
//! training and "excessive" noise for testing (Figures 7 and 8).
//!
//! - [`shapes`]: the nine shapes and their renderer;
//! - [`patterns`]: the 3 × 3 grid and the patterns;
//! - [`jitter`]: per-sample shift / scale / rotation;
//! - [`noise`]: salt-and-pepper and Gaussian noise;
//! - [`poc`]: the configuration and deterministic generation of the four sets;
//! - [`write`](mod@crate::write): the image-folder output with `synth.json`.
//!
//! All randomness comes from an RNG the caller passes in (or a seed, via
//! [`generate_poc_seeded`]); the same seed gives the same bytes.
//!
//! ```
//! let cfg = synth::PocConfig { train_per_class: 2, test_per_class: 1, ..Default::default() };
//! let data = synth::generate_poc_seeded(&cfg, 7).unwrap();
//! assert_eq!(data.shapes_train.len(), 18);
//! assert_eq!(data.patterns_test[0].pixels_f32().len(), 2500);
//! ```

pub mod canvas;
pub mod error;
pub mod jitter;
pub mod noise;
pub mod patterns;
pub mod poc;
pub mod shapes;
pub mod write;

pub use canvas::{Canvas, Rect};
pub use error::{Result, SynthError};
pub use jitter::{JitterConfig, Transform};
pub use noise::NoiseConfig;
pub use patterns::{clean_pattern, grid_box, render_pattern};
pub use poc::{generate_poc, generate_poc_seeded, Kind, PocConfig, PocData, Sample};
pub use shapes::Shape;
pub use write::{write_poc, META_FILE};
