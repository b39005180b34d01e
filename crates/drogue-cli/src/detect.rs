//! `drogue detect`: find the drogue in whole frames, score the boxes against the truth,
//! and calibrate the threshold for a false-alarm budget.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_detect::{DetectionScores, Detector};
use drogue_geometry::BoundingBox;
use drogue_pipeline::{FindConfig, Finder, FinderWorkspace, Finding, NoDrogue, Refinement};
use rayon::prelude::*;
use serde_json::json;

use crate::finder::{
    RefinerArgs, Thresholds, build_finder, default_detector, default_verifier, finding_pipeline,
};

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
    /// e.g. frames with drogues and drogue-free frames), folders of PNG or JPEG frames
    /// without annotations, or video files (MP4 / MOV with H.264, raw .h264; these two with
    /// no truth to score against).
    #[arg(long, value_name = "DIR|VIDEO")]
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

/// Where the frames come from: image files (a dataset, a frame folder, `--image`), or a
/// video decoded as it is looked at.
enum Source {
    Files(Vec<Item>),
    Video(PathBuf),
}

/// The frames to look at, and how many records their datasets left out (each named on
/// opening it).
fn sources(args: &DetectArgs) -> Result<(Vec<Source>, usize)> {
    if !args.data.is_empty() {
        let mut left_out = 0;
        let mut sources = Vec::new();
        for dir in &args.data {
            sources.push(if crate::sequence::is_video(dir) {
                Source::Video(dir.clone())
            } else {
                let (items, left) = dataset_items(dir)?;
                left_out += left;
                Source::Files(items)
            });
        }
        return Ok((sources, left_out));
    }
    Ok((
        vec![Source::Files(
            args.images
                .iter()
                .enumerate()
                .map(|(i, f)| Item {
                    image_id: i as u64,
                    file: f.clone(),
                    truth: None,
                    hidden: false,
                })
                .collect(),
        )],
        0,
    ))
}

/// Per item its outcome, and whether its drogue is blank in the frame, the images read
/// and looked at in parallel.
fn find_in_files(
    finder: &Finder,
    refinement: Refinement,
    items: Vec<Item>,
) -> (Vec<Item>, Vec<Outcome>, Vec<bool>) {
    let (outcomes, blank): (Vec<Outcome>, Vec<bool>) = items
        .par_iter()
        .map_init(FinderWorkspace::default, |ws, item| {
            let frame = match crate::images::open_grey(&item.file) {
                Ok(f) => f,
                Err(e) => {
                    let why = format!("{}: {e}", item.file.display());
                    return (Err(why), false);
                }
            };
            let blank = matches!(item.truth, Some(Some(t)) if blank_drogue(&frame, &t));
            (find_in(finder, &frame, refinement, ws, item), blank)
        })
        .unzip();
    (items, outcomes, blank)
}

/// Frames decoded and looked at at once: enough for both threads, few enough to keep the
/// memory of a long video flat.
const VIDEO_CHUNK: usize = 16;

/// Every frame of `video` as an item without truth (numbered on from `first_id`), with its
/// outcome; decoded a chunk at a time, each chunk looked at in parallel.
fn find_in_video(
    finder: &Finder,
    refinement: Refinement,
    video: &Path,
    first_id: usize,
) -> Result<(Vec<Item>, Vec<Outcome>, Vec<bool>)> {
    let camera = *finder.pipeline().camera();
    // (Frame times do not matter here: a stream without them is read at 30/s.)
    let mut frames = crate::sequence::Sequence::open(video, 30.0, camera, false)?;
    let (mut items, mut outcomes) = (Vec::new(), Vec::new());
    loop {
        let chunk: Vec<_> = frames
            .by_ref()
            .take(VIDEO_CHUNK)
            .collect::<Result<Vec<_>>>()?;
        if chunk.is_empty() {
            break;
        }
        let chunk_items: Vec<Item> = chunk
            .iter()
            .enumerate()
            .map(|(k, f)| Item {
                image_id: (first_id + items.len() + k) as u64,
                file: PathBuf::from(&f.name),
                truth: None,
                hidden: false,
            })
            .collect();
        let found: Vec<Outcome> = chunk
            .par_iter()
            .zip(&chunk_items)
            .map_init(FinderWorkspace::default, |ws, (f, item)| match &f.pixels {
                Ok(p) => find_in(finder, &p.grey, refinement, ws, item),
                Err(e) => Err(e.clone()),
            })
            .collect();
        items.extend(chunk_items);
        outcomes.extend(found);
    }
    frames.state_decoding();
    let blank = vec![false; items.len()];
    Ok((items, outcomes, blank))
}

fn dataset_items(dir: &Path) -> Result<(Vec<Item>, usize)> {
    let opened = crate::images::open_data(dir)?;
    // A folder of frames has no annotations: whether a drogue is there is unknown, not no.
    let annotated = opened.skipped.is_none();
    let dataset = opened.dataset;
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
            truth: annotated.then_some(truth),
            hidden,
        });
    }
    if out.is_empty() {
        bail!("{}: the dataset has no images", dir.display());
    }
    Ok((out, dataset.left_out.len()))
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
    finder: &Finder,
    frame: &image::GrayImage,
    refinement: Refinement,
    workspace: &mut FinderWorkspace,
    item: &Item,
) -> Outcome {
    let finding = finder
        .find(frame, refinement, workspace)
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
        outln!("{}", find.to_json());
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
    let thresholds = match args.calibrate {
        Some(_) => Thresholds::Calibrating,
        None => Thresholds::Configured,
    };
    let pipeline = finding_pipeline(args.model.as_deref(), &find)?;
    let finder = build_finder(
        pipeline,
        Some(&detector_dir),
        &args.refiners,
        &find,
        thresholds,
    )?;
    let refinement = find.refinement;
    let (mut items, mut outcomes, mut blank) = (Vec::new(), Vec::new(), Vec::new());
    let (sources, left_out) = sources(args)?;
    for source in sources {
        let (i, o, b) = match source {
            Source::Files(files) => find_in_files(&finder, refinement, files),
            Source::Video(video) => find_in_video(&finder, refinement, &video, items.len())?,
        };
        items.extend(i);
        outcomes.extend(o);
        blank.extend(b);
    }
    // Calibration sets the threshold of these copies (saved with --save-threshold).
    let mut detector = finder.detector().clone();
    let mut verifier = finder.verifier().cloned();
    let outcomes = match args.calibrate {
        Some(max) => match &mut verifier {
            None => calibrate(args, &detector_dir, &mut detector, &items, outcomes, max)?,
            Some(v) => calibrate_verifier(args, &find, v, &items, outcomes, max)?,
        },
        None => outcomes,
    };
    // The records the datasets left out count as failures.
    let mut failures = left_out;
    let (mut hidden, mut blank_frames) = (0usize, 0usize);
    // Drogues not found at IoU 0.5, by why.
    let mut misses = std::collections::BTreeMap::<&str, usize>::new();
    let mut coarse_results = Vec::new();
    let mut refined_results = Vec::new();
    if !args.json {
        outln!(
            "{:>8}  {:<40} {:>6}  box [x, y, w, h]",
            "image",
            "file",
            "score"
        );
    }
    for ((item, outcome), &blank) in items.iter().zip(&outcomes).zip(&blank) {
        let name = item.file.display().to_string();
        match outcome {
            Err(e) => {
                failures += 1;
                if args.json {
                    outln!("{}", json!({"image_id": item.image_id, "error": e}));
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
                    outln!("{record}");
                } else {
                    match found {
                        Some(Hit {
                            refined: b,
                            score,
                            washed,
                            ..
                        }) => outln!(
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
                            outln!("{:>8}  {:<40} {:>6}  no drogue", item.image_id, name, "-")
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
            outln!(
                "{}",
                json!({"summary": {"refined": refined, "coarse": coarse, "failed": failures,
                    "hidden_drogue_frames": hidden, "blank_drogue_frames": blank_frames,
                    "misses": misses,
                    "threshold": detector.config().score_threshold,
                    "verifier_threshold": verifier_threshold,
                    "refinement": finder.describe_refinement(refinement)}})
            );
        } else {
            outln!();
            outln!(
                "{} frames with a drogue, {} without (threshold {:.3}{}; refinement: {})",
                refined.drogue_frames,
                refined.empty_frames,
                detector.config().score_threshold,
                verifier_threshold
                    .map(|t| format!(", verified score {t:.3}"))
                    .unwrap_or_default(),
                finder.describe_refinement(refinement)
            );
            if hidden > 0 {
                outln!("{hidden} frame(s) whose drogue is wholly hidden left out of the scores");
            }
            if blank_frames > 0 {
                outln!(
                    "{blank_frames} frame(s) whose drogue is blank in the image (its box one even grey) left out of the scores"
                );
            }
            if !misses.is_empty() {
                let parts: Vec<String> = misses.iter().map(|(k, n)| format!("{n} {k}")).collect();
                outln!("drogues missed at IoU 0.5: {}", parts.join(", "));
            }
            outln!(
                "{:<8} {:>10} {:>11} {:>12} {:>13}",
                "box",
                "median IoU",
                "recall@0.5",
                "recall@0.75",
                "false alarms"
            );
            for (name, s) in [("coarse", coarse), ("refined", refined)] {
                outln!(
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
        eprintln!("{failures} image(s) failed or were left out; the others were detected");
        return Ok(ExitCode::FAILURE);
    }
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
