//! Layer 10, experiments: the thesis' experiments, each run from a validated config.
//!
//! - [`config`]: the experiment files of `experiments/`, parsed and validated.

pub mod config;
