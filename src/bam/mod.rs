//! (header written below)
pub mod kosko;
pub use kosko::{to_binary, to_bipolar, Bam, MAX_RECALL_ROUNDS};
