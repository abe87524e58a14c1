//! Layer 2, the network: the costs and gradients of the thesis' models behind one contract,
//! `[J, ∇J] = f(θ)` (UFLDL).
//!
//! - [`objective`]: the contract between models and optimizers;
//! - [`activation`]: transfer functions (`logsig`, `purelin`) and the fused bias + transfer;
//! - [`params`]: flat parameter vectors θ and the named matrices inside them;
//! - [`autoencoder`]: the sparse auto-encoder cost, J = reconstruction + (λ/2)‖W‖² + β Σ KL(ρ‖ρ̂);
//! - [`softmax`]: the softmax head with cross-entropy and weight decay;
//! - [`conv`]: convolutional features (patch encoder, whitening folded in, pooling);
//! - [`conv_finetune`]: fine-tuning through the convolutional features (the filters with the network);
//! - [`stack`]: the stacked network and its fine-tuning cost;
//! - [`svm`]: one-vs-all L2-SVM heads by dual coordinate descent (liblinear's solver);
//! - [`inference`]: repeated inference with the weights packed once;
//! - [`gradcheck`]: the numerical gradient check (central differences).

pub mod activation;
pub mod autoencoder;
pub mod conv;
pub mod conv_finetune;
pub mod gradcheck;
pub mod inference;
pub mod objective;
pub mod params;
pub mod softmax;
pub mod stack;
pub mod svm;
