//! The paper's position experiments (section VI-B) on a simulated platform sequence:
//! every method on every measurement (Fig. 8, Fig. 9, Table IV) and the fusion threshold
//! sweep (Fig. 10).

use std::path::Path;

use drogue_data::Dataset;
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{
    DrogueLandmarks, FusionCase, MeasureConfig, PositionError, baselines, fit_joint, joint_starts,
    measure, measure_contours,
};
use drogue_landmarks::Workspace;
use serde::{Deserialize, Serialize};

use crate::{Pipeline, PipelineError, Result};

/// A position measurement method of Table IV.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Martinez et al. \[3\].
    Martinez,
    /// Yin \[37\].
    Yin,
    /// The hub's own measurement 1O.
    InnerOnly,
    /// The hub through the rim, 1O' (equation 9).
    OuterOnly,
    /// The paper's fusion (equation 11).
    Fused,
    /// The paper's fusion on the full-resolution contours (the contour stage's edge points
    /// where refinement succeeded, the network's landmarks elsewhere).
    FusedRefined,
    /// Both circles fitted together ([`drogue_geometry::fit_joint`]) to the same points as
    /// [`Method::FusedRefined`].
    JointFit,
}

impl Method {
    /// The name in outputs (JSON, CSV).
    ///
    /// ```
    /// assert_eq!(drogue_pipeline::Method::InnerOnly.name(), "inner_only");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Method::Martinez => "martinez",
            Method::Yin => "yin",
            Method::InnerOnly => "inner_only",
            Method::OuterOnly => "outer_only",
            Method::Fused => "fused",
            Method::FusedRefined => "eq11_refined",
            Method::JointFit => "joint_fit",
        }
    }

    /// The name in tables and figures.
    ///
    /// ```
    /// assert_eq!(drogue_pipeline::Method::Fused.label(), "fused (eq. 11)");
    /// ```
    pub fn label(self) -> &'static str {
        match self {
            Method::Martinez => "Martinez [3]",
            Method::Yin => "Yin [37]",
            Method::InnerOnly => "inner ellipse only",
            Method::OuterOnly => "outer ellipse only",
            Method::Fused => "fused (eq. 11)",
            Method::FusedRefined => "eq. 11, refined",
            Method::JointFit => "joint fit, refined",
        }
    }
}

/// The methods compared, in Table IV's order: the paper's five, then this project's.
pub const METHODS: [Method; 7] = [
    Method::Martinez,
    Method::Yin,
    Method::InnerOnly,
    Method::OuterOnly,
    Method::Fused,
    Method::FusedRefined,
    Method::JointFit,
];

/// Every method's position for one measurement (metres, camera frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodPositions {
    /// The fused measurement (equation 11).
    pub fused: [f64; 3],
    /// The hub's own measurement 1O.
    pub inner_only: Option<[f64; 3]>,
    /// The hub through the rim, 1O' (equation 9).
    pub outer_only: Option<[f64; 3]>,
    /// Martinez et al.
    pub martinez: Option<[f64; 3]>,
    /// Yin.
    pub yin: Option<[f64; 3]>,
    /// Which case of equation 11 fired.
    pub fusion: FusionCase,
    /// e1 and e2 of equation 10, pixels.
    pub e1: Option<f64>,
    /// See `e1`.
    pub e2: Option<f64>,
    /// The paper's fusion on the full-resolution contours.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fused_refined: Option<[f64; 3]>,
    /// The joint fit on the same points.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_fit: Option<[f64; 3]>,
}

impl MethodPositions {
    /// The position of `method`.
    ///
    /// ```
    /// use drogue_pipeline::Method;
    /// # let m = drogue_pipeline::MethodPositions { fused: [0.0, 0.0, 1.0], inner_only: None, outer_only: None, martinez: None, yin: None, fusion: drogue_geometry::FusionCase::Average, e1: None, e2: None, fused_refined: None, joint_fit: None };
    /// assert_eq!(m.get(Method::Fused), Some([0.0, 0.0, 1.0]));
    /// assert_eq!(m.get(Method::Yin), None);
    /// ```
    pub fn get(&self, method: Method) -> Option<[f64; 3]> {
        match method {
            Method::Fused => Some(self.fused),
            Method::InnerOnly => self.inner_only,
            Method::OuterOnly => self.outer_only,
            Method::Martinez => self.martinez,
            Method::Yin => self.yin,
            Method::FusedRefined => self.fused_refined,
            Method::JointFit => self.joint_fit,
        }
    }
}

/// One measurement of the sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlatformFrame {
    /// Measurement number (1-based).
    pub measurement: u64,
    /// `head-on`, `tilted`, `self-occluded` or `illumination-changed`.
    pub kind: String,
    /// The image.
    pub file_name: String,
    /// Angle between the drogue axis and the line of sight, degrees.
    pub tilt_deg: f64,
    /// The bench's reference position (equations 18–19).
    pub reference: [f64; 3],
    /// The exact position the image was rendered with.
    pub truth: [f64; 3],
    /// Every method's position, or why the frame could not be measured.
    pub positions: std::result::Result<MethodPositions, String>,
}

/// Errors of one method over a set of measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodErrors {
    /// The method.
    pub method: Method,
    /// Measurements with a position from this method.
    pub measurements: usize,
    /// Average relative error (mean over measurements and axes; Table IV), a fraction.
    pub average_relative_error: f64,
    /// Mean relative error per axis (X, Y, Z), fractions.
    pub relative: [f64; 3],
    /// Mean absolute error per axis, millimetres.
    pub absolute_mm: [f64; 3],
}

/// The whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlatformRun {
    /// Every measurement.
    pub frames: Vec<PlatformFrame>,
    /// Errors against the bench's reference, per method (Table IV).
    pub against_reference: Vec<MethodErrors>,
    /// Errors against the exact positions (the simulation's own truth).
    pub against_truth: Vec<MethodErrors>,
    /// Errors against the reference on tilted poses (tilt ≥ 10°).
    pub tilted: Vec<MethodErrors>,
    /// Errors against the reference at close range (reference Z < [`CLOSE_RANGE_M`]).
    #[serde(default)]
    pub close: Vec<MethodErrors>,
    /// Errors against the reference beyond close range (reference Z ≥ [`CLOSE_RANGE_M`]).
    #[serde(default)]
    pub far: Vec<MethodErrors>,
}

/// Where Table IV's breakdown by distance splits, metres of the reference's Z: the bench's
/// closest measurements, where the paper's error is worst (docs/EXPERIMENTS.md).
pub const CLOSE_RANGE_M: f64 = 1.2;

/// Per-method errors of `frames` against `target` (the reference or the truth).
pub fn method_errors(
    frames: &[&PlatformFrame],
    target: impl Fn(&PlatformFrame) -> [f64; 3],
) -> Vec<MethodErrors> {
    METHODS
        .iter()
        .map(|method| {
            let mut n = 0usize;
            let (mut rel, mut abs) = (Vector3::zeros(), Vector3::zeros());
            for f in frames {
                let Ok(p) = &f.positions else { continue };
                let Some(estimate) = p.get(*method) else {
                    continue;
                };
                let Ok(e) = PositionError::new(&Vector3::from(estimate), &Vector3::from(target(f)))
                else {
                    continue;
                };
                n += 1;
                rel += e.relative;
                abs += e.absolute;
            }
            let k = n.max(1) as f64;
            MethodErrors {
                method: *method,
                measurements: n,
                average_relative_error: (rel / k).mean(),
                relative: (rel / k).into(),
                absolute_mm: (abs * (1000.0 / k)).into(),
            }
        })
        .collect()
}

fn positions(
    pipeline_config: &MeasureConfig,
    pipeline: &Pipeline,
    measured: &MeasuredFrame,
) -> Result<MethodPositions> {
    let MeasuredFrame {
        landmarks,
        bbox,
        contours,
    } = measured;
    let (camera, geometry) = (pipeline.camera(), pipeline.geometry());
    let m = measure(camera, geometry, pipeline_config, landmarks, bbox)?;
    let refined = contours.as_ref().and_then(|c| {
        measure_contours(
            camera,
            geometry,
            pipeline_config,
            &c.inner.points,
            &c.outer.points,
            bbox,
        )
        .ok()
    });
    // The joint fit from eq. 11's branches on the same points, with the pipeline's
    // settings (none when it has the joint fit off).
    let joint = match (contours, &refined, pipeline.joint_fit()) {
        (Some(c), Some(r), Some(config)) => fit_joint(
            camera,
            geometry,
            &c.inner.points,
            &c.outer.points,
            &joint_starts(r, geometry),
            config,
        )
        .ok(),
        _ => None,
    };
    let b = baselines(pipeline.camera(), pipeline.geometry(), &m);
    let a = |v: Vector3<f64>| -> [f64; 3] { v.into() };
    Ok(MethodPositions {
        fused: a(m.position),
        inner_only: m.inner_position.map(a),
        outer_only: m.inner_from_outer.map(a),
        martinez: b.martinez.map(a),
        yin: b.yin.map(a),
        fusion: m.case,
        e1: m.e1,
        e2: m.e2,
        fused_refined: refined.map(|r| a(r.position)),
        joint_fit: joint.map(|j| a(j.position)),
    })
}

/// What the pipeline measured a frame from: the network's landmarks, the box they were
/// detected in, and the full-resolution contours (when the pipeline refines them).
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredFrame {
    /// The network's 48 landmarks.
    pub landmarks: DrogueLandmarks,
    /// The box.
    pub bbox: drogue_geometry::BoundingBox,
    /// The contours' points ([`Pipeline::with_contours`]).
    pub contours: Option<crate::Contours>,
}

/// A frame's [`MeasuredFrame`], or why there is none.
pub type FrameLandmarks = std::result::Result<MeasuredFrame, String>;

/// Predicted landmarks per frame of a platform dataset (the network runs once per frame).
pub struct SequenceLandmarks {
    /// `(frame without positions, landmarks and box)` per image, or why none.
    pub frames: Vec<(PlatformFrame, FrameLandmarks)>,
}

/// Run the network on every frame of a platform sequence dataset (annotations with a
/// `platform` record, as `drogue synth --platform-sequence` writes), boxes from the
/// annotations.
pub fn sequence_landmarks(dir: &Path, pipeline: &Pipeline) -> Result<SequenceLandmarks> {
    let dataset = Dataset::open(dir).map_err(|e| PipelineError::Data(e.to_string()))?;
    let by_image = dataset.coco.annotations_by_image();
    let mut frames = Vec::new();
    let mut workspace = Workspace::default();
    for image in &dataset.coco.images {
        for a in by_image.get(&image.id).into_iter().flatten() {
            let Some(platform) = a.extra.get("platform") else {
                continue;
            };
            let number = |k: &str| platform.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
            let vec3 = |v: Option<&serde_json::Value>| -> Option<[f64; 3]> {
                let arr = v?.as_array()?;
                Some([
                    arr.first()?.as_f64()?,
                    arr.get(1)?.as_f64()?,
                    arr.get(2)?.as_f64()?,
                ])
            };
            let (Some(reference), Some(truth)) = (
                vec3(platform.get("reference_position")),
                a.drogue.as_ref().map(|d| d.position),
            ) else {
                continue;
            };
            let tilt_deg = a
                .conditions
                .as_ref()
                .and_then(|c| c.get("tilt_deg"))
                .and_then(|v| v.as_f64())
                .unwrap_or(f64::NAN);
            let frame = PlatformFrame {
                measurement: number("measurement"),
                kind: platform
                    .get("kind")
                    .and_then(|v| v.as_str())
                    .unwrap_or("")
                    .to_string(),
                file_name: image.file_name.clone(),
                tilt_deg,
                reference,
                truth,
                positions: Err(String::new()),
            };
            let path = dataset.image_path(image);
            let result = (|| -> std::result::Result<_, String> {
                drogue_data::check_image_file(&path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                let grey = image::open(&path)
                    .map_err(|e| format!("{}: {e}", path.display()))?
                    .to_luma8();
                let bbox = a.bounding_box()?;
                let fm = pipeline
                    .measure(&grey, &bbox, &mut workspace)
                    .map_err(|e| e.to_string())?;
                Ok(MeasuredFrame {
                    landmarks: fm.landmarks,
                    bbox,
                    contours: pipeline.contours().map(|_| fm.contours),
                })
            })();
            frames.push((frame, result));
        }
    }
    if frames.is_empty() {
        return Err(PipelineError::Data(format!(
            "{}: no platform measurements (make them with `drogue synth --preset platform --platform-sequence`)",
            dir.display()
        )));
    }
    frames.sort_by_key(|(f, _)| f.measurement);
    Ok(SequenceLandmarks { frames })
}

impl SequenceLandmarks {
    /// Every method on every frame with the fusion settings `config`.
    pub fn run(&self, pipeline: &Pipeline, config: &MeasureConfig) -> PlatformRun {
        let frames: Vec<PlatformFrame> = self
            .frames
            .iter()
            .map(|(frame, landmarks)| {
                let mut f = frame.clone();
                f.positions = match landmarks {
                    Ok(measured) => {
                        positions(config, pipeline, measured).map_err(|e| e.to_string())
                    }
                    Err(e) => Err(e.clone()),
                };
                f
            })
            .collect();
        let all: Vec<&PlatformFrame> = frames.iter().collect();
        let tilted: Vec<&PlatformFrame> = frames.iter().filter(|f| f.tilt_deg >= 10.0).collect();
        let (close, far): (Vec<&PlatformFrame>, Vec<&PlatformFrame>) =
            frames.iter().partition(|f| f.reference[2] < CLOSE_RANGE_M);
        PlatformRun {
            against_reference: method_errors(&all, |f| f.reference),
            against_truth: method_errors(&all, |f| f.truth),
            tilted: method_errors(&tilted, |f| f.reference),
            close: method_errors(&close, |f| f.reference),
            far: method_errors(&far, |f| f.reference),
            frames,
        }
    }

    /// Fig. 10: the fused average relative error (against the reference) for each threshold.
    pub fn threshold_sweep(
        &self,
        pipeline: &Pipeline,
        thresholds: &[f64],
    ) -> Vec<(f64, f64, [usize; 3])> {
        thresholds
            .iter()
            .map(|t| {
                let config = MeasureConfig {
                    threshold_px: *t,
                    ..*pipeline.config()
                };
                let run = self.run(pipeline, &config);
                let fused = run
                    .against_reference
                    .iter()
                    .find(|m| m.method == Method::Fused)
                    .map_or(f64::NAN, |m| m.average_relative_error);
                let mut cases = [0usize; 3];
                for f in &run.frames {
                    if let Ok(p) = &f.positions {
                        let i = match p.fusion {
                            FusionCase::Average => 0,
                            FusionCase::Inner | FusionCase::InnerFallback => 1,
                            FusionCase::Outer | FusionCase::OuterFallback => 2,
                        };
                        cases[i] += 1;
                    }
                }
                (*t, fused, cases)
            })
            .collect()
    }
}

/// The lowest error of a sweep and the range of thresholds within 1e-6 of it.
///
/// ```
/// let sweep = vec![(0.0, 0.02, [0; 3]), (1.0, 0.01, [0; 3]), (2.0, 0.01, [0; 3]), (3.0, 0.03, [0; 3])];
/// assert_eq!(drogue_pipeline::best_threshold_range(&sweep), Some((0.01, 1.0, 2.0)));
/// ```
pub fn best_threshold_range(sweep: &[(f64, f64, [usize; 3])]) -> Option<(f64, f64, f64)> {
    let best = sweep
        .iter()
        .map(|s| s.1)
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        return None;
    }
    let within: Vec<f64> = sweep
        .iter()
        .filter(|s| (s.1 - best).abs() <= 1e-6)
        .map(|s| s.0)
        .collect();
    Some((best, *within.first()?, *within.last()?))
}

/// What the sweep's case counts count: frames averaged, measured by the hub, by the rim.
pub const SWEEP_CASES: [&str; 3] = ["average", "inner", "outer"];
