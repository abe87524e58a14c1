//! Layer 7, fusion: the bidirectional association of two classifiers (the thesis' chapter 5).
//!
//! - [`bam`]: Kosko's BAM and the thesis' association and fusion (Algorithms 1 and 2);
//! - [`scores`]: fusion of scene and object scores, from CSV or in memory (Table 2).

pub mod bam;
pub mod scores;
