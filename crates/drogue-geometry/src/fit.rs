//! Ellipse fitting: the direct least-squares fit and a robust RANSAC variant.
//!
//! [`fit_ellipse`] is Halíř and Flusser's numerically stable form ("Numerically stable direct
//! least squares fitting of ellipses", 1998) of Fitzgibbon, Pilu and Fisher's direct fit: it
//! minimises the algebraic distance under the constraint `4AC − B² = 1`, which always gives
//! an ellipse. The points are first moved to their centroid and scaled to unit RMS radius,
//! which leaves the solution unchanged (the fit is similarity-equivariant) but keeps the
//! scatter matrices well conditioned. It is the method of OpenCV's `fitEllipseDirect`.
//!
//! [`fit_ellipse_ransac`] draws minimal five-point subsets, scores each exact conic by the
//! first-order distance of all points (MSAC), and refits the best consensus with
//! [`fit_ellipse`], for landmarks hit by occlusion.

use nalgebra::{Matrix3, Matrix5, Point2, Vector3, Vector6};
use rand::{Rng, RngExt};

use crate::conic::{Conic, Ellipse};
use crate::error::{GeometryError, Result};

/// A fitted ellipse with its conic and the quality of the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EllipseFit {
    /// Centre, semi-axes and angle.
    pub ellipse: Ellipse,
    /// The fitted conic, normalised (unit Frobenius norm, `A + C > 0`).
    pub conic: Conic,
    /// Root-mean-square first-order (Sampson) distance of the points to the curve, in the
    /// points' units.
    pub rms_residual: f64,
}

/// Centroid-and-scale normalisation of a point set.
#[derive(Debug, Clone, Copy)]
struct Normalization {
    centroid: Point2<f64>,
    /// Multiplies centred coordinates; the normalised points have unit RMS radius.
    scale: f64,
}

impl Normalization {
    fn apply(&self, p: Point2<f64>) -> Point2<f64> {
        Point2::from((p - self.centroid) * self.scale)
    }

    /// The matrix `H` with `normalised = H · original` (homogeneous).
    fn matrix(&self) -> Matrix3<f64> {
        let s = self.scale;
        Matrix3::new(
            s,
            0.0,
            -s * self.centroid.x,
            0.0,
            s,
            -s * self.centroid.y,
            0.0,
            0.0,
            1.0,
        )
    }
}

/// Check a point set for fitting: finite, at least five distinct points, not collinear.
fn validate(points: &[Point2<f64>]) -> Result<Normalization> {
    validate_iter(points.iter().copied())
}

/// [`validate`] of the points `points` yields (it is iterated more than once).
fn validate_iter(points: impl Iterator<Item = Point2<f64>> + Clone) -> Result<Normalization> {
    let (mut n, mut sum) = (0, nalgebra::Vector2::zeros());
    for (index, p) in points.clone().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(GeometryError::NonFinitePoint {
                index,
                x: p.x,
                y: p.y,
            });
        }
        n += 1;
        sum += p.coords;
    }
    if n < 5 {
        return Err(GeometryError::TooFewPoints { needed: 5, got: n });
    }
    let centroid = Point2::from(sum / n as f64);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points.clone() {
        let d = p - centroid;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let mean_square = (sxx + syy) / n as f64;
    if !(mean_square > 0.0) {
        return Err(GeometryError::TooFewPoints { needed: 5, got: 1 });
    }
    let scale = 1.0 / mean_square.sqrt();
    // Distinct points, up to a tolerance far below any pixel measurement.
    let tolerance = 1e-9 / scale;
    let mut distinct: Vec<Point2<f64>> = Vec::with_capacity(5);
    for p in points {
        if distinct.iter().all(|q| (p - q).norm() > tolerance) {
            distinct.push(p);
            if distinct.len() == 5 {
                break;
            }
        }
    }
    if distinct.len() < 5 {
        return Err(GeometryError::TooFewPoints {
            needed: 5,
            got: distinct.len(),
        });
    }
    // Collinearity: the smaller principal spread vanishes relative to the larger.
    let half_trace = 0.5 * (sxx + syy);
    let gap = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (major, minor) = (half_trace + gap, half_trace - gap);
    if minor <= 1e-20 * major {
        return Err(GeometryError::CollinearPoints);
    }
    Ok(Normalization { centroid, scale })
}

/// Direct least-squares ellipse fit (Halíř–Flusser) to five or more points.
///
/// Fails with a clear error on non-finite input, fewer than five distinct points, collinear
/// points, or points that determine no ellipse.
///
/// ```
/// use drogue_geometry::{fit_ellipse, Ellipse};
/// use nalgebra::Point2;
/// let truth = Ellipse::new(Point2::new(320.0, 240.0), 80.0, 35.0, 0.4).unwrap();
/// let points: Vec<_> = (0..16).map(|i| truth.point_at_parameter(i as f64 * 0.39)).collect();
/// let fit = fit_ellipse(&points).unwrap();
/// assert!((fit.ellipse.centre() - truth.centre()).norm() < 1e-9);
/// assert!((fit.ellipse.semi_major() - 80.0).abs() < 1e-9);
/// assert!(fit.rms_residual < 1e-9);
/// ```
pub fn fit_ellipse(points: &[Point2<f64>]) -> Result<EllipseFit> {
    let norm = validate(points)?;
    let conic_normalised = direct_fit_normalised(points.iter().map(|p| norm.apply(*p)))?;
    finish(points, &conic_normalised, &norm)
}

/// The direct fit with a weight per point (the weighted algebraic distance): for
/// iteratively reweighted robust fits, where a point's weight is its robust loss's weight
/// (an outlier's near zero). The residual is the weighted RMS first-order distance.
/// Weights must be finite and ≥ 0, and at least five points must weigh more than zero.
///
/// ```
/// use drogue_geometry::{fit_ellipse_weighted, Ellipse};
/// use nalgebra::Point2;
/// let truth = Ellipse::new(Point2::new(100.0, 80.0), 40.0, 25.0, 0.3).unwrap();
/// let mut points: Vec<_> = (0..24).map(|i| truth.point_at_parameter(i as f64 * 0.26)).collect();
/// points.push(Point2::new(300.0, 300.0)); // an outlier, weighed zero
/// let mut weights = vec![1.0; 24];
/// weights.push(0.0);
/// let fit = fit_ellipse_weighted(&points, &weights).unwrap();
/// assert!((fit.ellipse.centre() - truth.centre()).norm() < 1e-9);
/// assert!(fit_ellipse_weighted(&points, &[1.0; 3]).is_err()); // one weight per point
/// ```
pub fn fit_ellipse_weighted(points: &[Point2<f64>], weights: &[f64]) -> Result<EllipseFit> {
    if weights.len() != points.len() {
        return Err(GeometryError::InconsistentParameters(format!(
            "{} weights for {} points",
            weights.len(),
            points.len()
        )));
    }
    let valid = |w: &f64| w.is_finite() && *w >= 0.0;
    // A branch-free pass first; the search for the culprit only when there is one.
    if !weights
        .iter()
        .fold(true, |all, w| all & w.is_finite() & (*w >= 0.0))
    {
        if let Some(w) = weights.iter().find(|w| !valid(w)) {
            return Err(GeometryError::InvalidParameter {
                name: "weight",
                value: *w,
                expected: "a finite number ≥ 0",
            });
        }
    }
    let kept = points
        .iter()
        .zip(weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(p, w)| (*p, *w));
    let norm = validate_iter(kept.clone().map(|(p, _)| p))?;
    let conic_normalised = direct_fit_weighted(kept.clone().map(|(p, w)| (norm.apply(p), w)))?;
    let (ellipse, conic) = finish_conic(&conic_normalised, &norm)?;
    // The plain and the weighted sums of squared distances, in one pass.
    let (mut count, mut sum_sq, mut sum, mut total) = (0usize, 0.0, 0.0, 0.0);
    for (p, w) in kept {
        let d2 = conic.sampson_distance(p).powi(2);
        count += 1;
        sum_sq += d2;
        sum += w * d2;
        total += w;
    }
    check_residual((sum_sq / count as f64).sqrt())?;
    Ok(EllipseFit {
        ellipse,
        conic,
        rms_residual: (sum / total).sqrt(),
    })
}

/// Ellipse, conic and residual in the original coordinates from the normalised solution.
///
/// The ellipse's parameters are taken from the well-conditioned normalised conic and mapped
/// back by the similarity; converting the pixel-coordinate conic instead would lose digits
/// to cancellation for small ellipses far from the origin.
fn finish(points: &[Point2<f64>], normalised: &Conic, norm: &Normalization) -> Result<EllipseFit> {
    let (ellipse, conic) = finish_conic(normalised, norm)?;
    let sum_sq: f64 = points
        .iter()
        .map(|p| conic.sampson_distance(*p).powi(2))
        .sum();
    let rms_residual = check_residual((sum_sq / points.len() as f64).sqrt())?;
    Ok(EllipseFit {
        ellipse,
        conic,
        rms_residual,
    })
}

/// [`finish`]'s ellipse and conic, without the residual.
fn finish_conic(normalised: &Conic, norm: &Normalization) -> Result<(Ellipse, Conic)> {
    let local = normalised.to_ellipse().map_err(|e| match e {
        GeometryError::DegenerateConic(why) => GeometryError::NotAnEllipse(why),
        other => other,
    })?;
    let ellipse = Ellipse::new(
        norm.centroid + local.centre().coords / norm.scale,
        local.semi_major() / norm.scale,
        local.semi_minor() / norm.scale,
        local.angle(),
    )?;
    let conic = normalised.pull_back(&norm.matrix()).normalized();
    Ok((ellipse, conic))
}

/// `rms_residual` when finite; a conic without gradient at some point is no ellipse fit.
fn check_residual(rms_residual: f64) -> Result<f64> {
    if rms_residual.is_finite() {
        Ok(rms_residual)
    } else {
        Err(GeometryError::NotAnEllipse(
            "the fitted conic has no gradient at some point".into(),
        ))
    }
}

/// The Halíř–Flusser solve on already normalised points.
fn direct_fit_normalised(points: impl Iterator<Item = Point2<f64>>) -> Result<Conic> {
    direct_fit_weighted(points.map(|p| (p, 1.0)))
}

/// The Halíř–Flusser solve on already normalised, weighted points.
fn direct_fit_weighted(points: impl Iterator<Item = (Point2<f64>, f64)>) -> Result<Conic> {
    // Entry by entry: s1 += d1 (w d1)ᵀ, s2 += d1 (w d2)ᵀ, s3 += d2 (w d2)ᵀ.
    let (mut a1, mut a2, mut a3) = ([[0.0; 3]; 3], [[0.0; 3]; 3], [[0.0; 3]; 3]);
    for (p, w) in points {
        let d1 = [p.x * p.x, p.x * p.y, p.y * p.y];
        let d2 = [p.x, p.y, 1.0];
        let (wd1, wd2) = (d1.map(|v| w * v), d2.map(|v| w * v));
        for i in 0..3 {
            for j in 0..3 {
                a1[i][j] += d1[i] * wd1[j];
                a2[i][j] += d1[i] * wd2[j];
                a3[i][j] += d2[i] * wd2[j];
            }
        }
    }
    let matrix = |a: [[f64; 3]; 3]| Matrix3::from_fn(|i, j| a[i][j]);
    let (s1, s2, s3) = (matrix(a1), matrix(a2), matrix(a3));
    let s3_inverse = s3.try_inverse().ok_or(GeometryError::CollinearPoints)?;
    let t = -s3_inverse * s2.transpose();
    let reduced = s1 + s2 * t;
    // Premultiply by the inverse of the constraint matrix C1 = [[0,0,2],[0,-1,0],[2,0,0]].
    let m = Matrix3::from_rows(&[reduced.row(2) * 0.5, -reduced.row(1), reduced.row(0) * 0.5]);
    let scale = m.norm();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(GeometryError::NotAnEllipse(
            "degenerate scatter matrix".into(),
        ));
    }
    let schur = nalgebra::Schur::try_new(m, 1e-15 * scale, 1000)
        .ok_or_else(|| GeometryError::NotAnEllipse("eigen-decomposition failed".into()))?;
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for lambda in schur.complex_eigenvalues().iter() {
        if lambda.im.abs() > 1e-9 * scale {
            continue;
        }
        let Some(a1) = null_vector(&(m - Matrix3::identity() * lambda.re)) else {
            continue;
        };
        // The constraint value 4AC − B² of the unit eigenvector: positive for the ellipse.
        let constraint = 4.0 * a1.x * a1.z - a1.y * a1.y;
        if constraint > 0.0 && best.is_none_or(|(c, _)| constraint > c) {
            best = Some((constraint, a1));
        }
    }
    let (_, a1) = best.ok_or_else(|| {
        GeometryError::NotAnEllipse("no eigenvector satisfies the ellipse constraint".into())
    })?;
    let a2 = t * a1;
    Conic::from_matrix(Conic::from_coefficients([a1.x, a1.y, a1.z, a2.x, a2.y, a2.z]).matrix())
}

/// Unit null vector of a (numerically) rank-2 3×3 matrix: the largest cross product of rows.
fn null_vector(a: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let rows = [
        a.row(0).transpose(),
        a.row(1).transpose(),
        a.row(2).transpose(),
    ];
    let candidates = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ];
    let best = candidates
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let n = best.norm();
    (n > 0.0 && n.is_finite()).then(|| best / n)
}

/// Settings of [`fit_ellipse_ransac`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct RansacConfig {
    /// Most minimal subsets to draw. Fewer are drawn once `confidence` is reached.
    pub max_iterations: usize,
    /// A point is an inlier when its first-order distance to the curve is below this, in the
    /// points' units (pixels for landmarks).
    pub inlier_threshold: f64,
    /// Stop early once a consensus this likely to be outlier-free has been seen (0..1).
    pub confidence: f64,
    /// Fail unless at least this fraction of the points are inliers of the final fit (0..1).
    pub min_inlier_fraction: f64,
}

impl Default for RansacConfig {
    /// 500 subsets at most, a 1.5 px threshold (about 3σ of a half-pixel landmark noise),
    /// 99.9 % confidence, and at least half the points as inliers.
    fn default() -> Self {
        Self {
            max_iterations: 500,
            inlier_threshold: 1.5,
            confidence: 0.999,
            min_inlier_fraction: 0.5,
        }
    }
}

/// The result of a robust fit: the refitted ellipse and which points it kept.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// The direct fit on the final inliers.
    pub fit: EllipseFit,
    /// `inliers[i]` tells whether point `i` was used for the final fit.
    pub inliers: Vec<bool>,
}

impl RobustFit {
    /// How many points are inliers.
    ///
    /// ```
    /// use drogue_geometry::{EllipseFit, RobustFit};
    /// # let fit = drogue_geometry::fit_ellipse(&(0..6).map(|i| nalgebra::Point2::new((i as f64).cos(), (i as f64).sin())).collect::<Vec<_>>()).unwrap();
    /// let r = RobustFit { fit, inliers: vec![true, false, true] };
    /// assert_eq!(r.inlier_count(), 2);
    /// ```
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|i| **i).count()
    }
}

/// Robust ellipse fit: RANSAC (MSAC scoring) over five-point subsets, then direct refits on
/// the consensus set until it is stable. The random source is injected so that results
/// are reproducible for a seeded generator.
///
/// ```
/// use drogue_geometry::{fit_ellipse_ransac, Ellipse, RansacConfig};
/// use nalgebra::Point2;
/// use rand::SeedableRng;
/// let truth = Ellipse::new(Point2::new(100.0, 80.0), 40.0, 25.0, 0.3).unwrap();
/// let mut points: Vec<_> = (0..32).map(|i| truth.point_at_parameter(i as f64 * 0.196)).collect();
/// points[3] = Point2::new(300.0, 10.0); // an occluded landmark, badly predicted
/// points[4] = Point2::new(90.0, 85.0);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
/// let robust = fit_ellipse_ransac(&points, &RansacConfig::default(), &mut rng).unwrap();
/// assert!(!robust.inliers[3] && !robust.inliers[4]);
/// assert!((robust.fit.ellipse.centre() - truth.centre()).norm() < 1e-6);
/// ```
pub fn fit_ellipse_ransac<R: Rng + ?Sized>(
    points: &[Point2<f64>],
    config: &RansacConfig,
    rng: &mut R,
) -> Result<RobustFit> {
    validate_ransac_config(config)?;
    let norm = validate(points)?;
    let n = points.len();
    let normalised: Vec<Point2<f64>> = points.iter().map(|p| norm.apply(*p)).collect();
    let threshold = config.inlier_threshold * norm.scale;
    let threshold_sq = threshold * threshold;

    let mut best: Option<(f64, Conic)> = None;
    let mut needed = config.max_iterations;
    let mut iteration = 0;
    let mut indices: Vec<usize> = (0..n).collect();
    while iteration < needed.min(config.max_iterations) {
        iteration += 1;
        // Partial Fisher–Yates: the first five entries become a uniform random subset.
        for k in 0..5 {
            let j = rng.random_range(k..n);
            indices.swap(k, j);
        }
        let sample = [
            normalised[indices[0]],
            normalised[indices[1]],
            normalised[indices[2]],
            normalised[indices[3]],
            normalised[indices[4]],
        ];
        let Some(conic) = conic_through_five(&sample) else {
            continue;
        };
        if conic.to_ellipse().is_err() {
            continue;
        }
        let mut cost = 0.0;
        let mut inliers = 0usize;
        for p in &normalised {
            let d2 = conic.sampson_distance(*p).powi(2);
            if d2 < threshold_sq {
                inliers += 1;
                cost += d2;
            } else {
                cost += threshold_sq;
            }
        }
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, conic));
            let w = inliers as f64 / n as f64;
            let p_good = w.powi(5);
            needed = if p_good >= 1.0 - 1e-12 {
                iteration
            } else if p_good <= 0.0 {
                config.max_iterations
            } else {
                let k = (1.0 - config.confidence).ln() / (1.0 - p_good).ln();
                k.ceil().clamp(1.0, config.max_iterations as f64) as usize
            };
        }
    }
    let (_, mut conic) = best.ok_or_else(|| {
        GeometryError::NotAnEllipse(format!(
            "none of {iteration} five-point subsets determined an ellipse"
        ))
    })?;

    // Refit on the consensus until it stops changing.
    let mut inliers = vec![false; n];
    for _ in 0..5 {
        let next: Vec<bool> = normalised
            .iter()
            .map(|p| conic.sampson_distance(*p).powi(2) < threshold_sq)
            .collect();
        let count = next.iter().filter(|b| **b).count();
        if count < 5 {
            break;
        }
        let stable = next == inliers;
        inliers = next;
        if stable {
            break;
        }
        let subset: Vec<Point2<f64>> = normalised
            .iter()
            .zip(&inliers)
            .filter_map(|(p, keep)| keep.then_some(*p))
            .collect();
        match direct_fit_normalised(subset.into_iter()) {
            Ok(refit) if refit.to_ellipse().is_ok() => conic = refit.normalized(),
            _ => break,
        }
    }
    let count = inliers.iter().filter(|b| **b).count();
    let needed_inliers = ((config.min_inlier_fraction * n as f64).ceil() as usize).max(5);
    if count < needed_inliers {
        return Err(GeometryError::NotAnEllipse(format!(
            "only {count} of {n} points agree with one ellipse within {} (need {needed_inliers})",
            config.inlier_threshold
        )));
    }
    let kept: Vec<Point2<f64>> = points
        .iter()
        .zip(&inliers)
        .filter_map(|(p, keep)| keep.then_some(*p))
        .collect();
    let fit = finish(&kept, &conic, &norm)?;
    Ok(RobustFit { fit, inliers })
}

/// Check every value of a RANSAC configuration.
pub(crate) fn validate_ransac_config(config: &RansacConfig) -> Result<()> {
    if config.max_iterations == 0 {
        return Err(GeometryError::InvalidParameter {
            name: "max_iterations",
            value: 0.0,
            expected: "at least 1",
        });
    }
    crate::error::require_positive("inlier_threshold", config.inlier_threshold)?;
    for (name, v) in [
        ("confidence", config.confidence),
        ("min_inlier_fraction", config.min_inlier_fraction),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(GeometryError::InvalidParameter {
                name,
                value: v,
                expected: "a number in [0, 1]",
            });
        }
    }
    Ok(())
}

/// The conic through five points: the null vector of the 5×6 design matrix, from its signed
/// 5×5 minors (exact where the points are in general position).
fn conic_through_five(points: &[Point2<f64>; 5]) -> Option<Conic> {
    let rows: Vec<[f64; 6]> = points
        .iter()
        .map(|p| [p.x * p.x, p.x * p.y, p.y * p.y, p.x, p.y, 1.0])
        .collect();
    let mut coefficients = Vector6::zeros();
    for skip in 0..6 {
        let minor = Matrix5::from_fn(|r, c| rows[r][if c < skip { c } else { c + 1 }]);
        let sign = if skip % 2 == 0 { 1.0 } else { -1.0 };
        coefficients[skip] = sign * minor.determinant();
    }
    let norm = coefficients.norm();
    if !(norm.is_finite() && norm > 1e-14) {
        return None;
    }
    let c = coefficients / norm;
    Some(Conic::from_coefficients([c[0], c[1], c[2], c[3], c[4], c[5]]).normalized())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn sample(e: &Ellipse, n: usize, start: f64, span: f64) -> Vec<Point2<f64>> {
        (0..n)
            .map(|i| e.point_at_parameter(start + span * i as f64 / n as f64))
            .collect()
    }

    #[test]
    fn exact_points_give_the_exact_ellipse_at_many_scales_and_shapes() {
        for (scale, ratio, angle) in [
            (3.0, 0.9, 0.1),
            (50.0, 0.05, -1.2),
            (600.0, 0.999999, 0.0),
            (0.01, 0.5, 2.0),
            (1e4, 0.3, 1.57),
        ] {
            let e = Ellipse::new(Point2::new(640.0, 480.0), scale, scale * ratio, angle).unwrap();
            let fit = fit_ellipse(&sample(&e, 16, 0.3, std::f64::consts::TAU)).unwrap();
            let tol = 1e-8 * scale;
            assert!(
                (fit.ellipse.centre() - e.centre()).norm() < tol,
                "{scale} {ratio}"
            );
            assert!((fit.ellipse.semi_major() - e.semi_major()).abs() < tol);
            assert!((fit.ellipse.semi_minor() - e.semi_minor()).abs() < tol);
        }
    }

    #[test]
    fn partial_arcs_are_fitted() {
        let e = Ellipse::new(Point2::new(10.0, 20.0), 30.0, 12.0, 0.7).unwrap();
        let fit = fit_ellipse(&sample(&e, 8, 1.0, 1.5)).unwrap();
        assert!((fit.ellipse.centre() - e.centre()).norm() < 1e-7);
    }

    #[test]
    fn bad_point_sets_are_refused_with_the_right_error() {
        let p = |x: f64, y: f64| Point2::new(x, y);
        assert_eq!(
            fit_ellipse(&[p(0.0, 0.0), p(1.0, 0.0), p(0.0, 1.0), p(1.0, 1.0)]),
            Err(GeometryError::TooFewPoints { needed: 5, got: 4 })
        );
        let repeated = vec![
            p(1.0, 1.0),
            p(2.0, 1.0),
            p(1.0, 1.0),
            p(2.0, 1.0),
            p(1.0, 2.0),
            p(1.0, 2.0),
        ];
        assert_eq!(
            fit_ellipse(&repeated),
            Err(GeometryError::TooFewPoints { needed: 5, got: 3 })
        );
        let line: Vec<_> = (0..10).map(|i| p(i as f64, 2.0 * i as f64 + 1.0)).collect();
        assert_eq!(fit_ellipse(&line), Err(GeometryError::CollinearPoints));
        let same = vec![p(3.0, 3.0); 8];
        assert!(matches!(
            fit_ellipse(&same),
            Err(GeometryError::TooFewPoints { .. })
        ));
        let mut nan = line.clone();
        nan[4].y = f64::NAN;
        assert!(matches!(
            fit_ellipse(&nan),
            Err(GeometryError::NonFinitePoint { index: 4, .. })
        ));
        // Points on a hyperbola: the direct fit still returns an ellipse (its guarantee) or a
        // clear error; never a panic or a non-finite ellipse.
        let hyperbola: Vec<_> = (1..12).map(|i| p(i as f64, 10.0 / i as f64)).collect();
        if let Ok(fit) = fit_ellipse(&hyperbola) {
            assert!(fit.ellipse.semi_major().is_finite());
        }
        // Two clusters on a line pair: a degenerate conic.
        let pair = vec![
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(2.0, 0.0),
            p(3.0, 0.0),
            p(0.0, 1.0),
            p(0.0, 2.0),
            p(0.0, 3.0),
        ];
        if let Ok(fit) = fit_ellipse(&pair) {
            assert!(fit.ellipse.semi_minor() > 0.0);
        }
    }

    #[test]
    fn ransac_rejects_outliers_that_pull_the_direct_fit_off() {
        let e = Ellipse::new(Point2::new(200.0, 150.0), 60.0, 45.0, -0.4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let noise = Normal::new(0.0, 0.3).unwrap();
        let mut points: Vec<_> = sample(&e, 32, 0.0, std::f64::consts::TAU)
            .into_iter()
            .map(|p| p + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect();
        // A probe occludes a quarter of the rim: those landmarks collapse towards the probe.
        for p in points.iter_mut().take(8) {
            *p = Point2::new(p.x * 0.8 + 10.0, p.y * 0.9 + 30.0);
        }
        let direct = fit_ellipse(&points).unwrap();
        let robust = fit_ellipse_ransac(&points, &RansacConfig::default(), &mut rng).unwrap();
        let err_direct = (direct.ellipse.centre() - e.centre()).norm();
        let err_robust = (robust.fit.ellipse.centre() - e.centre()).norm();
        assert!(err_robust < 0.5, "robust centre error {err_robust}");
        assert!(
            err_direct > 5.0 * err_robust,
            "direct {err_direct} robust {err_robust}"
        );
        // Every displaced landmark that is off the true rim by more than 2 px is rejected.
        for (p, inlier) in points.iter().zip(&robust.inliers).take(8) {
            if e.distance_to(*p) > 2.0 {
                assert!(!inlier, "{p:?} kept");
            }
        }
        assert!(robust.inlier_count() >= 22);
    }

    #[test]
    fn ransac_is_reproducible_for_a_seed() {
        let e = Ellipse::new(Point2::new(0.0, 0.0), 10.0, 7.0, 0.2).unwrap();
        let mut points = sample(&e, 16, 0.0, std::f64::consts::TAU);
        points[0] = Point2::new(50.0, 50.0);
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            fit_ellipse_ransac(&points, &RansacConfig::default(), &mut rng).unwrap()
        };
        assert_eq!(run(5), run(5));
    }

    #[test]
    fn ransac_refuses_points_without_a_consensus() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 100.0).unwrap();
        let points: Vec<_> = (0..20)
            .map(|_| Point2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect();
        let config = RansacConfig {
            inlier_threshold: 0.01,
            ..Default::default()
        };
        assert!(matches!(
            fit_ellipse_ransac(&points, &config, &mut rng),
            Err(GeometryError::NotAnEllipse(_))
        ));
        let bad = RansacConfig {
            confidence: 1.5,
            ..Default::default()
        };
        assert!(fit_ellipse_ransac(&points, &bad, &mut rng).is_err());
    }

    #[test]
    fn five_point_conic_passes_through_its_points() {
        let e = Ellipse::new(Point2::new(0.1, -0.2), 1.3, 0.6, 0.9).unwrap();
        let pts = [0.1, 1.2, 2.0, 3.9, 5.1].map(|t| e.point_at_parameter(t));
        let c = conic_through_five(&pts).unwrap();
        for p in pts {
            assert!(c.evaluate(p).abs() < 1e-12);
        }
        let back = c.to_ellipse().unwrap();
        assert!((back.semi_major() - 1.3).abs() < 1e-9);
    }
}
