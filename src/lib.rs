//! # bidirnet
//!
//! A from-scratch toolkit for sparse stacked auto-encoders and bidirectional (associative)
//! fusion of classifiers, reproducing *Modelling of a Bidirectional Network* (2017).
//!
//! - [`autoencoder`]: the sparse auto-encoder cost (UFLDL) and its gradient;
//! - [`softmax`]: the softmax head with cross-entropy and weight decay;
//! - [`stack`]: greedy layer-wise stacking and fine-tuning;
//! - [`optim`]: L-BFGS, scaled conjugate gradient and Adam behind [`objective::Objective`];
//! - [`gradcheck`]: the numerical gradient check;
//! - [`bam`]: Kosko's BAM and the thesis' association / fusion (Algorithms 1 and 2);
//! - [`data`], [`metrics`], [`plot`], [`model_io`]: data sets, evaluation, figures, save/load.

pub mod bam;
pub mod data;
pub mod error;
pub mod fusion_csv;
pub mod io;
pub mod metrics;
pub mod objective;
pub mod optim;
pub mod plot;
pub mod real;

pub use error::{Error, Result};
pub use objective::{BatchObjective, Objective};
pub use real::Real;
pub mod activation;
pub mod autoencoder;
#[clippy::msrv = "1.89"] // AVX-512 intrinsics: stable since 1.89
pub mod gemm;
pub mod gradcheck;
pub mod linalg;
pub mod localize;
pub mod model_io;
pub mod params;
pub mod softmax;
pub mod stack;
pub mod train;
