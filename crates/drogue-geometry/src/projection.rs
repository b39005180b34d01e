//! 3-D circles and their exact images: the forward model used for ground truth and tests.

use nalgebra::{Matrix3, Point2, Vector3};

use crate::camera::Camera;
use crate::conic::Conic;
use crate::error::{GeometryError, Result, require_positive};

/// Two unit vectors completing the unit vector `n` to a right-handed orthonormal basis
/// `(e1, e2, n)`.
///
/// ```
/// use drogue_geometry::orthonormal_basis;
/// use nalgebra::Vector3;
/// let n = Vector3::new(0.3, -0.4, 0.866).normalize();
/// let (e1, e2) = orthonormal_basis(&n);
/// assert!(e1.dot(&n).abs() < 1e-15 && e2.dot(&n).abs() < 1e-15 && e1.dot(&e2).abs() < 1e-15);
/// assert!((e1.cross(&e2) - n).norm() < 1e-15);
/// ```
pub fn orthonormal_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    // Cross with the axis least aligned with n, for a well-conditioned e1.
    let helper = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
        Vector3::x()
    } else if n.y.abs() <= n.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let e1 = helper.cross(n).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// The unit vector at angle `polar` (radians) from the unit vector `axis`, turned by
/// `azimuth` about it from the first vector of [`orthonormal_basis`]`(axis)`.
///
/// ```
/// use drogue_geometry::tilted;
/// use nalgebra::Vector3;
/// let v = tilted(&-Vector3::z(), 30f64.to_radians(), 1.0);
/// assert!((v.dot(&-Vector3::z()) - 30f64.to_radians().cos()).abs() < 1e-15);
/// ```
pub fn tilted(axis: &Vector3<f64>, polar: f64, azimuth: f64) -> Vector3<f64> {
    let (e1, e2) = orthonormal_basis(axis);
    (axis * polar.cos() + (e1 * azimuth.cos() + e2 * azimuth.sin()) * polar.sin()).normalize()
}

/// A circle in the camera frame: centre, unit normal and radius (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Circle3 {
    /// Centre in the camera frame.
    pub centre: Vector3<f64>,
    /// Unit normal of the circle's plane.
    pub normal: Vector3<f64>,
    /// Radius.
    pub radius: f64,
}

impl Circle3 {
    /// A circle; the normal is normalised, and must be non-zero, the radius positive.
    ///
    /// ```
    /// use drogue_geometry::Circle3;
    /// use nalgebra::Vector3;
    /// let c = Circle3::new(Vector3::new(0.0, 0.0, 5.0), Vector3::new(0.0, 0.0, -2.0), 0.3).unwrap();
    /// assert_eq!(c.normal, Vector3::new(0.0, 0.0, -1.0));
    /// assert!(Circle3::new(Vector3::zeros(), Vector3::zeros(), 1.0).is_err());
    /// ```
    pub fn new(centre: Vector3<f64>, normal: Vector3<f64>, radius: f64) -> Result<Self> {
        require_positive("radius", radius)?;
        let len = normal.norm();
        if !(len.is_finite() && len > 0.0) || centre.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::InconsistentParameters(
                "a circle needs a finite centre and a non-zero finite normal".into(),
            ));
        }
        Ok(Self {
            centre,
            normal: normal / len,
            radius,
        })
    }

    /// Two unit vectors spanning the circle's plane, `(e1, e2, normal)` right-handed.
    ///
    /// ```
    /// use drogue_geometry::Circle3;
    /// use nalgebra::Vector3;
    /// let c = Circle3::new(Vector3::new(0.0, 0.0, 5.0), Vector3::new(0.3, 0.1, -1.0), 0.3).unwrap();
    /// let (e1, e2) = c.plane_basis();
    /// assert!(e1.dot(&c.normal).abs() < 1e-15 && e1.cross(&e2).dot(&c.normal) > 0.999);
    /// ```
    pub fn plane_basis(&self) -> (Vector3<f64>, Vector3<f64>) {
        orthonormal_basis(&self.normal)
    }

    /// The point at angle `t` of the circle, `centre + r(cos t·e1 + sin t·e2)`.
    ///
    /// ```
    /// use drogue_geometry::Circle3;
    /// use nalgebra::Vector3;
    /// let c = Circle3::new(Vector3::new(1.0, 2.0, 5.0), Vector3::new(0.0, 0.0, -1.0), 0.5).unwrap();
    /// assert!(((c.point_at(0.7) - c.centre).norm() - 0.5).abs() < 1e-15);
    /// ```
    pub fn point_at(&self, t: f64) -> Vector3<f64> {
        let (e1, e2) = self.plane_basis();
        self.centre + self.radius * (t.cos() * e1 + t.sin() * e2)
    }

    /// The exact image of the circle in *ideal* (undistorted) pixels, as a conic.
    ///
    /// With `H = [r·e1, r·e2, c]` the circle is `H·(cos t, sin t, 1)`, so its image under K
    /// is `C = (K H)⁻ᵀ diag(1, 1, −1) (K H)⁻¹`. Lens distortion, if the camera has any, is
    /// not applied: a distorted circle is no conic. Fails if the circle's plane passes
    /// through the camera centre.
    ///
    /// ```
    /// use drogue_geometry::{Camera, Circle3};
    /// use nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let c = Circle3::new(Vector3::new(0.2, -0.1, 4.0), Vector3::new(0.2, 0.1, -1.0), 0.3).unwrap();
    /// let conic = c.image_conic(&cam).unwrap();
    /// let p = cam.project(&c.point_at(1.0)).unwrap();
    /// assert!(conic.sampson_distance(p) < 1e-9);
    /// ```
    pub fn image_conic(&self, camera: &Camera) -> Result<Conic> {
        let (e1, e2) = self.plane_basis();
        let h = Matrix3::from_columns(&[self.radius * e1, self.radius * e2, self.centre]);
        let kh = camera.k() * h;
        let inverse = kh.try_inverse().ok_or_else(|| {
            GeometryError::DegenerateConic("the circle's plane passes through the camera".into())
        })?;
        let unit = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        Ok(Conic::from_matrix(inverse.transpose() * unit * inverse)?.normalized())
    }

    /// Observed pixels of `count` points evenly spaced on the circle from angle `phase`,
    /// through the camera's distortion. `None` where a point is behind the camera.
    ///
    /// ```
    /// use drogue_geometry::{Camera, Circle3};
    /// use nalgebra::Vector3;
    /// let c = Circle3::new(Vector3::new(0.0, 0.0, 4.0), Vector3::new(0.0, 0.0, -1.0), 0.3).unwrap();
    /// let pts = c.project_points(&Camera::platform_default(), 16, 0.0).unwrap();
    /// assert_eq!(pts.len(), 16);
    /// ```
    pub fn project_points(
        &self,
        camera: &Camera,
        count: usize,
        phase: f64,
    ) -> Option<Vec<Point2<f64>>> {
        (0..count)
            .map(|i| {
                let t = phase + std::f64::consts::TAU * i as f64 / count as f64;
                camera.project(&self.point_at(t))
            })
            .collect()
    }
}
