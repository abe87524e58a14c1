//! The error type of `synth`: every failure names the file (or the parameter) and the
//! problem, so that a caller can print it on one line.

use std::path::PathBuf;

/// Anything that can go wrong while generating or writing synthetic data.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A configuration value is out of range (the message names the field).
    #[error("invalid synthetic-data configuration: {0}")]
    InvalidConfig(String),
    /// The operating system refused a directory creation, a write or a rename.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An image could not be encoded.
    #[error("{}: cannot encode PNG: {source}", path.display())]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// The configuration could not be serialized to JSON.
    #[error("{}: cannot serialize: {source}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// A JSON file could not be read back (malformed, or not the expected layout).
    #[error("{}: cannot parse: {source}", path.display())]
    Parse {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// A JSON file parsed but its content is inconsistent (the message says how).
    #[error("{}: {message}", path.display())]
    BadIndex { path: PathBuf, message: String },
}

/// `Result` with [`SynthError`].
pub type Result<T> = std::result::Result<T, SynthError>;

impl SynthError {
    /// An [`SynthError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SynthError::Io {
            path: path.into(),
            source,
        }
    }
}
