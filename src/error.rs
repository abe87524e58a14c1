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

/// The most characters of a data line an error message quotes.
pub const EXCERPT_CHARS: usize = 40;

/// `text` quoted, cut to [`EXCERPT_CHARS`] characters (`…` marks the cut): what an error
/// message shows of a line it cannot read, so that a data file never has a whole line of
/// some other file printed.
pub fn excerpt(text: &str) -> String {
    let mut chars = text.chars();
    let head: String = chars.by_ref().take(EXCERPT_CHARS).collect();
    let cut = if chars.next().is_some() { "…" } else { "" };
    format!("{head:?}{cut}")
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_excerpt_quotes_at_most_forty_characters() {
        assert_eq!(excerpt("a b"), "\"a b\"");
        let line = "root:x:0:0:root:/root:/bin/bash and then some more";
        let e = excerpt(line);
        assert_eq!(e, format!("{:?}…", &line[..EXCERPT_CHARS]));
        assert_eq!(excerpt(&"é".repeat(50)).chars().count(), EXCERPT_CHARS + 3);
    }
}
