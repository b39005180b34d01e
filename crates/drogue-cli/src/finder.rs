//! The models a finding pipeline is built from, shared by `detect`, `measure` and `track`:
//! the detector, the box refiners and the verifier (each defaulting to the shipped one,
//! [`crate::models`]), loaded with errors that say how to get one.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use drogue_detect::Detector;
use drogue_pipeline::{FindConfig, Finder, Pipeline};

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

    /// The verifier that checks each detection's refined box on the region around it, or
    /// `none`: no verifier, the detector's threshold and the no-drogue check decide alone
    /// (a folder named `none`: `./none`) [default: models/verifier or $DROGUE_VERIFIER;
    /// none if that is missing].
    #[arg(long, value_name = "DIR|none")]
    pub verifier: Option<PathBuf>,
}

impl RefinerArgs {
    /// `--verifier none`.
    fn no_verifier(&self) -> bool {
        self.verifier.as_deref() == Some(Path::new("none"))
    }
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

/// The pipeline that measures the drogues a finder finds ([`build_finder`]): the landmark
/// model, the measurement's settings (`--config`'s `measurement`) and the settings'
/// measuring stages ([`FindConfig::configure`]).
pub fn finding_pipeline(model: Option<&Path>, find: &FindConfig) -> Result<Pipeline> {
    let model = model
        .map(Path::to_path_buf)
        .unwrap_or_else(crate::eval::default_model);
    let network = crate::eval::load_network(&model)?;
    let pipeline = Pipeline::new(
        network,
        drogue_geometry::Camera::platform_default(),
        Default::default(),
        find.measurement,
    )?;
    Ok(find.configure(&pipeline))
}

/// What a finder's thresholds are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Thresholds {
    /// The settings' (`threshold`, `verifier_threshold`), else the models' own.
    Configured,
    /// Zero, to see every score (`drogue detect --calibrate`): the verifier's with a
    /// verifier, the detector's otherwise.
    Calibrating,
}

/// The finder of `drogue detect`, `measure` and `track`: the detector in `detector` (the
/// shipped one by default), the box refiners and verifier of `refiners` (the shipped ones
/// by default; a stage whose default model is missing is left out, with a note), the
/// thresholds of `find`, and `pipeline` measuring, with the no-drogue check for detector
/// boxes (unless the check is off).
pub fn build_finder(
    pipeline: Pipeline,
    detector: Option<&Path>,
    refiners: &RefinerArgs,
    find: &FindConfig,
    thresholds: Thresholds,
) -> Result<Finder> {
    let mut detector = load_detector_arg(detector)?;
    if let Some(t) = find.threshold {
        detector.set_score_threshold(t)?;
    }
    if thresholds == Thresholds::Calibrating {
        detector.set_score_threshold(0.0)?;
    }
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
    let verifier = if refiners.no_verifier() {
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
    // With a verifier, calibrating sets its threshold instead of the detector's (whose
    // place the verification's min_detector_score takes).
    let verifier = match (verifier, thresholds, find.verifier_threshold) {
        (Some(mut v), Thresholds::Calibrating, _) => {
            v.detector_mut().set_score_threshold(0.0)?;
            Some(v)
        }
        (Some(mut v), Thresholds::Configured, Some(t)) => {
            v.detector_mut().set_score_threshold(t)?;
            Some(v)
        }
        (v, _, _) => v,
    };
    Ok(Finder::new(pipeline, detector)
        .with_refiners(chain)?
        .with_verifier(verifier))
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
