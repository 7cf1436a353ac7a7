//! Errors a user can cause: a bad model config, a missing or malformed weight file.

use std::path::PathBuf;

/// Every fallible depth operation returns this.
#[derive(Debug, thiserror::Error)]
pub enum DepthError {
    /// A config field is out of range or inconsistent with another.
    #[error("depth config: `{field}`: {message}")]
    InvalidConfig {
        /// Dotted field name, e.g. `model.embed_dim`.
        field: &'static str,
        /// What is wrong and what was given.
        message: String,
    },
    /// An input (image, buffer) does not fit the model.
    #[error("{message}")]
    Input {
        /// What does not fit.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file exists but its content is malformed.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is malformed.
        message: String,
    },
    /// A data set could not be read.
    #[error(transparent)]
    Dataset(#[from] crate::datagen::DatasetError),
    /// A checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// The tensors of a weight file do not match the model built from the config.
    #[error("{}: weights do not match the model ({summary})", path.display())]
    WeightMismatch {
        /// The weight file.
        path: PathBuf,
        /// Missing, unexpected and mis-shaped tensors, each named.
        summary: String,
    },
}

impl DepthError {
    /// An invalid-config error for `field`.
    pub fn config(field: &'static str, message: impl Into<String>) -> Self {
        Self::InvalidConfig { field, message: message.into() }
    }

    /// A format error for `path`.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Format { path: path.into(), message: message.into() }
    }

    /// An I/O error for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
}
