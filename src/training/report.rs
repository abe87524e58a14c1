//! What a training stage reports: its name, optimizer, the optimization's figures and its
//! time. Shared by [`super::train`] (which produces it) and [`super::checkpoint`] (which stores
//! the reports of finished stages), so that neither imports the other for it.

use crate::optim::OptimReport;
use serde::{Deserialize, Serialize};

/// What one stage did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// "autoencoder 1", …, "softmax", "fine-tuning".
    pub stage: String,
    /// The optimizer used.
    pub optimizer: String,
    /// Iterations, evaluations, costs and the loss curve.
    pub optimization: OptimReport,
    /// Wall-clock time of the stage.
    pub seconds: f64,
}
