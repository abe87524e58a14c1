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
//! The randomized object detector of section 4.2 (Figures 12 and 14, Table 1):
//!
//! - [`office`]: the eight office classes, drawn procedurally with real variation, and their
//!   image-folder output with `office.json`;
//! - [`objects`]: the per-class parametric drawings (what varies, and by how much);
//! - [`scenes`]: cluttered rooms with one or two objects and their boxes (ground truth for
//!   the randomized block localizer), written with `scenes.json`;
//! - [`sketch`] and [`clutter`]: the vector painter and the background textures they share.
//!
//! ```
//! let cfg = synth::OfficeConfig { per_class: 2, ..Default::default() };
//! let objects = synth::generate_office_seeded(&cfg, 7).unwrap();
//! assert_eq!((objects.len(), objects[2].label), (16, 1)); // 8 classes, class by class
//! let scenes = synth::generate_scenes_seeded(&synth::SceneConfig::default(), 1, 7).unwrap();
//! let o = scenes[0].objects[0];
//! assert!(o.w == o.h && o.x + o.w <= 320 && o.y + o.h <= 240);
//! ```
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
pub mod class;
pub mod clutter;
pub mod error;
pub mod jitter;
pub mod noise;
pub mod objects;
pub mod office;
pub mod patterns;
pub mod poc;
pub mod scenes;
pub mod shapes;
pub mod sketch;
pub mod write;

pub use canvas::{Canvas, Rect};
pub use error::{Result, SynthError};
pub use jitter::{JitterConfig, Transform};
pub use noise::NoiseConfig;
pub use office::{
    draw_object, generate_office, generate_office_seeded, render_object, write_office, OfficeClass,
    OfficeConfig, OFFICE_META_FILE,
};
pub use patterns::{clean_pattern, grid_box, render_pattern};
pub use poc::{generate_poc, generate_poc_seeded, Kind, PocConfig, PocData, Sample};
pub use scenes::{
    generate_scene, generate_scenes, generate_scenes_seeded, parse_scenes_json, read_scenes_json,
    write_scenes, Scene, SceneConfig, SceneEntry, SceneObject, ScenesIndex, SCENES_FILE,
};
pub use shapes::Shape;
pub use write::{write_poc, META_FILE};
