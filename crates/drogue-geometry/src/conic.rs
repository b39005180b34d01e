//! Conics and ellipses in the image plane.
//!
//! A conic is `A u² + B u v + C v² + D u + E v + F = 0`, stored as the symmetric matrix
//! `[[A, B/2, D/2], [B/2, C, E/2], [D/2, E/2, F]]` acting on homogeneous points `(u, v, 1)`.
//! An [`Ellipse`] is the same curve by centre, semi-axes and the angle of its major axis.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, Point2, Vector2, Vector3};

use crate::error::{GeometryError, Result};

/// A conic section as a symmetric 3×3 matrix on homogeneous image points.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Conic {
    matrix: Matrix3<f64>,
}

impl Conic {
    /// From the coefficients `[A, B, C, D, E, F]` of `A u² + B u v + C v² + D u + E v + F`.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// use nalgebra::Point2;
    /// // The unit circle.
    /// let c = Conic::from_coefficients([1.0, 0.0, 1.0, 0.0, 0.0, -1.0]);
    /// assert_eq!(c.evaluate(Point2::new(1.0, 0.0)), 0.0);
    /// ```
    pub fn from_coefficients(c: [f64; 6]) -> Self {
        let [a, b, cc, d, e, f] = c;
        Self {
            matrix: Matrix3::new(
                a,
                b / 2.0,
                d / 2.0,
                b / 2.0,
                cc,
                e / 2.0,
                d / 2.0,
                e / 2.0,
                f,
            ),
        }
    }

    /// From a 3×3 matrix, which is symmetrised; every entry must be finite.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// use nalgebra::Matrix3;
    /// let c = Conic::from_matrix(Matrix3::from_diagonal(&[1.0, 1.0, -4.0].into())).unwrap();
    /// assert_eq!(c.to_ellipse().unwrap().semi_major(), 2.0);
    /// assert!(Conic::from_matrix(Matrix3::from_element(f64::NAN)).is_err());
    /// ```
    pub fn from_matrix(matrix: Matrix3<f64>) -> Result<Self> {
        if matrix.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::DegenerateConic(
                "matrix has a non-finite entry".into(),
            ));
        }
        Ok(Self {
            matrix: (matrix + matrix.transpose()) * 0.5,
        })
    }

    /// The symmetric matrix.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// let c = Conic::from_coefficients([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    /// assert_eq!(c.matrix()[(0, 1)], 1.0);
    /// ```
    pub fn matrix(&self) -> Matrix3<f64> {
        self.matrix
    }

    /// The coefficients `[A, B, C, D, E, F]`.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// let c = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    /// assert_eq!(Conic::from_coefficients(c).coefficients(), c);
    /// ```
    pub fn coefficients(&self) -> [f64; 6] {
        let m = &self.matrix;
        [
            m[(0, 0)],
            2.0 * m[(0, 1)],
            m[(1, 1)],
            2.0 * m[(0, 2)],
            2.0 * m[(1, 2)],
            m[(2, 2)],
        ]
    }

    /// The algebraic value `(u, v, 1) C (u, v, 1)ᵀ` at a point (zero on the curve).
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// use nalgebra::Point2;
    /// let c = Conic::from_coefficients([1.0, 0.0, 1.0, 0.0, 0.0, -1.0]);
    /// assert_eq!(c.evaluate(Point2::new(0.0, 0.0)), -1.0);
    /// ```
    pub fn evaluate(&self, point: Point2<f64>) -> f64 {
        let p = Vector3::new(point.x, point.y, 1.0);
        p.dot(&(self.matrix * p))
    }

    /// First-order (Sampson) distance of a point to the curve, in the conic's units.
    ///
    /// Equal to the true distance to first order near the curve; used for RANSAC scoring.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// use nalgebra::Point2;
    /// let c = Conic::from_coefficients([1.0, 0.0, 1.0, 0.0, 0.0, -100.0]); // radius 10
    /// assert!((c.sampson_distance(Point2::new(10.1, 0.0)) - 0.1).abs() < 1e-3);
    /// ```
    #[inline]
    pub fn sampson_distance(&self, point: Point2<f64>) -> f64 {
        let p = Vector3::new(point.x, point.y, 1.0);
        let g = self.matrix * p;
        let value = p.dot(&g);
        let gradient = 2.0 * Vector2::new(g.x, g.y).norm();
        if gradient > 0.0 {
            value.abs() / gradient
        } else {
            f64::INFINITY
        }
    }

    /// Scaled to unit Frobenius norm with `A + C ≥ 0` (a canonical representative).
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// let c = Conic::from_coefficients([-2.0, 0.0, -2.0, 0.0, 0.0, 2.0]).normalized();
    /// assert!((c.matrix().norm() - 1.0).abs() < 1e-15);
    /// assert!(c.matrix()[(0, 0)] > 0.0);
    /// ```
    pub fn normalized(&self) -> Self {
        let norm = self.matrix.norm();
        if norm == 0.0 || !norm.is_finite() {
            return *self;
        }
        let sign = if self.matrix[(0, 0)] + self.matrix[(1, 1)] < 0.0 {
            -1.0
        } else {
            1.0
        };
        Self {
            matrix: self.matrix * (sign / norm),
        }
    }

    /// The conic in coordinates `x` where this conic's coordinates are `m·x`: `mᵀ C m`.
    ///
    /// With `m = K` this turns an image conic in pixels into the viewing cone in
    /// normalised camera coordinates (`Q = Kᵀ C K`, DESIGN §5).
    ///
    /// ```
    /// use drogue_geometry::{Camera, Conic};
    /// use nalgebra::Point2;
    /// let cam = Camera::platform_default();
    /// let pixel_circle = drogue_geometry::Ellipse::new(Point2::new(639.5, 479.5), 100.0, 100.0, 0.0)
    ///     .unwrap()
    ///     .conic();
    /// let cone = pixel_circle.pull_back(&cam.k());
    /// let r = 100.0 / cam.intrinsics().fx;
    /// assert!(cone.evaluate(Point2::new(r, 0.0)).abs() < 1e-12);
    /// ```
    pub fn pull_back(&self, m: &Matrix3<f64>) -> Self {
        let q = m.transpose() * self.matrix * m;
        Self {
            matrix: (q + q.transpose()) * 0.5,
        }
    }

    /// The image of the conic under the point map `p' = h·p` (a homography): `h⁻ᵀ C h⁻¹`.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::{Matrix3, Point2};
    /// let e = Ellipse::new(Point2::new(0.0, 0.0), 2.0, 1.0, 0.0).unwrap();
    /// let shift = Matrix3::new(1.0, 0.0, 5.0, 0.0, 1.0, -3.0, 0.0, 0.0, 1.0);
    /// let moved = e.conic().transformed(&shift).unwrap().to_ellipse().unwrap();
    /// assert!((moved.centre() - Point2::new(5.0, -3.0)).norm() < 1e-12);
    /// ```
    pub fn transformed(&self, h: &Matrix3<f64>) -> Result<Self> {
        let inverse = h.try_inverse().ok_or_else(|| {
            GeometryError::DegenerateConic("the transform is not invertible".into())
        })?;
        Conic::from_matrix(inverse.transpose() * self.matrix * inverse)
    }

    /// The ellipse this conic describes, or why it is not a real, non-degenerate ellipse.
    ///
    /// ```
    /// use drogue_geometry::Conic;
    /// // u²/4 + v² = 1
    /// let e = Conic::from_coefficients([0.25, 0.0, 1.0, 0.0, 0.0, -1.0]).to_ellipse().unwrap();
    /// assert!((e.semi_major() - 2.0).abs() < 1e-12 && (e.semi_minor() - 1.0).abs() < 1e-12);
    /// // A hyperbola is refused.
    /// assert!(Conic::from_coefficients([1.0, 0.0, -1.0, 0.0, 0.0, -1.0]).to_ellipse().is_err());
    /// ```
    pub fn to_ellipse(&self) -> Result<Ellipse> {
        let n = self.normalized();
        let m = n.matrix;
        let (a, b2, c) = (m[(0, 0)], m[(0, 1)], m[(1, 1)]);
        let (d2, e2, f) = (m[(0, 2)], m[(1, 2)], m[(2, 2)]);
        if [a, b2, c, d2, e2, f].iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::DegenerateConic(
                "non-finite coefficient".into(),
            ));
        }
        // Quadratic part must be positive definite (after normalising A + C ≥ 0).
        let det2 = a * c - b2 * b2;
        let scale2 = a * a + c * c + 2.0 * b2 * b2;
        if !(det2 > 1e-14 * scale2) {
            return Err(GeometryError::DegenerateConic(format!(
                "quadratic part is not definite (AC − B²/4 = {det2:.3e}): a hyperbola, parabola or line pair"
            )));
        }
        let centre = Point2::new((b2 * e2 - c * d2) / det2, (b2 * d2 - a * e2) / det2);
        // Value of the conic at the centre.
        let f_centre = f + d2 * centre.x + e2 * centre.y;
        if !(f_centre < 0.0) {
            return Err(GeometryError::DegenerateConic(format!(
                "no real points (value at the centre {f_centre:.3e} ≥ 0)"
            )));
        }
        let mean = 0.5 * (a + c);
        let half_gap = (0.25 * (a - c) * (a - c) + b2 * b2).sqrt();
        let (lambda_big, lambda_small) = (mean + half_gap, mean - half_gap);
        if !(lambda_small > 0.0) {
            return Err(GeometryError::DegenerateConic(
                "quadratic part is not definite".into(),
            ));
        }
        let semi_major = (-f_centre / lambda_small).sqrt();
        let semi_minor = (-f_centre / lambda_big).sqrt();
        // Eigenvector of the larger eigenvalue is along the minor axis.
        let minor_angle = 0.5 * (2.0 * b2).atan2(a - c);
        Ellipse::new(centre, semi_major, semi_minor, minor_angle + FRAC_PI_2)
    }
}

/// An ellipse by centre, semi-axes (major ≥ minor > 0) and the angle of its major axis.
///
/// The angle is measured from the image's +u axis towards +v (clockwise on screen, since v
/// points down) and kept in `(−π/2, π/2]`, so the major-axis direction `(cos θ, sin θ)`
/// points to the end with the larger u (on a vertical axis, the larger v) — the end that is
/// landmark 1 in the `major-axis` scheme (DESIGN §3).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Ellipse {
    centre: Point2<f64>,
    semi_major: f64,
    semi_minor: f64,
    angle: f64,
}

/// Wrap an axis angle (defined modulo π) into `(−π/2, π/2]`.
pub(crate) fn wrap_axis_angle(angle: f64) -> f64 {
    let mut a = angle.rem_euclid(PI); // [0, π)
    if a > FRAC_PI_2 {
        a -= PI;
    }
    a
}

impl Ellipse {
    /// An ellipse from centre, the two semi-axes (in either order) and the angle of the first.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// // Given as (minor, major): swapped, and the angle turned by 90°.
    /// let e = Ellipse::new(Point2::new(0.0, 0.0), 1.0, 3.0, 0.0).unwrap();
    /// assert_eq!(e.semi_major(), 3.0);
    /// assert!((e.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    /// assert!(Ellipse::new(Point2::new(0.0, 0.0), 0.0, 3.0, 0.0).is_err());
    /// ```
    pub fn new(
        centre: Point2<f64>,
        semi_axis_1: f64,
        semi_axis_2: f64,
        angle: f64,
    ) -> Result<Self> {
        for (name, v) in [
            ("centre u", centre.x),
            ("centre v", centre.y),
            ("angle", angle),
        ] {
            crate::error::require_finite(name, v)?;
        }
        crate::error::require_positive("semi-axis", semi_axis_1)?;
        crate::error::require_positive("semi-axis", semi_axis_2)?;
        let (semi_major, semi_minor, angle) = if semi_axis_1 >= semi_axis_2 {
            (semi_axis_1, semi_axis_2, angle)
        } else {
            (semi_axis_2, semi_axis_1, angle + FRAC_PI_2)
        };
        Ok(Self {
            centre,
            semi_major,
            semi_minor,
            angle: wrap_axis_angle(angle),
        })
    }

    /// The centre.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::new(1.0, 2.0), 3.0, 1.0, 0.0).unwrap();
    /// assert_eq!(e.centre(), Point2::new(1.0, 2.0));
    /// ```
    pub fn centre(&self) -> Point2<f64> {
        self.centre
    }

    /// The semi-major axis.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// assert_eq!(Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap().semi_major(), 3.0);
    /// ```
    pub fn semi_major(&self) -> f64 {
        self.semi_major
    }

    /// The semi-minor axis.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// assert_eq!(Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap().semi_minor(), 1.0);
    /// ```
    pub fn semi_minor(&self) -> f64 {
        self.semi_minor
    }

    /// The angle of the major axis from +u towards +v, in `(−π/2, π/2]` radians.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, std::f64::consts::PI).unwrap();
    /// assert!(e.angle().abs() < 1e-15);
    /// ```
    pub fn angle(&self) -> f64 {
        self.angle
    }

    /// The unit direction of the major axis towards landmark 1 of the `major-axis` scheme.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap();
    /// assert_eq!(e.major_direction().x, 1.0);
    /// ```
    pub fn major_direction(&self) -> Vector2<f64> {
        Vector2::new(self.angle.cos(), self.angle.sin())
    }

    /// The conic matrix of this ellipse.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::new(3.0, 4.0), 5.0, 2.0, 0.3).unwrap();
    /// let c = e.conic();
    /// assert!(c.evaluate(e.point_at_parameter(1.0)).abs() < 1e-9);
    /// ```
    pub fn conic(&self) -> Conic {
        let (s, c) = self.angle.sin_cos();
        let (a2, b2) = (self.semi_major.powi(2), self.semi_minor.powi(2));
        let qa = a2 * s * s + b2 * c * c;
        let qb = 2.0 * (b2 - a2) * s * c;
        let qc = a2 * c * c + b2 * s * s;
        let (x0, y0) = (self.centre.x, self.centre.y);
        let qd = -2.0 * qa * x0 - qb * y0;
        let qe = -qb * x0 - 2.0 * qc * y0;
        let qf = qa * x0 * x0 + qb * x0 * y0 + qc * y0 * y0 - a2 * b2;
        Conic::from_coefficients([qa, qb, qc, qd, qe, qf]).normalized()
    }

    /// The point at parametric angle `t`: `centre + R(θ)·(a cos t, b sin t)`.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap();
    /// assert!((e.point_at_parameter(0.0) - Point2::new(3.0, 0.0)).norm() < 1e-15);
    /// ```
    pub fn point_at_parameter(&self, t: f64) -> Point2<f64> {
        let (s, c) = self.angle.sin_cos();
        let (x, y) = (self.semi_major * t.cos(), self.semi_minor * t.sin());
        Point2::new(self.centre.x + c * x - s * y, self.centre.y + s * x + c * y)
    }

    /// Where the ray from the centre at angle `ray_angle` (from +u towards +v, i.e. clockwise
    /// on screen) meets the ellipse.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap();
    /// let p = e.point_on_ray(std::f64::consts::FRAC_PI_2); // straight down on screen
    /// assert!((p - Point2::new(0.0, 1.0)).norm() < 1e-15);
    /// ```
    pub fn point_on_ray(&self, ray_angle: f64) -> Point2<f64> {
        let relative = ray_angle - self.angle;
        let (a, b) = (self.semi_major, self.semi_minor);
        let r = a * b / ((b * relative.cos()).powi(2) + (a * relative.sin()).powi(2)).sqrt();
        let (s, c) = ray_angle.sin_cos();
        Point2::new(self.centre.x + r * c, self.centre.y + r * s)
    }

    /// Half-width and half-height of the tight axis-aligned box around the ellipse.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, std::f64::consts::FRAC_PI_2).unwrap();
    /// let [hw, hh] = e.half_extents();
    /// assert!((hw - 1.0).abs() < 1e-12 && (hh - 3.0).abs() < 1e-12);
    /// ```
    pub fn half_extents(&self) -> [f64; 2] {
        let (s, c) = self.angle.sin_cos();
        let (a2, b2) = (self.semi_major.powi(2), self.semi_minor.powi(2));
        [
            (a2 * c * c + b2 * s * s).sqrt(),
            (a2 * s * s + b2 * c * c).sqrt(),
        ]
    }

    /// The ellipse under an affine map `p ↦ A·p + t` of the image (rotation, mirror, scale,
    /// crop). Landmarks of a transformed image are regenerated from this, never mapped.
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::{Matrix2, Point2, Vector2};
    /// let e = Ellipse::new(Point2::new(10.0, 0.0), 3.0, 1.0, 0.2).unwrap();
    /// let mirror = Matrix2::new(-1.0, 0.0, 0.0, 1.0);
    /// let m = e.affine_transformed(&mirror, &Vector2::new(100.0, 0.0)).unwrap();
    /// assert!((m.centre() - Point2::new(90.0, 0.0)).norm() < 1e-12);
    /// assert!((m.angle() + 0.2).abs() < 1e-12);
    /// ```
    pub fn affine_transformed(
        &self,
        linear: &nalgebra::Matrix2<f64>,
        translation: &Vector2<f64>,
    ) -> Result<Ellipse> {
        let h = Matrix3::new(
            linear[(0, 0)],
            linear[(0, 1)],
            translation.x,
            linear[(1, 0)],
            linear[(1, 1)],
            translation.y,
            0.0,
            0.0,
            1.0,
        );
        self.conic().transformed(&h)?.to_ellipse()
    }

    /// Euclidean distance from a point to the ellipse curve (Eberly's robust bisection).
    ///
    /// ```
    /// use drogue_geometry::Ellipse;
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, 0.0).unwrap();
    /// assert!((e.distance_to(Point2::new(0.0, 2.5)) - 1.5).abs() < 1e-12);
    /// assert!((e.distance_to(Point2::new(0.0, 0.0)) - 1.0).abs() < 1e-12);
    /// ```
    pub fn distance_to(&self, point: Point2<f64>) -> f64 {
        let d = point - self.centre;
        let (s, c) = self.angle.sin_cos();
        let local = Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
        distance_point_ellipse(
            self.semi_major,
            self.semi_minor,
            local.x.abs(),
            local.y.abs(),
        )
    }
}

/// Eberly, "Distance from a point to an ellipse, an ellipsoid, or a hyperellipsoid" (2013),
/// for `e0 ≥ e1 > 0` and a point `(y0, y1)` in the first quadrant of the ellipse's frame.
fn distance_point_ellipse(e0: f64, e1: f64, y0: f64, y1: f64) -> f64 {
    if y1 > 0.0 {
        if y0 > 0.0 {
            let z0 = y0 / e0;
            let z1 = y1 / e1;
            let g = z0 * z0 + z1 * z1 - 1.0;
            if g != 0.0 {
                let r0 = (e0 / e1) * (e0 / e1);
                let sbar = ellipse_root(r0, z0, z1, g);
                let x0 = r0 * y0 / (sbar + r0);
                let x1 = y1 / (sbar + 1.0);
                ((x0 - y0).powi(2) + (x1 - y1).powi(2)).sqrt()
            } else {
                0.0
            }
        } else {
            (y1 - e1).abs()
        }
    } else {
        let numer0 = e0 * y0;
        let denom0 = e0 * e0 - e1 * e1;
        if numer0 < denom0 {
            let xde0 = numer0 / denom0;
            let x0 = e0 * xde0;
            let x1 = e1 * (1.0 - xde0 * xde0).max(0.0).sqrt();
            ((x0 - y0).powi(2) + x1 * x1).sqrt()
        } else {
            (y0 - e0).abs()
        }
    }
}

fn ellipse_root(r0: f64, z0: f64, z1: f64, g: f64) -> f64 {
    let n0 = r0 * z0;
    let mut s0 = z1 - 1.0;
    let mut s1 = if g < 0.0 { 0.0 } else { n0.hypot(z1) - 1.0 };
    let mut s = 0.0;
    for _ in 0..1100 {
        s = 0.5 * (s0 + s1);
        if s == s0 || s == s1 {
            break;
        }
        let ratio0 = n0 / (s + r0);
        let ratio1 = z1 / (s + 1.0);
        let g = ratio0 * ratio0 + ratio1 * ratio1 - 1.0;
        if g > 0.0 {
            s0 = s;
        } else if g < 0.0 {
            s1 = s;
        } else {
            break;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ellipse_strategy() -> impl Strategy<Value = Ellipse> {
        (
            -500.0..500.0f64,
            -500.0..500.0f64,
            0.5..300.0f64,
            0.05..1.0f64,
            -4.0..4.0f64,
        )
            .prop_map(|(x, y, a, ratio, angle)| {
                Ellipse::new(Point2::new(x, y), a, a * ratio, angle).unwrap()
            })
    }

    proptest! {
        #[test]
        fn conic_round_trip(e in ellipse_strategy()) {
            let back = e.conic().to_ellipse().unwrap();
            let scale = e.semi_major();
            // A conic in pixel coordinates holds a small ellipse far from the origin only to
            // about ε·(|centre| / b)² relative (the constant term cancels against the others).
            let condition = (1.0 + e.centre().coords.norm() / e.semi_minor()).powi(2);
            let tolerance = 1e-9 + 64.0 * f64::EPSILON * condition;
            prop_assert!((back.centre() - e.centre()).norm() < tolerance * scale);
            prop_assert!((back.semi_major() - e.semi_major()).abs() < tolerance * scale);
            prop_assert!((back.semi_minor() - e.semi_minor()).abs() < tolerance * scale);
            if e.semi_minor() < 0.99 * e.semi_major() {
                let d = wrap_axis_angle(back.angle() - e.angle());
                prop_assert!(d.abs() < 1e-7, "angle {} vs {}", back.angle(), e.angle());
            }
        }

        #[test]
        fn points_on_ray_lie_on_the_ellipse_in_the_ray_direction(e in ellipse_strategy(), phi in -7.0..7.0f64) {
            let p = e.point_on_ray(phi);
            prop_assert!(e.distance_to(p) < 1e-9 * e.semi_major());
            let d = p - e.centre();
            prop_assert!((d.y.atan2(d.x) - phi).sin().abs() < 1e-9);
            prop_assert!(d.dot(&Vector2::new(phi.cos(), phi.sin())) > 0.0);
        }

        #[test]
        fn distance_is_exact_along_normals(e in ellipse_strategy(), t in -7.0..7.0f64, offset in -0.9..5.0f64) {
            // Moving along the outward normal by `offset · b` (never past the evolute inside).
            let p = e.point_at_parameter(t);
            let (s, c) = e.angle().sin_cos();
            let local_normal = Vector2::new(e.semi_minor() * t.cos(), e.semi_major() * t.sin()).normalize();
            let normal = Vector2::new(c * local_normal.x - s * local_normal.y, s * local_normal.x + c * local_normal.y);
            let step = offset * e.semi_minor() * if offset < 0.0 { e.semi_minor() / e.semi_major() } else { 1.0 };
            let q = p + normal * step;
            prop_assert!((e.distance_to(q) - step.abs()).abs() < 1e-8 * e.semi_major());
        }
    }

    #[test]
    fn degenerate_conics_are_refused() {
        // Parabola v = u².
        assert!(
            Conic::from_coefficients([1.0, 0.0, 0.0, 0.0, -1.0, 0.0])
                .to_ellipse()
                .is_err()
        );
        // Imaginary ellipse u² + v² + 1 = 0.
        assert!(
            Conic::from_coefficients([1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
                .to_ellipse()
                .is_err()
        );
        // Line pair u·v = 0.
        assert!(
            Conic::from_coefficients([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
                .to_ellipse()
                .is_err()
        );
        // All zero.
        assert!(Conic::from_coefficients([0.0; 6]).to_ellipse().is_err());
    }

    #[test]
    fn axis_angle_wraps_into_half_open_interval() {
        assert_eq!(wrap_axis_angle(FRAC_PI_2), FRAC_PI_2);
        assert!((wrap_axis_angle(-FRAC_PI_2) - FRAC_PI_2).abs() < 1e-15);
        assert!((wrap_axis_angle(PI + 0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_axis_angle(-0.1) + 0.1).abs() < 1e-15);
    }

    #[test]
    fn half_extents_bound_sampled_points_tightly() {
        let e = Ellipse::new(Point2::new(5.0, -2.0), 7.0, 2.0, 0.7).unwrap();
        let [hw, hh] = e.half_extents();
        let (mut max_u, mut max_v) = (0.0f64, 0.0f64);
        for i in 0..20000 {
            let p = e.point_at_parameter(i as f64 * 2.0 * PI / 20000.0) - e.centre();
            max_u = max_u.max(p.x.abs());
            max_v = max_v.max(p.y.abs());
        }
        assert!(max_u <= hw + 1e-12 && hw - max_u < 1e-6);
        assert!(max_v <= hh + 1e-12 && hh - max_v < 1e-6);
    }
}
