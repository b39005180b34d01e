//! The solver of the joint fit: Levenberg–Marquardt from one start with Huber weights, the
//! normal equations, the robust cost and threshold, the noise estimate and the covariance
//! (see the notes of the parent module).

use nalgebra::{Matrix3, Matrix5, SymmetricEigen, Vector3, Vector5};

use super::residual::{Problem, State, dot, tangent_basis};
use super::{CircleFitStats, JointFit, JointFitConfig, JointFitMode, PARAMETERS, RobustLoss};
use crate::error::{GeometryError, Result};

/// Consistency factor of the median absolute deviation at Gaussian noise.
const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// An axis covariance with a larger trace (rad²) says the points do not determine the axis:
/// one circle seen head-on, whose image changes only to second order with its tilt. No
/// linearised covariance of a unit vector means anything there.
const MAX_AXIS_VARIANCE: f64 = 1.0;

/// Huber's estimate of the per-point noise variance σ̂² of `Cov = σ̂²(JᵀJ)⁻¹` (module notes):
/// `K²·[Σψ(rᵢ)²/(N − 5)]/m²`, at least `min_sigma²`.
pub(super) fn noise_variance(residuals: &[f64], t: Option<f64>, min_sigma: f64) -> Result<f64> {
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

pub(super) fn robust_cost(residuals: &[f64], threshold: Option<f64>) -> f64 {
    residuals.iter().map(|r| rho(*r, threshold)).sum()
}

/// One start's fit: the final state with its residuals and Jacobian.
pub(super) struct StartFit {
    pub(super) state: State,
    pub(super) tangent: [[f64; 3]; 2],
    pub(super) residuals: Vec<f64>,
    pub(super) jacobian: Vec<[f64; PARAMETERS]>,
    pub(super) threshold: Option<f64>,
    pub(super) iterations: usize,
    pub(super) converged: bool,
    /// Stopped early as a clearly worse minimum than a rival's.
    pub(super) abandoned: bool,
    /// The last Gauss–Newton decrement relative to the cost.
    pub(super) stationarity: f64,
    pub(super) last_step: f64,
}

/// The best fit so far, against which a later start may be abandoned.
pub(super) struct Rival<'a> {
    pub(super) residuals: &'a [f64],
    pub(super) threshold: Option<f64>,
}

/// A later start whose cost is this much above the best's is a worse minimum...
const ABANDON_RATIO: f64 = 1.01;
/// ... and is stopped once the Gauss–Newton model gives less than this fraction of its cost
/// still to gain: its cost, and so the branch margin, is then known to about this precision.
pub(super) const ABANDON_DECREMENT: f64 = 1e-3;

/// The adaptive Huber threshold is held once an iteration changes it by less than this.
const THRESHOLD_SETTLED: f64 = 0.02;

/// Levenberg–Marquardt with IRLS Huber weights from one start.
pub(super) fn fit_from(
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

pub(super) fn min_threshold(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Noise estimate, covariance and the checks that every output is finite and sound.
pub(super) fn finish(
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
