//! The crate's one error type.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong making synthetic data.
#[derive(Debug, Error)]
pub enum SynthError {
    /// A scene, preset, range or option is not valid.
    #[error("{0}")]
    Invalid(String),
    /// The geometry refused a value.
    #[error(transparent)]
    Geometry(#[from] drogue_geometry::GeometryError),
    /// A dataset file could not be read or written.
    #[error(transparent)]
    Data(#[from] drogue_data::DataError),
    /// An image could not be encoded, decoded or written.
    #[error("{}: {message}", path.display())]
    Image {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The output folder cannot be used as asked.
    #[error("{}: {message}", path.display())]
    Output {
        /// The folder.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, SynthError>;
