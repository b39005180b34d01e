//! Where the binary finds its shipped models and its default working folder, so that a
//! binary installed with `cargo install` or copied to another computer works without the
//! source tree it was built from.
//!
//! A shipped model is looked for, in order:
//! 1. the command's flag (`--model`, `--detector`, …: the caller's, before this module);
//! 2. the model's own environment variable (`$DROGUE_MODEL`, `$DROGUE_DETECTOR`, …);
//! 3. `$DROGUE_MODELS/NAME`, where that variable names a folder of model folders (and then
//!    nowhere else);
//! 4. beside the binary: `../share/drogue/models/NAME`, then `models/NAME` in the binary's
//!    folder;
//! 5. the source tree the binary was built from (`models/NAME` of the repository), where it
//!    still exists.

use std::path::{Path, PathBuf};

use anyhow::Result;

/// A model the project ships in `models/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shipped {
    /// The MPDCNN landmark network (`models/mpdcnn`).
    Landmarks,
    /// MPDCNN fine-tuned on platform images (`models/mpdcnn-platform`).
    Platform,
    /// The drogue detector (`models/detector`).
    Detector,
    /// The box refiner (`models/refiner`).
    Refiner,
    /// The fine box refiner (`models/refiner-fine`).
    FineRefiner,
    /// The finer box refiner (`models/refiner-finer`).
    FinerRefiner,
    /// The detector's verifier (`models/verifier`).
    Verifier,
}

impl Shipped {
    /// The model's folder name under `models/`.
    pub fn folder(self) -> &'static str {
        match self {
            Shipped::Landmarks => "mpdcnn",
            Shipped::Platform => "mpdcnn-platform",
            Shipped::Detector => "detector",
            Shipped::Refiner => "refiner",
            Shipped::FineRefiner => "refiner-fine",
            Shipped::FinerRefiner => "refiner-finer",
            Shipped::Verifier => "verifier",
        }
    }

    /// The environment variable that names this model's folder.
    pub fn variable(self) -> Option<&'static str> {
        match self {
            Shipped::Landmarks => Some("DROGUE_MODEL"),
            Shipped::Platform => None,
            Shipped::Detector => Some("DROGUE_DETECTOR"),
            Shipped::Refiner => Some("DROGUE_REFINER"),
            Shipped::FineRefiner => Some("DROGUE_FINE_REFINER"),
            Shipped::FinerRefiner => Some("DROGUE_FINER_REFINER"),
            Shipped::Verifier => Some("DROGUE_VERIFIER"),
        }
    }
}

/// The variable naming a folder of model folders.
pub const MODELS_VARIABLE: &str = "DROGUE_MODELS";

/// The repository the binary was built from, where it still exists.
pub fn source_tree() -> Option<PathBuf> {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    std::fs::canonicalize(dir)
        .ok()
        .filter(|d| d.join("Cargo.toml").is_file() && d.join("crates/drogue-cli").is_dir())
}

/// The folders of model folders searched, in order.
pub fn model_roots() -> Vec<PathBuf> {
    if let Some(dir) = std::env::var_os(MODELS_VARIABLE) {
        return vec![PathBuf::from(dir)];
    }
    let mut roots = Vec::new();
    if let Some(bin) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        roots.push(bin.join("../share/drogue/models"));
        roots.push(bin.join("models"));
    }
    if let Some(repo) = source_tree() {
        roots.push(repo.join("models"));
    }
    roots
}

/// The folder of a shipped model: its variable's value, else the first root that holds
/// it, else the first place looked (so that loading it fails with [`searched`]'s list).
pub fn shipped(model: Shipped) -> PathBuf {
    if let Some(dir) = model.variable().and_then(std::env::var_os) {
        return PathBuf::from(dir);
    }
    let roots = model_roots();
    roots
        .iter()
        .map(|r| r.join(model.folder()))
        .find(|d| d.is_dir())
        .or_else(|| roots.first().map(|r| r.join(model.folder())))
        .unwrap_or_else(|| PathBuf::from("models").join(model.folder()))
}

/// Every place a shipped model is looked for, for error messages.
pub fn searched(model: Shipped) -> String {
    let mut places: Vec<String> = Vec::new();
    if let Some(v) = model.variable() {
        places.push(format!("${v}"));
    }
    places.extend(
        model_roots()
            .iter()
            .map(|r| r.join(model.folder()).display().to_string()),
    );
    format!(
        "the shipped `{}` model is looked for in: {} (set ${MODELS_VARIABLE} to a copy of the \
         repository's models/ folder, or pass the model's flag)",
        model.folder(),
        places.join(", ")
    )
}

/// The default folder for generated data and reports: the source tree's `target/drogue`
/// where the binary runs from its source tree, else `drogue-work` in the current folder.
pub fn work_dir() -> PathBuf {
    match source_tree() {
        Some(repo) => repo.join("target/drogue"),
        None => PathBuf::from("drogue-work"),
    }
}

/// Make the dataset `spec` in `dir` unless it is there already with exactly that spec
/// (the folder is under [`work_dir`] and owned by the project, so it may be replaced).
pub fn generated(spec: &drogue_synth::DatasetSpec, dir: &Path, what: &str) -> Result<()> {
    let spec_file = dir.join(drogue_synth::SPEC_FILE);
    let current = std::fs::read_to_string(&spec_file)
        .ok()
        .and_then(|t| serde_json::from_str::<drogue_synth::DatasetSpec>(&t).ok())
        .is_some_and(|s| &s == spec)
        && dir.join(drogue_data::ANNOTATIONS_FILE).is_file();
    if !current {
        eprintln!("making {what} in {} …", dir.display());
        drogue_synth::write_dataset(spec, dir, drogue_synth::Existing::Force, |_| {})?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_model_has_a_folder_in_the_repository() {
        let repo = source_tree().expect("the tests run from the source tree");
        for m in [
            Shipped::Landmarks,
            Shipped::Platform,
            Shipped::Detector,
            Shipped::Refiner,
            Shipped::FineRefiner,
            Shipped::FinerRefiner,
            Shipped::Verifier,
        ] {
            assert!(repo.join("models").join(m.folder()).is_dir(), "{m:?}");
            assert!(searched(m).contains(m.folder()));
        }
    }
}
