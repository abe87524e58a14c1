//! Layer 6, training: greedy layer-wise pre-training, the softmax head and fine-tuning, and
//! the checkpoints that let an interrupted run resume bit for bit.
//!
//! - [`report`]: what a training stage reports (shared by training and checkpoints);
//! - [`checkpoint`]: checkpoints of interrupted runs and resuming them exactly;
//! - [`conv_finetune`]: fine-tuning the convolutional filters with the network above them;
//! - [`dictionary`]: the other filters: spherical k-means (OMP-1) and random patches;
//! - [`features`]: learning convolutional features (patches, ZCA, a linear-decoder SAE);
//! - [`self_taught`]: features learned without labels, saved, and borrowed by other tasks;
//! - [`train`]: `trainAutoencoder` → `stack` → `train`, with progress through an observer;
//! - [`work`]: each stage's flops and bytes from its sizes, against the machine's limits.

pub mod calibration;
pub mod checkpoint;
pub mod conv_finetune;
pub mod dictionary;
pub mod features;
pub mod report;
pub mod self_taught;
pub mod train;
pub mod work;
