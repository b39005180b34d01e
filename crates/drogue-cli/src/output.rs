//! One guard for the files a command writes into its output folder: every name stays
//! inside the folder, never lands on one of the run's inputs, never replaces a file that
//! was there before without `--force`, and two outputs of one run never share a name (the
//! second gets `_2`, the third `_3`, …).

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

use anyhow::{Context, Result, bail};

/// A command's output folder and what the run has written into it.
#[derive(Debug)]
pub struct OutputDir {
    /// Held while the run writes: a second run into the folder is refused.
    _lock: drogue_data::FolderLock,
    root: PathBuf,
    force: bool,
    inputs: HashSet<PathBuf>,
    taken: HashSet<PathBuf>,
}

/// `path` made absolute and free of `.` and `..` through its existing parent (the file
/// itself need not exist).
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    match (path.parent(), path.file_name()) {
        (Some(parent), Some(name)) if !parent.as_os_str().is_empty() => resolved(parent).join(name),
        _ => std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf()),
    }
}

/// Whether `a` and `b` name the same place (each made absolute, `.` and `..` resolved).
pub fn same_place(a: &Path, b: &Path) -> bool {
    resolved(a) == resolved(b)
}

/// Refuse to write `output` where it is one of `inputs` (files the run reads), with
/// `--force` or not: an input is never written over.
///
/// `flag` names the option that chose `output`.
pub fn refuse_input(output: &Path, inputs: &[PathBuf], flag: &str) -> Result<()> {
    if inputs.iter().any(|i| same_place(i, output)) {
        bail!(
            "{}: is an input of this run; it is not written over, even with --force (choose another {flag})",
            output.display()
        );
    }
    Ok(())
}

/// Refuse to write the file `path` where something is there already, unless `force`; and
/// even with `force` where what is there is not a regular file (a folder, a device such
/// as `/dev/null`, a pipe, a socket, or a link to one): the atomic rename would put a
/// regular file in its place.
pub fn replaceable(path: &Path, force: bool) -> Result<()> {
    let Ok(link) = std::fs::symlink_metadata(path) else {
        return Ok(());
    };
    // A link is judged by what it points to (a dangling link is replaced like a file).
    let kind = std::fs::metadata(path)
        .map(|m| m.file_type())
        .unwrap_or(link.file_type());
    if !kind.is_file() && !kind.is_symlink() {
        let what = if kind.is_dir() {
            "a folder"
        } else {
            "not a regular file (a device, a pipe or a socket)"
        };
        bail!(
            "{}: is {what}; an output is written only over a regular file, even with --force",
            path.display()
        );
    }
    if !force {
        bail!("{}: exists (use --force to replace it)", path.display());
    }
    Ok(())
}

impl OutputDir {
    /// Open `root` for writing: refused where it exists and is not empty, unless `force`;
    /// created where missing.
    pub fn create(root: &Path, force: bool) -> Result<Self> {
        if root.is_file() {
            bail!("{}: is a file, not a folder", root.display());
        }
        if root.is_dir() && std::fs::read_dir(root)?.next().is_some() && !force {
            bail!(
                "{}: exists and is not empty (use --force to write into it)",
                root.display()
            );
        }
        std::fs::create_dir_all(root)
            .with_context(|| format!("{}: cannot create", root.display()))?;
        let lock = drogue_data::FolderLock::acquire(root)?;
        if force {
            // What an interrupted earlier run was writing (never a finished file).
            drogue_data::remove_temporaries(root, 8)?;
        }
        Ok(Self {
            _lock: lock,
            root: root.to_path_buf(),
            force,
            inputs: HashSet::new(),
            taken: HashSet::new(),
        })
    }

    /// Never write onto `input` (a file the run reads).
    pub fn protect(&mut self, input: &Path) {
        self.inputs.insert(resolved(input));
    }

    /// A name relative to the folder for a file a dataset names: its own relative path
    /// where that stays inside, else (absolute, or with `..`) its file name alone.
    pub fn inside_name(name: &Path) -> PathBuf {
        let plain = name
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
        if plain {
            name.to_path_buf()
        } else {
            name.file_name().map(PathBuf::from).unwrap_or_default()
        }
    }

    /// The path to write `name` (relative, inside the folder) to, its parent folders made.
    /// Refused: a name that leaves the folder, an input of the run, an existing file
    /// without `--force`. A name this run has written already gets a numbered suffix.
    pub fn path(&mut self, name: &Path) -> Result<PathBuf> {
        let plain = name
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
        if !plain || name.file_name().is_none() {
            bail!(
                "{}: an output name must be a relative path inside {} (no `..`, not absolute)",
                name.display(),
                self.root.display()
            );
        }
        let mut candidate = self.root.join(name);
        let mut k = 1;
        while self.taken.contains(&resolved(&candidate)) {
            k += 1;
            let stem = name.file_stem().map(|s| s.to_string_lossy().into_owned());
            let ext = name.extension().map(|e| e.to_string_lossy().into_owned());
            let file = match ext {
                Some(e) => format!("{}_{k}.{e}", stem.unwrap_or_default()),
                None => format!("{}_{k}", stem.unwrap_or_default()),
            };
            candidate = self.root.join(name.with_file_name(file));
        }
        let full = resolved(&candidate);
        if self.inputs.contains(&full) {
            bail!(
                "{}: is an input of this run; it is not written over (choose another output folder)",
                candidate.display()
            );
        }
        replaceable(&candidate, self.force)?;
        if let Some(parent) = candidate.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("{}: cannot create", parent.display()))?;
        }
        self.taken.insert(full);
        Ok(candidate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_stay_inside_are_made_unique_and_inputs_are_never_written() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let out = dir.path().join("out");
        let mut o = OutputDir::create(&out, false).unwrap_or_else(|e| panic!("{e}"));
        let a = o.path(Path::new("x.png")).unwrap_or_else(|e| panic!("{e}"));
        let b = o.path(Path::new("x.png")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a, out.join("x.png"));
        assert_eq!(b, out.join("x_2.png"));
        for bad in ["../x.png", "/tmp/x.png", "a/../../x.png"] {
            let e = o.path(Path::new(bad)).unwrap_err().to_string();
            assert!(e.contains("relative path inside"), "{bad}: {e}");
        }
        assert_eq!(
            OutputDir::inside_name(Path::new("/data/images/f.png")),
            PathBuf::from("f.png")
        );
        assert_eq!(
            OutputDir::inside_name(Path::new("images/f.png")),
            PathBuf::from("images/f.png")
        );
        // An input inside the folder (written into with --force) is never replaced.
        std::fs::write(out.join("source.png"), b"input").unwrap_or_else(|e| panic!("{e}"));
        // While one run holds the folder, a second is refused, even with --force.
        let e = OutputDir::create(&out, true).unwrap_err().to_string();
        assert!(e.contains("being written by another run"), "{e}");
        drop(o);
        let mut o = OutputDir::create(&out, true).unwrap_or_else(|e| panic!("{e}"));
        o.protect(&out.join("source.png"));
        let e = o.path(Path::new("source.png")).unwrap_err().to_string();
        assert!(e.contains("input of this run"), "{e}");
        // Without --force an existing folder is refused, and so is an existing file.
        assert!(OutputDir::create(&out, false).is_err());
    }
}
