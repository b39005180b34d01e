//! `drogue detect` (find the drogue in whole frames) and `drogue train-detector`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_detect::{
    DetectionScores, Detector, DetectorConfig, DetectorFrame, DetectorTrainConfig, RegionConfig,
    RegionSampling, load_detector_frames, load_region_frames, train_detector,
};
use drogue_geometry::BoundingBox;
use drogue_landmarks::Split;
use drogue_pipeline::{FindConfig, FinderWorkspace, Finding, NoDrogue, Pipeline, Refinement};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;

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

/// The pipeline that finds and measures drogues: the landmark model and the refiners of
/// detector boxes ([`add_refiner`]).
pub fn finding_pipeline(model: Option<&Path>, refiners: &RefinerArgs) -> Result<Pipeline> {
    let model = model
        .map(Path::to_path_buf)
        .unwrap_or_else(crate::eval::default_model);
    let network = crate::eval::load_network(&model)?;
    let pipeline = Pipeline::new(
        network,
        drogue_geometry::Camera::platform_default(),
        Default::default(),
        Default::default(),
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

/// Find the drogue's box in whole frames with the learned detector (a heat map on the
/// downscaled frame, refined by the landmark network's rim fit).
///
/// Prints per image `image_id`, `box` [x, y, w, h] and `score` (no box: no drogue). When
/// the dataset has ground truth, the summary gives median IoU with the rim box, recall at
/// IoU 0.5 and 0.75, and false alarms on the drogue-free frames (images without an
/// annotation), for the detector's coarse box and the refined one. A drogue wholly hidden
/// (every landmark labelled hidden, e.g. behind the tanker), or blank in the image (its box
/// one even grey, e.g. clipped white against the sun), is left out of the scores and
/// counted apart: no detector can see it, and no box there is a false alarm either.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Full-frame dataset folders (DIR/annotations.json, DIR/images/; repeat to pool them,
    /// e.g. frames with drogues and drogue-free frames).
    #[arg(long, value_name = "DIR")]
    data: Vec<PathBuf>,

    /// Image files instead of a dataset (repeat).
    #[arg(long = "image", value_name = "IMG", conflicts_with = "data")]
    images: Vec<PathBuf>,

    /// The detector [default: the shipped one, models/detector, or $DROGUE_DETECTOR].
    #[arg(long, value_name = "DIR")]
    detector: Option<PathBuf>,

    /// The landmark model that refines the box [default: models/mpdcnn or $DROGUE_MODEL].
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    #[command(flatten)]
    refiners: RefinerArgs,

    #[command(flatten)]
    settings: crate::config::ConfigArgs,

    /// Choose the score threshold on these frames: the lowest that keeps the false alarms
    /// on their drogue-free frames, after refinement and the no-drogue check, at most this
    /// share (the frames are run once at threshold 0; a frame's best cell does not depend
    /// on the threshold). With a verifier, its threshold on the verified score (the
    /// detector's threshold is then not used). Prints the threshold; results are given at
    /// it.
    #[arg(long, value_name = "SHARE", value_parser = unit_interval)]
    calibrate: Option<f32>,

    /// With --calibrate: write the chosen threshold into the detector folder's
    /// detector.json, or the verifier folder's with a verifier (the weights are rewritten
    /// unchanged).
    #[arg(long, requires = "calibrate")]
    save_threshold: bool,

    /// Print one JSON object per image and a summary object instead of a table.
    #[arg(long)]
    json: bool,
}

/// The lowest threshold at which at most `max_false_alarms` of `empty_frames` drogue-free
/// frames give a drogue, from the scores of those that gave one at threshold 0.
fn calibrated_threshold(mut passing: Vec<f32>, empty_frames: usize, max_false_alarms: f32) -> f32 {
    passing.sort_by(|a, b| b.total_cmp(a));
    // (The nudge keeps 0.02 × 100 at 2 although 0.02 is a little less as an f32.)
    let allowed = (f64::from(max_false_alarms) * empty_frames as f64 + 1e-6).floor() as usize;
    match passing.get(allowed) {
        // Just above the first score that would be one false alarm too many.
        Some(&s) => (s + 1e-6).min(0.999_999),
        None => 0.0,
    }
}

fn unit_interval(s: &str) -> std::result::Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be within [0, 1), got {v}"))
    }
}

/// The most grey levels that the pixels of a drogue's true box may span for the drogue
/// to count as blank ([`blank_drogue`]). On the calibration frames the blank drogues' boxes
/// span 0–6 levels (clipped white: hub and canopy both washed out) and the next ones more
/// than 24.
const BLANK_GREY_RANGE: u8 = 8;

/// Whether the drogue whose true box is `truth` left no trace in `frame`: every pixel of
/// its box (clamped to the frame) within [`BLANK_GREY_RANGE`] grey levels. A box wholly
/// outside the frame is not blank (its drogue is hidden, not washed out).
fn blank_drogue(frame: &image::GrayImage, truth: &BoundingBox) -> bool {
    let (w, h) = (f64::from(frame.width()), f64::from(frame.height()));
    let (x0, y0) = (truth.x.max(0.0).floor(), truth.y.max(0.0).floor());
    let (x1, y1) = (
        (truth.x + truth.width).min(w).ceil(),
        (truth.y + truth.height).min(h).ceil(),
    );
    if !(x0 < x1 && y0 < y1) {
        return false;
    }
    let (mut low, mut high) = (u8::MAX, u8::MIN);
    for y in y0 as u32..y1 as u32 {
        for x in x0 as u32..x1 as u32 {
            let v = frame.get_pixel(x, y).0[0];
            (low, high) = (low.min(v), high.max(v));
        }
    }
    high - low <= BLANK_GREY_RANGE
}

/// One image to detect in: its id, file and the truth if known.
struct Item {
    image_id: u64,
    file: PathBuf,
    truth: Option<Option<BoundingBox>>,
    /// The drogue is there but wholly hidden: every landmark labelled hidden.
    hidden: bool,
}

fn items(args: &DetectArgs) -> Result<Vec<Item>> {
    if !args.data.is_empty() {
        let mut out = Vec::new();
        for dir in &args.data {
            out.extend(dataset_items(dir)?);
        }
        return Ok(out);
    }
    Ok(args
        .images
        .iter()
        .enumerate()
        .map(|(i, f)| Item {
            image_id: i as u64,
            file: f.clone(),
            truth: None,
            hidden: false,
        })
        .collect())
}

fn dataset_items(dir: &Path) -> Result<Vec<Item>> {
    let dataset = drogue_data::Dataset::open(dir)
        .with_context(|| format!("reading the dataset {}", dir.display()))?;
    let by_image = dataset.coco.annotations_by_image();
    let mut out = Vec::new();
    for image in &dataset.coco.images {
        let first = by_image.get(&image.id).and_then(|a| a.first());
        let truth = match first {
            None => None,
            Some(a) => Some(a.bounding_box().map_err(|e| {
                anyhow::anyhow!(
                    "{}: annotation {} (image {}): {e}",
                    dir.display(),
                    a.id,
                    image.id
                )
            })?),
        };
        // Unlabelled keypoints (an annotation with a box only) say nothing about visibility.
        let hidden = first
            .and_then(|a| a.labelled_landmarks().ok())
            .is_some_and(|l| l.visibility.iter().all(|&v| v == 1));
        out.push(Item {
            image_id: image.id,
            file: dataset.image_path(image),
            truth: Some(truth),
            hidden,
        });
    }
    if out.is_empty() {
        bail!("{}: the dataset has no images", dir.display());
    }
    Ok(out)
}

/// A drogue found in an image.
struct Hit {
    /// The detector's box.
    coarse: BoundingBox,
    /// The refined box, measured in.
    refined: BoundingBox,
    /// The detector's score.
    score: f32,
    /// The verified score (the detector's and the verifier's), with a verifier.
    verified_score: Option<f32>,
    /// The rim was drawn from the hub of a washed-out canopy.
    washed: bool,
}

/// Per image: an error, the drogue found, or why there is no drogue.
type Outcome = std::result::Result<std::result::Result<Hit, NoDrogue>, String>;

/// The pipeline's finding in `frame` (the image of `item`) as an outcome.
fn find_in(
    pipeline: &Pipeline,
    detector: &Detector,
    frame: &image::GrayImage,
    refinement: Refinement,
    workspace: &mut FinderWorkspace,
    item: &Item,
) -> Outcome {
    let finding = pipeline
        .find(detector, frame, refinement, workspace)
        .map_err(|e| format!("{}: {e}", item.file.display()))?;
    Ok(match finding {
        Finding::Found(f) => Ok(Hit {
            coarse: f.coarse.bbox,
            refined: f.bbox,
            score: f.score,
            verified_score: f.verified_score,
            washed: f.measurement.as_ref().is_ok_and(|m| m.washed_hub.is_some()),
        }),
        Finding::NoDrogue(why) => Err(why),
    })
}

/// The scores (`score` of each hit) of the drogue-free frames that gave a drogue, and how
/// many drogue-free frames there are; an error when there are none.
fn drogue_free_scores(
    items: &[Item],
    outcomes: &[Outcome],
    score: impl Fn(&Hit) -> f32,
) -> Result<(Vec<f32>, usize)> {
    let empty: Vec<&Outcome> = items
        .iter()
        .zip(outcomes)
        .filter(|(item, _)| matches!(item.truth, Some(None)))
        .map(|(_, o)| o)
        .collect();
    if empty.is_empty() {
        bail!(
            "--calibrate needs drogue-free frames (images without an annotation in a --data folder, e.g. `drogue synth --full-frame --no-drogue`)"
        );
    }
    let passing = empty
        .iter()
        .filter_map(|o| match o {
            Ok(Ok(hit)) => Some(score(hit)),
            _ => None,
        })
        .collect();
    Ok((passing, empty.len()))
}

/// Choose the threshold on `outcomes` (found at threshold 0), set it (and save it with
/// --save-threshold), and return the outcomes at it.
fn calibrate(
    args: &DetectArgs,
    dir: &Path,
    detector: &mut Detector,
    items: &[Item],
    outcomes: Vec<Outcome>,
    max_false_alarms: f32,
) -> Result<Vec<Outcome>> {
    let (passing, empty) = drogue_free_scores(items, &outcomes, |hit| hit.score)?;
    let threshold = calibrated_threshold(passing, empty, max_false_alarms);
    detector.set_score_threshold(threshold)?;
    eprintln!(
        "calibrated threshold {threshold:.4}: at most {:.1} % false alarms on {} drogue-free frame(s)",
        100.0 * max_false_alarms,
        empty
    );
    if args.save_threshold {
        save_threshold(detector, dir, "threshold")?;
    }
    Ok(outcomes
        .into_iter()
        .map(|o| match o {
            // At the threshold the detector stops before the refinement and the check.
            Ok(Ok(Hit { score, .. }) | Err(NoDrogue::NotADrogue { score, .. }))
                if score < threshold =>
            {
                Ok(Err(NoDrogue::BelowThreshold { score, threshold }))
            }
            other => other,
        })
        .collect())
}

/// Write `detector` (its new threshold; the weights unchanged) into `dir`, and say so.
fn save_threshold(detector: &Detector, dir: &Path, what: &str) -> Result<()> {
    detector
        .save(dir)
        .with_context(|| format!("saving the threshold into {}", dir.display()))?;
    eprintln!(
        "wrote the {what} into {}",
        dir.join(drogue_detect::DETECTOR_FILE).display()
    );
    Ok(())
}

/// [`calibrate`] for the verifier's threshold (the frames found at the detector's
/// --verify-from and the verifier's threshold 0).
fn calibrate_verifier(
    args: &DetectArgs,
    find: &FindConfig,
    verifier: &mut drogue_detect::Verifier,
    items: &[Item],
    outcomes: Vec<Outcome>,
    max_false_alarms: f32,
) -> Result<Vec<Outcome>> {
    let gate = gate_score(&find.refinement);
    let outcomes: Vec<Outcome> = outcomes
        .into_iter()
        .map(|o| match o {
            Ok(Ok(Hit { score, .. }) | Err(NoDrogue::NotADrogue { score, .. })) if score < gate => {
                Ok(Err(NoDrogue::BelowThreshold {
                    score,
                    threshold: gate,
                }))
            }
            other => other,
        })
        .collect();
    let (passing, empty) =
        drogue_free_scores(items, &outcomes, |hit| hit.verified_score.unwrap_or(0.0))?;
    let threshold = calibrated_threshold(passing, empty, max_false_alarms);
    verifier.detector_mut().set_score_threshold(threshold)?;
    eprintln!(
        "calibrated verifier threshold {threshold:.4} (detections from score {gate}): at most {:.1} % false alarms on {} drogue-free frame(s)",
        100.0 * max_false_alarms,
        empty
    );
    if args.save_threshold {
        let dir = args
            .refiners
            .verifier
            .clone()
            .unwrap_or_else(default_verifier);
        save_threshold(verifier.detector(), &dir, "verifier's threshold")?;
    }
    Ok(outcomes
        .into_iter()
        .map(|o| match o {
            Ok(Ok(Hit {
                score,
                verified_score,
                ..
            })) if verified_score.unwrap_or(0.0) < threshold => Ok(Err(NoDrogue::NotVerified {
                score,
                verified_score: verified_score.unwrap_or(0.0),
                threshold,
            })),
            other => other,
        })
        .collect())
}

/// The name of a miss's kind in the summary and the JSON records.
fn miss_kind(why: &NoDrogue) -> &'static str {
    match why {
        NoDrogue::BelowThreshold { .. } => "below_threshold",
        NoDrogue::NotADrogue { .. } => "not_a_drogue",
        NoDrogue::NotVerified { .. } => "not_verified",
    }
}

fn box_json(b: &BoundingBox) -> serde_json::Value {
    json!([b.x, b.y, b.width, b.height])
}

/// The least detector score that a verifier looks at, under `refinement`.
fn gate_score(refinement: &Refinement) -> f32 {
    refinement
        .verification
        .unwrap_or_default()
        .min_detector_score
}

/// Run `drogue detect`.
pub fn run(args: &DetectArgs) -> Result<ExitCode> {
    let find = args.settings.load()?;
    if args.settings.print_config {
        println!("{}", find.to_json());
        return Ok(ExitCode::SUCCESS);
    }
    if args.data.is_empty() && args.images.is_empty() {
        bail!("give frames to look at: --data DIR or --image IMG");
    }
    if args.calibrate.is_some() && (find.threshold.is_some() || find.verifier_threshold.is_some()) {
        bail!(
            "--calibrate chooses the threshold: leave `threshold` and `verifier_threshold` out of --config"
        );
    }
    let detector_dir = args.detector.clone().unwrap_or_else(default_detector);
    let mut detector = load_detector(&detector_dir)?;
    if let Some(t) = find.threshold {
        detector.set_score_threshold(t)?;
    }
    if args.calibrate.is_some() {
        detector.set_score_threshold(0.0)?;
    }
    let mut pipeline = finding_pipeline(args.model.as_deref(), &args.refiners)?;
    // With a verifier, --calibrate sets its threshold instead of the detector's (whose
    // place the verification's min_detector_score takes).
    let mut verifier = pipeline.verifier().cloned();
    if let Some(v) = &mut verifier {
        let threshold = match (args.calibrate, find.verifier_threshold) {
            (Some(_), _) => Some(0.0),
            (None, t) => t,
        };
        if let Some(t) = threshold {
            v.detector_mut().set_score_threshold(t)?;
            pipeline = pipeline.with_verifier(Some(v.clone()));
        }
    }
    let items = items(args)?;
    let refinement = find.refinement;
    // Per image the outcome, and whether its drogue is blank in the frame.
    let (outcomes, blank): (Vec<Outcome>, Vec<bool>) = items
        .par_iter()
        .map_init(FinderWorkspace::default, |ws, item| {
            let frame = match image::open(&item.file) {
                Ok(f) => f.to_luma8(),
                Err(e) => {
                    let why = format!("{}: cannot read the image: {e}", item.file.display());
                    return (Err(why), false);
                }
            };
            let blank = matches!(item.truth, Some(Some(t)) if blank_drogue(&frame, &t));
            (
                find_in(&pipeline, &detector, &frame, refinement, ws, item),
                blank,
            )
        })
        .unzip();
    let outcomes = match args.calibrate {
        Some(max) => match &mut verifier {
            None => calibrate(args, &detector_dir, &mut detector, &items, outcomes, max)?,
            Some(v) => calibrate_verifier(args, &find, v, &items, outcomes, max)?,
        },
        None => outcomes,
    };
    let mut failures = 0;
    let (mut hidden, mut blank_frames) = (0usize, 0usize);
    // Drogues not found at IoU 0.5, by why.
    let mut misses = std::collections::BTreeMap::<&str, usize>::new();
    let mut coarse_results = Vec::new();
    let mut refined_results = Vec::new();
    if !args.json {
        println!(
            "{:>8}  {:<40} {:>6}  box [x, y, w, h]",
            "image", "file", "score"
        );
    }
    for ((item, outcome), &blank) in items.iter().zip(&outcomes).zip(&blank) {
        let name = item.file.display().to_string();
        match outcome {
            Err(e) => {
                failures += 1;
                if args.json {
                    println!("{}", json!({"image_id": item.image_id, "error": e}));
                } else {
                    eprintln!("error: {e}");
                }
            }
            Ok(finding) => {
                let found = finding.as_ref().ok();
                match &item.truth {
                    Some(_) if item.hidden => hidden += 1,
                    Some(_) if blank => blank_frames += 1,
                    Some(truth) => {
                        let iou = |b: &BoundingBox| truth.map(|t| b.iou(&t)).unwrap_or(0.0);
                        coarse_results.push((found.map(|f| iou(&f.coarse)), truth.is_some()));
                        refined_results.push((found.map(|f| iou(&f.refined)), truth.is_some()));
                        if truth.is_some() {
                            let kind = match finding {
                                Ok(f) if iou(&f.refined) >= 0.5 => None,
                                Ok(_) => Some("box_off"),
                                Err(why) => Some(miss_kind(why)),
                            };
                            if let Some(kind) = kind {
                                *misses.entry(kind).or_insert(0) += 1;
                            }
                        }
                    }
                    None => {}
                }
                if args.json {
                    let mut record = json!({
                        "image_id": item.image_id,
                        "file": name,
                        "box": found.map(|f| box_json(&f.refined)),
                        "score": found.map(|f| f.score),
                        "coarse_box": found.map(|f| box_json(&f.coarse)),
                    });
                    if let Err(why) = finding {
                        record["no_drogue"] = json!(why.to_string());
                        record["no_drogue_reason"] = json!(miss_kind(why));
                    }
                    if item.hidden {
                        record["hidden"] = json!(true);
                    } else if blank {
                        record["blank"] = json!(true);
                    }
                    if found.is_some_and(|f| f.washed) {
                        record["washed_canopy"] = json!(true);
                    }
                    if let Some(v) = found.and_then(|f| f.verified_score) {
                        record["verified_score"] = json!(v);
                    }
                    if let Some(truth) = &item.truth {
                        record["truth_box"] = truth.map(|t| box_json(&t)).into();
                        record["iou"] = match (found, truth) {
                            (Some(f), Some(t)) => json!(f.refined.iou(t)),
                            _ => serde_json::Value::Null,
                        };
                    }
                    println!("{record}");
                } else {
                    match found {
                        Some(Hit {
                            refined: b,
                            score,
                            washed,
                            ..
                        }) => println!(
                            "{:>8}  {:<40} {:>6.3}  [{:.1}, {:.1}, {:.1}, {:.1}]{}",
                            item.image_id,
                            name,
                            score,
                            b.x,
                            b.y,
                            b.width,
                            b.height,
                            if *washed {
                                "  (washed-out canopy: rim drawn from the hub)"
                            } else {
                                ""
                            }
                        ),
                        None => {
                            println!("{:>8}  {:<40} {:>6}  no drogue", item.image_id, name, "-")
                        }
                    }
                }
            }
        }
    }
    if !coarse_results.is_empty() {
        let coarse = DetectionScores::from_results(&coarse_results);
        let refined = DetectionScores::from_results(&refined_results);
        let verifier_threshold = verifier
            .as_ref()
            .map(|v| v.detector().config().score_threshold);
        if args.json {
            println!(
                "{}",
                json!({"summary": {"refined": refined, "coarse": coarse, "failed": failures,
                    "hidden_drogue_frames": hidden, "blank_drogue_frames": blank_frames,
                    "misses": misses,
                    "threshold": detector.config().score_threshold,
                    "verifier_threshold": verifier_threshold,
                    "refinement": pipeline.describe_refinement(refinement)}})
            );
        } else {
            println!();
            println!(
                "{} frames with a drogue, {} without (threshold {:.3}{}; refinement: {})",
                refined.drogue_frames,
                refined.empty_frames,
                detector.config().score_threshold,
                verifier_threshold
                    .map(|t| format!(", verified score {t:.3}"))
                    .unwrap_or_default(),
                pipeline.describe_refinement(refinement)
            );
            if hidden > 0 {
                println!("{hidden} frame(s) whose drogue is wholly hidden left out of the scores");
            }
            if blank_frames > 0 {
                println!(
                    "{blank_frames} frame(s) whose drogue is blank in the image (its box one even grey) left out of the scores"
                );
            }
            if !misses.is_empty() {
                let parts: Vec<String> = misses.iter().map(|(k, n)| format!("{n} {k}")).collect();
                println!("drogues missed at IoU 0.5: {}", parts.join(", "));
            }
            println!(
                "{:<8} {:>10} {:>11} {:>12} {:>13}",
                "box", "median IoU", "recall@0.5", "recall@0.75", "false alarms"
            );
            for (name, s) in [("coarse", coarse), ("refined", refined)] {
                println!(
                    "{:<8} {:>10.3} {:>10.1} % {:>10.1} % {:>11.1} %",
                    name,
                    s.median_iou,
                    100.0 * s.recall_50,
                    100.0 * s.recall_75,
                    100.0 * s.false_alarms
                );
            }
        }
    }
    if failures > 0 {
        eprintln!("{failures} image(s) failed; the others were detected");
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

/// Train the drogue detector on full-frame datasets (their train split; the validation
/// split reports progress and sets the score threshold; images without an annotation are
/// drogue-free frames). Checkpoints are written atomically; --resume continues an
/// interrupted run. The same seed gives the same detector.
#[derive(Debug, Args)]
pub struct TrainDetectorArgs {
    /// Full-frame dataset folders (repeat; frames of all are pooled).
    #[arg(long = "data", value_name = "DIR", required = true)]
    data: Vec<PathBuf>,

    /// Output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// Steps.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..))]
    iterations: u64,

    /// Windows per step.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..))]
    batch: u64,

    /// Learning rate of Adam (a tenth for the last fifth of the run; a resumed run keeps
    /// the step where that happens).
    #[arg(long, value_name = "RATE", default_value_t = 1e-3)]
    lr: f32,

    /// Seed of the weights, the windows and the augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,

    /// Channels of the four convolutions, `c1,c2,c3,c4`.
    #[arg(long, value_name = "C1,C2,C3,C4", default_value = "12,24,32,32", value_parser = parse_channels)]
    channels: [usize; 4],

    /// Downscaled pixels of edge padding on each side of a frame, so that drogues at the
    /// frame's edges are covered by cells (0: none, as detectors before it) [default: 32;
    /// with --regions, 0 and nothing else].
    #[arg(long, value_name = "PX", value_parser = clap::value_parser!(u32).range(0..=256))]
    pad: Option<u32>,

    /// Train a verifier instead: a detector on square regions around candidate boxes (the
    /// true rim box, the hub's, and this whole-frame detector's best box, whose false
    /// alarms on drogue-free frames are the negatives that matter), resampled to
    /// --region-input pixels. `drogue detect --verifier OUT` then checks every detection
    /// with it.
    #[arg(long, value_name = "DETECTOR_DIR")]
    regions: Option<PathBuf>,

    /// With --regions: the region's side as a multiple of the candidate box's longer side.
    #[arg(long, value_name = "FACTOR", default_value_t = drogue_detect::RegionConfig::default().context, requires = "regions")]
    context: f64,

    /// With --regions: the side of the verifier's input, pixels (even, at least 76).
    #[arg(long, value_name = "PX", default_value_t = drogue_detect::RegionConfig::default().input, requires = "regions")]
    region_input: usize,

    /// Start from this trained detector's weights (same channels) instead of random ones.
    #[arg(long, value_name = "DIR")]
    init: Option<PathBuf>,

    /// Most false alarms allowed on the validation split's drogue-free frames when the
    /// score threshold is set (a share).
    #[arg(long, default_value_t = drogue_detect::DEFAULT_FALSE_ALARMS)]
    max_false_alarms: f64,

    /// Validate and checkpoint every this many steps.
    #[arg(long, value_name = "STEPS", default_value_t = 250)]
    validate_every: u64,

    /// Continue an interrupted run in OUT.
    #[arg(long, conflicts_with = "force")]
    resume: bool,

    /// Train into a non-empty OUT (its detector files are replaced).
    #[arg(long)]
    force: bool,
}

fn parse_channels(s: &str) -> std::result::Result<[usize; 4], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{p}` is not a whole number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v.as_slice() {
        [a, b, c, d] if v.iter().all(|c| (1..=512).contains(c)) => Ok([*a, *b, *c, *d]),
        [_, _, _, _] => Err("each channel count must be within 1–512".into()),
        _ => Err(format!("expected four channel counts, got {}", v.len())),
    }
}

/// Run `drogue train-detector`.
pub fn train(args: &TrainDetectorArgs) -> Result<ExitCode> {
    crate::train::refuse_non_empty(&args.out, args.resume, args.force)?;
    if !(0.0..1.0).contains(&args.max_false_alarms) {
        bail!(
            "--max-false-alarms {} must be within [0, 1)",
            args.max_false_alarms
        );
    }
    // With --regions: how the regions are drawn, and the detector whose boxes they are
    // drawn around.
    let regions = match &args.regions {
        None => None,
        Some(dir) => {
            if args.pad.is_some_and(|p| p != 0) {
                bail!("--regions: a verifier looks at its region as it is (--pad 0)");
            }
            let sampling = RegionSampling {
                region: RegionConfig {
                    context: args.context,
                    input: args.region_input,
                },
                ..Default::default()
            };
            sampling.validate().context("--context / --region-input")?;
            let mining = Detector::load(dir).with_context(|| {
                format!(
                    "--regions {}: the whole-frame detector whose boxes the regions are drawn around",
                    dir.display()
                )
            })?;
            Some((sampling, mining))
        }
    };
    let sampling = regions.as_ref().map(|r| r.0);
    let detector = DetectorConfig {
        seed: args.seed,
        channels: args.channels,
        pad: match sampling {
            Some(_) => 0,
            None => args.pad.unwrap_or(32),
        },
        downscale: match sampling {
            Some(_) => 1,
            None => DetectorConfig::default().downscale,
        },
        ..Default::default()
    };
    // A resumed run keeps the schedule it started with (the decay at four fifths of its
    // first --iterations), so that --iterations alone can extend it.
    let saved_decay = || -> Option<u64> {
        let text = std::fs::read_to_string(args.out.join("train.json")).ok()?;
        serde_json::from_str::<serde_json::Value>(&text)
            .ok()?
            .get("decay_step")?
            .as_u64()
    };
    let decay_step = args
        .resume
        .then(saved_decay)
        .flatten()
        .unwrap_or(args.iterations - args.iterations / 5);
    let config = DetectorTrainConfig {
        detector: detector.clone(),
        batch: args.batch as usize,
        learning_rate: args.lr,
        decay_step,
        iterations: args.iterations,
        validate_every: args.validate_every,
        checkpoint_every: args.validate_every,
        seed: args.seed,
        init: args.init.clone(),
        window: match sampling {
            Some(s) => [s.region.input, s.region.input],
            None => DetectorTrainConfig::default().window,
        },
        ..Default::default()
    };
    config.validate()?;
    let mut train_frames: Vec<DetectorFrame> = Vec::new();
    let mut validation: Vec<DetectorFrame> = Vec::new();
    for dir in &args.data {
        let loaded = match &regions {
            Some((s, det)) => load_region_frames(dir, det, s, args.seed),
            None => load_detector_frames(dir, detector.downscale),
        };
        let (frames, skipped) = loaded.with_context(|| format!("reading {}", dir.display()))?;
        for s in &skipped {
            eprintln!("warning: {}: skipped {s}", dir.display());
        }
        for f in frames {
            match Split::of(f.image_id) {
                Split::Train => train_frames.push(f),
                Split::Validation => validation.push(f),
                Split::Test => {}
            }
        }
    }
    let empty = |v: &[DetectorFrame]| v.iter().filter(|f| f.bbox.is_none()).count();
    eprintln!(
        "{} training {what} ({} drogue-free), {} validation {what} ({} drogue-free)",
        train_frames.len(),
        empty(&train_frames),
        validation.len(),
        empty(&validation),
        what = if sampling.is_some() {
            "regions"
        } else {
            "frames"
        }
    );
    if let Some(s) = &sampling {
        // Beside the weights from the start, so that a checkpoint is a usable verifier.
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        drogue_data::write_json_atomic(&args.out.join(drogue_detect::REGION_FILE), &s.region)?;
    }
    let bar = ProgressBar::new(args.iterations);
    bar.set_style(
        ProgressStyle::with_template(
            "detector [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta}  {msg}",
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let first_step = std::cell::Cell::new(None::<u64>);
    let state = train_detector(
        &config,
        &train_frames,
        &validation,
        &args.out,
        args.resume,
        |p| {
            if first_step.get().is_none() {
                first_step.set(Some(p.step));
            }
            bar.set_position(p.step);
            bar.set_message(format!(
                "loss {:.4}{}",
                p.loss,
                p.validation
                    .map(|v| format!(
                        ", validation median IoU {:.3}, recall@0.5 {:.1} %",
                        v.median_iou,
                        100.0 * v.recall_50
                    ))
                    .unwrap_or_default()
            ));
        },
    )?;
    bar.finish_and_clear();
    // The threshold for the requested false-alarm budget (train_detector uses the default).
    let mut trained = Detector::load(&args.out)?;
    if !validation.is_empty() {
        let best = drogue_detect::best_detections(&trained, &validation)?;
        let truth: Vec<_> = validation.iter().map(|f| f.frame_bbox).collect();
        if let Some(t) = drogue_detect::choose_threshold(&best, &truth, args.max_false_alarms) {
            trained.set_score_threshold(t)?;
            trained.save(&args.out)?;
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    let steps_this_run = first_step.get().map_or(0, |f| state.step + 1 - f);
    let last = state.validation.last().map(|v| v.1);
    let record = json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "data": args.data,
        "training_frames": train_frames.len(),
        "validation_frames": validation.len(),
        "iterations": args.iterations,
        "batch": args.batch,
        "learning_rate": args.lr,
        "score_threshold": trained.config().score_threshold,
        "final_validation": last,
        "steps_this_run": steps_this_run,
        "seconds_this_run": seconds,
    });
    let record_file = args.out.join("training.json");
    if steps_this_run > 0 || !record_file.is_file() {
        drogue_data::write_json_atomic(&record_file, &record)?;
    }
    eprintln!(
        "detector: {} steps, threshold {:.3}; validation (coarse boxes): {} → {}",
        state.step,
        trained.config().score_threshold,
        last.map(|s| format!(
            "median IoU {:.3}, recall@0.5 {:.1} %, false alarms {:.1} %",
            s.median_iou,
            100.0 * s.recall_50,
            100.0 * s.false_alarms
        ))
        .unwrap_or_else(|| "no validation frames".into()),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibrated_threshold_allows_the_share_of_false_alarms_and_no_more() {
        let passing = vec![0.9, 0.2, 0.5, 0.7];
        // 100 drogue-free frames, 2 % allowed: two may pass, so just above the third.
        let t = calibrated_threshold(passing.clone(), 100, 0.02);
        assert!(t > 0.5 && t < 0.5001, "{t}");
        assert_eq!(passing.iter().filter(|s| **s >= t).count(), 2);
        // None allowed: above the best.
        let t = calibrated_threshold(passing.clone(), 100, 0.0);
        assert!(passing.iter().all(|s| *s < t));
        // As many allowed as pass: no threshold is needed.
        assert_eq!(calibrated_threshold(passing, 100, 0.05), 0.0);
    }

    #[test]
    fn a_drogue_is_blank_only_when_its_whole_box_is_one_even_grey() {
        // Clipped white with a faint step of 8 levels: blank; 9 levels: a trace.
        let mut frame = image::GrayImage::from_pixel(100, 80, image::Luma([255]));
        frame.put_pixel(30, 30, image::Luma([247]));
        let b = |x, y, w, h| BoundingBox::new(x, y, w, h).unwrap_or_else(|e| panic!("{e}"));
        assert!(blank_drogue(&frame, &b(20.5, 20.5, 20.0, 20.0)));
        frame.put_pixel(39, 39, image::Luma([246]));
        assert!(!blank_drogue(&frame, &b(20.5, 20.5, 20.0, 20.0)));
        // The pixel at the box's far corner, partly covered, counts; one outside does not.
        assert!(!blank_drogue(&frame, &b(20.5, 20.5, 18.6, 18.6)));
        assert!(blank_drogue(&frame, &b(20.5, 20.5, 18.0, 18.0)));
        // Clamped to the frame; wholly outside it, not blank.
        assert!(blank_drogue(&frame, &b(90.0, -10.0, 30.0, 15.0)));
        assert!(!blank_drogue(&frame, &b(120.0, 10.0, 20.0, 20.0)));
    }
}
