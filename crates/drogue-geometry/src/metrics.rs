//! Error measures (DESIGN §4): position errors of section VI-B and landmark errors of
//! equations 16–17, plus the scheme-free point-to-ellipse error.

use nalgebra::Vector3;

use crate::conic::Ellipse;
use crate::error::{GeometryError, Result, require_positive};
use crate::measure::DrogueLandmarks;
use crate::scheme::{INNER_LANDMARKS, OUTER_LANDMARKS, TOTAL_LANDMARKS};

/// Errors of one position estimate against its reference.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PositionError {
    /// `|Ô − O|` per axis (X, Y, Z), metres.
    pub absolute: Vector3<f64>,
    /// Absolute error per axis divided by the reference Z (section VI-B).
    pub relative: Vector3<f64>,
    /// Mean of the three relative errors.
    pub average_relative: f64,
    /// Euclidean distance `‖Ô − O‖`, metres.
    pub euclidean: f64,
}

impl PositionError {
    /// Compare an estimate with a reference position (reference Z must be > 0).
    ///
    /// ```
    /// use drogue_geometry::PositionError;
    /// use nalgebra::Vector3;
    /// let e = PositionError::new(&Vector3::new(0.1, 0.0, 10.2), &Vector3::new(0.0, 0.0, 10.0)).unwrap();
    /// assert!((e.relative.z - 0.02).abs() < 1e-12);
    /// assert!((e.average_relative - 0.01).abs() < 1e-12);
    /// ```
    pub fn new(estimate: &Vector3<f64>, reference: &Vector3<f64>) -> Result<Self> {
        require_positive("reference Z", reference.z)?;
        if estimate
            .iter()
            .chain(reference.iter())
            .any(|v| !v.is_finite())
        {
            return Err(GeometryError::NonFiniteResult("position for the error"));
        }
        let absolute = (estimate - reference).abs();
        let relative = absolute / reference.z;
        Ok(Self {
            absolute,
            relative,
            average_relative: relative.mean(),
            euclidean: (estimate - reference).norm(),
        })
    }
}

/// Angle between an estimated and a reference axis, radians (both need not be unit).
///
/// ```
/// use drogue_geometry::axis_angle;
/// use nalgebra::Vector3;
/// let a = axis_angle(&Vector3::new(0.0, 0.0, -1.0), &Vector3::new(1.0, 0.0, -1.0));
/// assert!((a.to_degrees() - 45.0).abs() < 1e-12);
/// ```
pub fn axis_angle(estimate: &Vector3<f64>, reference: &Vector3<f64>) -> f64 {
    estimate
        .cross(reference)
        .norm()
        .atan2(estimate.dot(reference))
}

/// Means of position errors over a set of measurements.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PositionErrorSummary {
    count: usize,
    absolute: Vector3<f64>,
    relative: Vector3<f64>,
    euclidean: f64,
    axis_count: usize,
    axis_angle: f64,
}

impl PositionErrorSummary {
    /// Add one measurement's error, and its axis angle error if known.
    ///
    /// ```
    /// use drogue_geometry::{PositionError, PositionErrorSummary};
    /// use nalgebra::Vector3;
    /// let mut s = PositionErrorSummary::default();
    /// let truth = Vector3::new(0.0, 0.0, 10.0);
    /// s.push(&PositionError::new(&Vector3::new(0.0, 0.0, 10.1), &truth).unwrap(), Some(0.01));
    /// s.push(&PositionError::new(&Vector3::new(0.0, 0.0, 9.7), &truth).unwrap(), None);
    /// assert_eq!(s.count(), 2);
    /// assert!((s.mean_relative().z - 0.02).abs() < 1e-12);
    /// assert_eq!(s.mean_axis_angle(), Some(0.01));
    /// ```
    pub fn push(&mut self, error: &PositionError, axis_angle: Option<f64>) {
        self.count += 1;
        self.absolute += error.absolute;
        self.relative += error.relative;
        self.euclidean += error.euclidean;
        if let Some(a) = axis_angle.filter(|a| a.is_finite()) {
            self.axis_count += 1;
            self.axis_angle += a;
        }
    }

    /// Number of measurements.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().count(), 0);
    /// ```
    pub fn count(&self) -> usize {
        self.count
    }

    fn mean(&self, v: Vector3<f64>) -> Vector3<f64> {
        if self.count == 0 {
            Vector3::zeros()
        } else {
            v / self.count as f64
        }
    }

    /// Mean absolute error per axis, metres.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().mean_absolute().x, 0.0);
    /// ```
    pub fn mean_absolute(&self) -> nalgebra::Vector3<f64> {
        self.mean(self.absolute)
    }

    /// Mean relative error per axis.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().mean_relative().z, 0.0);
    /// ```
    pub fn mean_relative(&self) -> nalgebra::Vector3<f64> {
        self.mean(self.relative)
    }

    /// The average relative error: the mean over measurements and the three axes (Table IV).
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().average_relative(), 0.0);
    /// ```
    pub fn average_relative(&self) -> f64 {
        self.mean_relative().mean()
    }

    /// Mean Euclidean error, metres.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().mean_euclidean(), 0.0);
    /// ```
    pub fn mean_euclidean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.euclidean / self.count as f64
        }
    }

    /// Mean axis angle error, radians, over the measurements that had one.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::PositionErrorSummary::default().mean_axis_angle(), None);
    /// ```
    pub fn mean_axis_angle(&self) -> Option<f64> {
        (self.axis_count > 0).then(|| self.axis_angle / self.axis_count as f64)
    }
}

/// Landmark errors over a set of images: equations 16–17 and the scheme-free error.
///
/// Per landmark i, `δi` is the mean over images of `‖predicted − labelled‖ / box width`;
/// `e` is the mean of the 48 `δi`. The scheme-free error is the mean distance of every
/// predicted point to the true ellipse of its contour, over the box width: it does not
/// depend on where along the contour the labels were placed.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkErrors {
    per_landmark: [f64; TOTAL_LANDMARKS],
    ellipse: f64,
    images: usize,
}

impl Default for LandmarkErrors {
    fn default() -> Self {
        Self {
            per_landmark: [0.0; TOTAL_LANDMARKS],
            ellipse: 0.0,
            images: 0,
        }
    }
}

impl LandmarkErrors {
    /// Add one image: predicted and labelled landmarks, the true hub and rim ellipses, and
    /// the width of the image's drogue box.
    ///
    /// ```
    /// use drogue_geometry::{Ellipse, LandmarkErrors, LandmarkScheme, DrogueLandmarks};
    /// use nalgebra::{Point2, Vector2};
    /// let hub = Ellipse::new(Point2::new(50.0, 50.0), 10.0, 9.0, 0.0).unwrap();
    /// let rim = Ellipse::new(Point2::new(50.0, 50.0), 25.0, 22.0, 0.0).unwrap();
    /// let s = LandmarkScheme::ImageAxis;
    /// let truth = DrogueLandmarks::new(s.landmarks(&hub, 16), s.landmarks(&rim, 32)).unwrap();
    /// let shifted = DrogueLandmarks::new(
    ///     truth.inner().iter().map(|p| p + Vector2::new(1.0, 0.0)).collect(),
    ///     truth.outer().iter().map(|p| p + Vector2::new(1.0, 0.0)).collect(),
    /// ).unwrap();
    /// let mut errors = LandmarkErrors::default();
    /// errors.add(&shifted, &truth, &hub, &rim, 50.0).unwrap();
    /// assert!((errors.mean() - 0.02).abs() < 1e-12); // 1 px over a 50 px box
    /// assert!(errors.ellipse_error() < 0.02);        // sliding along the curve is free
    /// ```
    pub fn add(
        &mut self,
        predicted: &DrogueLandmarks,
        labelled: &DrogueLandmarks,
        true_inner: &Ellipse,
        true_outer: &Ellipse,
        box_width: f64,
    ) -> Result<()> {
        require_positive("box width", box_width)?;
        let pairs = predicted
            .inner()
            .iter()
            .zip(labelled.inner())
            .chain(predicted.outer().iter().zip(labelled.outer()));
        let mut distances = [0.0; TOTAL_LANDMARKS];
        for (i, (p, l)) in pairs.enumerate() {
            distances[i] = (p - l).norm() / box_width;
        }
        let to_curve: f64 = predicted
            .inner()
            .iter()
            .map(|p| true_inner.distance_to(*p))
            .chain(predicted.outer().iter().map(|p| true_outer.distance_to(*p)))
            .sum::<f64>()
            / (TOTAL_LANDMARKS as f64 * box_width);
        if distances.iter().any(|d| !d.is_finite()) || !to_curve.is_finite() {
            return Err(GeometryError::NonFiniteResult("landmark error"));
        }
        for (sum, d) in self.per_landmark.iter_mut().zip(distances) {
            *sum += d;
        }
        self.ellipse += to_curve;
        self.images += 1;
        Ok(())
    }

    /// Number of images added.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::LandmarkErrors::default().images(), 0);
    /// ```
    pub fn images(&self) -> usize {
        self.images
    }

    /// `δi` of equation 17 for the 16 inner landmarks (fractions of the box width).
    ///
    /// ```
    /// assert_eq!(drogue_geometry::LandmarkErrors::default().inner().len(), 16);
    /// ```
    pub fn inner(&self) -> Vec<f64> {
        self.deltas()[..INNER_LANDMARKS].to_vec()
    }

    /// `δi` of equation 17 for the 32 outer landmarks (fractions of the box width).
    ///
    /// ```
    /// assert_eq!(drogue_geometry::LandmarkErrors::default().outer().len(), 32);
    /// ```
    pub fn outer(&self) -> Vec<f64> {
        self.deltas()[INNER_LANDMARKS..INNER_LANDMARKS + OUTER_LANDMARKS].to_vec()
    }

    fn deltas(&self) -> [f64; TOTAL_LANDMARKS] {
        let n = self.images.max(1) as f64;
        self.per_landmark.map(|s| s / n)
    }

    /// `e` of equation 16: the mean of the 48 `δi` (a fraction; ×100 for Table II's %).
    ///
    /// ```
    /// assert_eq!(drogue_geometry::LandmarkErrors::default().mean(), 0.0);
    /// ```
    pub fn mean(&self) -> f64 {
        self.deltas().iter().sum::<f64>() / TOTAL_LANDMARKS as f64
    }

    /// The scheme-free error: mean point-to-true-ellipse distance over the box width.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::LandmarkErrors::default().ellipse_error(), 0.0);
    /// ```
    pub fn ellipse_error(&self) -> f64 {
        self.ellipse / self.images.max(1) as f64
    }
}
