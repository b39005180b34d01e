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

use nalgebra::{Matrix3, Point2, Vector3};

use crate::camera::Camera;
use crate::error::{GeometryError, Result};
use crate::measure::{CircleMeasurement, DrogueGeometry, DrogueMeasurement};
use crate::pose::CirclePose;
use crate::truth::DroguePose;

use residual::{Problem, State, observations, same_pose, usable};
use solve::{
    ABANDON_DECREMENT, Rival, StartFit, finish, fit_from, min_threshold, noise_variance,
    robust_cost,
};

mod residual;
mod solve;
#[cfg(test)]
mod tests;

/// The largest value [`JointFit::branch_margin`] takes: the other branch's cost over a best
/// cost that is zero to rounding (exact points).
pub const BRANCH_MARGIN_CAP: f64 = 1e12;

/// Number of fitted parameters: hub centre (3) + axis on the sphere (2).
const PARAMETERS: usize = 5;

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
