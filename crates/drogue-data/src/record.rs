//! Measurement output records (DESIGN §6): one JSON object per frame.

use drogue_geometry::nalgebra::Matrix3;
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{
    Baselines, CircleMeasurement, DrogueMeasurement, Headline, JointFit, JointFitMode,
    PositionError, PositionMethod, axis_angle,
};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::landmarks_file::DrogueTruth;

/// An ellipse in a record: ideal (undistorted) pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EllipseRecord {
    /// Centre (u, v).
    pub centre: [f64; 2],
    /// Semi-major axis.
    pub semi_major: f64,
    /// Semi-minor axis.
    pub semi_minor: f64,
    /// Angle of the major axis from +u towards +v, degrees.
    pub angle_deg: f64,
    /// RMS first-order distance of the landmarks to the fitted ellipse, pixels.
    pub rms_residual_px: f64,
}

impl EllipseRecord {
    fn from_circle(c: &CircleMeasurement) -> Self {
        let e = &c.fit.ellipse;
        Self {
            centre: [e.centre().x, e.centre().y],
            semi_major: e.semi_major(),
            semi_minor: e.semi_minor(),
            angle_deg: e.angle().to_degrees(),
            rms_residual_px: c.fit.rms_residual,
        }
    }
}

/// Position errors of one estimate against the reference (DESIGN §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositionErrorRecord {
    /// `|Ô − O|` per axis, metres.
    pub absolute: [f64; 3],
    /// Per-axis absolute error over the reference Z.
    pub relative: [f64; 3],
    /// Mean of the three relative errors.
    pub average_relative: f64,
    /// Euclidean error, millimetres.
    pub euclidean_mm: f64,
    /// Angle between the estimated and the reference axis, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_angle_deg: Option<f64>,
}

impl PositionErrorRecord {
    /// Errors of `estimate` (and its axis, if any) against a reference.
    ///
    /// ```
    /// use drogue_data::{DrogueTruth, PositionErrorRecord};
    /// use drogue_geometry::nalgebra::Vector3;
    /// let truth = DrogueTruth { position: [0.0, 0.0, 10.0], axis: None, inner_radius: None, outer_radius: None, depth: None, scheme: None };
    /// let e = PositionErrorRecord::new(&Vector3::new(0.0, 0.0, 10.1), None, &truth).unwrap();
    /// assert!((e.euclidean_mm - 100.0).abs() < 1e-9);
    /// ```
    pub fn new(
        estimate: &Vector3<f64>,
        axis: Option<&Vector3<f64>>,
        truth: &DrogueTruth,
    ) -> Option<Self> {
        let e = PositionError::new(estimate, &truth.position_vector()).ok()?;
        Some(Self {
            absolute: e.absolute.into(),
            relative: e.relative.into(),
            average_relative: e.average_relative,
            euclidean_mm: e.euclidean * 1000.0,
            axis_angle_deg: match (axis, truth.axis_vector()) {
                (Some(a), Some(t)) => Some(axis_angle(a, &t).to_degrees()),
                _ => None,
            },
        })
    }
}

/// Errors of every method on one frame, when its ground truth is known.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorsRecord {
    /// The fused measurement (equation 11).
    pub fused: PositionErrorRecord,
    /// The hub's own measurement 1O.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_only: Option<PositionErrorRecord>,
    /// The hub through the rim, 1O' (equation 9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_only: Option<PositionErrorRecord>,
    /// Martinez et al.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub martinez: Option<PositionErrorRecord>,
    /// Yin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yin: Option<PositionErrorRecord>,
    /// The joint fit of both circles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_fit: Option<PositionErrorRecord>,
}

/// The joint fit of a measured frame ([`drogue_geometry::fit_joint`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointFitRecord {
    /// Its hub centre, metres.
    pub position: [f64; 3],
    /// Its unit axis.
    pub axis: [f64; 3],
    /// The per-point noise estimated from its residuals, pixels.
    pub sigma_px: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Which circles it used: `both`, `hub-only` or `rim-only`.
    pub mode: JointFitMode,
    /// The other branch's cost over the best's (how clearly the branch was chosen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub branch_margin: Option<f64>,
}

/// A 3 × 3 matrix as its rows (DESIGN §7: covariances as nested lists, row-major).
///
/// ```
/// use drogue_geometry::nalgebra::Matrix3;
/// let m = Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0);
/// assert_eq!(drogue_data::matrix_rows(&m)[1], [4.0, 5.0, 6.0]);
/// ```
pub fn matrix_rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

fn eq11_method() -> PositionMethod {
    PositionMethod::Eq11
}

/// Where a contour's points came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContourSource {
    /// The image's edge, measured at full resolution (the contour stage).
    Refined,
    /// The landmark network's landmarks (the stage off, or its checks failed).
    Network,
}

impl ContourSource {
    /// The name in records: `refined` or `network`.
    ///
    /// ```
    /// assert_eq!(drogue_data::ContourSource::Refined.name(), "refined");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Self::Refined => "refined",
            Self::Network => "network",
        }
    }
}

/// One contour of a measured frame (DESIGN §7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContourRecord {
    /// Where its points came from.
    pub source: ContourSource,
    /// Points looked for: the normals searched, or the network's landmarks.
    pub points: usize,
    /// Points used by the geometry.
    pub inliers: usize,
    /// RMS distance of the used points to their ellipse, pixels.
    pub rms_px: f64,
    /// The arc of the contour the used points cover, degrees.
    pub arc_deg: f64,
}

/// The hub's and the rim's contours of a measured frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContoursRecord {
    /// The hub's.
    pub inner: ContourRecord,
    /// The rim's.
    pub outer: ContourRecord,
}

/// One measured frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasurementRecord {
    /// The frame's id from the input.
    pub id: Value,
    /// Dataset image id, for frames from a dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_id: Option<Value>,
    /// Dataset image file, for frames from a dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file_name: Option<String>,
    /// The drogue position O (hub centre), metres, camera frame: the joint fit's or eq. 11's
    /// (`method`).
    pub position: [f64; 3],
    /// The drogue axis n, unit (the same method's).
    pub axis: [f64; 3],
    /// The method behind `position` and `axis` (DESIGN §7): `eq11` or `joint-fit`.
    #[serde(default = "eq11_method")]
    pub method: PositionMethod,
    /// `position`'s covariance, m², rows (the joint fit's; absent for eq. 11's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[[f64; 3]; 3]>,
    /// `axis`' covariance, rows (rank 2; the joint fit's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_covariance: Option<[[f64; 3]; 3]>,
    /// The paper's fused position (equation 11), whatever `method` is.
    #[serde(default)]
    pub fused_position: [f64; 3],
    /// Which case of equation 11 gave the position: `average`, `inner`, `outer`,
    /// `inner-fallback` or `outer-fallback`.
    pub fusion: drogue_geometry::FusionCase,
    /// The hub from the inner circle alone, 1O.
    pub inner_position: Option<[f64; 3]>,
    /// The hub from the rim alone, 1O' = 2O − d·2n (equation 9).
    pub inner_from_outer: Option<[f64; 3]>,
    /// The rim centre 2O.
    pub outer_centre: Option<[f64; 3]>,
    /// e1 of equation 10, pixels.
    pub e1: Option<f64>,
    /// e2 of equation 10, pixels.
    pub e2: Option<f64>,
    /// The hub's fitted ellipse.
    pub inner_ellipse: Option<EllipseRecord>,
    /// The rim's fitted ellipse.
    pub outer_ellipse: Option<EllipseRecord>,
    /// Angle between the chosen hub and rim normals, degrees.
    pub coaxial_angle_deg: Option<f64>,
    /// `|2O − 1O − d·n̄|`, metres.
    pub coaxial_offset_m: Option<f64>,
    /// Martinez et al.'s position.
    pub martinez: Option<[f64; 3]>,
    /// Yin's position.
    pub yin: Option<[f64; 3]>,
    /// Why the hub was unusable, if it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_failure: Option<String>,
    /// Why the rim was unusable, if it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_failure: Option<String>,
    /// Fallbacks, unresolved ambiguities, head-on views.
    pub notes: Vec<String>,
    /// Where each contour's points came from, for frames measured in their image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contours: Option<ContoursRecord>,
    /// The joint fit, when it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_fit: Option<JointFitRecord>,
    /// Errors against the ground truth, when the input carried it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub errors: Option<ErrorsRecord>,
}

impl MeasurementRecord {
    /// The record of one measurement, with errors where the truth is known.
    ///
    /// ```
    /// use drogue_geometry::*;
    /// use drogue_geometry::nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let g = DrogueGeometry::default();
    /// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
    /// let img = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
    /// let m = measure(&cam, &g, &MeasureConfig::default(), &img.landmarks, &img.bbox).unwrap();
    /// let r = drogue_data::MeasurementRecord::new("f1".into(), &m, &baselines(&cam, &g, &m), None);
    /// assert_eq!(r.fusion, m.case);
    /// assert!(serde_json::to_string(&r).unwrap().contains("\"position\""));
    /// ```
    pub fn new(
        id: Value,
        m: &DrogueMeasurement,
        baselines: &Baselines,
        truth: Option<&DrogueTruth>,
    ) -> Self {
        let array = |v: &Vector3<f64>| -> [f64; 3] { (*v).into() };
        let inner = m.inner.as_ref().ok();
        let outer = m.outer.as_ref().ok();
        let errors = truth.and_then(|t| {
            let fused = PositionErrorRecord::new(&m.position, Some(&m.axis), t)?;
            Some(ErrorsRecord {
                fused,
                inner_only: inner.and_then(|c| {
                    PositionErrorRecord::new(&c.pose.centre, Some(&c.pose.normal), t)
                }),
                outer_only: match (&m.inner_from_outer, outer) {
                    (Some(p), Some(c)) => PositionErrorRecord::new(p, Some(&c.pose.normal), t),
                    _ => None,
                },
                martinez: baselines
                    .martinez
                    .and_then(|p| PositionErrorRecord::new(&p, None, t)),
                yin: baselines
                    .yin
                    .and_then(|p| PositionErrorRecord::new(&p, None, t)),
                joint_fit: None,
            })
        });
        Self {
            id,
            image_id: None,
            file_name: None,
            position: array(&m.position),
            axis: array(&m.axis),
            method: PositionMethod::Eq11,
            covariance: None,
            axis_covariance: None,
            fused_position: array(&m.position),
            fusion: m.case,
            inner_position: m.inner_position.as_ref().map(array),
            inner_from_outer: m.inner_from_outer.as_ref().map(array),
            outer_centre: outer.map(|c| array(&c.pose.centre)),
            e1: m.e1,
            e2: m.e2,
            inner_ellipse: inner.map(EllipseRecord::from_circle),
            outer_ellipse: outer.map(EllipseRecord::from_circle),
            coaxial_angle_deg: m.coaxial.map(|c| c.normal_angle.to_degrees()),
            coaxial_offset_m: m.coaxial.map(|c| c.offset),
            martinez: baselines.martinez.as_ref().map(array),
            yin: baselines.yin.as_ref().map(array),
            inner_failure: m.inner.as_ref().err().map(ToString::to_string),
            outer_failure: m.outer.as_ref().err().map(ToString::to_string),
            notes: m.notes.clone(),
            contours: None,
            joint_fit: None,
            errors,
        }
    }

    /// Report `headline` as the position (its method and covariances), with the joint fit
    /// that ran (and its errors against `truth`); a note where the headline is not the
    /// joint fit's.
    ///
    /// ```
    /// use drogue_geometry::*;
    /// use drogue_geometry::nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let g = DrogueGeometry::default();
    /// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
    /// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
    /// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
    /// let joint = fit_joint(&cam, &g, p.landmarks.inner(), p.landmarks.outer(), &joint_starts(&m, &g), &Default::default());
    /// let h = headline(&m, joint.as_ref());
    /// let mut r = drogue_data::MeasurementRecord::new(1.into(), &m, &baselines(&cam, &g, &m), None);
    /// r.set_headline(&h, joint.as_ref().ok(), None);
    /// assert_eq!(r.method, PositionMethod::JointFit);
    /// assert!(r.covariance.is_some() && r.joint_fit.is_some());
    /// ```
    pub fn set_headline(
        &mut self,
        headline: &Headline,
        joint: Option<&JointFit>,
        truth: Option<&DrogueTruth>,
    ) {
        let array = |v: &Vector3<f64>| -> [f64; 3] { (*v).into() };
        self.position = array(&headline.position);
        self.axis = array(&headline.axis);
        self.method = headline.method;
        self.covariance = headline.covariance.as_ref().map(matrix_rows);
        self.axis_covariance = headline.axis_covariance.as_ref().map(matrix_rows);
        if let Some(note) = &headline.note {
            self.notes.push(note.clone());
        }
        self.joint_fit = joint.map(|j| JointFitRecord {
            position: array(&j.position),
            axis: array(&j.axis),
            sigma_px: j.sigma_px,
            iterations: j.iterations,
            mode: j.mode,
            branch_margin: j.branch_margin,
        });
        if let (Some(errors), Some(j), Some(t)) = (self.errors.as_mut(), joint, truth) {
            errors.joint_fit = PositionErrorRecord::new(&j.position, Some(&j.axis), t);
        }
    }
}

/// A frame that could not be measured: its id (if known), line (if from a file), and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorRecord {
    /// The frame's id, when it could be read.
    pub id: Option<Value>,
    /// Line of the input file, for landmark files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    /// What went wrong.
    pub error: String,
}
