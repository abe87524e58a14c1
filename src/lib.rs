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
//! 0. the crate root
//!    - [`error`]: the typed error every reader returns;
//!    - [`io`]: atomic writes (temporary file + rename), JSON / PNG output, regular-file reads;
//!    - [`threads`]: the one thread cap of `--threads`, the environment and Python;
//! 1. [`kernels`] — numerical kernels
//!    - [`kernels::real`]: the `Real` trait (f32 / f64) with its vectorized reductions;
//!    - [`kernels::dispatch`]: which instruction set the kernels run on (`BIDIRNET_KERNELS`);
//!    - [`kernels::gemm`]: the packed f32 GEMM (AVX-512, AVX2 or portable micro-kernels, the
//!      same bits on each), C ← α·A·B + β·C;
//!    - [`kernels::vmath`]: vectorized f32 exp and σ(x) = 1 / (1 + e⁻ˣ);
//!    - [`kernels::eigen`]: symmetric eigen-decomposition (Jacobi), for ZCA whitening;
//!    - [`kernels::linalg`]: GEMM dispatch, gathers, deterministic column sums;
//!    - [`kernels::limits`]: the machine's FMA peak and memory bandwidth, measured in process;
//! 2. [`network`] — the models' costs and gradients
//!    - [`network::objective`]: the `[J, ∇J] = f(θ)` contract between models and optimizers;
//!    - [`network::activation`]: `logsig` / `purelin` and the fused bias + transfer;
//!    - [`network::params`]: flat parameter vectors θ and the matrices inside them;
//!    - [`network::autoencoder`]: the sparse auto-encoder cost (reconstruction, λ, β KL(ρ‖ρ̂));
//!    - [`network::softmax`]: the softmax head, cross-entropy with weight decay;
//!    - [`network::conv`]: convolutional features from a patch auto-encoder, pooled;
//!    - [`network::stack`]: the stacked network and its fine-tuning cost;
//!    - [`network::inference`]: repeated inference with the weights packed once;
//!    - [`network::gradcheck`]: the numerical gradient check;
//! 3. [`optim`] — optimizers behind [`network::objective::Objective`]
//!    - [`optim::config`]: which optimizer, when to stop, what it reports;
//!    - `optim::common`: the set-up, norms and stopping rules the three share;
//!    - [`optim::lbfgs`], [`optim::scg`], [`optim::adam`]: the three optimizers;
//!    - [`optim::state`]: their states between two iterations, for resuming exactly;
//! 4. [`data`] — data sets and file formats
//!    - [`data::annotations`]: object boxes of real photos (COCO JSON, YOLO, Pascal VOC,
//!      `scenes.json`);
//!    - [`data::cifar`]: CIFAR-10's binary and pickle batches;
//!    - [`data::dataset`]: the `Dataset` type, per-class splits, the image preprocessing;
//!    - [`data::idx`]: IDX (MNIST) files;
//!    - [`data::folder`]: image folders, one sub-folder per class;
//!    - [`data::model_io`]: model directories (safetensors + JSON description);
//!    - [`data::pickle`]: a bounded reader of Python pickles (CIFAR-10's Python batches);
//! 5. [`eval`] — evaluation
//!    - [`eval::metrics`]: the confusion matrix and the thesis' Appendix A rates;
//!    - [`eval::folds`]: stratified K-fold cross-validation;
//!    - [`eval::detection`]: per-class AP@0.5 (VOC all-point), recall, PR curves;
//! 6. [`training`] — training
//!    - [`training::report`]: what a stage reports;
//!    - [`training::checkpoint`]: checkpoint files and resuming bit for bit;
//!    - [`training::features`]: convolutional features learned on whitened patches;
//!    - [`training::self_taught`]: those features learned once without labels, saved, and
//!      borrowed by other tasks (self-taught learning);
//!    - [`training::train`]: greedy layer-wise pre-training, softmax head, fine-tuning;
//!    - [`training::work`]: each stage's flops and bytes, its time against the machine's limits;
//! 7. [`fusion`] — the bidirectional association
//!    - [`fusion::bam`]: Kosko's BAM and the thesis' Algorithms 1 and 2;
//!    - [`fusion::scores`]: scene and object scores fused and scored (Table 2);
//! 8. [`figures`] — PNG figures (confusion matrices, image grids, line charts, histograms);
//! 9. [`vision`] — [`vision::localize`], the randomized block localizer (section 4.2);
//!    [`vision::detect`], every object of a scene with non-maximum suppression;
//!    [`vision::conv_blocks`], block features from integral images of conv feature maps;
//! 10. [`experiments`] — the experiments, each from a validated config, with progress through
//!     an [`experiments::Observer`] and a typed report it also writes
//!     - [`experiments::config`]: the one reader of the experiment files of `experiments/`
//!       and their shared range checks (each experiment owns its schema);
//!     - [`experiments::front_end`]: the front end (dense, conv or borrowed features, pool
//!       grid, fine-tuning through them) resolved once for every task;
//!     - [`experiments::checkpoints`]: `--checkpoint-every` / `--resume` on disk;
//!     - [`experiments::trained`]: train, evaluate and save one stacked network;
//!     - [`experiments::figures`]: the figures every run writes;
//!     - [`experiments::poc`]: the proof of concept (section 4.1);
//!     - [`experiments::office`]: the office classifier and Table 1 (section 4.2);
//!     - [`experiments::detector`]: the localizer's detector data;
//!     - [`experiments::localizer`]: the localizer over scenes with ground truth, timed;
//!     - [`experiments::annotated`]: the localizer on annotated photos, search rate and AP;
//!     - [`experiments::search`]: `bidirnet localize` and `localize-bench`;
//!     - [`experiments::evaluate`]: `bidirnet eval`, a saved model on labelled data;
//!     - [`experiments::real_detector`]: the detector trained on real annotated photos;
//!     - [`experiments::rooms`]: places and objects on the IKEA rooms (Table 2);
//!     - [`experiments::self_taught`]: `bidirnet features`, a features directory learned
//!       without labels;
//!     - [`experiments::reproduce`]: every experiment on the built-in data, `REPORT.md`;
//!     - [`experiments::bench`]: the thesis' workloads timed.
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
pub mod threads;
pub mod training;
pub mod vision;

pub use error::{Error, Result};
pub use kernels::real::Real;
pub use network::objective::{BatchObjective, Objective};
