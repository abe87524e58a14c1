//! Layer 9, vision: finding objects in scenes with a trained classifier.
//!
//! - [`block`]: a rectangle of a scene and its IoU;
//! - [`scene`]: a gray or colour scene and its blocks in a model's channels;
//! - [`localize`]: the randomized block localizer (section 4.2, Figure 14);
//! - [`detect`]: every object of a scene, the localizer's blocks with non-maximum suppression;
//! - [`grid`]: the every-object search on a dense grid of per-class block shapes;
//! - [`conv_blocks`]: pooled convolutional features of many blocks from integral images of
//!   the scene's feature maps, one image pyramid per scene.

pub mod block;
pub mod conv_blocks;
pub mod detect;
pub mod grid;
pub mod localize;
pub mod scene;
