//! A drogue's pose and its exact image: the ground truth that synthetic data is labelled
//! with and that the measurement is tested against (DESIGN §3: labels come from the exactly
//! projected circles, never from pixels).

use nalgebra::{Point2, Vector3};

use crate::camera::Camera;
use crate::conic::Ellipse;
use crate::error::{GeometryError, Result};
use crate::measure::{BoundingBox, DrogueGeometry, DrogueLandmarks};
use crate::projection::Circle3;
use crate::scheme::{INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS};

/// The drogue's pose in the camera frame: hub centre and axis (DESIGN §2).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DroguePose {
    /// The hub (inner circle) centre, metres: the drogue's position.
    pub position: Vector3<f64>,
    /// Unit +Z_D: from the hub towards the rim, normally towards the camera.
    pub axis: Vector3<f64>,
}

/// What the camera sees of a drogue, exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedDrogue {
    /// The hub's image ellipse, ideal (undistorted) pixels.
    pub inner_ellipse: Ellipse,
    /// The rim's image ellipse, ideal pixels.
    pub outer_ellipse: Ellipse,
    /// The 48 landmarks in the scheme, observed (distorted) pixels.
    pub landmarks: DrogueLandmarks,
    /// The tight box of the rim in observed pixels (exact without distortion; from 1440
    /// samples of the distorted rim otherwise).
    pub bbox: BoundingBox,
}

impl DroguePose {
    /// A pose; the axis is normalised and must be non-zero, the position in front (z > 0).
    ///
    /// ```
    /// use drogue_geometry::DroguePose;
    /// use nalgebra::Vector3;
    /// let p = DroguePose::new(Vector3::new(0.0, 0.0, 5.0), Vector3::new(0.0, 0.0, -3.0)).unwrap();
    /// assert_eq!(p.axis.z, -1.0);
    /// assert!(DroguePose::new(Vector3::new(0.0, 0.0, -5.0), Vector3::z()).is_err());
    /// ```
    pub fn new(position: Vector3<f64>, axis: Vector3<f64>) -> Result<Self> {
        let len = axis.norm();
        if !(position.iter().all(|v| v.is_finite()) && position.z > 0.0) {
            return Err(GeometryError::InconsistentParameters(
                "the drogue must be in front of the camera (finite, z > 0)".into(),
            ));
        }
        if !(len.is_finite() && len > 0.0) {
            return Err(GeometryError::InconsistentParameters(
                "the drogue axis must be a finite non-zero vector".into(),
            ));
        }
        Ok(Self {
            position,
            axis: axis / len,
        })
    }

    /// The hub circle (radius r1, centred at the position).
    ///
    /// ```
    /// use drogue_geometry::{DrogueGeometry, DroguePose};
    /// use nalgebra::Vector3;
    /// let p = DroguePose::new(Vector3::new(0.0, 0.0, 5.0), -Vector3::z()).unwrap();
    /// assert_eq!(p.inner_circle(&DrogueGeometry::default()).radius, 0.12);
    /// ```
    pub fn inner_circle(&self, geometry: &DrogueGeometry) -> Circle3 {
        Circle3 {
            centre: self.position,
            normal: self.axis,
            radius: geometry.inner_radius(),
        }
    }

    /// The rim circle (radius r2, `d` along the axis from the hub).
    ///
    /// ```
    /// use drogue_geometry::{DrogueGeometry, DroguePose};
    /// use nalgebra::Vector3;
    /// let p = DroguePose::new(Vector3::new(0.0, 0.0, 5.0), -Vector3::z()).unwrap();
    /// assert_eq!(p.outer_circle(&DrogueGeometry::default()).centre.z, 4.75);
    /// ```
    pub fn outer_circle(&self, geometry: &DrogueGeometry) -> Circle3 {
        Circle3 {
            centre: self.position + self.axis * geometry.depth(),
            normal: self.axis,
            radius: geometry.outer_radius(),
        }
    }

    /// The exact image: both ellipses, the 48 landmarks in `scheme`, the rim box.
    ///
    /// ```
    /// use drogue_geometry::{Camera, DrogueGeometry, DroguePose, LandmarkScheme};
    /// use nalgebra::Vector3;
    /// let p = DroguePose::new(Vector3::new(0.2, 0.1, 6.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
    /// let cam = Camera::platform_default();
    /// let img = p.project(&cam, &DrogueGeometry::default(), LandmarkScheme::MajorAxis).unwrap();
    /// assert!(img.landmarks.outer().iter().all(|l| img.outer_ellipse.distance_to(*l) < 1e-9));
    /// ```
    pub fn project(
        &self,
        camera: &Camera,
        geometry: &DrogueGeometry,
        scheme: LandmarkScheme,
    ) -> Result<ProjectedDrogue> {
        let inner_ellipse = self
            .inner_circle(geometry)
            .image_conic(camera)?
            .to_ellipse()?;
        let outer_ellipse = self
            .outer_circle(geometry)
            .image_conic(camera)?
            .to_ellipse()?;
        let observe = |points: Vec<Point2<f64>>| -> Result<Vec<Point2<f64>>> {
            match camera.distortion() {
                None => Ok(points),
                Some(d) => Ok(points
                    .into_iter()
                    .map(|p| camera.ideal_from_normalized(d.distort(camera.normalize_ideal(p))))
                    .collect()),
            }
        };
        let landmarks = DrogueLandmarks::new(
            observe(scheme.landmarks(&inner_ellipse, INNER_LANDMARKS))?,
            observe(scheme.landmarks(&outer_ellipse, OUTER_LANDMARKS))?,
        )?;
        let bbox = match camera.distortion() {
            None => BoundingBox::around_ellipse(&outer_ellipse),
            Some(_) => {
                let rim = observe(
                    (0..1440)
                        .map(|i| {
                            outer_ellipse
                                .point_at_parameter(i as f64 * std::f64::consts::TAU / 1440.0)
                        })
                        .collect(),
                )?;
                let (mut lo, mut hi) = (rim[0], rim[0]);
                for p in &rim {
                    lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
                    hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
                }
                BoundingBox::new(lo.x, lo.y, hi.x - lo.x, hi.y - lo.y)?
            }
        };
        Ok(ProjectedDrogue {
            inner_ellipse,
            outer_ellipse,
            landmarks,
            bbox,
        })
    }
}
