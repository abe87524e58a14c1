//! # bidirnet
//!
//! A from-scratch toolkit for sparse stacked auto-encoders and bidirectional (associative)
//! fusion of classifiers, reproducing *Modelling of a Bidirectional Network* (2017).
//!
//! ## Layers
//!
//! Each folder of `src/` is one layer; a module imports only from its own layer or from the
//! layers below it, and the modules of a layer import one another without cycles
//! (`tests/layers.rs` checks both on every test run). From the bottom up:
//!
//! 0. the crate root: [`error`] (the typed error every reader returns) and [`io`] (atomic
//!    writes, size-checked reads);
//! 1. [`kernels`]: [`kernels::real`] (f32 / f64), [`kernels::gemm`] (the packed AVX-512
//!    GEMM), [`kernels::vmath`] (vectorized exp and sigmoid), [`kernels::linalg`] (GEMM
//!    dispatch, gathers, deterministic sums);
//! 2. [`network`]: [`network::objective`] (the `[J, ∇J] = f(θ)` contract),
//!    [`network::activation`], [`network::params`], [`network::autoencoder`] (the sparse
//!    auto-encoder cost), [`network::softmax`], [`network::stack`] (fine-tuning cost),
//!    [`network::inference`] (packed repeated inference), [`network::gradcheck`];
//! 3. [`optim`]: L-BFGS, scaled conjugate gradient and Adam, resumable, behind
//!    [`network::objective::Objective`];
//! 4. [`data`]: data sets and file formats: [`data`] (the `Dataset` type), [`data::idx`],
//!    [`data::folder`] (image folders), [`data::model_io`] (model directories);
//! 5. [`eval`]: [`eval::metrics`] (confusion matrix, Appendix A rates) and [`eval::folds`]
//!    (stratified K-fold);
//! 6. [`training`]: [`training::train`] (greedy layer-wise training, softmax head,
//!    fine-tuning), [`training::checkpoint`] (resuming bit for bit), [`training::report`];
//! 7. [`fusion`]: [`fusion::bam`] (Kosko's BAM, Algorithms 1 and 2) and [`fusion::scores`]
//!    (scene and object scores, Table 2);
//! 8. [`figures`]: PNG figures (confusion matrices, image grids, line charts, histograms);
//! 9. [`vision`]: [`vision::localize`] (the randomized block localizer, section 4.2);
//! 10. [`experiments`]: [`experiments::config`] (the files of `experiments/`) and one module
//!     per experiment, each run from a validated config with progress through an observer.
//!
//! The `bidirnet` binary (`src/main.rs`, `src/cli/`) sits above them all: it parses
//! arguments, calls one library function per sub-command, and prints.

pub mod data;
pub mod error;
pub mod eval;
pub mod experiments;
pub mod figures;
pub mod fusion;
pub mod io;
pub mod kernels;
pub mod network;
pub mod optim;
pub mod training;
pub mod vision;

pub use error::{Error, Result};
pub use kernels::real::Real;
pub use network::objective::{BatchObjective, Objective};
