//! The joint pose fit: both circles' points fitted together to one drogue pose, with a
//! calibrated covariance (DESIGN §7, `"method": "joint-fit"`).
//!
//! Equation 11 fuses two poses that were each computed from one circle alone. The joint fit
//! instead finds the one pose that best explains *all* the points at once: the hub circle
//! (radius r1, centred at the position O, unit axis n) and the rim circle (radius r2,
//! centred at `O + d·n`, the convention of [`DroguePose::outer_circle`] and of equation 9,
//! `1O' = 2O − d·2n`), with the radii and the depth known.
//!
//! **Parameters.** Five: the hub centre (3, metres) and the axis (2: a step `δ` in the plane
//! tangent to the unit sphere at the current axis, `n ← (n + t1·δ1 + t2·δ2)/|…|`, the basis
//! `(t1, t2)` re-based on the new axis after every step), so the axis never leaves the sphere
//! and no parameterisation has a singularity.
//!
//! **Residual.** Per point, the signed Sampson distance `f / |∇f|` to the exact image conic
//! of its circle, in *ideal* (undistorted) pixels. The observed pixels are undistorted with
//! the camera first: a circle's image under a distorted lens is no conic, while in ideal
//! pixels it is exactly one, and the distances differ from observed-pixel distances only by
//! the local scale of the distortion (≈ `1 + k1·r²`, a few per cent at the image corners).
//! The conic of the circle (c, n, r) is built without K⁻¹ or a plane basis: a ray `x`
//! (normalised coordinates, `x_z = 1`) meets the circle's plane at `(n·c/n·x)·x`, which lies
//! on the circle when `f(x) = |(n·c)·x − (n·x)·c|² − r²·(n·x)² = 0`, a quadratic form that is
//! polynomial in c and n, so its Jacobian is exact and cheap (checked against central
//! differences in the tests). The Sampson distance is the orthogonal distance to first order,
//! is exactly zero on the curve (so exact points give the exact pose), and for a circle its
//! second-order bias from isotropic noise cancels (radial and tangential terms).
//!
//! **Solver.** Levenberg–Marquardt with Marquardt's diagonal scaling (metres and radians need
//! no hand-set scale), written here in a few dozen lines on nalgebra rather than taken from
//! the `levenberg-marquardt` crate: the problem has five parameters, the normal equations are
//! a 5×5 Cholesky solve, and that crate's releases are built on older nalgebra versions
//! (0.14 goes with nalgebra 0.33), which would bring a second nalgebra into the build beside
//! the workspace's 0.35. The residuals and the Jacobian are plain `f64` arithmetic
//! accumulated straight into the 5×5 normal equations (about a hundred flops, one root and
//! one division per point). A fit stops when a step is below [`JointFitConfig::tolerance`]
//! or when the Gauss–Newton model predicts a relative decrease of the cost below it.
//!
//! **Robust loss.** Huber's loss ([`RobustLoss`]), by default with the threshold `k·σ̂`,
//! `k = 1.345` (95 % efficiency at Gaussian noise), `σ̂ = 1.4826·median|r|` and never below
//! [`JointFitConfig::min_sigma_px`]. The threshold follows the residuals (so that a bad
//! start, with large residuals, begins as plain least squares) until an iteration changes it
//! by less than 2 %, and is then held, so that the fit converges on one fixed problem. Each
//! step is a reweighted Gauss–Newton step: the gradient `Σψ(rᵢ)·Jᵢ` with `ψ(r) = w·r`, `w`
//! the IRLS weight (1 within the threshold, `threshold/|r|` beyond), and the curvature
//! `Σψ'(rᵢ)·JᵢJᵢᵀ` (1 within, 0 beyond), Huber's own Newton step, which finishes once the
//! set of points within the threshold stops changing, where the IRLS curvature `Σw·JᵢJᵢᵀ`
//! only converges linearly (6 against 10 iterations on the benchmark frame). A step is
//! accepted when it lowers the Huber cost at the same threshold.
//!
//! **Noise and covariance.** The per-point noise is estimated from the final residuals, not
//! assumed. The covariance of an M-estimator is not `σ̂²(JᵀWJ)⁻¹` with `σ̂² = Σwr²/(N−5)`: at
//! Gaussian noise and `k = 1.345` that understates the variance by ≈ 19 % (`E[w r²] = 0.82σ²`,
//! `E[w] = 0.96`, while the estimator's variance is `E[ψ²]/E[ψ']² = 1.053σ²` times
//! `(JᵀJ)⁻¹`). The fit uses Huber's own estimate (Huber, *Robust Statistics*, 1981, §7.6):
//! `Cov = K²·[Σψ(rᵢ)²/(N − 5)]/m²·(JᵀJ)⁻¹`, `m` the fraction of points within the threshold
//! (`ψ' = 1`), `K = 1 + (5/N)(1 − m)/m`. [`JointFit::sigma_px`] is the `σ̂` of
//! `Cov = σ̂²(JᵀJ)⁻¹` (the Gauss–Newton covariance at the solution): at Gaussian noise it
//! estimates σ (≈ 2.6 % above it, the efficiency the robust loss gives up), outliers do not
//! inflate it, and with [`RobustLoss::Squared`] it is the classic `Σr²/(N − 5)`. The test
//! `covariance_matches_monte_carlo` checks it against 1000 noisy repeats.
//!
//! **Branches.** One circle's conic has two exact pose solutions (Chen–Huang's two-fold
//! ambiguity). Jointly the wrong pair of candidates is no solution, but it usually lies in
//! the basin of a distinct, worse local minimum (with exact points its hub residuals are
//! 5–30 px), so a start there does not reach the truth. [`joint_starts`] gives the coaxial
//! pair of equation 11's choice and the other pair; [`fit_joint`] fits from every start,
//! keeps the lowest cost and reports how much worse the best *distinct* other minimum is
//! ([`JointFit::branch_margin`]). Costs within the noise of each other (σ̂², one unit of
//! ½χ²) are a tie, which the earlier start wins: with one circle the two branches always
//! tie, and the caller's order (equation 11's single-circle prior first) decides. A later start is abandoned once it is nearly stationary
//! (the Gauss–Newton model gives less than 0.1 % of its cost to gain) at a cost more than
//! 1 % above the best's: its cost, and so the margin, is then known to about 0.1 %, and the
//! wrong branch, which converges only linearly (a large-residual minimum), costs a few
//! iterations instead of twenty.
//!
//! **Degenerate input** never panics and never returns NaN: a circle with fewer than
//! [`JointFitConfig::min_points_per_circle`] points, or with all its points on one line (or
//! on one spot), is left out and the fit uses the other circle alone ([`JointFitMode`]; five
//! parameters from one conic, a larger covariance and an unresolved two-fold ambiguity);
//! neither circle usable, no converged start, or a singular normal matrix is an error, and
//! the caller falls back to equation 11.

use std::fmt;

use nalgebra::{Matrix3, Matrix5, Point2, SymmetricEigen, Vector3, Vector5};

use crate::camera::Camera;
use crate::error::{GeometryError, Result};
use crate::measure::{CircleMeasurement, DrogueGeometry, DrogueMeasurement};
use crate::pose::CirclePose;
use crate::projection::orthonormal_basis;
use crate::truth::DroguePose;

/// The largest value [`JointFit::branch_margin`] takes: the other branch's cost over a best
/// cost that is zero to rounding (exact points).
pub const BRANCH_MARGIN_CAP: f64 = 1e12;

/// Number of fitted parameters: hub centre (3) + axis on the sphere (2).
const PARAMETERS: usize = 5;

/// Consistency factor of the median absolute deviation at Gaussian noise.
const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// An axis covariance with a larger trace (rad²) says the points do not determine the axis:
/// one circle seen head-on, whose image changes only to second order with its tilt. No
/// linearised covariance of a unit vector means anything there.
const MAX_AXIS_VARIANCE: f64 = 1.0;

/// Two poses closer than this (relative position, axis angle in radians) are one minimum.
const SAME_POSE: f64 = 1e-6;

/// How the residuals are weighted.
///
/// In JSON: `"squared"`, `{"huber": {"k": 1.345}}` or `{"huber_fixed": {"threshold_px": 1.0}}`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(rename_all = "snake_case", deny_unknown_fields)
)]
pub enum RobustLoss {
    /// Plain least squares: every point counts fully, however far it is.
    Squared,
    /// Huber's loss with the threshold `k·σ̂`, `σ̂ = 1.4826·median|r|` of the current
    /// residuals (at least [`JointFitConfig::min_sigma_px`]), re-estimated every iteration
    /// until an iteration changes it by less than 2 %, then held.
    Huber {
        /// Threshold in units of the noise estimate; 1.345 gives 95 % efficiency at Gaussian
        /// noise.
        k: f64,
    },
    /// Huber's loss with a fixed threshold.
    HuberFixed {
        /// The threshold, ideal pixels.
        threshold_px: f64,
    },
}

impl Default for RobustLoss {
    /// `Huber { k: 1.345 }`.
    fn default() -> Self {
        Self::Huber { k: 1.345 }
    }
}

/// Settings of [`fit_joint`]. Every field has a documented default.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct JointFitConfig {
    /// Most Levenberg–Marquardt iterations per start. Default 30 (from the closed-form starts
    /// a fit needs 3–8).
    pub max_iterations: usize,
    /// Convergence: the fit stops when a step moves the hub centre by less than this
    /// fraction of its range and the axis by less than this many radians, or when the
    /// Gauss–Newton model predicts a decrease of the cost by less than this fraction of it.
    /// Default 1e-10.
    pub tolerance: f64,
    /// The robust loss. Default Huber with `k = 1.345`.
    pub loss: RobustLoss,
    /// Floor of the noise estimate, pixels: of the adaptive Huber scale and of the reported
    /// [`JointFit::sigma_px`], so that exact points give a small positive definite covariance
    /// instead of a zero one. Default 0.01 px, far below any landmark's accuracy.
    pub min_sigma_px: f64,
    /// A circle with fewer points is left out (the fit uses the other circle alone).
    /// Default 5 (a conic's five degrees of freedom); at least 3.
    pub min_points_per_circle: usize,
    /// Smallest reciprocal condition number of the (Jacobi-scaled) normal matrix `JᵀJ`
    /// below which the points are taken not to determine the pose: an error, not a huge
    /// covariance. Default 1e-12.
    pub min_reciprocal_condition: f64,
    /// Return a fit that reached `max_iterations` without converging (with
    /// `converged: false`) instead of [`GeometryError::NotConverged`]. Default false.
    pub accept_unconverged: bool,
}

impl Default for JointFitConfig {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            tolerance: 1e-10,
            loss: RobustLoss::default(),
            min_sigma_px: 0.01,
            min_points_per_circle: 5,
            min_reciprocal_condition: 1e-12,
            accept_unconverged: false,
        }
    }
}

impl JointFitConfig {
    /// Check every value; the error names the field.
    ///
    /// ```
    /// use drogue_geometry::{GeometryError, JointFitConfig, RobustLoss};
    /// assert!(JointFitConfig::default().validate().is_ok());
    /// let bad = JointFitConfig { tolerance: 0.0, ..Default::default() };
    /// assert!(matches!(bad.validate(), Err(GeometryError::InvalidParameter { name: "tolerance", .. })));
    /// let bad = JointFitConfig { loss: RobustLoss::Huber { k: -1.0 }, ..Default::default() };
    /// assert!(matches!(bad.validate(), Err(GeometryError::InvalidParameter { name: "loss.huber.k", .. })));
    /// ```
    pub fn validate(&self) -> Result<()> {
        let invalid = |name: &'static str, value: f64, expected: &'static str| {
            Err(GeometryError::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if self.max_iterations == 0 {
            return invalid("max_iterations", 0.0, "an integer ≥ 1");
        }
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return invalid("tolerance", self.tolerance, "a number in (0, 1)");
        }
        match self.loss {
            RobustLoss::Squared => {}
            RobustLoss::Huber { k } => {
                if !(k.is_finite() && k > 0.0) {
                    return invalid("loss.huber.k", k, "a finite number > 0");
                }
            }
            RobustLoss::HuberFixed { threshold_px } => {
                if !(threshold_px.is_finite() && threshold_px > 0.0) {
                    return invalid(
                        "loss.huber_fixed.threshold_px",
                        threshold_px,
                        "a finite number > 0 (pixels)",
                    );
                }
            }
        }
        if !(self.min_sigma_px.is_finite() && self.min_sigma_px > 0.0) {
            return invalid(
                "min_sigma_px",
                self.min_sigma_px,
                "a finite number > 0 (pixels)",
            );
        }
        if self.min_points_per_circle < 3 {
            return invalid(
                "min_points_per_circle",
                self.min_points_per_circle as f64,
                "an integer ≥ 3",
            );
        }
        if !(self.min_reciprocal_condition > 0.0 && self.min_reciprocal_condition < 1.0) {
            return invalid(
                "min_reciprocal_condition",
                self.min_reciprocal_condition,
                "a number in (0, 1)",
            );
        }
        Ok(())
    }
}

/// Which circles the fit used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum JointFitMode {
    /// Hub and rim together: the coaxial constraint holds by construction.
    Both,
    /// The rim was unusable (too few points, or degenerate): the hub's conic alone. Its axis
    /// sign is not observable and is set to face the camera.
    HubOnly,
    /// The hub was unusable: the rim's conic alone, the position `d` behind the rim's centre.
    RimOnly,
}

impl JointFitMode {
    /// The name used in outputs.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::JointFitMode::RimOnly.name(), "rim-only");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Self::Both => "both",
            Self::HubOnly => "hub-only",
            Self::RimOnly => "rim-only",
        }
    }
}

impl fmt::Display for JointFitMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How well one circle's points fit the final pose.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CircleFitStats {
    /// Points of this circle in the fit.
    pub points: usize,
    /// Points within the final Huber threshold (all of them with [`RobustLoss::Squared`]).
    pub inliers: usize,
    /// Root-mean-square Sampson distance of all the circle's points, ideal pixels.
    pub rms_px: f64,
}

/// The result of [`fit_joint`]. Every value is finite; both covariances are symmetric and
/// positive semi-definite (the position's definite).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JointFit {
    /// The drogue's position: the hub centre in the camera frame, metres.
    pub position: Vector3<f64>,
    /// The drogue's unit axis +Z_D (hub towards rim), camera frame.
    pub axis: Vector3<f64>,
    /// Covariance of `position`, m² (DESIGN §7 `covariance`).
    pub covariance: Matrix3<f64>,
    /// Covariance of the unit `axis`, rank 2: the tangent-plane covariance mapped to 3-D
    /// (DESIGN §7 `axis_covariance`).
    pub axis_covariance: Matrix3<f64>,
    /// The per-point noise estimated from the residuals, ideal pixels: the σ of
    /// `Cov = σ²(JᵀJ)⁻¹` (see the module notes), at least [`JointFitConfig::min_sigma_px`].
    pub sigma_px: f64,
    /// The final Huber threshold, pixels; `None` with [`RobustLoss::Squared`].
    pub threshold_px: Option<f64>,
    /// `Σ ρ(rᵢ)` at the final threshold (`ρ(r) = r²/2` within it), px².
    pub cost: f64,
    /// Levenberg–Marquardt iterations of the chosen start.
    pub iterations: usize,
    /// Whether the chosen start converged (always true unless
    /// [`JointFitConfig::accept_unconverged`]).
    pub converged: bool,
    /// Which circles were used.
    pub mode: JointFitMode,
    /// The hub's points, `None` when the hub was left out.
    pub hub: Option<CircleFitStats>,
    /// The rim's points, `None` when the rim was left out.
    pub rim: Option<CircleFitStats>,
    /// Index (into the starts given) of the start that gave this fit.
    pub best_start: usize,
    /// The cost of the best *distinct* other minimum reached from the other starts over this
    /// fit's cost, both at one threshold (the smallest of the fits'): ≥ 1, near 1 when the
    /// data cannot tell the two branches apart (always so with one circle), capped at
    /// [`BRANCH_MARGIN_CAP`]. A start abandoned as a worse minimum, or stopped nearly
    /// stationary at the iteration limit, counts with its last cost (known to about 0.1 %).
    /// `None` when no other start reached a distinct minimum.
    pub branch_margin: Option<f64>,
}

/// Start poses for [`fit_joint`] from a measurement (equation 11's chain): first the coaxial
/// pair that the measurement chose, then the other branch (both circles' other candidates).
/// Each pair's start is the mean of `1O` and `1O' = 2O − d·2n` with the mean normal. With
/// one usable circle: its chosen candidate, then the other. Coinciding starts (a head-on
/// view) are given once.
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let truth = DroguePose::new(Vector3::new(0.3, -0.2, 9.0), Vector3::new(0.4, 0.1, -1.0))?;
/// let image = truth.project(&cam, &g, LandmarkScheme::MajorAxis)?;
/// let m = measure(&cam, &g, &MeasureConfig::default(), &image.landmarks, &image.bbox)?;
/// let starts = joint_starts(&m, &g);
/// assert_eq!(starts.len(), 2);
/// assert!((starts[0].position - truth.position).norm() < 1e-8);
/// assert!((starts[1].axis - truth.axis).norm() > 0.1); // the other branch
/// # Ok::<(), GeometryError>(())
/// ```
pub fn joint_starts(measurement: &DrogueMeasurement, geometry: &DrogueGeometry) -> Vec<DroguePose> {
    let depth = geometry.depth();
    let chosen = |c: &CircleMeasurement| usize::from(c.pose == c.candidates[1]);
    let through_rim = |p: &CirclePose| p.centre - p.normal * depth;
    let mut poses: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::with_capacity(2);
    match (&measurement.inner, &measurement.outer) {
        (Ok(inner), Ok(outer)) => {
            let (i, j) = (chosen(inner), chosen(outer));
            for (a, b) in [(i, j), (1 - i, 1 - j)] {
                let (hub, rim) = (&inner.candidates[a], &outer.candidates[b]);
                poses.push((
                    0.5 * (hub.centre + through_rim(rim)),
                    hub.normal + rim.normal,
                ));
            }
        }
        (Ok(inner), Err(_)) => {
            let i = chosen(inner);
            for a in [i, 1 - i] {
                let p = &inner.candidates[a];
                poses.push((p.centre, p.normal));
            }
        }
        (Err(_), Ok(outer)) => {
            let j = chosen(outer);
            for b in [j, 1 - j] {
                let p = &outer.candidates[b];
                poses.push((through_rim(p), p.normal));
            }
        }
        (Err(_), Err(_)) => {}
    }
    let mut starts: Vec<DroguePose> = Vec::with_capacity(poses.len());
    for (position, axis) in poses {
        let Ok(pose) = DroguePose::new(position, axis) else {
            continue;
        };
        if !starts.iter().any(|s| same_pose(s, &pose)) {
            starts.push(pose);
        }
    }
    starts
}

/// Fit one drogue pose to the hub's and the rim's points together (see the module notes).
///
/// `hub_points` and `rim_points` are observed (distorted) pixels, any number of each (the 16
/// and 32 landmarks, or a few hundred edge points); they are undistorted with `camera` and
/// the distances measured in ideal pixels. `starts` are initial poses (from
/// [`joint_starts`], or a tracker's prediction); the fit runs from each in turn and keeps the
/// lowest cost, except that a later start must beat an earlier one by more than the noise
/// (σ̂², one unit of ½χ²), so put the preferred start first.
///
/// A non-finite point is an error (its index counts the hub's points first, then the rim's),
/// and so is a point the lens model cannot undistort; a circle with too few points or all
/// its points on a line is left out ([`JointFitMode`]); no usable circle, no valid or
/// converged start, a singular normal matrix or an undetermined axis is an error.
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let truth = DroguePose::new(Vector3::new(0.3, -0.2, 9.0), Vector3::new(0.4, 0.1, -1.0))?;
/// let image = truth.project(&cam, &g, LandmarkScheme::MajorAxis)?;
/// let m = measure(&cam, &g, &MeasureConfig::default(), &image.landmarks, &image.bbox)?;
/// let fit = fit_joint(
///     &cam,
///     &g,
///     image.landmarks.inner(),
///     image.landmarks.outer(),
///     &joint_starts(&m, &g),
///     &JointFitConfig::default(),
/// )?;
/// assert_eq!(fit.mode, JointFitMode::Both);
/// assert!((fit.position - truth.position).norm() < 1e-9 * 9.0);
/// assert!((fit.axis - truth.axis).norm() < 1e-9);
/// assert!(fit.covariance.trace() > 0.0);
/// # Ok::<(), GeometryError>(())
/// ```
pub fn fit_joint(
    camera: &Camera,
    geometry: &DrogueGeometry,
    hub_points: &[Point2<f64>],
    rim_points: &[Point2<f64>],
    starts: &[DroguePose],
    config: &JointFitConfig,
) -> Result<JointFit> {
    config.validate()?;
    if starts.is_empty() {
        return Err(GeometryError::InconsistentParameters(
            "the joint fit needs at least one start pose".into(),
        ));
    }
    let hub = observations(camera, hub_points, 0)?;
    let rim = observations(camera, rim_points, hub_points.len())?;
    let hub_usable = usable(&hub, config.min_points_per_circle);
    let rim_usable = usable(&rim, config.min_points_per_circle);
    let mode = match (hub_usable, rim_usable) {
        (Ok(()), Ok(())) => JointFitMode::Both,
        (Ok(()), Err(_)) => JointFitMode::HubOnly,
        (Err(_), Ok(())) => JointFitMode::RimOnly,
        (Err(a), Err(b)) => {
            // The more telling reason: degenerate points over a mere count.
            return Err(if b == GeometryError::CollinearPoints {
                b
            } else {
                a
            });
        }
    };
    let problem = Problem::new(
        if mode == JointFitMode::RimOnly {
            Vec::new()
        } else {
            hub
        },
        if mode == JointFitMode::HubOnly {
            Vec::new()
        } else {
            rim
        },
        camera,
        geometry,
    );
    let count = problem.hub.len() + problem.rim.len();
    if count <= PARAMETERS {
        return Err(GeometryError::TooFewPoints {
            needed: PARAMETERS + 1,
            got: count,
        });
    }

    // Each start in turn; a later one is abandoned once it is clearly a worse minimum than
    // the best so far (see `fit_from`).
    let mut fits: Vec<(usize, StartFit)> = Vec::with_capacity(starts.len());
    let mut rival: Option<usize> = None;
    let mut first_error = None;
    for (index, start) in starts.iter().enumerate() {
        let state = State::from_pose(start);
        if !problem.valid(&state) {
            first_error.get_or_insert(GeometryError::InconsistentParameters(format!(
                "start {index} is not a valid pose (non-finite, behind the camera, or a circle \
                 plane through the camera)"
            )));
            continue;
        }
        let result = {
            let against = rival.map(|k| Rival {
                residuals: &fits[k].1.residuals,
                threshold: fits[k].1.threshold,
            });
            fit_from(&problem, state, config, against.as_ref())
        };
        match result {
            Ok(fit) if fit.abandoned => fits.push((index, fit)),
            Ok(fit) if fit.converged || config.accept_unconverged => {
                // A later start must beat the best so far by more than the noise (the
                // smaller σ̂² of the two, one unit of ½χ²); within it the earlier start, the
                // caller's preference, stays (with one circle both branches fit equally).
                let better = rival.is_none_or(|k| {
                    let best = &fits[k].1;
                    let common = min_threshold(fit.threshold, best.threshold);
                    let noise = |f: &StartFit| {
                        noise_variance(&f.residuals, f.threshold, config.min_sigma_px)
                            .unwrap_or(f64::INFINITY)
                    };
                    let tie = noise(&fit).min(noise(best));
                    robust_cost(&fit.residuals, common) < robust_cost(&best.residuals, common) - tie
                });
                fits.push((index, fit));
                if better {
                    rival = Some(fits.len() - 1);
                }
            }
            Ok(fit) => {
                first_error.get_or_insert(GeometryError::NotConverged {
                    iterations: fit.iterations,
                    last_step: fit.last_step,
                });
                // Not a result, but nearly stationary: a minimum known well enough for the
                // margin (a large-residual minimum that crawls, typically the wrong branch).
                if fit.stationarity <= ABANDON_DECREMENT {
                    fits.push((
                        index,
                        StartFit {
                            abandoned: true,
                            ..fit
                        },
                    ));
                }
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let Some(best) = rival else {
        return Err(first_error.unwrap_or(GeometryError::NonFiniteResult("joint fit")));
    };

    // The margin: every other minimum against the best, at one threshold (each fit's own
    // adapts to its residuals).
    let common = fits
        .iter()
        .map(|(_, f)| f.threshold)
        .fold(fits[best].1.threshold, min_threshold);
    let best_cost = robust_cost(&fits[best].1.residuals, common);
    // Costs below this are rounding (exact points): the ratio is taken against it.
    let floor = count as f64 * 1e-20;
    let branch_margin = fits
        .iter()
        .enumerate()
        .filter(|(k, (_, f))| *k != best && !f.state.same_as(&fits[best].1.state))
        .map(|(_, (_, f))| robust_cost(&f.residuals, common))
        .fold(None, |acc: Option<f64>, c| {
            Some(acc.map_or(c, |a| a.min(c)))
        })
        .map(|other| (other / best_cost.max(floor)).clamp(1.0, BRANCH_MARGIN_CAP));
    let (best_start, fit) = &fits[best];
    finish(&problem, fit, *best_start, branch_margin, mode, config)
}

/// Huber's estimate of the per-point noise variance σ̂² of `Cov = σ̂²(JᵀJ)⁻¹` (module notes):
/// `K²·[Σψ(rᵢ)²/(N − 5)]/m²`, at least `min_sigma²`.
fn noise_variance(residuals: &[f64], t: Option<f64>, min_sigma: f64) -> Result<f64> {
    let count = residuals.len();
    let inliers = residuals
        .iter()
        .filter(|r| t.is_none_or(|t| r.abs() <= t))
        .count();
    if inliers == 0 || count <= PARAMETERS {
        return Err(GeometryError::SingularNormalMatrix(
            "no point lies within the Huber threshold".into(),
        ));
    }
    let psi2: f64 = residuals
        .iter()
        .map(|r| t.map_or(*r, |t| r.clamp(-t, t)).powi(2))
        .sum();
    let m = inliers as f64 / count as f64;
    let k = 1.0 + PARAMETERS as f64 / count as f64 * (1.0 - m) / m;
    Ok((k * k * psi2 / (count - PARAMETERS) as f64 / (m * m)).max(min_sigma * min_sigma))
}

/// One point, undistorted: the normalised ray `(x, y, 1)` and its squared length.
#[derive(Debug, Clone, Copy)]
struct Observation {
    ray: [f64; 3],
    ray2: f64,
}

/// Undistort and check the points; `offset` is added to error indices.
fn observations(
    camera: &Camera,
    points: &[Point2<f64>],
    offset: usize,
) -> Result<Vec<Observation>> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(GeometryError::NonFinitePoint {
                    index: offset + i,
                    x: p.x,
                    y: p.y,
                });
            }
            let n = camera.normalize(*p)?;
            Ok(Observation {
                ray: [n.x, n.y, 1.0],
                ray2: n.x * n.x + n.y * n.y + 1.0,
            })
        })
        .collect()
}

/// Enough points, spread in two dimensions (not all on one line or one spot).
fn usable(points: &[Observation], min_points: usize) -> Result<()> {
    if points.len() < min_points {
        return Err(GeometryError::TooFewPoints {
            needed: min_points,
            got: points.len(),
        });
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.ray[0] / n, y + p.ray[1] / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.ray[0] - mx, p.ray[1] - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let half_trace = 0.5 * (sxx + syy);
    let gap = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (major, minor) = (half_trace + gap, half_trace - gap);
    // Spread ratio 1e-6: far below the thinnest ellipse that gives a pose.
    if !(major > 0.0 && minor > 1e-12 * major) {
        return Err(GeometryError::CollinearPoints);
    }
    Ok(())
}

/// The fitted pose: hub centre and unit axis.
#[derive(Debug, Clone, Copy)]
struct State {
    centre: [f64; 3],
    axis: [f64; 3],
}

impl State {
    fn from_pose(pose: &DroguePose) -> Self {
        let n = pose.axis.norm();
        Self {
            centre: [pose.position.x, pose.position.y, pose.position.z],
            axis: [pose.axis.x / n, pose.axis.y / n, pose.axis.z / n],
        }
    }

    fn centre(&self) -> Vector3<f64> {
        Vector3::from(self.centre)
    }

    fn axis(&self) -> Vector3<f64> {
        Vector3::from(self.axis)
    }

    fn rim_centre(&self, depth: f64) -> [f64; 3] {
        let (c, n) = (&self.centre, &self.axis);
        [
            c[0] + depth * n[0],
            c[1] + depth * n[1],
            c[2] + depth * n[2],
        ]
    }

    /// The state moved by `step` = (Δc, δ1, δ2) in the tangent basis `tangent`.
    fn stepped(&self, step: &Vector5<f64>, tangent: &[[f64; 3]; 2]) -> Self {
        let c = &self.centre;
        let mut n = self.axis;
        for (k, t) in tangent.iter().enumerate() {
            for (nj, tj) in n.iter_mut().zip(t) {
                *nj += step[3 + k] * tj;
            }
        }
        let len = dot(&n, &n).sqrt();
        Self {
            centre: [c[0] + step[0], c[1] + step[1], c[2] + step[2]],
            axis: [n[0] / len, n[1] / len, n[2] / len],
        }
    }

    fn same_as(&self, other: &Self) -> bool {
        let (a, b) = (self.centre(), other.centre());
        (a - b).norm() <= SAME_POSE * a.norm() && angle(&self.axis(), &other.axis()) <= SAME_POSE
    }
}

fn same_pose(a: &DroguePose, b: &DroguePose) -> bool {
    State::from_pose(a).same_as(&State::from_pose(b))
}

fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Two unit vectors spanning the plane tangent to the unit sphere at `axis`.
fn tangent_basis(axis: &[f64; 3]) -> [[f64; 3]; 2] {
    let (t1, t2) = orthonormal_basis(&Vector3::from(*axis));
    [[t1.x, t1.y, t1.z], [t2.x, t2.y, t2.z]]
}

#[inline]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The points of the circles in use and what is known of the drogue and the camera.
struct Problem {
    hub: Vec<Observation>,
    rim: Vec<Observation>,
    /// `[1/fx, 1/fy]`: normalised to ideal pixel units.
    inv_f: [f64; 2],
    hub_radius2: f64,
    rim_radius2: f64,
    depth: f64,
}

impl Problem {
    fn new(
        hub: Vec<Observation>,
        rim: Vec<Observation>,
        camera: &Camera,
        geometry: &DrogueGeometry,
    ) -> Self {
        let k = camera.intrinsics();
        Self {
            hub,
            rim,
            inv_f: [1.0 / k.fx, 1.0 / k.fy],
            hub_radius2: geometry.inner_radius().powi(2),
            rim_radius2: geometry.outer_radius().powi(2),
            depth: geometry.depth(),
        }
    }

    fn count(&self) -> usize {
        self.hub.len() + self.rim.len()
    }

    /// Finite, each used circle in front of the camera and its plane not through it.
    fn valid(&self, state: &State) -> bool {
        let ok = |c: &[f64; 3], n: &[f64; 3]| {
            c.iter().chain(n).all(|v| v.is_finite())
                && c[2] > 0.0
                && dot(n, c).abs() > 1e-9 * dot(c, c).sqrt()
        };
        (self.hub.is_empty() || ok(&state.centre, &state.axis))
            && (self.rim.is_empty() || ok(&state.rim_centre(self.depth), &state.axis))
    }

    /// The residuals only (hub first); false if any is not finite. The plain evaluation,
    /// which the tests hold [`Problem::linearise`] against.
    #[cfg(test)]
    fn residuals(&self, state: &State, out: &mut Vec<f64>) -> bool {
        out.clear();
        let rim_centre = state.rim_centre(self.depth);
        for (points, c, r2) in [
            (&self.hub, &state.centre, self.hub_radius2),
            (&self.rim, &rim_centre, self.rim_radius2),
        ] {
            for o in points {
                out.push(sampson(o, c, &state.axis, r2, self.inv_f));
            }
        }
        out.iter().all(|r| r.is_finite())
    }

    /// Residuals and Jacobian rows (∂r/∂c, ∂r/∂δ in `tangent`); false if any is not finite.
    fn linearise(
        &self,
        state: &State,
        tangent: &[[f64; 3]; 2],
        residuals: &mut Vec<f64>,
        jacobian: &mut Vec<[f64; PARAMETERS]>,
    ) -> bool {
        residuals.clear();
        jacobian.clear();
        let n = &state.axis;
        let rim_centre = state.rim_centre(self.depth);
        for (points, c, r2, depth) in [
            (&self.hub, &state.centre, self.hub_radius2, 0.0),
            (&self.rim, &rim_centre, self.rim_radius2, self.depth),
        ] {
            let circle = CircleTerms::new(c, n, r2);
            // Two passes: first every point's 1/|∇f| (a root and a division, independent
            // from point to point, so that they overlap), kept in `residuals`; then the
            // rest, which overwrites them with the residuals.
            let first = residuals.len();
            residuals.extend(
                points
                    .iter()
                    .map(|o| circle.inverse_gradient_norm(o, c, n, self.inv_f)),
            );
            for (o, slot) in points.iter().zip(&mut residuals[first..]) {
                let (r, d_centre, mut d_axis) =
                    sampson_gradient(o, c, n, &circle, self.inv_f, *slot);
                // The rim's centre is c + d·n: its derivative reaches the axis too.
                for (a, dc) in d_axis.iter_mut().zip(&d_centre) {
                    *a += depth * dc;
                }
                *slot = r;
                jacobian.push([
                    d_centre[0],
                    d_centre[1],
                    d_centre[2],
                    dot(&d_axis, &tangent[0]),
                    dot(&d_axis, &tangent[1]),
                ]);
            }
        }
        residuals.iter().all(|r| r.is_finite()) && jacobian.iter().flatten().all(|v| v.is_finite())
    }
}

/// Signed Sampson distance (ideal pixels, positive outside) of one point to the image of the
/// circle (centre `c`, unit normal `n`, squared radius `r2`); `inv_f = [1/fx, 1/fy]`.
///
/// `f(x) = s²|x|² − 2·s·p·q + k·p²` with `s = n·c`, `p = n·x`, `q = c·x`, `k = |c|² − r²`
/// is `|s·x − p·c|² − r²p²`; its gradient in pixels is `2·(Qx)₀/fx, 2·(Qx)₁/fy` with
/// `Qx = s²x − s(p·c + q·n) + k·p·n`.
#[cfg(test)]
#[inline]
fn sampson(o: &Observation, c: &[f64; 3], n: &[f64; 3], r2: f64, inv_f: [f64; 2]) -> f64 {
    let x = &o.ray;
    let (s, p, q) = (dot(n, c), dot(n, x), dot(c, x));
    let k = dot(c, c) - r2;
    let f = s * s * o.ray2 - 2.0 * s * p * q + k * p * p;
    let g0 = s * s * x[0] - s * (p * c[0] + q * n[0]) + k * p * n[0];
    let g1 = s * s * x[1] - s * (p * c[1] + q * n[1]) + k * p * n[1];
    let (a, b) = (g0 * inv_f[0], g1 * inv_f[1]);
    f / (2.0 * (a * a + b * b).sqrt())
}

/// The per-circle terms of the Sampson distance: `s = n·c`, `k = |c|² − r²`.
struct CircleTerms {
    s: f64,
    k: f64,
}

impl CircleTerms {
    fn new(c: &[f64; 3], n: &[f64; 3], r2: f64) -> Self {
        Self {
            s: dot(n, c),
            k: dot(c, c) - r2,
        }
    }

    /// `1/|∇f|` in pixels, up to the factor 2: `1/|((Qx)₀/fx, (Qx)₁/fy)|`.
    #[inline]
    fn inverse_gradient_norm(
        &self,
        o: &Observation,
        c: &[f64; 3],
        n: &[f64; 3],
        inv_f: [f64; 2],
    ) -> f64 {
        let (s, k, x) = (self.s, self.k, &o.ray);
        let (p, q) = (dot(n, x), dot(c, x));
        let a = (s * s * x[0] - s * (p * c[0] + q * n[0]) + k * p * n[0]) * inv_f[0];
        let b = (s * s * x[1] - s * (p * c[1] + q * n[1]) + k * p * n[1]) * inv_f[1];
        1.0 / (a * a + b * b).sqrt()
    }
}

/// The Sampson distance and its exact gradient with respect to the centre and to the (free) normal,
/// given `inv_g` = [`CircleTerms::inverse_gradient_norm`].
#[inline]
fn sampson_gradient(
    o: &Observation,
    c: &[f64; 3],
    n: &[f64; 3],
    circle: &CircleTerms,
    inv_f: [f64; 2],
    inv_g: f64,
) -> (f64, [f64; 3], [f64; 3]) {
    let x = &o.ray;
    let (s, k) = (circle.s, circle.k);
    let (p, q) = (dot(n, x), dot(c, x));
    let f = s * s * o.ray2 - 2.0 * s * p * q + k * p * p;
    // Qx = s²x − s(p·c + q·n) + k·p·n: its first two components and, per component i,
    // ∇_c(Qx)ᵢ = uᵢ·n − s·nᵢ·x + 2p·nᵢ·c − p·s·eᵢ and ∇_n(Qx)ᵢ = uᵢ·c + (k·nᵢ − s·cᵢ)·x +
    // (k·p − q·s)·eᵢ with uᵢ = 2s·xᵢ − p·cᵢ − q·nᵢ.
    let g0 = s * s * x[0] - s * (p * c[0] + q * n[0]) + k * p * n[0];
    let g1 = s * s * x[1] - s * (p * c[1] + q * n[1]) + k * p * n[1];
    let (a, b) = (g0 * inv_f[0], g1 * inv_f[1]);
    let r = 0.5 * f * inv_g;
    // r = f/(2g), g = |(a, b)|: ∇r = ∇f/(2g) − r·∇g/g with ∇g/g = ca·∇(Qx)₀ + cb·∇(Qx)₁.
    // The two components' gradients are combined through the scalars α, β, γ first.
    let inv_g2 = inv_g * inv_g;
    let (ca, cb) = (a * inv_f[0] * inv_g2, b * inv_f[1] * inv_g2);
    let u0 = 2.0 * s * x[0] - p * c[0] - q * n[0];
    let u1 = 2.0 * s * x[1] - p * c[1] - q * n[1];
    let alpha = ca * u0 + cb * u1;
    let beta = ca * n[0] + cb * n[1];
    let gamma = ca * c[0] + cb * c[1];
    let half = 0.5 * inv_g;
    // ∇f: ∇_c f = w·n − 2sp·x + 2p²·c, ∇_n f = w·c + 2(kp − sq)·x, w = 2(s|x|² − pq).
    let w = 2.0 * (s * o.ray2 - p * q);
    let on_n = half * w - r * alpha;
    let c_x = r * s * beta - 2.0 * half * s * p;
    let c_c = 2.0 * p * (half * p - r * beta);
    let n_x = 2.0 * half * (k * p - s * q) - r * (k * beta - s * gamma);
    let e_c = r * p * s;
    let e_n = -r * (k * p - q * s);
    let mut dr_dc = [0.0; 3];
    let mut dr_dn = [0.0; 3];
    for j in 0..3 {
        dr_dc[j] = on_n * n[j] + c_x * x[j] + c_c * c[j];
        dr_dn[j] = on_n * c[j] + n_x * x[j];
    }
    dr_dc[0] += e_c * ca;
    dr_dc[1] += e_c * cb;
    dr_dn[0] += e_n * ca;
    dr_dn[1] += e_n * cb;
    (r, dr_dc, dr_dn)
}

/// The Huber threshold for these residuals (`None`: plain least squares).
fn threshold(
    loss: &RobustLoss,
    residuals: &[f64],
    scratch: &mut Vec<f64>,
    floor: f64,
) -> Option<f64> {
    match *loss {
        RobustLoss::Squared => None,
        RobustLoss::HuberFixed { threshold_px } => Some(threshold_px),
        RobustLoss::Huber { k } => Some(k * mad_sigma(residuals, scratch).max(floor)),
    }
}

/// `1.4826·median|r|`.
fn mad_sigma(residuals: &[f64], scratch: &mut Vec<f64>) -> f64 {
    scratch.clear();
    scratch.extend(residuals.iter().map(|r| r.abs()));
    if scratch.is_empty() {
        return 0.0;
    }
    let middle = scratch.len() / 2;
    let (_, median, _) = scratch.select_nth_unstable_by(middle, f64::total_cmp);
    MAD_TO_SIGMA * *median
}

/// Huber's ρ (`r²/2` within the threshold, linear beyond), or `r²/2` without one.
#[inline]
fn rho(r: f64, threshold: Option<f64>) -> f64 {
    match threshold {
        Some(t) if r.abs() > t => t * (r.abs() - 0.5 * t),
        _ => 0.5 * r * r,
    }
}

fn robust_cost(residuals: &[f64], threshold: Option<f64>) -> f64 {
    residuals.iter().map(|r| rho(*r, threshold)).sum()
}

/// One start's fit: the final state with its residuals and Jacobian.
struct StartFit {
    state: State,
    tangent: [[f64; 3]; 2],
    residuals: Vec<f64>,
    jacobian: Vec<[f64; PARAMETERS]>,
    threshold: Option<f64>,
    iterations: usize,
    converged: bool,
    /// Stopped early as a clearly worse minimum than a rival's.
    abandoned: bool,
    /// The last Gauss–Newton decrement relative to the cost.
    stationarity: f64,
    last_step: f64,
}

/// The best fit so far, against which a later start may be abandoned.
struct Rival<'a> {
    residuals: &'a [f64],
    threshold: Option<f64>,
}

/// A later start whose cost is this much above the best's is a worse minimum...
const ABANDON_RATIO: f64 = 1.01;
/// ... and is stopped once the Gauss–Newton model gives less than this fraction of its cost
/// still to gain: its cost, and so the branch margin, is then known to about this precision.
const ABANDON_DECREMENT: f64 = 1e-3;

/// The adaptive Huber threshold is held once an iteration changes it by less than this.
const THRESHOLD_SETTLED: f64 = 0.02;

/// Levenberg–Marquardt with IRLS Huber weights from one start.
fn fit_from(
    problem: &Problem,
    start: State,
    config: &JointFitConfig,
    rival: Option<&Rival<'_>>,
) -> Result<StartFit> {
    let mut state = start;
    let mut tangent = tangent_basis(&state.axis);
    let count = problem.count();
    let mut residuals = Vec::with_capacity(count);
    let mut jacobian = Vec::with_capacity(count);
    let mut trial_residuals = Vec::with_capacity(count);
    let mut trial_jacobian = Vec::with_capacity(count);
    let mut scratch = Vec::with_capacity(count);
    if !problem.linearise(&state, &tangent, &mut residuals, &mut jacobian) {
        return Err(GeometryError::NonFiniteResult(
            "joint-fit residuals at the start",
        ));
    }
    let (mut lambda, mut nu) = (1e-3, 2.0);
    let mut stationarity = f64::INFINITY;
    let mut converged = false;
    let mut abandoned = false;
    let mut iterations = 0;
    let mut last_step = f64::INFINITY;
    // The adaptive threshold follows the residuals until it settles, then stays: a threshold
    // that keeps moving makes every iteration a new problem and the fit crawl.
    let mut t = threshold(&config.loss, &residuals, &mut scratch, config.min_sigma_px);
    let mut settled = !matches!(config.loss, RobustLoss::Huber { .. });
    while iterations < config.max_iterations {
        iterations += 1;
        if !settled && iterations > 1 {
            let next = threshold(&config.loss, &residuals, &mut scratch, config.min_sigma_px);
            if let (Some(now), Some(new)) = (t, next) {
                settled = (new - now).abs() <= THRESHOLD_SETTLED * now;
            }
            t = next;
        }
        // While the threshold still moves, the IRLS curvature (a majoriser of the Huber cost:
        // safe far from the minimum); once it holds, Huber's Newton curvature (finite
        // convergence).
        let curvature = if settled {
            Curvature::Newton
        } else {
            Curvature::Irls
        };
        let (normal, gradient, cost) = normal_equations(&residuals, &jacobian, t, curvature);
        if gradient.iter().all(|g| *g == 0.0) {
            converged = true;
            break;
        }
        // The Gauss–Newton decrement ½·gᵀA⁻¹g: how much the quadratic model could still
        // lower the cost. Below `tolerance` of the cost the minimum is reached to any use
        // (a large-residual minimum, e.g. the wrong branch's, converges only linearly and
        // would otherwise crawl to the step criterion).
        if let Some(cholesky) = normal.cholesky() {
            let decrement = 0.5 * gradient.dot(&cholesky.solve(&gradient));
            stationarity = decrement / cost;
            if decrement <= config.tolerance * cost {
                last_step = 0.0;
                converged = true;
                break;
            }
            if let Some(rival) = rival {
                if decrement <= ABANDON_DECREMENT * cost {
                    let common = min_threshold(t, rival.threshold);
                    if robust_cost(&residuals, common)
                        > ABANDON_RATIO * robust_cost(rival.residuals, common)
                    {
                        abandoned = true;
                        break;
                    }
                }
            }
        }
        // A zero column (a parameter no point sees) still gets some damping.
        let largest = (0..PARAMETERS).map(|a| normal[(a, a)]).fold(0.0, f64::max);
        let mut accepted = false;
        for _ in 0..16 {
            let mut damped = normal;
            for a in 0..PARAMETERS {
                damped[(a, a)] += lambda * normal[(a, a)].max(1e-12 * largest);
            }
            let Some(cholesky) = damped.cholesky() else {
                lambda *= nu;
                nu *= 2.0;
                continue;
            };
            let step = cholesky.solve(&(-gradient));
            let predicted = -gradient.dot(&step) - 0.5 * step.dot(&(normal * step));
            let centre_step = (step[0].powi(2) + step[1].powi(2) + step[2].powi(2)).sqrt();
            let axis_step = step[3].hypot(step[4]);
            let size = (centre_step / dot(&state.centre, &state.centre).sqrt()).max(axis_step);
            let trial = state.stepped(&step, &tangent);
            // Most steps are taken: linearise the trial at once rather than twice.
            let trial_tangent = tangent_basis(&trial.axis);
            let better = size.is_finite()
                && problem.valid(&trial)
                && problem.linearise(
                    &trial,
                    &trial_tangent,
                    &mut trial_residuals,
                    &mut trial_jacobian,
                )
                && robust_cost(&trial_residuals, t) <= cost;
            if better {
                // Nielsen's update: more damping where the model predicted the decrease
                // poorly, less where well.
                let gain = (cost - robust_cost(&trial_residuals, t)) / predicted;
                lambda *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
                lambda = lambda.max(1e-12);
                nu = 2.0;
                state = trial;
                tangent = trial_tangent;
                std::mem::swap(&mut residuals, &mut trial_residuals);
                std::mem::swap(&mut jacobian, &mut trial_jacobian);
                last_step = size;
                accepted = true;
                converged = size < config.tolerance;
                break;
            }
            if size < config.tolerance {
                // The minimum to rounding: no step this small lowers the cost.
                last_step = size;
                converged = true;
                break;
            }
            lambda *= nu;
            nu *= 2.0;
        }
        if converged || !accepted {
            // Not accepted and not converged: no damping found a lower cost (stalled).
            break;
        }
    }
    Ok(StartFit {
        state,
        tangent,
        residuals,
        jacobian,
        threshold: t,
        iterations,
        converged,
        abandoned,
        stationarity,
        last_step,
    })
}

/// Which curvature the normal matrix carries (the module notes, *Robust loss*).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Curvature {
    /// `Σwᵢ·JᵢJᵢᵀ`, the IRLS weights `w = ψ(r)/r`.
    Irls,
    /// `Σψ'(rᵢ)·JᵢJᵢᵀ`: 1 within the threshold, 0 beyond.
    Newton,
}

/// The normal matrix (see [`Curvature`]), the gradient `Σψ(rᵢ)·Jᵢ` and the cost `Σρ(rᵢ)` at
/// the threshold `t` (no threshold: least squares, `ψ(r) = r`, both curvatures `JᵀJ`).
fn normal_equations(
    residuals: &[f64],
    jacobian: &[[f64; PARAMETERS]],
    t: Option<f64>,
    curvature: Curvature,
) -> (Matrix5<f64>, Vector5<f64>, f64) {
    let mut normal = Matrix5::<f64>::zeros();
    let mut gradient = Vector5::<f64>::zeros();
    let mut cost = 0.0;
    for (r, row) in residuals.iter().zip(jacobian) {
        // Gradient Σψ(r)·J, ψ(r) = w·r with the IRLS weight w = min(1, t/|r|).
        let w = t.map_or(1.0, |t| if r.abs() <= t { 1.0 } else { t / r.abs() });
        let c = match curvature {
            Curvature::Irls => w,
            Curvature::Newton => f64::from(u8::from(w == 1.0)),
        };
        cost += rho(*r, t);
        for a in 0..PARAMETERS {
            gradient[a] += w * r * row[a];
            if c != 0.0 {
                for b in 0..=a {
                    normal[(a, b)] += c * row[a] * row[b];
                }
            }
        }
    }
    for a in 0..PARAMETERS {
        for b in 0..a {
            normal[(b, a)] = normal[(a, b)];
        }
    }
    (normal, gradient, cost)
}

fn min_threshold(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Noise estimate, covariance and the checks that every output is finite and sound.
fn finish(
    problem: &Problem,
    fit: &StartFit,
    best_start: usize,
    branch_margin: Option<f64>,
    mode: JointFitMode,
    config: &JointFitConfig,
) -> Result<JointFit> {
    let count = fit.residuals.len();
    let t = fit.threshold;
    let inside = |r: f64| t.is_none_or(|t| r.abs() <= t);
    let sigma2 = noise_variance(&fit.residuals, t, config.min_sigma_px)?;

    // JᵀJ: unweighted, as Huber's estimate has it (the weights' effect is in K and m).
    let (normal, _, _) = normal_equations(&fit.residuals, &fit.jacobian, None, Curvature::Newton);
    let inverse = scaled_inverse(&normal, config.min_reciprocal_condition)?;
    let parameters = inverse * sigma2;
    let covariance = symmetric(&parameters.fixed_view::<3, 3>(0, 0).into_owned());
    let [t1, t2] = fit.tangent;
    let tangent = nalgebra::Matrix3x2::from_columns(&[Vector3::from(t1), Vector3::from(t2)]);
    let axis_covariance = symmetric(
        &(tangent * parameters.fixed_view::<2, 2>(3, 3).into_owned() * tangent.transpose()),
    );

    if axis_covariance.trace() > MAX_AXIS_VARIANCE {
        return Err(GeometryError::SingularNormalMatrix(format!(
            "the points do not determine the axis (standard deviation {:.2} rad)",
            axis_covariance.trace().sqrt()
        )));
    }
    let position = fit.state.centre();
    let mut axis = fit.state.axis();
    if mode == JointFitMode::HubOnly && axis.dot(&position) > 0.0 {
        // One circle fixes its normal only up to sign: face the camera (DESIGN §2).
        axis = -axis;
    }
    let stats = |range: std::ops::Range<usize>| {
        let r = &fit.residuals[range];
        (!r.is_empty()).then(|| CircleFitStats {
            points: r.len(),
            inliers: r.iter().filter(|v| inside(**v)).count(),
            rms_px: (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt(),
        })
    };
    let hub = stats(0..problem.hub.len());
    let rim = stats(problem.hub.len()..count);
    let result = JointFit {
        position,
        axis,
        covariance,
        axis_covariance,
        sigma_px: sigma2.sqrt(),
        threshold_px: t,
        cost: robust_cost(&fit.residuals, t),
        iterations: fit.iterations,
        converged: fit.converged,
        mode,
        hub,
        rim,
        best_start,
        branch_margin,
    };
    check(&result)?;
    Ok(result)
}

/// `A⁻¹` of a symmetric positive definite 5×5 matrix through its Jacobi-scaled form, or an
/// error if its reciprocal condition number is below `min_rcond`.
fn scaled_inverse(a: &Matrix5<f64>, min_rcond: f64) -> Result<Matrix5<f64>> {
    let diagonal = a.diagonal();
    if !diagonal.iter().all(|d| d.is_finite() && *d > 0.0) {
        return Err(GeometryError::SingularNormalMatrix(
            "a parameter is not seen by any point".into(),
        ));
    }
    let scale = diagonal.map(|d| 1.0 / d.sqrt());
    let scaled = Matrix5::from_fn(|i, j| a[(i, j)] * scale[i] * scale[j]);
    let eigen = SymmetricEigen::new(scaled);
    let (low, high) = eigen
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
    let rcond = low / high;
    if !(rcond.is_finite() && rcond >= min_rcond) {
        return Err(GeometryError::SingularNormalMatrix(format!(
            "reciprocal condition {rcond:.2e} < {min_rcond:.1e}: the points do not determine \
             the pose"
        )));
    }
    let inverse_scaled = eigen.eigenvectors
        * Matrix5::from_diagonal(&eigen.eigenvalues.map(|v| 1.0 / v))
        * eigen.eigenvectors.transpose();
    Ok(Matrix5::from_fn(|i, j| {
        inverse_scaled[(i, j)] * scale[i] * scale[j]
    }))
}

fn symmetric(m: &Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}

/// Every output finite; the covariances symmetric and positive semi-definite.
fn check(fit: &JointFit) -> Result<()> {
    let finite = fit
        .position
        .iter()
        .chain(fit.axis.iter())
        .chain(fit.covariance.iter())
        .chain(fit.axis_covariance.iter())
        .chain([fit.sigma_px, fit.cost].iter())
        .chain(fit.threshold_px.iter())
        .chain(fit.branch_margin.iter())
        .chain(fit.hub.iter().chain(fit.rim.iter()).map(|s| &s.rms_px))
        .all(|v| v.is_finite());
    if !finite {
        return Err(GeometryError::NonFiniteResult("joint fit"));
    }
    for (name, m, definite) in [
        ("position covariance", &fit.covariance, true),
        ("axis covariance", &fit.axis_covariance, false),
    ] {
        let eigen = SymmetricEigen::new(*m).eigenvalues;
        let high = eigen.iter().fold(0.0f64, |h, v| h.max(*v));
        let low = eigen.iter().fold(f64::INFINITY, |l, v| l.min(*v));
        let sound = high > 0.0
            && if definite {
                low > 0.0
            } else {
                low >= -1e-9 * high
            };
        if !sound {
            return Err(GeometryError::SingularNormalMatrix(format!(
                "the {name} is not positive (eigenvalues {eigen:?})"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Distortion, Intrinsics, LandmarkScheme, MeasureConfig, measure, tilted};
    use nalgebra::Vector2;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn pose(position: [f64; 3], axis: [f64; 3]) -> DroguePose {
        DroguePose::new(Vector3::from(position), Vector3::from(axis)).unwrap()
    }

    /// Exact landmarks of `truth` and the starts from equation 11's measurement of them.
    fn scene(
        camera: &Camera,
        truth: &DroguePose,
    ) -> (Vec<Point2<f64>>, Vec<Point2<f64>>, Vec<DroguePose>) {
        let g = DrogueGeometry::default();
        let image = truth
            .project(camera, &g, LandmarkScheme::MajorAxis)
            .unwrap();
        let m = measure(
            camera,
            &g,
            &MeasureConfig::default(),
            &image.landmarks,
            &image.bbox,
        )
        .unwrap();
        (
            image.landmarks.inner().to_vec(),
            image.landmarks.outer().to_vec(),
            joint_starts(&m, &g),
        )
    }

    fn fit(
        camera: &Camera,
        hub: &[Point2<f64>],
        rim: &[Point2<f64>],
        starts: &[DroguePose],
    ) -> Result<JointFit> {
        fit_joint(
            camera,
            &DrogueGeometry::default(),
            hub,
            rim,
            starts,
            &JointFitConfig::default(),
        )
    }

    fn assert_exact(fit: &JointFit, truth: &DroguePose) {
        let range = truth.position.norm();
        assert!(
            (fit.position - truth.position).norm() < 1e-9 * range,
            "position {:?} vs {:?}",
            fit.position,
            truth.position
        );
        assert!(
            (fit.axis - truth.axis).norm() < 1e-9,
            "axis {:?} vs {:?}",
            fit.axis,
            truth.axis
        );
    }

    fn distorted_camera() -> Camera {
        Camera::new(
            Intrinsics {
                fx: 1400.0,
                fy: 1390.0,
                cx: 650.0,
                cy: 470.0,
            },
            Some(Distortion {
                k1: -0.28,
                k2: 0.09,
                p1: 8e-4,
                p2: -5e-4,
                k3: -0.01,
            }),
        )
        .unwrap()
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let camera = distorted_camera();
        let g = DrogueGeometry::default();
        let truth = pose([0.4, -0.3, 6.0], [0.5, 0.2, -1.0]);
        let hub = truth
            .inner_circle(&g)
            .project_points(&camera, 7, 0.3)
            .unwrap();
        let rim = truth
            .outer_circle(&g)
            .project_points(&camera, 9, 0.1)
            .unwrap();
        let problem = Problem::new(
            observations(&camera, &hub, 0).unwrap(),
            observations(&camera, &rim, 7).unwrap(),
            &camera,
            &g,
        );
        // Away from the truth, so that the residuals (and the second term of ∇r) are not zero.
        let state = State::from_pose(&pose([0.43, -0.28, 6.3], [0.45, 0.25, -1.0]));
        let tangent = tangent_basis(&state.axis);
        let (mut r, mut j) = (Vec::new(), Vec::new());
        assert!(problem.linearise(&state, &tangent, &mut r, &mut j));
        let mut plain = Vec::new();
        assert!(problem.residuals(&state, &mut plain));
        for (a, b) in r.iter().zip(&plain) {
            assert!((a - b).abs() < 1e-12 * a.abs().max(1.0));
        }
        assert!(r.iter().all(|v| v.abs() > 1e-3));
        for a in 0..PARAMETERS {
            let h = 1e-6;
            let mut step = Vector5::zeros();
            step[a] = h;
            let (mut plus, mut minus) = (Vec::new(), Vec::new());
            assert!(problem.residuals(&state.stepped(&step, &tangent), &mut plus));
            assert!(problem.residuals(&state.stepped(&(-step), &tangent), &mut minus));
            for i in 0..r.len() {
                let numeric = (plus[i] - minus[i]) / (2.0 * h);
                let scale = j.iter().map(|row| row[a].abs()).fold(0.0, f64::max);
                assert!(
                    (numeric - j[i][a]).abs() < 1e-6 * scale,
                    "point {i} parameter {a}: analytic {} numeric {numeric}",
                    j[i][a]
                );
            }
        }
    }

    /// Every output finite, both covariances symmetric, the position's positive definite and
    /// the axis's positive semi-definite of rank 2 with the axis in its null space.
    fn assert_sound(fit: &JointFit) {
        let scalars = [fit.sigma_px, fit.cost];
        let values = fit
            .position
            .iter()
            .chain(fit.axis.iter())
            .chain(fit.covariance.iter())
            .chain(fit.axis_covariance.iter())
            .chain(scalars.iter());
        for v in values {
            assert!(v.is_finite(), "{fit:?}");
        }
        assert!((fit.axis.norm() - 1.0).abs() < 1e-12);
        for m in [&fit.covariance, &fit.axis_covariance] {
            assert!((m - m.transpose()).norm() <= 1e-15 * m.norm());
        }
        let position = SymmetricEigen::new(fit.covariance).eigenvalues;
        assert!(position.iter().all(|v| *v > 0.0), "{position:?}");
        let axis = SymmetricEigen::new(fit.axis_covariance).eigenvalues;
        let largest = axis.iter().fold(0.0f64, |a, v| a.max(*v));
        let mut sorted: Vec<f64> = axis.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        assert!(
            sorted[0].abs() <= 1e-9 * largest && sorted[1] > 1e-6 * largest,
            "{axis:?}"
        );
        assert!((fit.axis_covariance * fit.axis).norm() <= 1e-9 * largest);
        assert!(fit.sigma_px >= JointFitConfig::default().min_sigma_px);
    }

    fn tilted_pose(position: [f64; 3], tilt_deg: f64, azimuth_deg: f64) -> DroguePose {
        let centre = Vector3::from(position);
        let axis = tilted(
            &-centre.normalize(),
            tilt_deg.to_radians(),
            azimuth_deg.to_radians(),
        );
        DroguePose::new(centre, axis).unwrap()
    }

    fn jitter(rng: &mut ChaCha8Rng, points: &[Point2<f64>], sigma: f64) -> Vec<Point2<f64>> {
        let normal = Normal::new(0.0, sigma).unwrap();
        points
            .iter()
            .map(|p| p + Vector2::new(normal.sample(rng), normal.sample(rng)))
            .collect()
    }

    #[test]
    fn exact_landmarks_give_the_exact_pose_from_both_branches() {
        let camera = Camera::platform_default();
        for truth in [
            pose(
                [0.4, -0.3, 10.0],
                [25f64.to_radians().sin(), 0.0, -25f64.to_radians().cos()],
            ),
            pose([-0.5, 0.2, 5.0], [0.5, 0.3, -1.0]),
            pose([1.0, 0.8, 20.0], [-0.2, 0.6, -1.0]),
            pose([0.1, 0.1, 3.0], [0.7, -0.2, -1.0]),
        ] {
            let (hub, rim, starts) = scene(&camera, &truth);
            assert_eq!(starts.len(), 2);
            // The coaxial pair first, then the other branch; and the other way round.
            let swapped = [starts[1], starts[0]];
            for (order, right) in [(&starts[..], 0), (&swapped[..], 1)] {
                let both = fit(&camera, &hub, &rim, order).unwrap();
                assert_exact(&both, &truth);
                assert_sound(&both);
                assert_eq!(both.best_start, right);
                assert_eq!(both.mode, JointFitMode::Both);
                assert!(both.converged && both.iterations <= 3, "{both:?}");
                assert!(both.hub.unwrap().rms_px < 1e-9 && both.rim.unwrap().rms_px < 1e-9);
                assert_eq!(
                    (both.hub.unwrap().points, both.rim.unwrap().points),
                    (16, 32)
                );
                assert_eq!(both.branch_margin, Some(BRANCH_MARGIN_CAP), "{both:?}");
            }
            // From the wrong branch alone the fit settles in a distinct, clearly worse
            // minimum: the best of the two is what finds the truth.
            let wrong = fit(&camera, &hub, &rim, &starts[1..]).unwrap();
            assert!((wrong.position - truth.position).norm() > 0.05, "{wrong:?}");
            assert!(wrong.hub.unwrap().rms_px > 1.0, "{wrong:?}");
            assert_eq!(wrong.branch_margin, None);
        }
    }

    #[test]
    fn a_perturbed_start_converges_to_the_exact_pose() {
        let camera = Camera::platform_default();
        let truth = pose([-0.3, 0.25, 7.0], [0.35, -0.2, -1.0]);
        let (hub, rim, _) = scene(&camera, &truth);
        for (dp, tilt_deg) in [(0.03, 5.0f64), (0.08, 10.0), (-0.05, 8.0)] {
            let start = DroguePose::new(
                truth.position * (1.0 + dp) + Vector3::new(0.05, -0.04, 0.0),
                tilted(&truth.axis, tilt_deg.to_radians(), 1.0),
            )
            .unwrap();
            let f = fit(&camera, &hub, &rim, &[start]).unwrap();
            assert_exact(&f, &truth);
            assert_sound(&f);
            assert!(f.iterations <= 15, "{f:?}");
        }
    }

    #[test]
    fn a_distorted_camera_gives_the_exact_pose() {
        let camera = distorted_camera();
        let g = DrogueGeometry::default();
        for truth in [
            pose([0.6, 0.4, 4.0], [-0.3, -0.2, -1.0]),
            pose([-1.2, -0.9, 6.0], [0.4, 0.1, -1.0]),
        ] {
            let (hub, rim, starts) = scene(&camera, &truth);
            let f = fit(&camera, &hub, &rim, &starts).unwrap();
            assert_exact(&f, &truth);
            assert_sound(&f);
            // Any number of points sampled on the circles, seen through the lens.
            let hub = truth
                .inner_circle(&g)
                .project_points(&camera, 41, 0.2)
                .unwrap();
            let rim = truth
                .outer_circle(&g)
                .project_points(&camera, 97, 0.7)
                .unwrap();
            let f = fit(&camera, &hub, &rim, &starts).unwrap();
            assert_exact(&f, &truth);
            assert_eq!((f.hub.unwrap().points, f.rim.unwrap().points), (41, 97));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Exact landmarks of any pose in view: the fit from equation 11's starts is exact.
        #[test]
        fn exact_landmarks_round_trip(
            z in 2.5..25.0f64,
            fu in -0.4..0.4f64,
            fv in -0.3..0.3f64,
            tilt in 0.0..50.0f64,
            azimuth in 0.0..360.0f64,
        ) {
            let camera = Camera::platform_default();
            let truth = tilted_pose([fu * z, fv * z, z], tilt, azimuth);
            let (hub, rim, starts) = scene(&camera, &truth);
            let f = fit(&camera, &hub, &rim, &starts).unwrap();
            prop_assert!((f.position - truth.position).norm() < 1e-9 * z, "{f:?} vs {truth:?}");
            prop_assert!((f.axis - truth.axis).norm() < 1e-9, "{f:?} vs {truth:?}");
            assert_sound(&f);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// Noise, outliers and dropped points anywhere: an error or a sound fit, never a
        /// panic or a NaN.
        #[test]
        fn noisy_input_gives_a_sound_fit_or_an_error(
            z in 2.5..25.0f64,
            fu in -0.4..0.4f64,
            fv in -0.3..0.3f64,
            tilt in 0.0..60.0f64,
            azimuth in 0.0..360.0f64,
            sigma in 0.05..3.0f64,
            outliers in 0usize..8,
            hub_kept in 0usize..17,
            seed in 0u64..1000,
        ) {
            let camera = Camera::platform_default();
            let truth = tilted_pose([fu * z, fv * z, z], tilt, azimuth);
            let (hub, rim, starts) = scene(&camera, &truth);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let hub = jitter(&mut rng, &hub[..hub_kept], sigma);
            let mut rim = jitter(&mut rng, &rim, sigma);
            for p in rim.iter_mut().take(outliers) {
                *p += Vector2::new(25.0, -15.0);
            }
            match fit(&camera, &hub, &rim, &starts) {
                Ok(f) => {
                    assert_sound(&f);
                    let expected = if hub_kept >= 5 { JointFitMode::Both } else { JointFitMode::RimOnly };
                    prop_assert_eq!(f.mode, expected);
                }
                Err(e) => prop_assert!(
                    matches!(e, GeometryError::SingularNormalMatrix(_) | GeometryError::NotConverged { .. }),
                    "{e}"
                ),
            }
        }
    }

    /// The covariance against the spread of 1000 noisy repeats of one frame (Gaussian pixel
    /// noise, seeded): per axis, in total, as the mean NEES, and for the axis.
    #[test]
    fn covariance_matches_monte_carlo() {
        let camera = Camera::platform_default();
        let truth = tilted_pose([0.3, -0.2, 8.0], 25.0, 40.0);
        let (hub, rim, _) = scene(&camera, &truth);
        let sigma = 0.5;
        let repeats = 1000;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut positions, mut axes) = (Vec::new(), Vec::new());
        let (mut predicted, mut predicted_axis) = (Matrix3::zeros(), Matrix3::zeros());
        let (mut nees, mut sigma_sum) = (0.0, 0.0);
        for _ in 0..repeats {
            let (h, r) = (jitter(&mut rng, &hub, sigma), jitter(&mut rng, &rim, sigma));
            let f = fit(&camera, &h, &r, &[truth]).unwrap();
            let e = f.position - truth.position;
            nees += e.dot(&(f.covariance.try_inverse().unwrap() * e));
            predicted += f.covariance;
            predicted_axis += f.axis_covariance;
            sigma_sum += f.sigma_px;
            positions.push(f.position);
            axes.push(f.axis);
        }
        let n = repeats as f64;
        let spread = |v: &[Vector3<f64>]| {
            let mean = v.iter().sum::<Vector3<f64>>() / n;
            let cov = v
                .iter()
                .map(|p| (p - mean) * (p - mean).transpose())
                .sum::<Matrix3<f64>>();
            (mean, cov / (n - 1.0))
        };
        let (mean, sample) = spread(&positions);
        let (_, sample_axis) = spread(&axes);
        predicted /= n;
        predicted_axis /= n;
        let (nees, sigma_mean) = (nees / n, sigma_sum / n);
        let ratios: Vec<f64> = (0..3).map(|i| predicted[(i, i)] / sample[(i, i)]).collect();
        let trace = predicted.trace() / sample.trace();
        let axis_trace = predicted_axis.trace() / sample_axis.trace();
        eprintln!(
            "monte carlo ({repeats} repeats, σ = {sigma} px): predicted/sample variance x {:.3} \
             y {:.3} z {:.3}, trace {trace:.3}, axis trace {axis_trace:.3}, mean NEES {nees:.3}, \
             mean σ̂ {sigma_mean:.4} px, bias {:.2e} m (sd z {:.2e} m)",
            ratios[0],
            ratios[1],
            ratios[2],
            (mean - truth.position).norm(),
            sample[(2, 2)].sqrt()
        );
        for r in ratios.iter().chain([trace, axis_trace].iter()) {
            assert!((r - 1.0).abs() < 0.15, "ratio {r}");
        }
        assert!((nees / 3.0 - 1.0).abs() < 0.15, "mean NEES {nees}");
        assert!(
            (sigma_mean / sigma - 1.0).abs() < 0.05,
            "mean σ̂ {sigma_mean}"
        );
    }

    #[test]
    fn a_hub_with_two_points_gives_a_rim_only_fit() {
        let camera = Camera::platform_default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (hub, rim) = (jitter(&mut rng, &hub, 0.3), jitter(&mut rng, &rim, 0.3));
        let joint = fit(&camera, &hub, &rim, &starts).unwrap();
        let alone = fit(&camera, &hub[..2], &rim, &starts).unwrap();
        assert_eq!(alone.mode, JointFitMode::RimOnly);
        assert!(alone.hub.is_none() && alone.rim.unwrap().points == 32);
        assert_sound(&alone);
        assert!((alone.position - truth.position).norm() < 0.1, "{alone:?}");
        // One conic fixes the pose less well than two; and its two branches fit equally.
        assert!(alone.covariance.trace() > 1.5 * joint.covariance.trace());
        assert!(alone.branch_margin.unwrap() < 1.5, "{alone:?}");
        // The same with the rim: the hub alone, its axis facing the camera.
        let hub_only = fit(&camera, &hub, &rim[..4], &starts).unwrap();
        assert_eq!(hub_only.mode, JointFitMode::HubOnly);
        assert!(hub_only.rim.is_none() && hub_only.axis.dot(&hub_only.position) < 0.0);
        assert_sound(&hub_only);
        assert!(
            (hub_only.position - truth.position).norm() < 0.3,
            "{hub_only:?}"
        );
    }

    #[test]
    fn degenerate_points_are_errors_or_leave_their_circle_out() {
        let camera = Camera::platform_default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        let same = |n: usize| vec![Point2::new(600.0, 400.0); n];
        let line = |n: usize| -> Vec<Point2<f64>> {
            (0..n)
                .map(|i| Point2::new(500.0 + 3.0 * i as f64, 300.0 + 2.0 * i as f64))
                .collect()
        };
        for (h, r) in [
            (same(16), same(32)),
            (line(16), line(32)),
            (same(16), line(32)),
        ] {
            assert_eq!(
                fit(&camera, &h, &r, &starts),
                Err(GeometryError::CollinearPoints)
            );
        }
        assert!(matches!(
            fit(&camera, &hub[..3], &rim[..4], &starts),
            Err(GeometryError::TooFewPoints { needed: 5, got: 3 })
        ));
        assert!(matches!(
            fit(&camera, &[], &[], &starts),
            Err(GeometryError::TooFewPoints { .. })
        ));
        // One degenerate circle is left out.
        let f = fit(&camera, &line(16), &rim, &starts).unwrap();
        assert_eq!(f.mode, JointFitMode::RimOnly);
        assert_sound(&f);
        let f = fit(&camera, &hub, &same(32), &starts).unwrap();
        assert_eq!(f.mode, JointFitMode::HubOnly);
        assert_sound(&f);
    }

    #[test]
    fn a_non_finite_point_is_an_error() {
        let camera = Camera::platform_default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, mut rim, starts) = scene(&camera, &truth);
        rim[3].x = f64::NAN;
        assert!(matches!(
            fit(&camera, &hub, &rim, &starts),
            Err(GeometryError::NonFinitePoint { index: 19, .. })
        ));
        let mut hub = hub;
        rim[3].x = 100.0;
        hub[0].y = f64::INFINITY;
        assert!(matches!(
            fit(&camera, &hub, &rim, &starts),
            Err(GeometryError::NonFinitePoint { index: 0, .. })
        ));
    }

    #[test]
    fn an_unobservable_tilt_is_an_error_not_a_huge_covariance() {
        // One circle exactly head-on on the optical axis: its image does not change to first
        // order with the tilt, so the normal matrix is singular.
        let camera = Camera::platform_default();
        let truth = pose([0.0, 0.0, 8.0], [0.0, 0.0, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        match fit(&camera, &hub, &rim[..2], &starts) {
            Err(GeometryError::SingularNormalMatrix(_)) => {}
            other => panic!("{other:?}"),
        }
        // Both circles fix the tilt head-on too (the rim's centre moves with it).
        let f = fit(&camera, &hub, &rim, &starts).unwrap();
        assert_exact(&f, &truth);
        assert_sound(&f);
    }

    #[test]
    fn bad_starts_and_non_convergence_are_errors() {
        let camera = Camera::platform_default();
        let g = DrogueGeometry::default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        assert!(matches!(
            fit(&camera, &hub, &rim, &[]),
            Err(GeometryError::InconsistentParameters(_))
        ));
        let behind = DroguePose {
            position: Vector3::new(0.0, 0.0, -5.0),
            axis: Vector3::z(),
        };
        let nan = DroguePose {
            position: Vector3::new(f64::NAN, 0.0, 5.0),
            axis: Vector3::z(),
        };
        for start in [behind, nan] {
            assert!(matches!(
                fit(&camera, &hub, &rim, &[start]),
                Err(GeometryError::InconsistentParameters(_))
            ));
            // A bad start beside a good one is skipped.
            assert_exact(
                &fit(&camera, &hub, &rim, &[start, starts[0]]).unwrap(),
                &truth,
            );
        }
        let far = DroguePose::new(truth.position * 1.3, tilted(&truth.axis, 0.3, 0.0)).unwrap();
        let once = JointFitConfig {
            max_iterations: 1,
            ..Default::default()
        };
        assert!(matches!(
            fit_joint(&camera, &g, &hub, &rim, &[far], &once),
            Err(GeometryError::NotConverged { iterations: 1, .. })
        ));
        let accept = JointFitConfig {
            accept_unconverged: true,
            ..once
        };
        let f = fit_joint(&camera, &g, &hub, &rim, &[far], &accept).unwrap();
        assert!(!f.converged && f.iterations == 1);
        assert_sound(&f);
    }

    #[test]
    fn huber_resists_outliers_that_pull_least_squares() {
        let camera = Camera::platform_default();
        let g = DrogueGeometry::default();
        let truth = pose([0.3, -0.1, 9.0], [0.25, 0.3, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (hub, mut rim) = (jitter(&mut rng, &hub, 0.3), jitter(&mut rng, &rim, 0.3));
        // Four neighbouring rim landmarks 12 px outwards (an occluding hose, say).
        let centre = rim.iter().map(|p| p.coords).sum::<Vector2<f64>>() / rim.len() as f64;
        for p in &mut rim[5..9] {
            let out = (p.coords - centre).normalize();
            *p += out * 12.0;
        }
        let huber = fit(&camera, &hub, &rim, &starts).unwrap();
        let squared = JointFitConfig {
            loss: RobustLoss::Squared,
            ..Default::default()
        };
        let plain = fit_joint(&camera, &g, &hub, &rim, &starts, &squared).unwrap();
        let error = |f: &JointFit| (f.position - truth.position).norm();
        assert!(
            error(&huber) < 0.5 * error(&plain),
            "{} vs {}",
            error(&huber),
            error(&plain)
        );
        assert!(huber.rim.unwrap().inliers <= 28 && huber.hub.unwrap().inliers >= 10);
        assert!(
            huber.sigma_px < 0.6 && plain.sigma_px > 1.0,
            "{} {}",
            huber.sigma_px,
            plain.sigma_px
        );
        assert_eq!(plain.threshold_px, None);
        assert_eq!(plain.rim.unwrap().inliers, 32);
        assert_sound(&huber);
        assert_sound(&plain);
        // A fixed threshold does as well.
        let fixed = JointFitConfig {
            loss: RobustLoss::HuberFixed { threshold_px: 1.0 },
            ..Default::default()
        };
        let f = fit_joint(&camera, &g, &hub, &rim, &starts, &fixed).unwrap();
        assert_eq!(f.threshold_px, Some(1.0));
        assert!(error(&f) < 0.5 * error(&plain));
    }

    #[test]
    fn starts_come_from_either_circle_when_one_is_missing() {
        let camera = Camera::platform_default();
        let g = DrogueGeometry::default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let image = truth
            .project(&camera, &g, LandmarkScheme::MajorAxis)
            .unwrap();
        let config = MeasureConfig {
            min_semi_minor_px: 30.0,
            ..Default::default()
        };
        let m = measure(&camera, &g, &config, &image.landmarks, &image.bbox).unwrap();
        assert!(m.inner.is_err());
        let starts = joint_starts(&m, &g);
        assert_eq!(starts.len(), 2);
        let nearest = starts
            .iter()
            .map(|s| (s.position - truth.position).norm())
            .fold(f64::MAX, f64::min);
        assert!(nearest < 1e-8);
        // Head-on the two candidates coincide: one start.
        let head_on = pose([0.0, 0.0, 8.0], [0.0, 0.0, -1.0]);
        let (_, _, starts) = scene(&camera, &head_on);
        assert_eq!(starts.len(), 1);
    }

    #[test]
    fn config_is_validated_field_by_field() {
        let base = JointFitConfig::default();
        let cases: [(JointFitConfig, &str); 7] = [
            (
                JointFitConfig {
                    max_iterations: 0,
                    ..base
                },
                "max_iterations",
            ),
            (
                JointFitConfig {
                    tolerance: f64::NAN,
                    ..base
                },
                "tolerance",
            ),
            (
                JointFitConfig {
                    loss: RobustLoss::Huber { k: 0.0 },
                    ..base
                },
                "loss.huber.k",
            ),
            (
                JointFitConfig {
                    loss: RobustLoss::HuberFixed {
                        threshold_px: f64::INFINITY,
                    },
                    ..base
                },
                "loss.huber_fixed.threshold_px",
            ),
            (
                JointFitConfig {
                    min_sigma_px: 0.0,
                    ..base
                },
                "min_sigma_px",
            ),
            (
                JointFitConfig {
                    min_points_per_circle: 2,
                    ..base
                },
                "min_points_per_circle",
            ),
            (
                JointFitConfig {
                    min_reciprocal_condition: 1.0,
                    ..base
                },
                "min_reciprocal_condition",
            ),
        ];
        for (config, field) in cases {
            match config.validate() {
                Err(GeometryError::InvalidParameter { name, .. }) => assert_eq!(name, field),
                other => panic!("{field}: {other:?}"),
            }
            let camera = Camera::platform_default();
            let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
            let (hub, rim, starts) = scene(&camera, &truth);
            let g = DrogueGeometry::default();
            assert!(fit_joint(&camera, &g, &hub, &rim, &starts, &config).is_err());
        }
        assert_eq!(JointFitMode::Both.to_string(), "both");
        assert_eq!(JointFitMode::HubOnly.name(), "hub-only");
    }

    #[cfg(feature = "serde")]
    #[test]
    fn config_serde_round_trip_defaults_and_unknown_fields() {
        let config = JointFitConfig {
            loss: RobustLoss::HuberFixed { threshold_px: 2.0 },
            max_iterations: 12,
            ..Default::default()
        };
        let json = serde_json::to_string(&config).unwrap();
        assert_eq!(
            serde_json::from_str::<JointFitConfig>(&json).unwrap(),
            config
        );
        let partial: JointFitConfig =
            serde_json::from_str(r#"{"loss": {"huber": {"k": 2.0}}}"#).unwrap();
        assert_eq!(
            partial,
            JointFitConfig {
                loss: RobustLoss::Huber { k: 2.0 },
                ..Default::default()
            }
        );
        let squared: JointFitConfig = serde_json::from_str(r#"{"loss": "squared"}"#).unwrap();
        assert_eq!(squared.loss, RobustLoss::Squared);
        assert_eq!(
            serde_json::from_str::<JointFitConfig>("{}").unwrap(),
            JointFitConfig::default()
        );
        assert!(serde_json::from_str::<JointFitConfig>(r#"{"max_iteration": 3}"#).is_err());
        assert!(
            serde_json::from_str::<JointFitConfig>(r#"{"loss": {"huber": {"c": 1.0}}}"#).is_err()
        );
        // The result serialises too (for the measurement lines).
        let camera = Camera::platform_default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        let f = fit(&camera, &hub, &rim, &starts).unwrap();
        let back: JointFit = serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap();
        assert_eq!(back.mode, f.mode);
        assert!((back.position - f.position).norm() < 1e-12);
    }
}
