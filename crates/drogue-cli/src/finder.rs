//! The models a finding pipeline is built from, shared by `detect`, `measure` and `track`:
//! the detector, the box refiners and the verifier (each defaulting to the shipped one,
//! [`crate::models`]), loaded with errors that say how to get one.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use drogue_detect::Detector;
use drogue_pipeline::Pipeline;

use crate::models::{Shipped, searched, shipped};

/// The shipped detector, or `$DROGUE_DETECTOR` ([`crate::models`]).
pub fn default_detector() -> PathBuf {
    shipped(Shipped::Detector)
}

/// Load the detector of `--detector` (the shipped one, or `$DROGUE_DETECTOR`, by default).
pub fn load_detector_arg(dir: Option<&Path>) -> Result<Detector> {
    load_detector(&dir.map_or_else(default_detector, Path::to_path_buf))
}

/// Load a detector folder, saying how to get one when it fails.
pub fn load_detector(dir: &Path) -> Result<Detector> {
    Detector::load(dir).with_context(|| {
        format!(
            "loading the detector {} (train one with `drogue train-detector`, or pass --detector; {})",
            dir.display(),
            searched(Shipped::Detector)
        )
    })
}

/// The box refiners of `drogue detect`, `measure` and `track` (each stage defaults to the
/// shipped model, and is left out, with a note, when that is missing).
#[derive(Debug, Clone, Default, Args)]
pub struct RefinerArgs {
    /// A box refiner, a stage of the refinement chain: given once per stage, in order
    /// (the settings' `refinement.passes` lists each stage's passes) [default: the shipped
    /// chain models/refiner, models/refiner-fine, models/refiner-finer, or
    /// $DROGUE_REFINER, $DROGUE_FINE_REFINER, $DROGUE_FINER_REFINER, each left out with a
    /// note where it is missing; no refiner at all: the landmark model refines].
    #[arg(long = "refiner", value_name = "DIR")]
    pub refiners: Vec<PathBuf>,

    /// The verifier that checks each detection's refined box on the region around it
    /// [default: models/verifier or $DROGUE_VERIFIER; none if that is missing].
    #[arg(long, value_name = "DIR", conflicts_with = "no_verifier")]
    pub verifier: Option<PathBuf>,

    /// No verifier: the detector's threshold and the no-drogue check decide alone.
    #[arg(long)]
    pub no_verifier: bool,
}

/// A shipped model folder, or the environment variable's.
/// The shipped box refiner, or `$DROGUE_REFINER`.
pub fn default_refiner() -> PathBuf {
    shipped(Shipped::Refiner)
}

/// The shipped fine box refiner, or `$DROGUE_FINE_REFINER`.
pub fn default_fine_refiner() -> PathBuf {
    shipped(Shipped::FineRefiner)
}

/// The shipped finer box refiner, or `$DROGUE_FINER_REFINER`.
pub fn default_finer_refiner() -> PathBuf {
    shipped(Shipped::FinerRefiner)
}

/// The shipped verifier, or `$DROGUE_VERIFIER`.
pub fn default_verifier() -> PathBuf {
    shipped(Shipped::Verifier)
}

/// The pipeline that finds and measures drogues: the landmark model, the refiners of
/// detector boxes ([`add_refiner`]) and the measurement's settings (`--config`'s
/// `measurement`).
pub fn finding_pipeline(
    model: Option<&Path>,
    refiners: &RefinerArgs,
    measurement: drogue_geometry::MeasureConfig,
) -> Result<Pipeline> {
    let model = model
        .map(Path::to_path_buf)
        .unwrap_or_else(crate::eval::default_model);
    let network = crate::eval::load_network(&model)?;
    let pipeline = Pipeline::new(
        network,
        drogue_geometry::Camera::platform_default(),
        Default::default(),
        measurement,
    )?;
    add_refiner(pipeline, refiners)
}

/// `pipeline` with the box refiners of `refiners` (the shipped ones by default; a stage
/// whose default model is missing is left out, with a note), and the no-drogue check for
/// detector boxes (unless the check is off).
pub fn add_refiner(pipeline: Pipeline, refiners: &RefinerArgs) -> Result<Pipeline> {
    let pipeline = match pipeline.drogue_check() {
        Some(_) => pipeline.with_drogue_check(Some(drogue_pipeline::DrogueCheck::after_detector())),
        None => pipeline,
    };
    // The shipped chain, each stage trained on boxes closer than the one before.
    let stages = [
        ("box refiner", "--jitter 0.3"),
        (
            "fine box refiner",
            "--fine-tune models/refiner --jitter 0.15",
        ),
        (
            "finer box refiner",
            "--fine-tune models/refiner-fine --jitter 0.08",
        ),
    ];
    let chain = if refiners.refiners.is_empty() {
        let shipped = [
            default_refiner(),
            default_fine_refiner(),
            default_finer_refiner(),
        ];
        let mut chain = Vec::new();
        for (k, (dir, (what, how))) in shipped.into_iter().zip(stages).enumerate() {
            if dir.join(drogue_landmarks::CONFIG_FILE).is_file() {
                chain.push(load_refiner(&dir, what, how)?);
            } else {
                let without = if k == 0 {
                    "the landmark model refines the detector's boxes"
                } else {
                    "boxes are refined without that stage"
                };
                eprintln!("note: no {what} at {}: {without}", dir.display());
            }
        }
        chain
    } else {
        refiners
            .refiners
            .iter()
            .enumerate()
            .map(|(k, dir)| {
                let (what, how) = stages[k.min(stages.len() - 1)];
                load_refiner(dir, what, how)
            })
            .collect::<Result<_>>()?
    };
    let verifier = if refiners.no_verifier {
        None
    } else {
        let dir = refiners.verifier.clone().unwrap_or_else(default_verifier);
        if refiners.verifier.is_none() && !dir.join(drogue_detect::REGION_FILE).is_file() {
            eprintln!(
                "note: no verifier at {}: the detector's threshold and the no-drogue check decide alone",
                dir.display()
            );
            None
        } else {
            Some(drogue_detect::Verifier::load(&dir).with_context(|| {
                format!(
                    "loading the verifier {} (train one with `drogue train-detector --regions models/detector`)",
                    dir.display()
                )
            })?)
        }
    };
    Ok(pipeline.with_refiners(chain)?.with_verifier(verifier))
}

/// The box refiner (`what`, trained with `drogue train --arch sc2 HOW`) in `dir`.
fn load_refiner(dir: &Path, what: &str, how: &str) -> Result<drogue_landmarks::Network> {
    drogue_landmarks::load_model(dir).with_context(|| {
        format!(
            "loading the {what} {} (train one with `drogue train --arch sc2 {how}`)",
            dir.display()
        )
    })
}
