//! Layer 9, vision: finding objects in scenes with a trained classifier.
//!
//! - [`localize`]: the randomized block localizer (section 4.2, Figure 14).

pub mod localize;
