//! The two simplified methods the paper compares against (section VI-B).
//!
//! Both assume the optical axis is perpendicular to the drogue, so that a circle of radius
//! r at depth Z images as a circle of radius `f·r/Z`. Neither source paper gives every
//! detail, so this is exactly what is computed here, on the same fitted ellipses the main
//! method uses (in normalised coordinates, so `fx ≠ fy` and distortion are handled alike):
//!
//! * **Martinez et al. \[3\]**: the rim ellipse's circumscribed axis-aligned rectangle, of
//!   half-sides `hw`, `hh`. Under the assumption it is a square of half-side `r2/Z`, so
//!   `Z_rim = 2·r2 / (hw + hh)`; X and Y back-project the rectangle's centre at that depth.
//!   The drogue position (the hub) lies `d` behind the rim along the assumed axis:
//!   `O = (X, Y, Z_rim + d)`.
//! * **Yin \[37\]**: the hub ellipse's size and centre. Under the assumption its radius is
//!   `r1/Z`; the fitted ellipse's equal-area radius `√(a·b)` is taken for it, so
//!   `Z = r1 / √(a·b)`, and X, Y back-project the ellipse centre.

use nalgebra::{Matrix2, Vector2, Vector3};

use crate::camera::Camera;
use crate::conic::Ellipse;
use crate::error::{GeometryError, Result};
use crate::measure::{DrogueGeometry, DrogueMeasurement};

/// An ideal-pixel ellipse in normalised camera coordinates.
fn normalised(camera: &Camera, ellipse: &Ellipse) -> Result<Ellipse> {
    let k = camera.intrinsics();
    ellipse.affine_transformed(
        &Matrix2::new(1.0 / k.fx, 0.0, 0.0, 1.0 / k.fy),
        &Vector2::new(-k.cx / k.fx, -k.cy / k.fy),
    )
}

fn finite(v: Vector3<f64>, what: &'static str) -> Result<Vector3<f64>> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(GeometryError::NonFiniteResult(what))
    }
}

/// Martinez et al.'s position from the rim ellipse (in ideal pixels); see the module docs.
///
/// ```
/// use drogue_geometry::{martinez, Camera, Circle3, DrogueGeometry};
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// // Facing the image plane, the assumption holds and the method is exact.
/// let rim = Circle3::new(Vector3::new(0.5, 0.2, 9.75), -Vector3::z(), g.outer_radius()).unwrap();
/// let e = rim.image_conic(&cam).unwrap().to_ellipse().unwrap();
/// let o = martinez(&cam, &g, &e).unwrap();
/// assert!((o - Vector3::new(0.5, 0.2, 10.0)).norm() < 1e-9);
/// ```
pub fn martinez(camera: &Camera, geometry: &DrogueGeometry, rim: &Ellipse) -> Result<Vector3<f64>> {
    let e = normalised(camera, rim)?;
    let [hw, hh] = e.half_extents();
    let z_rim = 2.0 * geometry.outer_radius() / (hw + hh);
    let c = e.centre();
    finite(
        Vector3::new(c.x * z_rim, c.y * z_rim, z_rim + geometry.depth()),
        "Martinez position",
    )
}

/// Yin's position from the hub ellipse (in ideal pixels); see the module docs.
///
/// ```
/// use drogue_geometry::{yin, Camera, Circle3, DrogueGeometry};
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let hub = Circle3::new(Vector3::new(0.0, 0.0, 7.0), -Vector3::z(), g.inner_radius()).unwrap();
/// let e = hub.image_conic(&cam).unwrap().to_ellipse().unwrap();
/// assert!((yin(&cam, &g, &e).unwrap() - hub.centre).norm() < 1e-9);
/// ```
pub fn yin(camera: &Camera, geometry: &DrogueGeometry, hub: &Ellipse) -> Result<Vector3<f64>> {
    let e = normalised(camera, hub)?;
    let z = geometry.inner_radius() / (e.semi_major() * e.semi_minor()).sqrt();
    let c = e.centre();
    finite(Vector3::new(c.x * z, c.y * z, z), "Yin position")
}

/// Both baselines on the ellipses a [`DrogueMeasurement`] fitted, where each circle was usable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Baselines {
    /// Martinez et al. from the rim ellipse.
    pub martinez: Option<Vector3<f64>>,
    /// Yin from the hub ellipse.
    pub yin: Option<Vector3<f64>>,
}

/// Run both baselines on a measurement's fitted ellipses (the same landmarks, the same fits).
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let pose = DroguePose::new(Vector3::new(0.0, 0.0, 8.0), -Vector3::z()).unwrap();
/// let img = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
/// let m = measure(&cam, &g, &MeasureConfig::default(), &img.landmarks, &img.bbox).unwrap();
/// let b = baselines(&cam, &g, &m);
/// assert!((b.yin.unwrap() - pose.position).norm() < 1e-9);
/// ```
pub fn baselines(
    camera: &Camera,
    geometry: &DrogueGeometry,
    measurement: &DrogueMeasurement,
) -> Baselines {
    Baselines {
        martinez: measurement
            .outer
            .as_ref()
            .ok()
            .and_then(|c| martinez(camera, geometry, &c.fit.ellipse).ok()),
        yin: measurement
            .inner
            .as_ref()
            .ok()
            .and_then(|c| yin(camera, geometry, &c.fit.ellipse).ok()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Circle3;

    #[test]
    fn baselines_degrade_with_tilt_while_their_assumption_holds_head_on() {
        let cam = Camera::platform_default();
        let g = DrogueGeometry::default();
        let hub = Vector3::new(0.0, 0.0, 6.0);
        let error_at = |tilt_deg: f64| {
            let t = tilt_deg.to_radians();
            let axis = Vector3::new(t.sin(), 0.0, -t.cos());
            let inner = Circle3::new(hub, axis, g.inner_radius()).unwrap();
            let outer = Circle3::new(hub + axis * g.depth(), axis, g.outer_radius()).unwrap();
            let ei = inner.image_conic(&cam).unwrap().to_ellipse().unwrap();
            let eo = outer.image_conic(&cam).unwrap().to_ellipse().unwrap();
            (
                (martinez(&cam, &g, &eo).unwrap() - hub).norm(),
                (yin(&cam, &g, &ei).unwrap() - hub).norm(),
            )
        };
        let (m0, y0) = error_at(0.0);
        assert!(m0 < 1e-9 && y0 < 1e-9, "{m0} {y0}");
        let (m30, y30) = error_at(30.0);
        assert!(m30 > 0.05 && y30 > 0.05, "{m30} {y30}");
    }
}
