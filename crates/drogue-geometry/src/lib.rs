//! The geometric half of monocular drogue position measurement.
//!
//! Data flows one way, with a typed value between every two stages:
//!
//! ```text
//! DrogueLandmarks (pixels) ──undistort──► fit_ellipse ──► EllipseFit (hub, rim)
//!     ──viewing_cone──► chen_huang ──► [CirclePose; 2] per circle
//!     ──coaxial pair, eq. 9──► 1O, 1O' ──fusion, eq. 10–14──► DrogueMeasurement
//! ```
//!
//! [`measure()`] runs the whole chain. The pieces are public so that each can be used and
//! tested alone: [`Camera`] (pinhole + OpenCV distortion), [`fit_ellipse`] and
//! [`fit_ellipse_ransac`], [`LandmarkScheme`] and [`auto_label`], [`chen_huang`] and the
//! independent [`closed_form`], the baselines [`martinez`] and [`yin`], and the metrics.
//! [`fit_joint`] fits both circles' points together to one pose with a calibrated
//! covariance (DESIGN §7, `joint-fit`), started from [`joint_starts`] of a measurement.
//! Conventions (frames, units, schemes) are those of the project's `DESIGN.md`.
//!
//! The crate has no image or ML dependencies and no `unwrap` in library code: every
//! failure is a [`GeometryError`].
//!
//! ```
//! use drogue_geometry::*;
//! use nalgebra::Vector3;
//!
//! let camera = Camera::platform_default();
//! let drogue = DrogueGeometry::default();
//! // A drogue 12 m ahead, tilted 20°; its exact landmarks.
//! let axis = Vector3::new(20f64.to_radians().sin(), 0.0, -20f64.to_radians().cos());
//! let hub = Circle3::new(Vector3::new(0.5, -0.3, 12.0), axis, drogue.inner_radius())?;
//! let rim = Circle3::new(hub.centre + axis * drogue.depth(), axis, drogue.outer_radius())?;
//! let landmarks = DrogueLandmarks::new(
//!     LandmarkScheme::MajorAxis.landmarks(&hub.image_conic(&camera)?.to_ellipse()?, 16),
//!     LandmarkScheme::MajorAxis.landmarks(&rim.image_conic(&camera)?.to_ellipse()?, 32),
//! )?;
//! let bbox = BoundingBox::around_ellipse(&rim.image_conic(&camera)?.to_ellipse()?);
//! let m = measure(&camera, &drogue, &MeasureConfig::default(), &landmarks, &bbox)?;
//! assert!((m.position - hub.centre).norm() < 1e-8);
//! # Ok::<(), GeometryError>(())
//! ```

mod baselines;
mod camera;
mod conic;
mod error;
mod fit;
mod headline;
mod joint;
mod measure;
mod metrics;
mod pose;
mod projection;
mod scheme;
mod truth;

pub use nalgebra;

pub use baselines::{Baselines, baselines, martinez, yin};
pub use camera::{Camera, Distortion, Intrinsics};
pub use conic::{Conic, Ellipse};
pub use error::{GeometryError, Result};
pub use fit::{
    EllipseFit, RansacConfig, RobustFit, fit_ellipse, fit_ellipse_ransac, fit_ellipse_weighted,
};
pub use headline::{
    Headline, MAX_JOINT_SHIFT, PositionMethod, headline, joint_headline, with_systematic_error,
};
pub use joint::{
    BRANCH_MARGIN_CAP, CircleFitStats, JointFit, JointFitConfig, JointFitMode, RobustLoss,
    fit_joint, joint_starts,
};
pub use measure::{
    BoundingBox, COAXIAL_OFFSET_WEIGHT, CircleMeasurement, CoaxialResidual, DrogueGeometry,
    DrogueLandmarks, DrogueMeasurement, FitMethod, FusionCase, MeasureConfig, fusion_case,
    impossible_pair, measure, measure_contours,
};
pub use metrics::{LandmarkErrors, PositionError, PositionErrorSummary, axis_angle};
pub use pose::{ChenHuang, CirclePose, chen_huang, closed_form, viewing_cone};
pub use projection::{Circle3, orthonormal_basis, tilted};
pub use scheme::{
    AutoLabel, INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS, TOTAL_LANDMARKS, auto_label,
};
pub use truth::{DroguePose, ProjectedDrogue};
