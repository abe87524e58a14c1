//! # bidirnet
//!
//! A from-scratch toolkit for sparse stacked auto-encoders and bidirectional (associative)
//! fusion of classifiers, reproducing *Modelling of a Bidirectional Network* (2017).
//!
//! - [`autoencoder`]: the sparse auto-encoder cost (UFLDL) and its gradient;
//! - [`softmax`]: the softmax head with cross-entropy and weight decay;
//! - [`stack`]: the stacked network and its fine-tuning cost;
//! - [`inference`]: repeated inference with the weights packed once for the GEMM;
//! - [`train`]: greedy layer-wise training, softmax head, fine-tuning;
//! - [`checkpoint`]: checkpoints of interrupted training runs and resuming them exactly;
//! - [`optim`]: L-BFGS, scaled conjugate gradient and Adam behind [`objective::Objective`];
//! - [`gradcheck`]: the numerical gradient check;
//! - [`bam`]: Kosko's BAM and the thesis' association / fusion (Algorithms 1 and 2);
//! - [`fusion_csv`]: fusion of scene and object scores, from CSV or in memory (Table 2);
//! - [`folds`]: stratified K-fold cross-validation;
//! - [`localize`]: the randomized block localizer (section 4.2);
//! - [`experiment`]: the experiment files of `experiments/`, parsed and validated;
//! - [`data`], [`metrics`], [`plot`], [`model_io`]: data sets, evaluation, figures, save/load;
//! - [`linalg`], [`gemm`], [`vmath`], [`params`], [`activation`], [`real`]: the numerical
//!   building blocks.

pub mod activation;
pub mod autoencoder;
pub mod bam;
pub mod checkpoint;
pub mod data;
pub mod error;
pub mod experiment;
pub mod folds;
pub mod fusion_csv;
pub mod gemm;
pub mod gradcheck;
pub mod inference;
pub mod io;
pub mod linalg;
pub mod localize;
pub mod metrics;
pub mod model_io;
pub mod objective;
pub mod optim;
pub mod params;
pub mod plot;
pub mod real;
pub mod softmax;
pub mod stack;
pub mod train;
pub mod vmath;

pub use error::{Error, Result};
pub use objective::{BatchObjective, Objective};
pub use real::Real;
