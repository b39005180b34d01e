//! Pinhole camera with optional OpenCV lens distortion (DESIGN §2).
//!
//! Pixel coordinates follow OpenCV: u right, v down, the centre of the top-left pixel at (0, 0).
//! The camera frame has X right, Y down and Z along the optical axis, in metres.
//! *Normalised* coordinates are the undistorted ray directions `(X/Z, Y/Z)`; the paper's
//! equation 15, `((u − u0)/α, (v − v0)/α, f)`, is the same ray scaled by the focal length `f`,
//! and every construction here is invariant to that scale, so `f = 1` is used throughout.

use nalgebra::{Matrix2, Matrix3, Point2, Vector2, Vector3};

use crate::error::{GeometryError, Result, require_finite, require_positive};

/// Focal lengths and principal point, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Intrinsics {
    /// Focal length along u, in pixels (`f/α` of equation 15).
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point u coordinate (`u0` of equation 15).
    pub cx: f64,
    /// Principal point v coordinate (`v0` of equation 15).
    pub cy: f64,
}

/// OpenCV's five-coefficient ("plumb bob") lens distortion, in OpenCV's order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Distortion {
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of r⁶.
    pub k3: f64,
}

impl Distortion {
    /// Build from OpenCV's coefficient order `[k1, k2, p1, p2]` or `[k1, k2, p1, p2, k3]`.
    ///
    /// ```
    /// use drogue_geometry::Distortion;
    /// let d = Distortion::from_coefficients(&[-0.1, 0.01, 0.0, 0.0]).unwrap();
    /// assert_eq!(d.k3, 0.0);
    /// assert!(Distortion::from_coefficients(&[0.1, 0.2]).is_err());
    /// ```
    pub fn from_coefficients(coefficients: &[f64]) -> Result<Self> {
        let c = match coefficients.len() {
            4 => [
                coefficients[0],
                coefficients[1],
                coefficients[2],
                coefficients[3],
                0.0,
            ],
            5 => [
                coefficients[0],
                coefficients[1],
                coefficients[2],
                coefficients[3],
                coefficients[4],
            ],
            n => {
                return Err(GeometryError::InconsistentParameters(format!(
                    "distortion needs 4 or 5 coefficients (k1, k2, p1, p2[, k3]), got {n}"
                )));
            }
        };
        for (name, value) in ["k1", "k2", "p1", "p2", "k3"].into_iter().zip(c) {
            require_finite(name, value)?;
        }
        Ok(Self {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c[4],
        })
    }

    /// The coefficients in OpenCV's order `[k1, k2, p1, p2, k3]`.
    ///
    /// ```
    /// use drogue_geometry::Distortion;
    /// let d = Distortion { k1: 0.1, ..Default::default() };
    /// assert_eq!(d.coefficients(), [0.1, 0.0, 0.0, 0.0, 0.0]);
    /// ```
    pub fn coefficients(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// True when every coefficient is zero.
    ///
    /// ```
    /// use drogue_geometry::Distortion;
    /// assert!(Distortion::default().is_zero());
    /// ```
    pub fn is_zero(&self) -> bool {
        self.coefficients().iter().all(|c| *c == 0.0)
    }

    /// Apply the distortion to an undistorted normalised point (OpenCV's model).
    ///
    /// ```
    /// use drogue_geometry::Distortion;
    /// use nalgebra::Point2;
    /// let d = Distortion { k1: 0.1, ..Default::default() };
    /// let p = d.distort(Point2::new(0.5, 0.0));
    /// assert!((p.x - 0.5 * (1.0 + 0.1 * 0.25)).abs() < 1e-15);
    /// ```
    pub fn distort(&self, point: Point2<f64>) -> Point2<f64> {
        let (x, y) = (point.x, point.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Point2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Jacobian of [`Distortion::distort`] at `point`.
    fn jacobian(&self, point: Point2<f64>) -> Matrix2<f64> {
        let (x, y) = (point.x, point.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let d_radial_d_r2 = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let (dr_dx, dr_dy) = (2.0 * x * d_radial_d_r2, 2.0 * y * d_radial_d_r2);
        Matrix2::new(
            radial + x * dr_dx + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            x * dr_dy + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            y * dr_dx + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            radial + y * dr_dy + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Invert the distortion: the undistorted normalised point whose distortion is `distorted`.
    ///
    /// Runs OpenCV's `undistortPoints` fixed-point iteration, then polishes with Newton steps
    /// so that the result is exact to rounding even where the fixed point converges slowly.
    /// Fails (rather than returning a wrong point) where the model cannot be inverted there,
    /// e.g. far outside the calibrated field of view of a strongly distorted lens.
    ///
    /// ```
    /// use drogue_geometry::Distortion;
    /// use nalgebra::Point2;
    /// let d = Distortion { k1: -0.2, k2: 0.05, p1: 1e-3, p2: -5e-4, k3: 0.0 };
    /// let ideal = Point2::new(0.3, -0.2);
    /// let back = d.undistort(d.distort(ideal)).unwrap();
    /// assert!((back - ideal).norm() < 1e-12);
    /// ```
    pub fn undistort(&self, distorted: Point2<f64>) -> Result<Point2<f64>> {
        if !(distorted.x.is_finite() && distorted.y.is_finite()) {
            return Err(GeometryError::NonFinitePoint {
                index: 0,
                x: distorted.x,
                y: distorted.y,
            });
        }
        if self.is_zero() {
            return Ok(distorted);
        }
        // OpenCV's iteration (cv::undistortPoints).
        let mut p = distorted;
        for _ in 0..20 {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let inv_radial = 1.0 / (1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3)));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let next = Point2::new(
                (distorted.x - dx) * inv_radial,
                (distorted.y - dy) * inv_radial,
            );
            if !(next.x.is_finite() && next.y.is_finite()) {
                break;
            }
            let step = (next - p).norm();
            p = next;
            if step < 1e-15 {
                break;
            }
        }
        // Newton polish on distort(p) = distorted.
        for _ in 0..4 {
            let residual: Vector2<f64> = self.distort(p) - distorted;
            if residual.norm() < 1e-16 {
                break;
            }
            let Some(inverse) = self.jacobian(p).try_inverse() else {
                break;
            };
            p -= inverse * residual;
        }
        let residual = (self.distort(p) - distorted).norm();
        if p.x.is_finite() && p.y.is_finite() && residual <= 1e-10 * (1.0 + distorted.coords.norm())
        {
            Ok(p)
        } else {
            Err(GeometryError::UndistortionFailed {
                x: distorted.x,
                y: distorted.y,
            })
        }
    }
}

/// A calibrated camera: intrinsics, optional distortion and optional image size.
///
/// Construct with [`Camera::new`], which validates every value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    intrinsics: Intrinsics,
    distortion: Option<Distortion>,
    image_size: Option<[u32; 2]>,
}

impl Camera {
    /// A camera from intrinsics and optional distortion; `fx`, `fy` must be > 0 and all finite.
    ///
    /// ```
    /// use drogue_geometry::{Camera, Intrinsics};
    /// let cam = Camera::new(Intrinsics { fx: 800.0, fy: 800.0, cx: 320.0, cy: 240.0 }, None).unwrap();
    /// assert_eq!(cam.intrinsics().fx, 800.0);
    /// let bad = Camera::new(Intrinsics { fx: 0.0, fy: 800.0, cx: 320.0, cy: 240.0 }, None);
    /// assert!(bad.is_err());
    /// ```
    pub fn new(intrinsics: Intrinsics, distortion: Option<Distortion>) -> Result<Self> {
        require_positive("fx", intrinsics.fx)?;
        require_positive("fy", intrinsics.fy)?;
        require_finite("cx", intrinsics.cx)?;
        require_finite("cy", intrinsics.cy)?;
        if let Some(d) = distortion {
            for (name, value) in ["k1", "k2", "p1", "p2", "k3"]
                .into_iter()
                .zip(d.coefficients())
            {
                require_finite(name, value)?;
            }
        }
        Ok(Self {
            intrinsics,
            distortion: distortion.filter(|d| !d.is_zero()),
            image_size: None,
        })
    }

    /// The same camera with a known image size in pixels (width, height).
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// let cam = Camera::platform_default();
    /// assert_eq!(cam.image_size(), Some([1280, 960]));
    /// assert!(cam.with_image_size(0, 10).is_err());
    /// ```
    pub fn with_image_size(mut self, width: u32, height: u32) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(GeometryError::InconsistentParameters(format!(
                "image size must be positive, got {width}×{height}"
            )));
        }
        self.image_size = Some([width, height]);
        Ok(self)
    }

    /// The paper's platform camera (DESIGN §2): f = 5 mm, 3.75 µm pixels, 1280×960, no
    /// distortion, so `fx = fy = 5 mm / 3.75 µm = 1333.33…` and `(cx, cy) = (639.5, 479.5)`.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// let k = Camera::platform_default().intrinsics();
    /// assert!((k.fx - 1333.333).abs() < 1e-3 && k.cx == 639.5 && k.cy == 479.5);
    /// ```
    pub fn platform_default() -> Self {
        Self {
            intrinsics: Intrinsics {
                fx: 5.0e-3 / 3.75e-6,
                fy: 5.0e-3 / 3.75e-6,
                cx: 639.5,
                cy: 479.5,
            },
            distortion: None,
            image_size: Some([1280, 960]),
        }
    }

    /// The intrinsics.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// assert_eq!(Camera::platform_default().intrinsics().cy, 479.5);
    /// ```
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The distortion, if any non-zero coefficient was given.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// assert!(Camera::platform_default().distortion().is_none());
    /// ```
    pub fn distortion(&self) -> Option<Distortion> {
        self.distortion
    }

    /// The image size (width, height) in pixels, when known.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// assert_eq!(Camera::platform_default().image_size(), Some([1280, 960]));
    /// ```
    pub fn image_size(&self) -> Option<[u32; 2]> {
        self.image_size
    }

    /// The calibration matrix K.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// let k = Camera::platform_default().k();
    /// assert_eq!(k[(0, 2)], 639.5);
    /// assert_eq!(k[(2, 2)], 1.0);
    /// ```
    pub fn k(&self) -> Matrix3<f64> {
        let i = self.intrinsics;
        Matrix3::new(i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0)
    }

    /// Ideal (undistorted) pixel → normalised coordinates: equation 15 divided by `f`.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// use nalgebra::Point2;
    /// let cam = Camera::platform_default();
    /// assert_eq!(cam.normalize_ideal(Point2::new(639.5, 479.5)), Point2::new(0.0, 0.0));
    /// ```
    pub fn normalize_ideal(&self, pixel: Point2<f64>) -> Point2<f64> {
        let i = self.intrinsics;
        Point2::new((pixel.x - i.cx) / i.fx, (pixel.y - i.cy) / i.fy)
    }

    /// Normalised coordinates → ideal (undistorted) pixel.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// use nalgebra::Point2;
    /// let cam = Camera::platform_default();
    /// let p = Point2::new(100.0, 200.0);
    /// assert!((cam.ideal_from_normalized(cam.normalize_ideal(p)) - p).norm() < 1e-12);
    /// ```
    pub fn ideal_from_normalized(&self, normalized: Point2<f64>) -> Point2<f64> {
        let i = self.intrinsics;
        Point2::new(i.fx * normalized.x + i.cx, i.fy * normalized.y + i.cy)
    }

    /// Observed pixel → undistorted normalised coordinates (OpenCV's `undistortPoints`).
    ///
    /// ```
    /// use drogue_geometry::{Camera, Distortion, Intrinsics};
    /// use nalgebra::{Point2, Vector3};
    /// let k = Intrinsics { fx: 900.0, fy: 910.0, cx: 640.0, cy: 480.0 };
    /// let d = Distortion { k1: -0.25, k2: 0.08, p1: 1e-3, p2: 2e-4, k3: -0.01 };
    /// let cam = Camera::new(k, Some(d)).unwrap();
    /// let x = Vector3::new(0.4, -0.3, 2.0);
    /// let n = cam.normalize(cam.project(&x).unwrap()).unwrap();
    /// assert!((n - Point2::new(0.2, -0.15)).norm() < 1e-12);
    /// ```
    pub fn normalize(&self, pixel: Point2<f64>) -> Result<Point2<f64>> {
        let distorted = self.normalize_ideal(pixel);
        match self.distortion {
            None => Ok(distorted),
            Some(d) => d.undistort(distorted),
        }
    }

    /// Observed pixel → ideal (undistorted) pixel of the same camera without distortion.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// use nalgebra::Point2;
    /// let cam = Camera::platform_default();
    /// let p = Point2::new(10.0, 20.0);
    /// assert_eq!(cam.undistort_pixel(p).unwrap(), p);
    /// ```
    pub fn undistort_pixel(&self, pixel: Point2<f64>) -> Result<Point2<f64>> {
        if self.distortion.is_none() {
            return Ok(pixel);
        }
        Ok(self.ideal_from_normalized(self.normalize(pixel)?))
    }

    /// Project a camera-frame point to an observed (distorted) pixel; `None` behind the camera.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// use nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let p = cam.project(&Vector3::new(0.0, 0.0, 5.0)).unwrap();
    /// assert_eq!((p.x, p.y), (639.5, 479.5));
    /// assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    /// ```
    pub fn project(&self, point: &Vector3<f64>) -> Option<Point2<f64>> {
        if !(point.z > 0.0) {
            return None;
        }
        let n = Point2::new(point.x / point.z, point.y / point.z);
        let d = match self.distortion {
            None => n,
            Some(d) => d.distort(n),
        };
        Some(self.ideal_from_normalized(d))
    }

    /// The unit viewing ray through an observed pixel.
    ///
    /// ```
    /// use drogue_geometry::Camera;
    /// use nalgebra::Point2;
    /// let ray = Camera::platform_default().ray(Point2::new(639.5, 479.5)).unwrap();
    /// assert_eq!(ray.z, 1.0);
    /// ```
    pub fn ray(&self, pixel: Point2<f64>) -> Result<Vector3<f64>> {
        let n = self.normalize(pixel)?;
        Ok(Vector3::new(n.x, n.y, 1.0).normalize())
    }
}

impl Default for Camera {
    /// The platform camera of DESIGN §2 (see [`Camera::platform_default`]).
    fn default() -> Self {
        Self::platform_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strong() -> Distortion {
        Distortion {
            k1: -0.28,
            k2: 0.07,
            p1: 8e-4,
            p2: -3e-4,
            k3: 0.0,
        }
    }

    #[test]
    fn undistortion_inverts_distortion_across_the_field() {
        let d = strong();
        for i in -10..=10 {
            for j in -8..=8 {
                let ideal = Point2::new(i as f64 * 0.05, j as f64 * 0.05);
                let back = d.undistort(d.distort(ideal)).unwrap();
                assert!((back - ideal).norm() < 1e-13, "{ideal:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = strong();
        let p = Point2::new(0.31, -0.22);
        let j = d.jacobian(p);
        let h = 1e-7;
        for col in 0..2 {
            let mut dp = Vector2::zeros();
            dp[col] = h;
            let fd = (d.distort(p + dp) - d.distort(p - dp)) / (2.0 * h);
            assert!((fd - j.column(col)).norm() < 1e-7, "column {col}");
        }
    }

    #[test]
    fn non_finite_and_invalid_values_are_rejected() {
        let k = Intrinsics {
            fx: 1.0,
            fy: f64::NAN,
            cx: 0.0,
            cy: 0.0,
        };
        assert!(matches!(
            Camera::new(k, None),
            Err(GeometryError::InvalidParameter { name: "fy", .. })
        ));
        let k = Intrinsics { fy: -1.0, ..k };
        assert!(Camera::new(k, None).is_err());
        let k = Intrinsics { fy: 1.0, ..k };
        let d = Distortion {
            k2: f64::INFINITY,
            ..Default::default()
        };
        assert!(matches!(
            Camera::new(k, Some(d)),
            Err(GeometryError::InvalidParameter { name: "k2", .. })
        ));
        assert!(
            d.undistort(Point2::new(f64::NAN, 0.0)).is_err(),
            "NaN input must not give a point"
        );
    }

    #[test]
    fn zero_distortion_is_dropped() {
        let cam = Camera::new(
            Intrinsics {
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
            },
            Some(Distortion::default()),
        )
        .unwrap();
        assert!(cam.distortion().is_none());
    }
}
