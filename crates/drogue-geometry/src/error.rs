//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong in the geometric half of the system.
///
/// Each variant says what was wrong and, where it helps, with which value, so that the
/// command-line front end can prefix the file, line and field and print it as it is.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryError {
    /// A parameter is outside its valid range (e.g. `fx <= 0`, a negative depth).
    #[error("invalid {name}: {value} ({expected})")]
    InvalidParameter {
        /// The parameter's name as users see it (`fx`, `inner_radius`, ...).
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What a valid value looks like.
        expected: &'static str,
    },
    /// Two parameters contradict each other (e.g. inner radius ≥ outer radius).
    #[error("inconsistent parameters: {0}")]
    InconsistentParameters(String),
    /// An input coordinate is NaN or infinite.
    #[error("point {index} is not finite ({x}, {y})")]
    NonFinitePoint {
        /// Index of the point in its input set.
        index: usize,
        /// Its first coordinate.
        x: f64,
        /// Its second coordinate.
        y: f64,
    },
    /// Fewer points than the operation needs.
    #[error("{needed} distinct points needed, got {got}")]
    TooFewPoints {
        /// How many distinct points the operation needs.
        needed: usize,
        /// How many distinct points there were.
        got: usize,
    },
    /// The points lie (numerically) on one line, so no conic is determined.
    #[error("points are collinear: no ellipse fits them")]
    CollinearPoints,
    /// The points determine no ellipse (a hyperbola, parabola, line pair, or nothing stable).
    #[error("no ellipse fits the points: {0}")]
    NotAnEllipse(String),
    /// A conic that should be a real ellipse is not.
    #[error("the conic is not a real ellipse: {0}")]
    DegenerateConic(String),
    /// An ellipse is too small in the image to give a pose.
    #[error("ellipse too small: semi-minor axis {semi_minor_px:.3} px < {min_px} px")]
    EllipseTooSmall {
        /// Its semi-minor axis in pixels.
        semi_minor_px: f64,
        /// The configured minimum.
        min_px: f64,
    },
    /// The viewing cone of an ellipse does not correspond to a circle in front of the camera.
    #[error("no circle pose: {0}")]
    NoCirclePose(String),
    /// A wrong number of landmarks.
    #[error("{set}: expected {expected} landmarks, got {got}")]
    WrongLandmarkCount {
        /// Which set (`inner` or `outer`).
        set: &'static str,
        /// How many were expected.
        expected: usize,
        /// How many there were.
        got: usize,
    },
    /// Both circles are unusable, so no position can be measured.
    #[error("neither circle is usable: inner: {inner}; outer: {outer}")]
    NoUsableCircle {
        /// Why the inner circle failed.
        inner: Box<GeometryError>,
        /// Why the outer circle failed.
        outer: Box<GeometryError>,
    },
    /// Lens distortion could not be inverted at a point (outside the model's valid range).
    #[error("lens distortion cannot be inverted at normalised point ({x:.6}, {y:.6})")]
    UndistortionFailed {
        /// Distorted normalised x.
        x: f64,
        /// Distorted normalised y.
        y: f64,
    },
    /// A computation produced a non-finite value (guarded so that no NaN reaches an output).
    #[error("numerical failure: {0} is not finite")]
    NonFiniteResult(&'static str),
    /// An iterative fit stopped at its iteration limit before its steps became negligible.
    #[error(
        "the fit did not converge in {iterations} iterations (last relative step {last_step:.3e})"
    )]
    NotConverged {
        /// How many iterations were run.
        iterations: usize,
        /// The size of the last step, relative to the parameters.
        last_step: f64,
    },
    /// A least-squares problem's normal matrix is (numerically) singular: the points do not
    /// determine every parameter, so no covariance can be given.
    #[error("singular normal matrix: {0}")]
    SingularNormalMatrix(String),
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, GeometryError>;

/// Check that `value` is finite and strictly positive.
pub(crate) fn require_positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(GeometryError::InvalidParameter {
            name,
            value,
            expected: "a finite number > 0",
        })
    }
}

/// Check that `value` is finite.
pub(crate) fn require_finite(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(GeometryError::InvalidParameter {
            name,
            value,
            expected: "a finite number",
        })
    }
}
