//! Datasets on disk (DESIGN §6): `images/NNNNNN.png` and `annotations.json`, made in
//! parallel. Sample i depends only on (seed, i), so the same command gives the same bytes,
//! and an interrupted run can be resumed: every image is written atomically, existing ones
//! are kept, and `annotations.json` is written (atomically) at the end.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use drogue_data::{
    CameraSpec, CocoAnnotation, CocoDataset, CocoImage, DrogueTruth, EllipsePair, EllipseSpec,
    write_bytes_atomic, write_json_atomic,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::error::{Result, SynthError};
use crate::platform::{HandEyeError, platform_measurement};
use crate::presets::Scenario;
use crate::sample::{Framing, Sample, SampleOptions, make_sample, render_sample};

/// The run's settings, stored as `synth.json` beside the data (and checked on `--resume`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSpec {
    /// The scenario drawn from.
    pub scenario: Scenario,
    /// Number of samples.
    pub count: u64,
    /// Seed of the run.
    pub seed: u64,
    /// Rendering and labelling options.
    pub options: SampleOptions,
    /// Make the platform experiment's measurement sequence (section VI-B) instead of
    /// independent samples, with this hand-eye calibration error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub platform: Option<HandEyeError>,
    /// Drogue-free frames (the detector's negatives, [`crate::drogue_free_scene`]): the
    /// scenario's scenes with the drogue turned out of view; images without annotations.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub drogue_free: bool,
}

/// What to do when the output folder already has files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Refuse unless the folder is empty or absent.
    Refuse,
    /// Write into it, replacing this run's own file names only (nothing is deleted).
    Force,
    /// Continue an interrupted run with the same settings: keep images already written.
    Resume,
}

/// The settings file's name.
pub const SPEC_FILE: &str = "synth.json";

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Samples written (rendered now or kept from an interrupted run).
    pub written: u64,
    /// Samples kept from before (with `Existing::Resume`).
    pub resumed: u64,
    /// Samples that could not be made, with why (the others were made).
    pub failures: Vec<(u64, String)>,
    /// Images written without an annotation because the drogue is wholly outside them
    /// (a sequence's drogue may leave the view).
    pub unannotated: u64,
}

/// A sample's COCO entries (no annotation when the drogue is wholly outside the image) and
/// whether its image was kept from before, or why it failed.
type SampleOutcome = std::result::Result<((CocoImage, Option<CocoAnnotation>), bool), String>;

/// What a sequence adds to a sample's COCO entries.
pub(crate) struct FrameInfo {
    /// `images[].timestamp`, seconds.
    pub timestamp: f64,
    /// `images[].frame`.
    pub frame: u64,
    /// `annotations[].sequence`: the frame's exact state.
    pub record: Value,
}

/// The file name of sample `index`.
///
/// ```
/// assert_eq!(drogue_synth::image_file_name(42), "images/000042.png");
/// ```
pub fn image_file_name(index: u64) -> String {
    format!("images/{index:06}.png")
}

impl DatasetSpec {
    /// Check every setting.
    ///
    /// ```
    /// use drogue_synth::{DatasetSpec, SampleOptions, Scenario};
    /// let spec = DatasetSpec { scenario: Scenario::preset("flight").unwrap(), count: 0, seed: 1, options: SampleOptions::default(), platform: None, drogue_free: false };
    /// assert!(spec.validate().unwrap_err().to_string().contains("count"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if self.count == 0 {
            return Err(SynthError::Invalid("count must be at least 1".into()));
        }
        self.scenario.validate()?;
        if self.drogue_free
            && (self.platform.is_some() || self.options.framing != Framing::FullFrame)
        {
            return Err(SynthError::Invalid(
                "drogue-free frames are whole frames of independent samples (not crops, not the platform sequence)".into(),
            ));
        }
        if self.scenario.clipped_probability > 0.0 && self.options.framing != Framing::FullFrame {
            // A crop around a rim past the frame's edge would show what the camera cannot see.
            return Err(SynthError::Invalid(format!(
                "scenario `{}` runs the rim past the frame's edge (clipped_probability {}): render it with --full-frame",
                self.scenario.name, self.scenario.clipped_probability
            )));
        }
        self.options.validate()
    }
}

fn prepare_output<S>(out: &Path, spec: &S, existing: Existing) -> Result<()>
where
    S: Serialize + serde::de::DeserializeOwned + PartialEq,
{
    let fail = |message: String| SynthError::Output {
        path: out.to_path_buf(),
        message,
    };
    if out.exists() && !out.is_dir() {
        return Err(fail("exists and is not a folder".into()));
    }
    if existing != Existing::Refuse && out.is_dir() {
        // What a killed run was writing is dropped (here and in `images/`); its whole
        // files are kept.
        drogue_data::remove_temporaries(out, 1)?;
    }
    let images = out.join("images");
    let only_empty_images = || {
        std::fs::read_dir(out).is_ok_and(|entries| {
            entries.flatten().all(|e| e.path() == images)
                && std::fs::read_dir(&images).is_ok_and(|mut i| i.next().is_none())
        })
    };
    // A run killed before it wrote anything left at most an empty `images/`.
    let non_empty = out.is_dir()
        && std::fs::read_dir(out)
            .map_err(|e| fail(format!("cannot read: {e}")))?
            .next()
            .is_some()
        && !(existing == Existing::Resume && only_empty_images());
    match existing {
        Existing::Refuse if non_empty => {
            return Err(fail(
                "exists and is not empty; use --force to write into it (files of other names are kept) \
                 or --resume to continue an interrupted run"
                    .into(),
            ));
        }
        Existing::Resume if non_empty => {
            let path = out.join(SPEC_FILE);
            let text = std::fs::read_to_string(&path).map_err(|e| {
                fail(format!(
                    "--resume needs {SPEC_FILE} from the interrupted run: {e}"
                ))
            })?;
            let previous: S = serde_json::from_str(&text)
                .map_err(|e| fail(format!("{SPEC_FILE} is not a valid run description: {e}")))?;
            if previous != *spec {
                return Err(fail(format!(
                    "--resume: the settings differ from the interrupted run's ({SPEC_FILE}); run with the same \
                     preset, count (or sequence), seed and options, or write to a new folder"
                )));
            }
        }
        _ => {}
    }
    // The settings first: a folder with images always says how they were made.
    std::fs::create_dir_all(out).map_err(|e| fail(format!("cannot create: {e}")))?;
    write_json_atomic(&out.join(SPEC_FILE), spec)?;
    std::fs::create_dir_all(images).map_err(|e| fail(format!("cannot create: {e}")))?;
    Ok(())
}

/// The COCO image and annotation of a sample (no annotation when the drogue is wholly
/// outside the image).
fn coco_entries(
    index: u64,
    sample: &Sample,
    scheme: drogue_geometry::LandmarkScheme,
    frame: Option<FrameInfo>,
) -> (CocoImage, Option<CocoAnnotation>) {
    let id = index + 1;
    let t = &sample.truth;
    let b = t.projected.bbox;
    let image = CocoImage {
        id,
        file_name: image_file_name(index),
        width: sample.image.width(),
        height: sample.image.height(),
        camera: Some(CameraSpec::from_camera(&sample.camera)),
        timestamp: frame.as_ref().map(|f| f.timestamp),
        frame: frame.as_ref().map(|f| f.frame),
        extra: Map::new(),
    };
    if t.outside >= drogue_geometry::TOTAL_LANDMARKS {
        return (image, None);
    }
    let g = sample.scene.geometry;
    let mut conditions = serde_json::to_value(&sample.conditions).unwrap_or(Value::Null);
    if let Value::Object(map) = &mut conditions {
        map.insert("self_occluded".into(), json!(t.self_occluded));
        map.insert("occluded".into(), json!(t.occluded));
        map.insert("outside".into(), json!(t.outside));
        map.insert(
            "rim_diameter_px".into(),
            json!(2.0 * t.projected.outer_ellipse.semi_major()),
        );
    }
    let mut annotation = CocoAnnotation {
        id,
        image_id: id,
        category_id: 1,
        bbox: [b.x, b.y, b.width, b.height],
        area: b.width * b.height,
        iscrowd: 0,
        num_keypoints: 0,
        keypoints: Vec::new(),
        drogue: Some(DrogueTruth {
            position: sample.scene.position.into(),
            axis: Some(sample.scene.axis.into()),
            inner_radius: Some(g.inner_radius),
            outer_radius: Some(g.outer_radius),
            depth: Some(g.depth),
            scheme: Some(scheme.name().to_string()),
        }),
        ellipses: Some(EllipsePair {
            inner: EllipseSpec::from_ellipse(&t.projected.inner_ellipse),
            outer: EllipseSpec::from_ellipse(&t.projected.outer_ellipse),
        }),
        contours: None,
        conditions: Some(conditions),
        extra: Map::new(),
    };
    if let Some(record) = &sample.platform {
        if let Ok(value) = serde_json::to_value(record) {
            annotation.extra.insert("platform".into(), value);
        }
    }
    if let Some(f) = frame {
        annotation.extra.insert("sequence".into(), f.record);
    }
    annotation.set_landmarks(&t.projected.landmarks, &t.visibility);
    (image, Some(annotation))
}

fn encode_png(image: &image::DynamicImage, path: &Path) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| SynthError::Image {
            path: path.to_path_buf(),
            message: format!("PNG encoding: {e}"),
        })?;
    Ok(bytes)
}

/// Make (or resume) a dataset in `out`. `progress` is called with the number of samples
/// done so far, from the worker threads.
///
/// ```no_run
/// use drogue_synth::{write_dataset, DatasetSpec, Existing, SampleOptions, Scenario};
/// let spec = DatasetSpec { scenario: Scenario::preset("flight").unwrap(), count: 100, seed: 1, options: SampleOptions::default(), platform: None, drogue_free: false };
/// let summary = write_dataset(&spec, "data/flight".as_ref(), Existing::Refuse, |_| {}).unwrap();
/// assert_eq!(summary.written, 100);
/// ```
pub fn write_dataset(
    spec: &DatasetSpec,
    out: &Path,
    existing: Existing,
    progress: impl Fn(u64) + Sync,
) -> Result<DatasetSummary> {
    spec.validate()?;
    let info = json!({
        "generator": "drogue synth",
        "version": env!("CARGO_PKG_VERSION"),
        "scenario": spec.scenario.name,
        "seed": spec.seed,
        "count": spec.count,
        "framing": spec.options.framing,
        "scheme": spec.options.scheme.name(),
        "grey": spec.options.grey,
        "coordinates": "DESIGN §2: pixel centres at integer coordinates, the top-left pixel's centre at (0, 0)",
        "settings": SPEC_FILE,
        "platform_sequence": spec.platform.is_some(),
        "drogue_free": spec.drogue_free,
    });
    let make = |index: u64| -> Result<(Sample, Option<FrameInfo>)> {
        let sample = match &spec.platform {
            None if spec.drogue_free => {
                let (scene, conditions) =
                    crate::drogue_free_scene(&spec.scenario, spec.seed, index)?;
                render_sample(scene, conditions, &spec.scenario.camera()?, &spec.options)?
            }
            None => make_sample(&spec.scenario, spec.seed, index, &spec.options)?,
            Some(error) => {
                let (scene, conditions, record) =
                    platform_measurement(&spec.scenario, spec.seed, index, spec.count, error)?;
                let mut sample =
                    render_sample(scene, conditions, &spec.scenario.camera()?, &spec.options)?;
                sample.platform = Some(record);
                sample
            }
        };
        Ok((sample, None))
    };
    write_samples(
        spec,
        out,
        existing,
        spec.count,
        spec.options.scheme,
        info,
        make,
        progress,
    )
}

/// The machinery of every dataset: prepare (or check, on resume) the folder and its
/// settings file `stored`, make samples `0..count` in parallel, write each image
/// atomically (kept on resume), then `annotations.json` in index order.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_samples<S>(
    stored: &S,
    out: &Path,
    existing: Existing,
    count: u64,
    scheme: drogue_geometry::LandmarkScheme,
    info: Value,
    make: impl Fn(u64) -> Result<(Sample, Option<FrameInfo>)> + Sync,
    progress: impl Fn(u64) + Sync,
) -> Result<DatasetSummary>
where
    S: Serialize + serde::de::DeserializeOwned + PartialEq,
{
    prepare_output(out, stored, existing)?;
    let done = AtomicU64::new(0);
    let results: Vec<(u64, SampleOutcome)> = (0..count)
        .into_par_iter()
        .map(|index| {
            let path: PathBuf = out.join(image_file_name(index));
            let result = (|| -> Result<((CocoImage, Option<CocoAnnotation>), bool)> {
                let keep = existing == Existing::Resume && path.is_file();
                let (sample, frame) = make(index)?;
                if !keep {
                    write_bytes_atomic(&path, &encode_png(&sample.image, &path)?)?;
                }
                Ok((coco_entries(index, &sample, scheme, frame), keep))
            })()
            .map_err(|e| e.to_string());
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            (index, result)
        })
        .collect();
    let mut coco = CocoDataset::new(info);
    let mut summary = DatasetSummary {
        written: 0,
        resumed: 0,
        failures: Vec::new(),
        unannotated: 0,
    };
    for (index, result) in results {
        match result {
            Ok(((image, annotation), kept)) => {
                coco.images.push(image);
                match annotation {
                    Some(a) => coco.annotations.push(a),
                    None => summary.unannotated += 1,
                }
                summary.written += 1;
                summary.resumed += u64::from(kept);
            }
            Err(e) => summary.failures.push((index, e)),
        }
    }
    write_json_atomic(&out.join(drogue_data::ANNOTATIONS_FILE), &coco)?;
    Ok(summary)
}
