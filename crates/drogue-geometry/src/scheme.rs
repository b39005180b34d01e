//! Landmark schemes (DESIGN §3) and the paper's auto-labelling (section IV-A).
//!
//! Landmark k (1-based) of N lies where the ray from the ellipse centre, turned clockwise on
//! screen (from +u towards +v) by `(k − 1)·360°/N` from a reference direction, meets the
//! ellipse: 22.5° steps for the 16 inner landmarks, 11.25° for the 32 outer ones.

use std::f64::consts::TAU;
use std::fmt;
use std::str::FromStr;

use nalgebra::Point2;

use crate::conic::Ellipse;
use crate::error::{GeometryError, Result};
use crate::fit::{EllipseFit, fit_ellipse};

/// Number of landmarks on the inner (hub) contour.
pub const INNER_LANDMARKS: usize = 16;
/// Number of landmarks on the outer (canopy rim) contour.
pub const OUTER_LANDMARKS: usize = 32;
/// All landmarks of one drogue, inner first.
pub const TOTAL_LANDMARKS: usize = INNER_LANDMARKS + OUTER_LANDMARKS;

/// Which direction landmark 1 is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum LandmarkScheme {
    /// The paper's: from the end of the major axis with the larger u (vertical: larger v).
    /// Ill-posed for near-circular ellipses, where the major axis turns freely.
    #[default]
    MajorAxis,
    /// From the image's +u direction, whatever the ellipse's orientation.
    ImageAxis,
}

impl LandmarkScheme {
    /// The scheme's name as used in files and on the command line.
    ///
    /// ```
    /// use drogue_geometry::LandmarkScheme;
    /// assert_eq!(LandmarkScheme::ImageAxis.name(), "image-axis");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Self::MajorAxis => "major-axis",
            Self::ImageAxis => "image-axis",
        }
    }

    /// The absolute ray angle (from +u towards +v) of landmark 1 on `ellipse`.
    ///
    /// ```
    /// use drogue_geometry::{Ellipse, LandmarkScheme};
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::origin(), 3.0, 1.0, 0.5).unwrap();
    /// assert_eq!(LandmarkScheme::MajorAxis.reference_angle(&e), 0.5);
    /// assert_eq!(LandmarkScheme::ImageAxis.reference_angle(&e), 0.0);
    /// ```
    pub fn reference_angle(&self, ellipse: &Ellipse) -> f64 {
        match self {
            Self::MajorAxis => ellipse.angle(),
            Self::ImageAxis => 0.0,
        }
    }

    /// `count` evenly spaced landmarks on `ellipse`, landmark 1 first, turning clockwise on
    /// screen.
    ///
    /// ```
    /// use drogue_geometry::{Ellipse, LandmarkScheme};
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::new(100.0, 100.0), 30.0, 10.0, 0.0).unwrap();
    /// let l = LandmarkScheme::MajorAxis.landmarks(&e, 16);
    /// assert_eq!(l.len(), 16);
    /// assert!((l[0] - Point2::new(130.0, 100.0)).norm() < 1e-12); // end of the major axis
    /// assert!((l[4] - Point2::new(100.0, 110.0)).norm() < 1e-12); // 90° clockwise: below
    /// ```
    pub fn landmarks(&self, ellipse: &Ellipse, count: usize) -> Vec<Point2<f64>> {
        let start = self.reference_angle(ellipse);
        (0..count)
            .map(|k| ellipse.point_on_ray(start + TAU * k as f64 / count as f64))
            .collect()
    }
}

impl fmt::Display for LandmarkScheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LandmarkScheme {
    type Err = GeometryError;

    /// Parse `major-axis` or `image-axis`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "major-axis" => Ok(Self::MajorAxis),
            "image-axis" => Ok(Self::ImageAxis),
            other => Err(GeometryError::InconsistentParameters(format!(
                "unknown landmark scheme `{other}` (expected `major-axis` or `image-axis`)"
            ))),
        }
    }
}

/// The result of auto-labelling one contour.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoLabel {
    /// The ellipse fitted to the manual points.
    pub fit: EllipseFit,
    /// The generated landmarks, landmark 1 first.
    pub landmarks: Vec<Point2<f64>>,
}

/// Section IV-A's auto-labelling: fit an ellipse to a few manually clicked contour points
/// (least squares) and generate `count` evenly spaced landmarks from it in `scheme`.
///
/// ```
/// use drogue_geometry::{auto_label, LandmarkScheme, INNER_LANDMARKS};
/// use nalgebra::Point2;
/// // Six clicks on a circle of radius 20 around (50, 60).
/// let clicks: Vec<_> = [0.1f64, 1.0, 2.2, 3.0, 4.1, 5.3]
///     .iter()
///     .map(|t| Point2::new(50.0 + 20.0 * t.cos(), 60.0 + 20.0 * t.sin()))
///     .collect();
/// let label = auto_label(&clicks, LandmarkScheme::ImageAxis, INNER_LANDMARKS).unwrap();
/// assert_eq!(label.landmarks.len(), 16);
/// assert!((label.landmarks[0] - Point2::new(70.0, 60.0)).norm() < 1e-9);
/// ```
pub fn auto_label(
    points: &[Point2<f64>],
    scheme: LandmarkScheme,
    count: usize,
) -> Result<AutoLabel> {
    if count == 0 {
        return Err(GeometryError::InvalidParameter {
            name: "landmark count",
            value: 0.0,
            expected: "at least 1",
        });
    }
    let fit = fit_ellipse(points)?;
    let landmarks = scheme.landmarks(&fit.ellipse, count);
    Ok(AutoLabel { fit, landmarks })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};
    use proptest::prelude::*;

    #[test]
    fn landmark_one_is_the_major_axis_end_with_larger_u_or_v() {
        // Major axis tilted up to the right on screen (negative angle): landmark 1 at larger u.
        let e = Ellipse::new(Point2::new(0.0, 0.0), 10.0, 4.0, -0.6).unwrap();
        let l = LandmarkScheme::MajorAxis.landmarks(&e, 16);
        assert!(l[0].x > 0.0 && (l[0].coords.norm() - 10.0).abs() < 1e-12);
        // Vertical major axis: the end with the larger v (lower on screen).
        let v = Ellipse::new(Point2::new(0.0, 0.0), 4.0, 10.0, 0.0).unwrap();
        let l = LandmarkScheme::MajorAxis.landmarks(&v, 32);
        assert!((l[0] - Point2::new(0.0, 10.0)).norm() < 1e-12);
        // Clockwise on screen: from the bottom, the next landmark is to the left (smaller u).
        assert!(l[1].x < 0.0);
    }

    #[test]
    fn image_axis_scheme_ignores_the_ellipse_orientation() {
        let a = Ellipse::new(Point2::new(5.0, 5.0), 10.0, 9.99, 0.0).unwrap();
        let b = Ellipse::new(Point2::new(5.0, 5.0), 10.0, 9.99, 1.2).unwrap();
        let la = LandmarkScheme::ImageAxis.landmarks(&a, 16);
        let lb = LandmarkScheme::ImageAxis.landmarks(&b, 16);
        for (p, q) in la.iter().zip(&lb) {
            assert!((p - q).norm() < 0.02);
        }
        // The major-axis scheme, by contrast, turns every label with the axis.
        let ma = LandmarkScheme::MajorAxis.landmarks(&a, 16);
        let mb = LandmarkScheme::MajorAxis.landmarks(&b, 16);
        assert!((ma[0] - mb[0]).norm() > 5.0);
    }

    #[test]
    fn names_parse_back() {
        for s in [LandmarkScheme::MajorAxis, LandmarkScheme::ImageAxis] {
            assert_eq!(s.name().parse::<LandmarkScheme>().unwrap(), s);
        }
        assert!("major".parse::<LandmarkScheme>().is_err());
    }

    #[test]
    fn auto_label_refuses_too_few_clicks() {
        let clicks = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 1.0),
        ];
        assert!(matches!(
            auto_label(&clicks, LandmarkScheme::MajorAxis, 16),
            Err(GeometryError::TooFewPoints { .. })
        ));
    }

    proptest! {
        /// DESIGN §3: a mirrored image gets landmarks regenerated from the mirrored ellipse,
        /// which are again in clockwise order starting from the scheme's reference: never the
        /// mirrored labels in reversed order.
        #[test]
        fn mirrored_ellipses_give_clockwise_landmarks(
            x in 50.0..500.0f64, y in 50.0..500.0f64, a in 5.0..100.0f64,
            ratio in 0.2..0.95f64, angle in -3.0..3.0f64, width in 600.0..700.0f64
        ) {
            let e = Ellipse::new(Point2::new(x, y), a, a * ratio, angle).unwrap();
            let mirror = Matrix2::new(-1.0, 0.0, 0.0, 1.0);
            let m = e.affine_transformed(&mirror, &Vector2::new(width - 1.0, 0.0)).unwrap();
            for scheme in [LandmarkScheme::MajorAxis, LandmarkScheme::ImageAxis] {
                let l = scheme.landmarks(&m, 16);
                for pair in l.windows(2) {
                    // Clockwise on screen = positive cross product in (u, v).
                    let (p, q) = (pair[0] - m.centre(), pair[1] - m.centre());
                    prop_assert!(p.x * q.y - p.y * q.x > 0.0);
                }
                for p in &l {
                    prop_assert!(m.distance_to(*p) < 1e-9 * a);
                }
            }
        }
    }
}
