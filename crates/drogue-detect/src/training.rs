//! Training the drogue detector: frames from full-frame datasets (with and without a
//! drogue), random windows with mirror and brightness/contrast augmentation, Adam,
//! validation (median IoU, recall, false alarms), atomic checkpoints and resumption. The
//! same seed gives the same detector.

use std::path::Path;

use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use drogue_data::Dataset;
use drogue_geometry::BoundingBox;

use drogue_nn::{
    Adam, AdamConfig, NnError, ParamSet, Result, STATE_FILE, StepDecay, TRAIN_FILE, WEIGHTS_FILE,
    check_resume, load_training, save_training, write_checkpoint,
};

use crate::config::{DETECTOR_FILE, DetectorConfig, MIN_INPUT, Shape};
use crate::detector::{Batch, Detector, DetectorTarget, DetectorWorkspace};
use crate::input::{DetectorInput, box_to_downscaled, downscale_frame, pad_edges};

/// A frame prepared for the detector: downscaled, with its drogue's rim box (downscaled
/// pixels) if it shows one.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorFrame {
    /// Where it came from (`dataset/images/000001.png`).
    pub source: String,
    /// The dataset's image id.
    pub image_id: u64,
    /// Downscaled grey values in [0, 1], row-major.
    pub pixels: Vec<f32>,
    /// Downscaled width.
    pub width: usize,
    /// Downscaled height.
    pub height: usize,
    /// The rim box in downscaled pixels; `None`: no drogue in the frame.
    pub bbox: Option<BoundingBox>,
    /// The rim box in the frame's pixels.
    pub frame_bbox: Option<BoundingBox>,
}

/// Read every image of a full-frame dataset as detector frames. Images without an
/// annotation are drogue-free frames. An image that cannot be read or whose annotation
/// cannot be used is reported in the second list and skipped.
///
/// ```no_run
/// let (frames, skipped) = drogue_detect::load_detector_frames("data/full_flight".as_ref(), 4).unwrap();
/// println!("{} frames, {} skipped", frames.len(), skipped.len());
/// ```
pub fn load_detector_frames(
    dir: &Path,
    downscale: u32,
) -> Result<(Vec<DetectorFrame>, Vec<String>)> {
    frames_of_dataset(dir, |image, _ws| {
        let (pixels, width, height) = downscale_frame(image.frame, downscale);
        if Shape::of_input(height / 2, width / 2).is_none() {
            return Err(format!(
                "{}: {}×{} is too small for the detector",
                image.source,
                image.frame.width(),
                image.frame.height()
            ));
        }
        Ok(vec![DetectorFrame {
            source: image.source.to_string(),
            image_id: image.id,
            pixels,
            width,
            height,
            bbox: image.bbox.map(|b| box_to_downscaled(&b, downscale)),
            frame_bbox: image.bbox,
        }])
    })
}

/// One image of a full-frame dataset, read.
pub(crate) struct DatasetImage<'a> {
    /// Its path, for messages.
    pub source: &'a str,
    /// The dataset's image id.
    pub id: u64,
    /// The grey frame.
    pub frame: &'a GrayImage,
    /// Its drogue's rim box; `None`: a drogue-free frame.
    pub bbox: Option<BoundingBox>,
}

/// Every image of a full-frame dataset read as grey with its drogue's rim box, made into
/// frames by `make` (given a detector workspace of its thread), on all cores. An image that
/// cannot be read, whose annotation cannot be used or that `make` refuses is reported in
/// the second list and skipped; no usable frame at all is an error naming the folder.
pub(crate) fn frames_of_dataset<F>(dir: &Path, make: F) -> Result<(Vec<DetectorFrame>, Vec<String>)>
where
    F: Fn(
            &DatasetImage<'_>,
            &mut DetectorWorkspace,
        ) -> std::result::Result<Vec<DetectorFrame>, String>
        + Sync,
{
    let dataset = Dataset::open(dir)?;
    let by_image = dataset.coco.annotations_by_image();
    let loaded: Vec<std::result::Result<Vec<DetectorFrame>, String>> = dataset
        .coco
        .images
        .par_iter()
        .map_init(DetectorWorkspace::default, |ws, image| {
            let path = dataset.image_path(image);
            let source = path.display().to_string();
            drogue_data::check_image_file(&path).map_err(|e| format!("{source}: {e}"))?;
            let frame = image::open(&path)
                .map_err(|e| format!("{source}: cannot read the image: {e}"))?
                .to_luma8();
            let bbox = match by_image.get(&image.id).map(|a| a.as_slice()) {
                None | Some([]) => None,
                Some([a]) => Some(
                    a.bounding_box()
                        .map_err(|e| format!("annotation {} (image {}): {e}", a.id, image.id))?,
                ),
                Some(_) => {
                    return Err(format!(
                        "{source}: more than one drogue annotated (the detector finds one)"
                    ));
                }
            };
            let read = DatasetImage {
                source: &source,
                id: image.id,
                frame: &frame,
                bbox,
            };
            make(&read, ws)
        })
        .collect();
    let mut frames = Vec::new();
    let mut skipped = Vec::new();
    for f in loaded {
        match f {
            Ok(f) => frames.extend(f),
            Err(e) => skipped.push(e),
        }
    }
    if frames.is_empty() {
        return Err(NnError::Config(format!(
            "{}: no usable frame{}",
            dir.display(),
            skipped
                .first()
                .map(|s| format!(" (first problem: {s})"))
                .unwrap_or_default()
        )));
    }
    Ok((frames, skipped))
}

/// The detector's training configuration (saved as `train.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorTrainConfig {
    /// The detector to train.
    pub detector: DetectorConfig,
    /// Windows per step.
    pub batch: usize,
    /// Learning rate (Adam).
    pub learning_rate: f32,
    /// From this step on the learning rate is a tenth.
    pub decay_step: u64,
    /// Steps to train.
    pub iterations: u64,
    /// Size of the training windows in downscaled pixels `[width, height]` (even; the
    /// network is fully convolutional, so windows train it as whole frames would).
    pub window: [usize; 2],
    /// Share of windows placed on the drogue (the others anywhere).
    pub positive_fraction: f64,
    /// Largest brightness shift and contrast change (fractions).
    pub photometric: f32,
    /// Mirror left–right with probability one half.
    pub mirror: bool,
    /// Adam's settings.
    pub adam: AdamConfig,
    /// Validate every this many steps (and at the end).
    pub validate_every: u64,
    /// Checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Seed of the window draws and augmentation.
    pub seed: u64,
    /// Start from the weights of this trained detector folder (same downscale and
    /// channels; its padding and threshold are not taken) instead of random ones.
    #[serde(default)]
    pub init: Option<std::path::PathBuf>,
}

impl Default for DetectorTrainConfig {
    /// Batch 32 windows of 224 × 160 downscaled pixels, learning rate 1e-3 (a tenth from
    /// step 2400), 3000 steps.
    fn default() -> Self {
        Self {
            detector: DetectorConfig::default(),
            batch: 32,
            learning_rate: 1e-3,
            decay_step: 2400,
            iterations: 3000,
            window: [224, 160],
            positive_fraction: 0.7,
            photometric: 0.2,
            mirror: true,
            adam: AdamConfig {
                weight_decay: 1e-5,
                ..AdamConfig::default()
            },
            validate_every: 250,
            checkpoint_every: 250,
            seed: 1,
            init: None,
        }
    }
}

impl DetectorTrainConfig {
    /// Check the values.
    ///
    /// ```
    /// let mut c = drogue_detect::DetectorTrainConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.window = [225, 160];
    /// assert!(c.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        self.detector.validate()?;
        let bad = |m: String| Err(NnError::Config(m));
        if self.batch == 0 || self.iterations == 0 {
            return bad("batch and iterations must be positive".into());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad(format!(
                "learning rate {} must be positive",
                self.learning_rate
            ));
        }
        let [w, h] = self.window;
        if w % 2 != 0 || h % 2 != 0 || Shape::of_input(h / 2, w / 2).is_none() {
            return bad(format!(
                "window {w}×{h}: both sides must be even and at least {}",
                2 * MIN_INPUT
            ));
        }
        if !(0.0..=1.0).contains(&self.positive_fraction) {
            return bad(format!(
                "positive_fraction {} must be within 0–1",
                self.positive_fraction
            ));
        }
        if !(0.0..0.9).contains(&self.photometric) {
            return bad(format!(
                "photometric {} must be within [0, 0.9)",
                self.photometric
            ));
        }
        if self.validate_every == 0 || self.checkpoint_every == 0 {
            return bad("validate_every and checkpoint_every must be positive".into());
        }
        Ok(())
    }

    fn rate_at(&self, step: u64) -> f32 {
        StepDecay {
            rate: self.learning_rate,
            gamma: 0.1,
            every: self.decay_step,
            max_drops: 1,
        }
        .rate_at(step)
    }
}

/// How well a detector does on frames (box against the frame's rim box).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DetectionScores {
    /// Frames showing a drogue.
    pub drogue_frames: usize,
    /// Frames without one.
    pub empty_frames: usize,
    /// Median IoU over drogue frames (a missed drogue counts 0).
    pub median_iou: f64,
    /// Share of drogue frames found with IoU ≥ 0.5.
    pub recall_50: f64,
    /// Share found with IoU ≥ 0.75.
    pub recall_75: f64,
    /// Share of drogue-free frames where a drogue was reported.
    pub false_alarms: f64,
}

impl DetectionScores {
    /// Scores from per-frame results: `(IoU with the truth or None if nothing was
    /// reported, frame has a drogue)`.
    ///
    /// ```
    /// let s = drogue_detect::DetectionScores::from_results(&[(Some(0.9), true), (None, true), (Some(0.0), false), (None, false)]);
    /// assert_eq!((s.recall_50, s.false_alarms), (0.5, 0.5));
    /// ```
    pub fn from_results(results: &[(Option<f64>, bool)]) -> Self {
        let mut ious: Vec<f64> = results
            .iter()
            .filter(|r| r.1)
            .map(|r| r.0.unwrap_or(0.0))
            .collect();
        let empty: Vec<bool> = results
            .iter()
            .filter(|r| !r.1)
            .map(|r| r.0.is_some())
            .collect();
        ious.sort_by(f64::total_cmp);
        let n = ious.len();
        let share = |k: usize, of: usize| if of == 0 { 0.0 } else { k as f64 / of as f64 };
        Self {
            drogue_frames: n,
            empty_frames: empty.len(),
            median_iou: if n == 0 {
                0.0
            } else if n % 2 == 1 {
                ious[n / 2]
            } else {
                0.5 * (ious[n / 2 - 1] + ious[n / 2])
            },
            recall_50: share(ious.iter().filter(|v| **v >= 0.5).count(), n),
            recall_75: share(ious.iter().filter(|v| **v >= 0.75).count(), n),
            false_alarms: share(empty.iter().filter(|v| **v).count(), empty.len()),
        }
    }
}

/// The best cell of every frame: `(score, box in frame pixels)` (`None` for a degenerate
/// box), in frame order, on all cores.
///
/// ```no_run
/// # let (det, frames): (drogue_detect::Detector, Vec<drogue_detect::DetectorFrame>) = todo!();
/// let best = drogue_detect::best_detections(&det, &frames).unwrap();
/// ```
pub fn best_detections(
    detector: &Detector,
    frames: &[DetectorFrame],
) -> Result<Vec<Option<(f32, BoundingBox)>>> {
    frames
        .par_iter()
        .map_init(DetectorWorkspace::default, |ws, f| {
            let input = DetectorInput::of_downscaled_padded(
                &f.pixels,
                f.width,
                f.height,
                detector.config().downscale,
                detector.config().pad,
            );
            Ok(detector
                .detect_input(&input, ws)?
                .map(|d| (d.score, d.bbox)))
        })
        .collect()
}

/// Scores of the coarse boxes at a score threshold.
///
/// ```
/// use drogue_geometry::BoundingBox;
/// let b = BoundingBox::new(0.0, 0.0, 10.0, 10.0).unwrap();
/// let s = drogue_detect::score_detections(&[Some((0.9, b))], &[Some(b)], 0.5);
/// assert_eq!(s.median_iou, 1.0);
/// ```
pub fn score_detections(
    best: &[Option<(f32, BoundingBox)>],
    truth: &[Option<BoundingBox>],
    threshold: f32,
) -> DetectionScores {
    let results: Vec<(Option<f64>, bool)> = best
        .iter()
        .zip(truth)
        .map(|(b, t)| {
            let found = b.filter(|(s, _)| *s >= threshold);
            match (found, t) {
                (Some((_, b)), Some(t)) => (Some(b.iou(t)), true),
                (None, Some(_)) => (None, true),
                (Some(_), None) => (Some(0.0), false),
                (None, None) => (None, false),
            }
        })
        .collect();
    DetectionScores::from_results(&results)
}

/// The lowest threshold whose false alarms on the drogue-free frames stay at or below
/// `max_false_alarms` (a share), with a margin: the threshold sits halfway (in logit) to
/// the next empty frame's score above it. `None` when there are no drogue-free frames.
///
/// ```
/// use drogue_geometry::BoundingBox;
/// let b = BoundingBox::new(0.0, 0.0, 10.0, 10.0).unwrap();
/// let best = [Some((0.2, b)), Some((0.9, b)), Some((0.95, b))];
/// let t = drogue_detect::choose_threshold(&best, &[None, Some(b), Some(b)], 0.0).unwrap();
/// assert!(t > 0.2 && t < 0.9);
/// ```
pub fn choose_threshold(
    best: &[Option<(f32, BoundingBox)>],
    truth: &[Option<BoundingBox>],
    max_false_alarms: f64,
) -> Option<f32> {
    let mut empty: Vec<f32> = best
        .iter()
        .zip(truth)
        .filter(|(_, t)| t.is_none())
        .map(|(b, _)| b.map(|(s, _)| s).unwrap_or(0.0))
        .collect();
    if empty.is_empty() {
        return None;
    }
    empty.sort_by(|a, b| b.total_cmp(a));
    // Allowed alarms: the `allowed` highest empty scores may pass.
    let allowed = (max_false_alarms * empty.len() as f64).floor() as usize;
    let above = empty.get(allowed).copied().unwrap_or(0.0);
    let logit = |p: f32| (p.clamp(1e-6, 1.0 - 1e-6) / (1.0 - p.clamp(1e-6, 1.0 - 1e-6))).ln();
    let mut t = 1.0 / (1.0 + (-(logit(above) + 0.5)).exp());
    if allowed > 0 {
        // Stay below the lowest score allowed to pass.
        t = t.min(empty[allowed - 1]);
    }
    Some(t.clamp(0.05, 0.95))
}

/// The share of the validation split's drogue-free frames on which the detector alone may
/// report a drogue when its threshold is set: 5 %. The pipeline's no-drogue check on the
/// refined box (drogue-pipeline's `DrogueCheck`) rejects most of those.
pub const DEFAULT_FALSE_ALARMS: f64 = 0.05;

/// Where a detector training run stands (saved as `state.json`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DetectorTrainState {
    /// Steps done.
    pub step: u64,
    /// `(step, mean training loss since the previous entry)`.
    pub losses: Vec<(u64, f64)>,
    /// `(step, scores on the validation frames at the configured threshold)`.
    pub validation: Vec<(u64, DetectionScores)>,
    /// Training frames.
    pub training_frames: usize,
    /// Validation frames.
    pub validation_frames: usize,
}

/// What the progress callback is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorProgress {
    /// Steps done.
    pub step: u64,
    /// Steps in all.
    pub iterations: u64,
    /// Loss of the last step.
    pub loss: f64,
    /// The latest validation scores.
    pub validation: Option<DetectionScores>,
}

/// One training window: `[4][rows][cols]` input and its target.
fn draw_window(
    frame: &DetectorFrame,
    config: &DetectorTrainConfig,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Vec<f32>, DetectorTarget) {
    let [ww, wh] = config.window;
    let (fw, fh) = (frame.width, frame.height);
    let (ww, wh) = (ww.min(fw & !1), wh.min(fh & !1));
    let positive = frame.bbox.is_some() && rng.random_bool(config.positive_fraction);
    let mut origin = (0usize, 0usize);
    let mut target = None;
    for attempt in 0..20 {
        let x0 = rng.random_range(0..=fw - ww);
        let y0 = rng.random_range(0..=fh - wh);
        let (x0, y0) = match (positive, frame.bbox) {
            (true, Some(b)) => {
                // Place the window so that the centre lies inside, 8 px from its edges.
                let c = b.centre();
                let lo_x = (c.x - (ww as f64 - 8.0)).ceil().max(0.0) as usize;
                let hi_x = ((c.x - 8.0).floor().max(0.0) as usize).min(fw - ww);
                let lo_y = (c.y - (wh as f64 - 8.0)).ceil().max(0.0) as usize;
                let hi_y = ((c.y - 8.0).floor().max(0.0) as usize).min(fh - wh);
                (
                    if lo_x <= hi_x {
                        rng.random_range(lo_x..=hi_x)
                    } else {
                        x0
                    },
                    if lo_y <= hi_y {
                        rng.random_range(lo_y..=hi_y)
                    } else {
                        y0
                    },
                )
            }
            _ => (x0, y0),
        };
        origin = (x0, y0);
        let Some(b) = frame.bbox else {
            target = None;
            break;
        };
        let shifted = BoundingBox {
            x: b.x - x0 as f64,
            y: b.y - y0 as f64,
            ..b
        };
        let c = shifted.centre();
        let inside = c.x >= 0.0 && c.y >= 0.0 && c.x <= ww as f64 && c.y <= wh as f64;
        let clear = shifted.x + shifted.width <= 0.0
            || shifted.y + shifted.height <= 0.0
            || shifted.x >= ww as f64
            || shifted.y >= wh as f64;
        if inside {
            target = Some(shifted);
            break;
        }
        // A drogue cut by the window's edge is an ambiguous label: draw again (the last
        // attempt keeps it as a negative only if it lies wholly outside).
        if clear {
            target = None;
            break;
        }
        if attempt == 19 {
            target = Some(shifted);
        }
    }
    let mut pixels = vec![0.0f32; ww * wh];
    let mirror = config.mirror && rng.random_bool(0.5);
    let p = config.photometric;
    let (gain, shift) = if p > 0.0 {
        (1.0 + rng.random_range(-p..p), rng.random_range(-p..p) * 0.5)
    } else {
        (1.0, 0.0)
    };
    for y in 0..wh {
        let src =
            &frame.pixels[(origin.1 + y) * fw + origin.0..(origin.1 + y) * fw + origin.0 + ww];
        let dst = &mut pixels[y * ww..(y + 1) * ww];
        for (x, d) in dst.iter_mut().enumerate() {
            let v = if mirror { src[ww - 1 - x] } else { src[x] };
            *d = (v - 0.5) * gain + 0.5 + shift;
        }
    }
    if mirror {
        target = target.map(|b| BoundingBox {
            x: ww as f64 - b.x - b.width - 1.0,
            ..b
        });
    }
    let input = DetectorInput::of_downscaled(&pixels, ww, wh, config.detector.downscale);
    (input.planes, target)
}

/// The settings `--resume` compares: all but the step count and the threshold (set after
/// training).
fn comparable(c: &DetectorTrainConfig) -> DetectorTrainConfig {
    DetectorTrainConfig {
        iterations: 0,
        detector: DetectorConfig {
            score_threshold: 0.5,
            ..c.detector.clone()
        },
        ..c.clone()
    }
}

fn save_checkpoint(
    dir: &Path,
    det: &Detector,
    adam: &Adam<Detector>,
    config: &DetectorTrainConfig,
    state: &DetectorTrainState,
) -> Result<()> {
    // One transaction: weights, moments and state of one step, whatever interrupts it.
    write_checkpoint(dir, |stage| {
        det.save(stage)?;
        save_training(stage, adam, config, state)
    })
}

fn load_checkpoint(
    dir: &Path,
    config: &DetectorTrainConfig,
) -> Result<(Detector, Adam<Detector>, DetectorTrainState)> {
    check_resume(dir, config, comparable, config.iterations)?;
    let det = Detector::load(dir)?;
    let mut adam = Adam::new(&det, config.adam);
    let state = load_training(dir, &mut adam, DETECTOR_FILE)?;
    Ok((det, adam, state))
}

/// The state of a finished run with `config`'s settings in `dir`; `None` where `dir` holds
/// no run or an unfinished one (which [`train_detector`] resumes). A run with other
/// settings is refused as on `--resume`. The CLI finishes a run killed after its last
/// checkpoint (the threshold and the record) from this.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let c = drogue_detect::DetectorTrainConfig::default();
/// assert!(drogue_detect::finished_run(dir.path(), &c).unwrap().is_none());
/// ```
pub fn finished_run(
    dir: &Path,
    config: &DetectorTrainConfig,
) -> Result<Option<DetectorTrainState>> {
    if !drogue_nn::has_checkpoint(dir) {
        return Ok(None);
    }
    check_resume(dir, config, comparable, u64::MAX)?;
    let (_, state): (u64, DetectorTrainState) = drogue_nn::read_state(dir)?;
    Ok((state.step >= config.iterations).then_some(state))
}

/// A detector of `config` with the weights of the trained detector in `dir`.
fn initial_weights(dir: &Path, config: &DetectorConfig) -> Result<Detector> {
    let from = Detector::load(dir)?;
    let c = from.config();
    if (c.downscale, c.channels) != (config.downscale, config.channels) {
        return Err(NnError::Config(format!(
            "{}: a detector of downscale {} and channels {:?} cannot start one of downscale {} and channels {:?}",
            dir.display(),
            c.downscale,
            c.channels,
            config.downscale,
            config.channels
        )));
    }
    let mut det = Detector::new(config.clone())?;
    det.copy_values_from(&from).map_err(|e| NnError::Model {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(det)
}

/// `frame` with `pad` pixels of its edges repeated on each side, its box moved with it.
fn pad_frame(frame: &DetectorFrame, pad: u32) -> DetectorFrame {
    let (pixels, width, height) = pad_edges(&frame.pixels, frame.width, frame.height, pad as usize);
    let p = f64::from(pad);
    DetectorFrame {
        pixels,
        width,
        height,
        bbox: frame.bbox.map(|b| BoundingBox {
            x: b.x + p,
            y: b.y + p,
            ..b
        }),
        ..frame.clone()
    }
}

/// Train a detector on `train` frames, validating on `validation`, writing into `out`
/// (`detector.json`, `model.safetensors`, `train.json`, `state.json`, Adam's moments). With
/// `resume`, an interrupted run continues from its last checkpoint. At the end the score
/// threshold is set from the validation frames (≤ [`DEFAULT_FALSE_ALARMS`] on the drogue-free
/// ones, if there are any) and saved with the weights.
///
/// ```no_run
/// # let (train, val): (Vec<drogue_detect::DetectorFrame>, Vec<drogue_detect::DetectorFrame>) = todo!();
/// let config = drogue_detect::DetectorTrainConfig::default();
/// let state = drogue_detect::train_detector(&config, &train, &val, "runs/detector".as_ref(), false, |_| {}).unwrap();
/// ```
pub fn train_detector(
    config: &DetectorTrainConfig,
    train: &[DetectorFrame],
    validation: &[DetectorFrame],
    out: &Path,
    resume: bool,
    mut progress: impl FnMut(DetectorProgress),
) -> Result<DetectorTrainState> {
    config.validate()?;
    if train.is_empty() {
        return Err(NnError::Config("no training frames".into()));
    }
    if let Some(f) = train
        .iter()
        .find(|f| f.width < config.window[0] || f.height < config.window[1])
    {
        return Err(NnError::Config(format!(
            "{}: downscaled to {}×{}, smaller than the {}×{} training window",
            f.source, f.width, f.height, config.window[0], config.window[1]
        )));
    }
    // Windows are drawn from frames padded as the detector will see them.
    let padded: Vec<DetectorFrame>;
    let train = match config.detector.pad {
        0 => train,
        pad => {
            padded = train.iter().map(|f| pad_frame(f, pad)).collect();
            &padded[..]
        }
    };
    std::fs::create_dir_all(out).map_err(|source| NnError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let (mut det, mut adam, mut state) = if resume {
        load_checkpoint(out, config)?
    } else {
        let det = match &config.init {
            None => Detector::new(config.detector.clone())?,
            Some(dir) => initial_weights(dir, &config.detector)?,
        };
        let adam = Adam::new(&det, config.adam);
        let state = DetectorTrainState {
            training_frames: train.len(),
            validation_frames: validation.len(),
            ..Default::default()
        };
        (det, adam, state)
    };
    // Two workers always: the same split of each batch, hence the same model, on any
    // machine.
    const WORKERS: usize = 2;
    let mut workspaces: Vec<DetectorWorkspace> =
        (0..WORKERS).map(|_| DetectorWorkspace::default()).collect();
    let (mut loss_sum, mut loss_count) = (0.0, 0u64);
    while state.step < config.iterations {
        let step = state.step;
        let windows: Vec<(Vec<f32>, DetectorTarget)> = (0..config.batch)
            .into_par_iter()
            .map(|slot| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                    config
                        .seed
                        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                        .wrapping_add(step.wrapping_mul(1_000_003))
                        .wrapping_add(slot as u64),
                );
                let frame = &train[rng.random_range(0..train.len())];
                draw_window(frame, config, &mut rng)
            })
            .collect();
        let objects = windows.iter().filter(|w| w.1.is_some()).count().max(1) as f32;
        let chunk = config.batch.div_ceil(WORKERS);
        let results: Vec<(f64, Detector)> = windows
            .par_chunks(chunk)
            .zip(workspaces.par_iter_mut())
            .map(|(part, ws)| {
                let mut grads = det.zeros_like();
                // Every window has the configured size (frames were checked above).
                let (rows, cols) = (config.window[1] / 2, config.window[0] / 2);
                let Some(shape) = Shape::of_input(rows, cols) else {
                    return (0.0, grads);
                };
                let count = part.len();
                // [4][N][rows][cols] from per-window [4][rows][cols].
                let plane = rows * cols;
                let mut input = vec![0.0f32; 4 * count * plane];
                for (n, m) in part.iter().enumerate() {
                    for c in 0..4 {
                        input[(c * count + n) * plane..(c * count + n + 1) * plane]
                            .copy_from_slice(&m.0[c * plane..(c + 1) * plane]);
                    }
                }
                let targets: Vec<DetectorTarget> = part.iter().map(|m| m.1).collect();
                let loss = det.loss_and_gradients(
                    &Batch {
                        input: &input,
                        count,
                        shape: &shape,
                    },
                    &targets,
                    objects,
                    ws,
                    &mut grads,
                );
                (loss, grads)
            })
            .collect();
        let mut loss = 0.0;
        let mut total = det.zeros_like();
        for (l, g) in &results {
            loss += l;
            for (t, v) in total
                .tensors_mut()
                .into_iter()
                .zip(g.parameters().into_iter().map(|(_, p)| p))
            {
                for (a, b) in t.iter_mut().zip(v) {
                    *a += b;
                }
            }
        }
        if !loss.is_finite() {
            return Err(NnError::NonFiniteLoss(loss));
        }
        adam.update(&mut det, &total, config.rate_at(step));
        state.step += 1;
        loss_sum += loss;
        loss_count += 1;
        let last = state.step == config.iterations;
        let mut scores = state.validation.last().map(|v| v.1);
        if state.step % config.validate_every == 0 || last {
            state
                .losses
                .push((state.step, loss_sum / loss_count.max(1) as f64));
            (loss_sum, loss_count) = (0.0, 0);
            if !validation.is_empty() {
                let best = best_detections(&det, validation)?;
                let truth: Vec<Option<BoundingBox>> =
                    validation.iter().map(|f| f.frame_bbox).collect();
                if let Some(t) =
                    choose_threshold(&best, &truth, DEFAULT_FALSE_ALARMS).filter(|_| last)
                {
                    det.set_score_threshold(t)?;
                }
                let s = score_detections(&best, &truth, det.config().score_threshold);
                state.validation.push((state.step, s));
                scores = Some(s);
            }
        }
        if state.step % config.checkpoint_every == 0 || last {
            save_checkpoint(out, &det, &adam, config, &state)?;
        }
        progress(DetectorProgress {
            step: state.step,
            iterations: config.iterations,
            loss,
            validation: scores,
        });
    }
    Ok(state)
}

/// The files a detector training folder holds (for refusing to overwrite one).
///
/// ```
/// assert!(drogue_detect::detector_training_files().contains(&"detector.json"));
/// ```
pub fn detector_training_files() -> [&'static str; 6] {
    [
        DETECTOR_FILE,
        WEIGHTS_FILE,
        TRAIN_FILE,
        STATE_FILE,
        "optimizer.safetensors.m",
        "optimizer.safetensors.v",
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_with_disk(
        width: usize,
        height: usize,
        centre: (f64, f64),
        radius: f64,
    ) -> DetectorFrame {
        let mut pixels = vec![0.8f32; width * height];
        for y in 0..height {
            for x in 0..width {
                let d = ((x as f64 - centre.0).powi(2) + (y as f64 - centre.1).powi(2)).sqrt();
                if d < radius {
                    pixels[y * width + x] = if d < 0.4 * radius { 0.05 } else { 0.45 };
                }
            }
        }
        let b = BoundingBox::new(
            centre.0 - radius,
            centre.1 - radius,
            2.0 * radius,
            2.0 * radius,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        DetectorFrame {
            source: "test".into(),
            image_id: 0,
            pixels,
            width,
            height,
            bbox: Some(b),
            // The detector's downscale is 4: the frame box is four times larger.
            frame_bbox: Some(BoundingBox {
                x: crate::input::to_frame(b.x, 4),
                y: crate::input::to_frame(b.y, 4),
                width: 4.0 * b.width,
                height: 4.0 * b.height,
            }),
        }
    }

    #[test]
    fn windows_keep_the_drogue_label_under_mirroring() {
        let frame = frame_with_disk(240, 180, (150.0, 90.0), 12.0);
        let config = DetectorTrainConfig {
            window: [96, 96],
            positive_fraction: 1.0,
            photometric: 0.0,
            ..Default::default()
        };
        for seed in 0..20 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (planes, target) = draw_window(&frame, &config, &mut rng);
            let b = target.unwrap_or_else(|| panic!("positive window without a target"));
            // The target's centre pixel is the disk's dark hub in the window.
            let c = b.centre();
            let (x, y) = (c.x.round() as usize, c.y.round() as usize);
            let plane = 48 * 48;
            let channel = 2 * (y % 2) + x % 2;
            let v = planes[channel * plane + (y / 2) * 48 + x / 2];
            assert!(v < 0.1, "seed {seed}: value {v} at the target centre {c:?}");
            assert!((b.width - 24.0).abs() < 1e-9);
        }
    }

    #[test]
    fn thresholds_respect_the_false_alarm_budget() {
        let b = BoundingBox::new(0.0, 0.0, 10.0, 10.0).unwrap_or_else(|e| panic!("{e}"));
        let best: Vec<Option<(f32, BoundingBox)>> =
            (0..100).map(|i| Some((i as f32 / 100.0, b))).collect();
        let truth = vec![None; 100];
        let t = choose_threshold(&best, &truth, 0.05).unwrap_or_else(|| panic!("none"));
        let s = score_detections(&best, &truth, t);
        assert!(s.false_alarms <= 0.05, "{s:?} at {t}");
        assert!(
            s.false_alarms >= 0.03,
            "{s:?} at {t}: far stricter than asked"
        );
    }

    /// A tiny detector's training for 600 steps on small windows, with `pad`.
    fn tiny_config(pad: u32) -> DetectorTrainConfig {
        DetectorTrainConfig {
            detector: DetectorConfig {
                channels: [6, 8, 8, 8],
                pad,
                ..Default::default()
            },
            batch: 8,
            iterations: 600,
            window: [112, 96],
            learning_rate: 3e-3,
            decay_step: 480,
            validate_every: 600,
            checkpoint_every: 600,
            ..Default::default()
        }
    }

    #[test]
    fn padding_moves_the_box_with_the_frame_and_init_checks_the_channels() {
        let frame = frame_with_disk(240, 180, (150.0, 90.0), 12.0);
        let padded = pad_frame(&frame, 8);
        assert_eq!((padded.width, padded.height), (256, 196));
        let (a, b) = (
            frame.bbox.unwrap_or_else(|| panic!()),
            padded.bbox.unwrap_or_else(|| panic!()),
        );
        assert_eq!((b.x - a.x, b.y - a.y, b.width), (8.0, 8.0, a.width));
        assert_eq!(padded.frame_bbox, frame.frame_bbox);
        // The disk's centre pixel moved by the padding.
        assert_eq!(padded.pixels[98 * 256 + 158], frame.pixels[90 * 240 + 150]);

        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        Detector::new(DetectorConfig::default())
            .and_then(|d| d.save(dir.path()))
            .unwrap_or_else(|e| panic!("{e}"));
        let wider = DetectorConfig {
            channels: [16, 32, 48, 48],
            ..Default::default()
        };
        let e = initial_weights(dir.path(), &wider).map(|_| ()).unwrap_err();
        assert!(e.to_string().contains("channels"), "{e}");
        let padded_config = DetectorConfig {
            pad: 16,
            seed: 9,
            ..Default::default()
        };
        let started = initial_weights(dir.path(), &padded_config).unwrap_or_else(|e| panic!("{e}"));
        let original = Detector::load(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(started.parameters(), original.parameters());
        assert_eq!(started.config().pad, 16);
    }

    #[test]
    fn a_padded_detector_finds_disks_at_the_frame_edge() {
        // Disks whose centres lie within 12 pixels of an edge: outside every cell of an
        // unpadded detector (the first cell's centre is 37.5 pixels in).
        let frames: Vec<DetectorFrame> = (0..24)
            .map(|i| {
                let along = 30.0 + (i * 37 % 160) as f64;
                let near = 4.0 + (i % 3) as f64 * 4.0;
                let (cx, cy) = match i % 4 {
                    0 => (near, along * 0.7),
                    1 => (223.0 - near, along * 0.7),
                    2 => (along, near),
                    _ => (along, 159.0 - near),
                };
                frame_with_disk(224, 160, (cx, cy), 10.0 + (i % 5) as f64 * 2.0)
            })
            .collect();
        let config = tiny_config(32);
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        train_detector(&config, &frames, &frames, dir.path(), false, |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
        let trained = Detector::load(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(trained.config().pad, 32);
        let truth: Vec<_> = frames.iter().map(|f| f.frame_bbox).collect();
        let after = score_detections(
            &best_detections(&trained, &frames).unwrap_or_else(|e| panic!("{e}")),
            &truth,
            0.0,
        );
        assert!(after.median_iou > 0.5, "{after:?}");
    }

    #[test]
    fn a_tiny_detector_learns_to_find_a_disk() {
        // Frames of a dark-hubbed disk on a light background: a few hundred steps take the
        // detector from chance to finding it.
        let frames: Vec<DetectorFrame> = (0..24)
            .map(|i| {
                let cx = 40.0 + (i * 37 % 140) as f64;
                let cy = 40.0 + (i * 23 % 80) as f64;
                frame_with_disk(224, 160, (cx, cy), 10.0 + (i % 5) as f64 * 3.0)
            })
            .collect();
        let config = tiny_config(0);
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let untrained = Detector::new(config.detector.clone()).unwrap_or_else(|e| panic!("{e}"));
        let truth: Vec<_> = frames.iter().map(|f| f.frame_bbox).collect();
        let before = score_detections(
            &best_detections(&untrained, &frames).unwrap_or_else(|e| panic!("{e}")),
            &truth,
            0.0,
        );
        let state = train_detector(&config, &frames, &frames, dir.path(), false, |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
        let trained = Detector::load(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        let after = score_detections(
            &best_detections(&trained, &frames).unwrap_or_else(|e| panic!("{e}")),
            &truth,
            0.0,
        );
        assert!(
            after.median_iou > 0.5 && after.median_iou > before.median_iou + 0.3,
            "{before:?} → {after:?}"
        );
        assert_eq!(state.step, 600);
        // Resuming a finished run does nothing more; the same seed gives the same model.
        let dir2 = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let half = DetectorTrainConfig {
            iterations: 300,
            ..config.clone()
        };
        train_detector(&half, &frames, &frames, dir2.path(), false, |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
        train_detector(&config, &frames, &frames, dir2.path(), true, |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
        let resumed = Detector::load(dir2.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(resumed.parameters(), trained.parameters());
    }
}
