//! The position a measurement reports (DESIGN §7): the joint fit of both circles
//! ([`crate::fit_joint`]) when it converged and agrees with equation 11's, otherwise
//! equation 11's (the paper's fusion), with a note saying why.

use nalgebra::{Matrix3, Point2, Vector3};

use crate::camera::Camera;
use crate::error::GeometryError;
use crate::joint::{JointFit, JointFitConfig, fit_joint, joint_starts};
use crate::measure::{DrogueGeometry, DrogueMeasurement};

/// The method behind a reported position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum PositionMethod {
    /// The paper's fusion (equation 11).
    #[cfg_attr(feature = "serde", serde(rename = "eq11"))]
    Eq11,
    /// Both circles fitted together.
    #[cfg_attr(feature = "serde", serde(rename = "joint-fit"))]
    JointFit,
}

impl PositionMethod {
    /// The name in records: `eq11` or `joint-fit`.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionMethod::JointFit.name(), "joint-fit");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Self::Eq11 => "eq11",
            Self::JointFit => "joint-fit",
        }
    }
}

/// The reported position, its axis, the method behind them and their covariances (the
/// joint fit's; none for equation 11's).
#[derive(Debug, Clone, PartialEq)]
pub struct Headline {
    /// The method.
    pub method: PositionMethod,
    /// The hub centre, metres, camera frame.
    pub position: Vector3<f64>,
    /// The unit axis.
    pub axis: Vector3<f64>,
    /// The position's covariance, m² (the joint fit's).
    pub covariance: Option<Matrix3<f64>>,
    /// The unit axis' covariance (rank 2; the joint fit's).
    pub axis_covariance: Option<Matrix3<f64>>,
    /// Why the joint fit was not taken, when it was not.
    pub note: Option<String>,
}

impl Headline {
    /// Equation 11's position as the headline, without a note (no joint fit was asked
    /// for).
    ///
    /// ```
    /// use drogue_geometry::*;
    /// use nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let g = DrogueGeometry::default();
    /// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
    /// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
    /// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
    /// let h = Headline::eq11(&m);
    /// assert_eq!((h.method, h.position), (PositionMethod::Eq11, m.position));
    /// ```
    pub fn eq11(m: &DrogueMeasurement) -> Self {
        Self {
            method: PositionMethod::Eq11,
            position: m.position,
            axis: m.axis,
            covariance: None,
            axis_covariance: None,
            note: None,
        }
    }
}

/// The joint fit's covariance with each circle's systematic error added: the residuals
/// measure how the points scatter about the fitted ellipses, not how far a whole contour
/// is off (the network's landmarks of a frame err together; a refined edge can sit a
/// fraction of a pixel off the true one all round). Each point's variance becomes
/// `σ² + N·s²` for a circle of `N` points with a systematic error `s` (pixels), as if the
/// circle's offset were spread over its points, which scales the covariances by
/// `1 + (N_hub·s_hub² + N_rim·s_rim²) / σ²` (the calibration: docs/CONTOURS.md).
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
/// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
/// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
/// let j = fit_joint(&cam, &g, p.landmarks.inner(), p.landmarks.outer(), &joint_starts(&m, &g), &Default::default()).unwrap();
/// let wider = with_systematic_error(&j, 0.6, 0.6);
/// assert!(wider.covariance[(2, 2)] > 100.0 * j.covariance[(2, 2)]);
/// assert_eq!(with_systematic_error(&j, 0.0, 0.0).covariance, j.covariance);
/// ```
pub fn with_systematic_error(joint: &JointFit, hub_px: f64, rim_px: f64) -> JointFit {
    let points = |c: Option<crate::joint::CircleFitStats>| c.map_or(0.0, |c| c.inliers as f64);
    let sigma2 = joint.sigma_px.max(1e-6).powi(2);
    let added = points(joint.hub) * hub_px * hub_px + points(joint.rim) * rim_px * rim_px;
    let factor = 1.0 + added / sigma2;
    JointFit {
        covariance: joint.covariance * factor,
        axis_covariance: joint.axis_covariance * factor,
        ..*joint
    }
}

/// How far the joint fit may land from equation 11's position, as a share of its range:
/// further, it found another minimum than the one its start was in (a wrong branch or a
/// contour of something else), and equation 11's position is kept.
pub const MAX_JOINT_SHIFT: f64 = 0.1;

/// The headline of measurement `m` given its joint fit (or why there is none).
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
/// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
/// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
/// let joint = fit_joint(&cam, &g, p.landmarks.inner(), p.landmarks.outer(), &joint_starts(&m, &g), &Default::default());
/// let h = headline(&m, joint.as_ref());
/// assert_eq!(h.method, PositionMethod::JointFit);
/// assert!(h.covariance.is_some() && h.note.is_none());
/// // Without a joint fit: equation 11's, with the reason.
/// let none = headline(&m, Err(&GeometryError::NotConverged { iterations: 30, last_step: 1.0 }));
/// assert_eq!(none.method, PositionMethod::Eq11);
/// assert!(none.note.unwrap().contains("joint fit"));
/// ```
pub fn headline(m: &DrogueMeasurement, joint: Result<&JointFit, &GeometryError>) -> Headline {
    let eq11 = |note: String| Headline {
        note: Some(note),
        ..Headline::eq11(m)
    };
    match joint {
        Err(e) => eq11(format!("no joint fit ({e}): the position is eq. 11's")),
        Ok(j) if !j.converged => eq11(format!(
            "the joint fit did not converge in {} iterations: the position is eq. 11's",
            j.iterations
        )),
        Ok(j) => {
            let shift = (j.position - m.position).norm();
            let range = m.position.norm();
            if !(shift <= MAX_JOINT_SHIFT * range) {
                return eq11(format!(
                    "the joint fit landed {shift:.3} m from eq. 11's position (more than {:.0} % of the range): the position is eq. 11's",
                    100.0 * MAX_JOINT_SHIFT
                ));
            }
            Headline {
                method: PositionMethod::JointFit,
                position: j.position,
                axis: j.axis,
                covariance: Some(j.covariance),
                axis_covariance: Some(j.axis_covariance),
                note: None,
            }
        }
    }
}

/// The joint fit of the hub's and the rim's points (observed pixels) from `m`'s branches,
/// with each circle's systematic error (`systematic_px`: hub, rim) added to its covariance,
/// and the headline it gives; with no `config`, no joint fit and eq. 11's headline.
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
/// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
/// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
/// let points = (p.landmarks.inner(), p.landmarks.outer());
/// let (j, h) = joint_headline(&cam, &g, &m, points, Some(&Default::default()), [0.6, 0.6]);
/// assert!(j.is_some() && h.method == PositionMethod::JointFit);
/// let (none, h) = joint_headline(&cam, &g, &m, points, None, [0.6, 0.6]);
/// assert!(none.is_none() && h == Headline::eq11(&m));
/// ```
pub fn joint_headline(
    camera: &Camera,
    geometry: &DrogueGeometry,
    m: &DrogueMeasurement,
    (hub_points, rim_points): (&[Point2<f64>], &[Point2<f64>]),
    config: Option<&JointFitConfig>,
    systematic_px: [f64; 2],
) -> (Option<JointFit>, Headline) {
    let Some(config) = config else {
        return (None, Headline::eq11(m));
    };
    let joint = fit_joint(
        camera,
        geometry,
        hub_points,
        rim_points,
        &joint_starts(m, geometry),
        config,
    )
    .map(|j| with_systematic_error(&j, systematic_px[0], systematic_px[1]));
    let headline = headline(m, joint.as_ref());
    (joint.ok(), headline)
}
