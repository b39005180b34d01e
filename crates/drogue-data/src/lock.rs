//! An output folder held by one run at a time.

use std::fs::{File, TryLockError};
use std::path::Path;

use crate::error::{DataError, Result};

/// An exclusive lock on a folder, held while a run writes into it and released when it is
/// dropped (or the process ends, however it ends: a killed run leaves no stale lock). The
/// lock is the operating system's advisory lock on the folder itself, so no lock file is
/// left among the outputs. Where the file system cannot lock a folder the run goes on
/// unlocked.
#[derive(Debug)]
pub struct FolderLock {
    _folder: Option<File>,
}

impl FolderLock {
    /// Locks `dir` (created where missing); refused where another run holds it.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let held = drogue_data::FolderLock::acquire(dir.path()).unwrap();
    /// let e = drogue_data::FolderLock::acquire(dir.path()).unwrap_err().to_string();
    /// assert!(e.contains("another run"), "{e}");
    /// drop(held);
    /// assert!(drogue_data::FolderLock::acquire(dir.path()).is_ok());
    /// ```
    pub fn acquire(dir: &Path) -> Result<Self> {
        let write_error = |source| DataError::Write {
            path: dir.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(write_error)?;
        let Ok(folder) = File::open(dir) else {
            return Ok(Self { _folder: None });
        };
        match folder.try_lock() {
            Ok(()) => Ok(Self {
                _folder: Some(folder),
            }),
            Err(TryLockError::WouldBlock) => Err(DataError::invalid(
                dir,
                "",
                "is being written by another run (it holds the folder's lock): wait for it to finish, or choose another folder",
            )),
            Err(TryLockError::Error(_)) => Ok(Self { _folder: None }),
        }
    }
}
