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
    /// The network that refines the detector's box [default: models/refiner or
    /// $DROGUE_REFINER; the landmark model if that is missing].
    #[arg(long, value_name = "DIR")]
    pub refiner: Option<PathBuf>,

    /// The network that refines a box already close, after the refiner [default:
    /// models/refiner-fine or $DROGUE_FINE_REFINER; none if that is missing].
    #[arg(long, value_name = "DIR")]
    pub fine_refiner: Option<PathBuf>,

    /// The network for a box closer still, after the fine refiner [default:
    /// models/refiner-finer or $DROGUE_FINER_REFINER; none if that is missing].
    #[arg(long, value_name = "DIR")]
    pub finer_refiner: Option<PathBuf>,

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
    let refiner = load_refiner(
        refiners.refiner.as_deref(),
        default_refiner(),
        "box refiner",
        "--jitter 0.3",
        "the landmark model refines the detector's boxes",
    )?;
    let fine = load_refiner(
        refiners.fine_refiner.as_deref(),
        default_fine_refiner(),
        "fine box refiner",
        "--fine-tune models/refiner --jitter 0.15",
        "boxes are refined without that stage",
    )?;
    let finer = load_refiner(
        refiners.finer_refiner.as_deref(),
        default_finer_refiner(),
        "finer box refiner",
        "--fine-tune models/refiner-fine --jitter 0.08",
        "boxes are refined without that stage",
    )?;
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
    Ok(pipeline
        .with_refiner(refiner)?
        .with_fine_refiner(fine)?
        .with_finer_refiner(finer)?
        .with_verifier(verifier))
}

/// The refiner (`what`) in `given`, else in `default` if that folder has a model; `None`
/// if not, with a note saying so and what follows (`without`).
fn load_refiner(
    given: Option<&Path>,
    default: PathBuf,
    what: &str,
    how: &str,
    without: &str,
) -> Result<Option<drogue_landmarks::Network>> {
    let dir = given.map(Path::to_path_buf).unwrap_or(default);
    if given.is_none() && !dir.join(drogue_landmarks::CONFIG_FILE).is_file() {
        eprintln!("note: no {what} at {}: {without}", dir.display());
        return Ok(None);
    }
    let network = drogue_landmarks::load_model(&dir).with_context(|| {
        format!(
            "loading the box refiner {} (train one with `drogue train --arch sc2 {how}`)",
            dir.display()
        )
    })?;
    Ok(Some(network))
}
