//! The one error type of the network crates (drogue-nn, drogue-landmarks, drogue-detect).

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong building, running, training or loading a network.
#[derive(Debug, Error)]
pub enum NnError {
    /// A network or training configuration is not valid.
    #[error("{0}")]
    Config(String),
    /// Buffers of the wrong size were passed.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// The loss became NaN or infinite.
    #[error("the loss is not finite ({0}); training stopped, the last good checkpoint is kept")]
    NonFiniteLoss(f64),
    /// A model or checkpoint file is missing, truncated, corrupt or does not match its config.
    #[error("{}: {message}", path.display())]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A dataset could not be used.
    #[error(transparent)]
    Data(#[from] drogue_data::DataError),
    /// Geometry refused a value (e.g. an augmented ellipse).
    #[error(transparent)]
    Geometry(#[from] drogue_geometry::GeometryError),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, NnError>;
