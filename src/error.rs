//! The error type of the library: every failure names the file (or the parameter) and the
//! problem, so that the CLI can print it on one line.

use std::path::PathBuf;

/// Anything that can go wrong in bidirnet.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read or a write.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is wrong (bad magic, truncated, bad shape, ...).
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// A hyper-parameter or option is out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// Two things that must agree in size do not.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// Training produced a NaN or infinite loss; the last finite parameters were kept.
    #[error("{stage}: the loss became non-finite at iteration {iteration}")]
    NonFinite { stage: String, iteration: usize },
    /// The run was stopped on request (a test's `--stop-after-checkpoints`, an interrupt);
    /// what it had saved so far can be resumed.
    #[error("{0}")]
    Interrupted(String),
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// An [`Error::Format`] for `path`.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            message: message.into(),
        }
    }
    /// Names the training stage of a [`Error::NonFinite`] (other errors pass through).
    pub fn in_stage(self, name: &str) -> Self {
        match self {
            Error::NonFinite { iteration, .. } => Error::NonFinite {
                stage: name.to_string(),
                iteration,
            },
            other => other,
        }
    }
}
