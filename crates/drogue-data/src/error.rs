//! The crate's one error type: every variant names the file and, where known, the line,
//! column and field.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// What went wrong reading or writing one of the project's files.
#[derive(Debug, Error)]
pub enum DataError {
    /// The file could not be opened or read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid JSON or YAML, or does not have the expected structure.
    #[error("{}:{line}:{column}: {}{message}", path.display(), field_prefix(field))]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The field path (`camera_matrix.data[3]`), empty at the top level.
        field: String,
        /// What was wrong.
        message: String,
    },
    /// A value parsed but is not valid (e.g. `fx <= 0`, inner radius ≥ outer radius).
    #[error("{}: {}{message}", path.display(), field_prefix(field))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field, empty when the problem is not one field's.
        field: String,
        /// What was wrong and what was expected.
        message: String,
    },
    /// The file's kind could not be told from its name.
    #[error("{}: unsupported file type (expected {expected})", path.display())]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// What is supported.
        expected: &'static str,
    },
}

fn field_prefix(field: &str) -> String {
    if field.is_empty() || field == "." {
        String::new()
    } else {
        format!("field `{field}`: ")
    }
}

impl DataError {
    pub(crate) fn invalid(path: &Path, field: &str, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            field: field.to_string(),
            message: message.into(),
        }
    }
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, DataError>;
