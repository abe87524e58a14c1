//! `--checkpoint-every N` and `--resume` of the training commands (`train`, `poc`, `office`);
//! what they do is [`bidirnet::experiments::checkpoints`]'s.

use bidirnet::experiments::checkpoints::CheckpointOptions;

/// Exit status of a run stopped by `--stop-after-checkpoints`.
pub const STOPPED_STATUS: i32 = 3;

#[derive(clap::Args, Debug, Clone, Default)]
pub struct CheckpointArgs {
    /// Save the training state every N optimizer iterations (Adam: epochs) and at the end of
    /// each stage, to checkpoint.safetensors in each model folder.
    #[arg(long, value_name = "N")]
    pub checkpoint_every: Option<usize>,
    /// Continue an interrupted run of the same command (same options) from the checkpoints in
    /// --out; the results are those of an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// Testing: exit with status 3 right after writing this many checkpoints, as if killed.
    #[arg(long, hide = true, value_name = "K")]
    pub stop_after_checkpoints: Option<usize>,
}

impl CheckpointArgs {
    /// The library's options.
    pub fn options(&self) -> CheckpointOptions {
        CheckpointOptions::new(
            self.checkpoint_every,
            self.resume,
            self.stop_after_checkpoints,
        )
    }
}
