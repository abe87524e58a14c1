//! Layer 5, evaluation: what a classifier's predictions are worth, and how data is split to
//! measure it.
//!
//! - [`detection`]: per-class average precision (AP@0.5), recall and PR curves of a detector;
//! - [`metrics`]: the confusion matrix and the one-vs-rest rates of the thesis' Appendix A;
//! - [`folds`]: stratified K-fold cross-validation.

pub mod detection;
pub mod folds;
pub mod metrics;
