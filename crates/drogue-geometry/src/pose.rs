//! The pose of a circle of known radius from its image ellipse.
//!
//! Two independent constructions give the same two candidate poses:
//!
//! * [`chen_huang`]: the paper's method (section V-A, Algorithm 1 steps 1–6, after Chen and
//!   Huang, "Vision-based circle pose determination with a direct geometric interpretation").
//! * [`closed_form`]: the eigen-decomposition formula of DESIGN §5, used as a test oracle.
//!
//! Both take the *viewing cone* `Q = Kᵀ C K` of the ellipse (see [`viewing_cone`]): the
//! quadric of all rays from the optical centre G through the ellipse, in normalised camera
//! coordinates. Each candidate is a centre in metres and a unit normal that faces the camera
//! (`n·c < 0`). The true one of the two is chosen elsewhere (two coaxial circles, see
//! [`crate::measure()`]).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::camera::Camera;
use crate::conic::Conic;
use crate::error::{GeometryError, Result, require_positive};

/// One candidate pose of a circle in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CirclePose {
    /// Centre of the circle, metres, camera frame (`z > 0`).
    pub centre: Vector3<f64>,
    /// Unit normal of the circle's plane, pointing to the camera's side (`normal·centre < 0`).
    pub normal: Vector3<f64>,
}

impl CirclePose {
    /// Orient: centre in front of the camera, normal towards it.
    fn oriented(mut centre: Vector3<f64>, mut normal: Vector3<f64>) -> Self {
        if centre.z < 0.0 {
            centre = -centre;
            normal = -normal;
        }
        if normal.dot(&centre) > 0.0 {
            normal = -normal;
        }
        Self {
            centre,
            normal: normal.normalize(),
        }
    }

    fn is_finite(&self) -> bool {
        self.centre
            .iter()
            .chain(self.normal.iter())
            .all(|v| v.is_finite())
    }
}

/// The viewing cone `Q = Kᵀ C K` of an image conic given in *ideal* (undistorted) pixels.
///
/// ```
/// use drogue_geometry::{viewing_cone, Camera, Ellipse};
/// use nalgebra::{Point2, Vector3};
/// let cam = Camera::platform_default();
/// let e = Ellipse::new(Point2::new(639.5, 479.5), 133.333, 133.333, 0.0).unwrap();
/// let q = viewing_cone(&cam, &e.conic());
/// // The ray to the rim point (0.1, 0, 1) lies on the cone.
/// let x = Vector3::new(0.1, 0.0, 1.0);
/// assert!(x.dot(&(q.matrix() * x)).abs() < 1e-6);
/// ```
pub fn viewing_cone(camera: &Camera, image_conic: &Conic) -> Conic {
    image_conic.pull_back(&camera.k()).normalized()
}

/// The cone's principal axes: `λ1 ≥ λ2 > 0 > λ3`, `v3` its axis of symmetry with `v3.z > 0`.
#[derive(Debug, Clone, Copy)]
struct ConeAxes {
    lambda: [f64; 3],
    v: [Vector3<f64>; 3],
}

fn cone_axes(cone: &Conic) -> Result<ConeAxes> {
    let m = cone.matrix();
    if m.iter().any(|v| !v.is_finite()) {
        return Err(GeometryError::NoCirclePose("non-finite cone".into()));
    }
    let eig = SymmetricEigen::new(m);
    let mut idx = [0usize, 1, 2];
    let mut values = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    let positives = values.iter().filter(|l| **l > 0.0).count();
    let sign = match positives {
        2 => 1.0,
        1 => -1.0,
        _ => {
            return Err(GeometryError::NoCirclePose(format!(
                "the cone's eigenvalues {values:?} do not have the signature of a real ellipse"
            )));
        }
    };
    for v in &mut values {
        *v *= sign;
    }
    idx.sort_by(|a, b| values[*b].total_cmp(&values[*a]));
    let lambda = [values[idx[0]], values[idx[1]], values[idx[2]]];
    let scale = lambda[0].abs().max(lambda[2].abs());
    if !(lambda[1] > 1e-13 * scale && lambda[2] < -1e-13 * scale) {
        return Err(GeometryError::NoCirclePose(format!(
            "degenerate viewing cone (eigenvalues {lambda:?})"
        )));
    }
    let column = |i: usize| -> Vector3<f64> { eig.eigenvectors.column(idx[i]).into_owned() };
    let v1 = column(0);
    let mut v3 = column(2);
    if v3.z < 0.0 {
        v3 = -v3;
    }
    // Right-handed basis.
    let v2 = v3.cross(&v1);
    Ok(ConeAxes {
        lambda,
        v: [v1, v2, v3],
    })
}

/// The closed form of DESIGN §5: with `Q`'s eigenvalues `λ1 ≥ λ2 > 0 > λ3` and eigenvectors
/// `V`, `g = √((λ1−λ2)/(λ1−λ3))`, `h = √((λ2−λ3)/(λ1−λ3))`, the candidates (s = ±1) are
/// `n = V·[s·g, 0, −h]` and `c = V·[s·λ3·g, 0, −λ1·h]·r/√(−λ1·λ3)`.
///
/// ```
/// use drogue_geometry::{closed_form, viewing_cone, Camera, Circle3};
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let truth = Circle3::new(Vector3::new(0.4, -0.2, 6.0), Vector3::new(0.3, 0.2, -1.0), 0.3).unwrap();
/// let cone = viewing_cone(&cam, &truth.image_conic(&cam).unwrap());
/// let [a, b] = closed_form(&cone, 0.3).unwrap();
/// let best = if (a.centre - truth.centre).norm() < (b.centre - truth.centre).norm() { a } else { b };
/// assert!((best.centre - truth.centre).norm() < 1e-9 * 6.0);
/// assert!((best.normal - truth.normal).norm() < 1e-9);
/// ```
pub fn closed_form(cone: &Conic, radius: f64) -> Result<[CirclePose; 2]> {
    require_positive("radius", radius)?;
    let ConeAxes { lambda, v } = cone_axes(cone)?;
    let [l1, l2, l3] = lambda;
    let g = ((l1 - l2) / (l1 - l3)).max(0.0).sqrt();
    let h = ((l2 - l3) / (l1 - l3)).max(0.0).sqrt();
    let k = radius / (-l1 * l3).sqrt();
    let candidate = |s: f64| {
        let normal = v[0] * (s * g) - v[2] * h;
        let centre = (v[0] * (s * l3 * g) - v[2] * (l1 * h)) * k;
        CirclePose::oriented(centre, normal)
    };
    let poses = [candidate(1.0), candidate(-1.0)];
    if poses.iter().all(CirclePose::is_finite) {
        Ok(poses)
    } else {
        Err(GeometryError::NonFiniteResult("closed-form circle pose"))
    }
}

/// The intermediate quantities of the Chen–Huang construction, for inspection and plots.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChenHuang {
    /// The largest apex angle θm of the viewing cone (radians).
    pub apex_angle: f64,
    /// The ellipse points p, q subtending the LAA, on the normalised image plane `z = 1`.
    pub p: Vector3<f64>,
    /// See `p`.
    pub q: Vector3<f64>,
    /// The chord b–c of the ellipse in the plane through the LAA's bisector perpendicular to
    /// the LAA plane (`b·u = c·u = 0`): the image of a diameter of the circle.
    pub b: Vector3<f64>,
    /// See `b`.
    pub c: Vector3<f64>,
    /// The rotation `R = [w, v, u]` from the imagined frame to the camera frame (equation 7):
    /// `v` bisects the LAA, `u` lies in the LAA plane perpendicular to `v`, `w = v × u` is
    /// normal to the LAA plane.
    pub rotation: Matrix3<f64>,
    /// The two candidate poses in the camera frame (equation 8).
    pub candidates: [CirclePose; 2],
}

/// The paper's circle pose (Algorithm 1, steps 2–6) from the viewing cone of a fitted ellipse.
///
/// 2. **LAA.** The largest apex angle of the cone lies in the plane of its axis v3 and its
///    direction of widest opening v2 (DESIGN §5). Where that plane cuts the ellipse are p
///    and q (the roots of the cone's quadratic in the plane), and the cosine theorem on
///    the triangle G p q, in its numerically stable half-angle form, gives θm. (The plane
///    is taken from the cone's principal axes rather than by searching pairs of ellipse
///    points, which is slower and only approximate.)
/// 3. **R = [w, v, u]**: v = v3 bisects the angle pGq, u = v2 lies in the LAA plane
///    perpendicular to it (along `p̂ − q̂`), w = v × u is normal to the LAA plane.
/// 4. **b, c**: the ellipse points with `b·u = c·u = 0`; the back-projection plane of bc
///    bisects the LAA, so bc is the image of a diameter BC (length 2r) of the circle.
/// 5. **Imagined frame.** In the plane (w, v) the circle's diameter BC is a segment from
///    ray Gb to ray Gc through the point M where the bisector meets the circle, and the
///    chord PQ through M, perpendicular to that plane, has half-length `|GM|·tan(θm/2)`,
///    so `|OM|² + (|GM| tan(θm/2))² = r²`. With α, β the angles of Gb, Gc from the
///    bisector and φ the direction of BC, this gives
///    `cos(2φ + α − β) = 2 sin α sin β / tan²(θm/2) − cos(α + β)`: two solutions, the
///    two-fold ambiguity, and `|GM| = 2r / (sin α / cos(φ+α) + sin β / cos(φ−β))`.
/// 6. **Equation 8**: `O = R·O'`, `n = R·n'`.
///
/// ```
/// use drogue_geometry::{chen_huang, closed_form, viewing_cone, Camera, Circle3};
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let truth = Circle3::new(Vector3::new(-0.5, 0.3, 8.0), Vector3::new(-0.4, 0.1, -1.0), 0.12).unwrap();
/// let cone = viewing_cone(&cam, &truth.image_conic(&cam).unwrap());
/// let ch = chen_huang(&cone, 0.12).unwrap();
/// let cf = closed_form(&cone, 0.12).unwrap();
/// for pose in ch.candidates {
///     let nearest = cf.iter().map(|p| (p.centre - pose.centre).norm()).fold(f64::MAX, f64::min);
///     assert!(nearest < 1e-9 * 8.0);
/// }
/// ```
pub fn chen_huang(cone: &Conic, radius: f64) -> Result<ChenHuang> {
    require_positive("radius", radius)?;
    let q_matrix = cone.matrix();
    let axes = cone_axes(cone)?;
    let [_, v2, v3] = axes.v;
    // The cone's bilinear form, signed so that it is negative inside the cone.
    let sign = axes_sign(&axes, &q_matrix);
    let form = |x: &Vector3<f64>, y: &Vector3<f64>| sign * x.dot(&(q_matrix * y));

    // Step 2: the LAA lies in the plane of the cone's axis v3 and its widest direction v2;
    // its generators are where that plane cuts the cone, p and q their image points.
    // Both chords below are solved against the same axis v, so that θm and α, β share
    // its rounding: their difference decides the tilt of a near head-on circle.
    let (v, u) = (v3, v2);
    let (t_p, t_q) = chord(&form, &v, &u).ok_or_else(|| {
        GeometryError::NoCirclePose("the LAA plane does not cut the ellipse in two points".into())
    })?;
    let (dp, dq) = (v + u * t_p, v + u * t_q);
    if !(dp.z > 0.0 && dq.z > 0.0) {
        return Err(GeometryError::NoCirclePose(
            "the ellipse's viewing cone reaches behind the camera".into(),
        ));
    }
    let (p, q) = (dp / dp.z, dq / dq.z);
    // The cosine theorem on triangle G p q, in its half-angle form (`acos` of the law of
    // cosines loses half the digits at the small apex angles of a distant drogue).
    let (p_unit, q_unit) = (p.normalize(), q.normalize());
    let apex_angle = 2.0 * (p_unit - q_unit).norm().atan2((p_unit + q_unit).norm());

    // Step 3: the imagined frame: v bisects the LAA (the cone is symmetric about the
    // plane ⊥ u through v3), u ∥ p̂ − q̂, w = v × u.
    let w = v.cross(&u);
    let rotation = Matrix3::from_columns(&[w, v, u]);

    // Step 4: b and c, where the plane ⊥ u through G cuts the cone: X = v + t·w.
    let (t_b, t_c) = chord(&form, &v, &w).ok_or_else(|| {
        GeometryError::NoCirclePose(
            "the bisecting plane does not cut the ellipse in two points".into(),
        )
    })?;
    let (dir_b, dir_c) = (v + w * t_b, v + w * t_c);
    let (b, c) = (dir_b / dir_b.z, dir_c / dir_c.z);
    let alpha = t_b.atan(); // angle of Gb from the bisector towards +w
    let beta = -t_c.atan(); // angle of Gc from the bisector towards −w

    // Step 5: the diameter BC in the (w, v) plane of the imagined frame.
    let tan_half = (0.5 * apex_angle).tan();
    let k = (2.0 * alpha.sin() * beta.sin() / (tan_half * tan_half) - (alpha + beta).cos())
        .clamp(-1.0, 1.0);
    let spread_angle = k.acos();
    let candidate = |sign: f64| -> Result<CirclePose> {
        let phi = 0.5 * (sign * spread_angle - alpha + beta);
        let (cb, cc) = ((phi + alpha).cos(), (phi - beta).cos());
        if !(cb > 0.0 && cc > 0.0) {
            return Err(GeometryError::NoCirclePose(
                "the diameter does not meet both rays in front of the camera".into(),
            ));
        }
        let (ab, ac) = (alpha.sin() / cb, beta.sin() / cc);
        let gm = 2.0 * radius / (ab + ac);
        let s_centre = 0.5 * gm * (ab - ac);
        let (sin_phi, cos_phi) = phi.sin_cos();
        // O' and n' in imagined coordinates (along w, along v, along u).
        let centre_imagined = Vector3::new(s_centre * cos_phi, gm + s_centre * sin_phi, 0.0);
        let normal_imagined = Vector3::new(-sin_phi, cos_phi, 0.0);
        // Step 6, equation 8.
        Ok(CirclePose::oriented(
            rotation * centre_imagined,
            rotation * normal_imagined,
        ))
    };
    let candidates = [candidate(1.0)?, candidate(-1.0)?];
    if !candidates.iter().all(CirclePose::is_finite) || !apex_angle.is_finite() {
        return Err(GeometryError::NonFiniteResult("Chen–Huang circle pose"));
    }
    Ok(ChenHuang {
        apex_angle,
        p,
        q,
        b,
        c,
        rotation,
        candidates,
    })
}

/// Where the plane through G spanned by `axis` (inside the cone) and `direction` cuts the
/// cone: the roots `t+ > 0 > t−` of `form(axis + t·direction) = 0`.
fn chord(
    form: &impl Fn(&Vector3<f64>, &Vector3<f64>) -> f64,
    axis: &Vector3<f64>,
    direction: &Vector3<f64>,
) -> Option<(f64, f64)> {
    let (q_aa, q_ad, q_dd) = (
        form(axis, axis),
        form(axis, direction),
        form(direction, direction),
    );
    let discriminant = q_ad * q_ad - q_dd * q_aa;
    if !(q_dd > 0.0 && q_aa < 0.0 && discriminant > 0.0) {
        return None;
    }
    let root = discriminant.sqrt();
    // The larger-magnitude root directly, the other from the product t+·t− = q_aa/q_dd:
    // no cancellation.
    let (plus, minus) = if q_ad <= 0.0 {
        let t_plus = (-q_ad + root) / q_dd;
        (t_plus, q_aa / (q_dd * t_plus))
    } else {
        let t_minus = (-q_ad - root) / q_dd;
        (q_aa / (q_dd * t_minus), t_minus)
    };
    Some((plus, minus))
}

/// +1 or −1 so that the cone's quadratic form is negative inside (along its axis).
fn axes_sign(axes: &ConeAxes, q: &Matrix3<f64>) -> f64 {
    let axis = axes.v[2];
    if axis.dot(&(q * axis)) < 0.0 {
        1.0
    } else {
        -1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Circle3;
    use proptest::prelude::*;

    fn pose_strategy() -> impl Strategy<Value = Circle3> {
        (
            2.5..25.0f64,
            -0.45..0.45f64,
            -0.34..0.34f64,
            0.0..40.0f64,
            0.0..360.0f64,
            0.05..0.5f64,
        )
            .prop_map(|(z, fu, fv, tilt_deg, azimuth_deg, radius)| {
                // Anywhere in a 1280×960 view (half-angles ≈ 25.6°, 19.8°): x/z ≤ 0.48, y/z ≤ 0.36.
                let centre = Vector3::new(fu * z, fv * z, z);
                let normal = crate::tilted(
                    &-centre.normalize(),
                    tilt_deg.to_radians(),
                    azimuth_deg.to_radians(),
                );
                Circle3::new(centre, normal, radius).unwrap()
            })
    }

    fn nearest<'a>(poses: &'a [CirclePose; 2], truth: &Circle3) -> &'a CirclePose {
        let d =
            |p: &CirclePose| (p.centre - truth.centre).norm() + (p.normal - truth.normal).norm();
        if d(&poses[0]) <= d(&poses[1]) {
            &poses[0]
        } else {
            &poses[1]
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn both_constructions_agree_and_recover_the_truth(truth in pose_strategy()) {
            let cam = Camera::platform_default();
            let cone = viewing_cone(&cam, &truth.image_conic(&cam).unwrap());
            let ch = chen_huang(&cone, truth.radius).unwrap();
            let cf = closed_form(&cone, truth.radius).unwrap();
            let range = truth.centre.norm();
            // Within about 0.5° of facing the line of sight the tilt is the square root of a
            // rounding-limited difference (λ1 − λ2 in the closed form, θm/2 − α in
            // Chen–Huang), so either normal is fixed only to ~1e-8 (20 000 such poses: at
            // most 6.5e-9 and 7.3e-10, 1.3e-8 exactly head-on); elsewhere they agree to 1e-9.
            let separation = (ch.candidates[0].normal - ch.candidates[1].normal).norm();
            let normal_tolerance = if separation > 1e-2 { 1e-9 } else { 1e-9 + 8.0 * f64::EPSILON.sqrt() };
            for pose in &ch.candidates {
                let twin = nearest(&cf, &Circle3 { centre: pose.centre, normal: pose.normal, radius: 1.0 });
                prop_assert!((twin.centre - pose.centre).norm() <= 1e-9 * range);
                prop_assert!((twin.normal - pose.normal).norm() <= normal_tolerance, "sep {separation:e} dn {:e} tol {normal_tolerance:e}", (twin.normal - pose.normal).norm());
            }
            let best = nearest(&ch.candidates, &truth);
            prop_assert!((best.centre - truth.centre).norm() <= 1e-9 * range, "{:?} vs {:?}", best, truth);
            prop_assert!((best.normal - truth.normal).norm() <= 1e-8);
        }

        /// Project a circle of known pose, sample points on it (not on the ellipse), fit,
        /// and recover the pose.
        #[test]
        fn sampled_points_fitted_recover_the_pose(truth in pose_strategy(), phase in 0.0..6.3f64, count in 6usize..40) {
            let cam = Camera::platform_default();
            let points = truth.project_points(&cam, count, phase).unwrap();
            let fit = crate::fit_ellipse(&points).unwrap();
            let cone = viewing_cone(&cam, &fit.conic);
            let ch = chen_huang(&cone, truth.radius).unwrap();
            let best = nearest(&ch.candidates, &truth);
            let range = truth.centre.norm();
            prop_assert!((best.centre - truth.centre).norm() <= 1e-9 * range, "{:?} vs {:?}", best, truth);
            prop_assert!((best.normal - truth.normal).norm() <= 1e-7);
        }

        #[test]
        fn the_laa_is_the_largest_angle_between_generators(truth in pose_strategy()) {
            let cam = Camera::platform_default();
            let conic = truth.image_conic(&cam).unwrap();
            let cone = viewing_cone(&cam, &conic);
            let ch = chen_huang(&cone, truth.radius).unwrap();
            // Brute force over pairs of ellipse points.
            let e = conic.to_ellipse().unwrap();
            let rays: Vec<Vector3<f64>> = (0..180)
                .map(|i| {
                    let p = cam.normalize_ideal(e.point_at_parameter(i as f64 * std::f64::consts::TAU / 180.0));
                    Vector3::new(p.x, p.y, 1.0).normalize()
                })
                .collect();
            let mut widest = 0.0f64;
            for a in &rays {
                for b in &rays {
                    widest = widest.max(a.dot(b).clamp(-1.0, 1.0).acos());
                }
            }
            prop_assert!(widest <= ch.apex_angle + 1e-12);
            prop_assert!(ch.apex_angle - widest < 2e-3 * ch.apex_angle);
            // p, q, b, c lie on the ellipse; b, c in the plane ⊥ u.
            let u = ch.rotation.column(2).into_owned();
            for x in [ch.p, ch.q, ch.b, ch.c] {
                let pixel = cam.ideal_from_normalized(nalgebra::Point2::new(x.x, x.y));
                prop_assert!(conic.sampson_distance(pixel) < 1e-6);
            }
            prop_assert!(ch.b.dot(&u).abs() < 1e-9 && ch.c.dot(&u).abs() < 1e-9);
            prop_assert!((ch.rotation.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn head_on_candidates_merge_without_nan() {
        let cam = Camera::platform_default();
        let truth = Circle3::new(Vector3::new(0.0, 0.0, 10.0), -Vector3::z(), 0.3).unwrap();
        let cone = viewing_cone(&cam, &truth.image_conic(&cam).unwrap());
        for poses in [
            chen_huang(&cone, 0.3).unwrap().candidates,
            closed_form(&cone, 0.3).unwrap(),
        ] {
            for p in poses {
                // Head-on, the tilt grows as the square root of rounding in the conic; the
                // position stays within the 1e-9 relative target.
                assert!((p.centre - truth.centre).norm() < 1e-9 * 10.0);
                assert!((p.normal - truth.normal).norm() < 1e-6);
            }
        }
    }

    #[test]
    fn cones_of_non_ellipses_are_refused() {
        let hyperbola = Conic::from_coefficients([1.0, 0.0, -1.0, 0.0, 0.0, -1.0]);
        let cam = Camera::platform_default();
        let cone = viewing_cone(&cam, &hyperbola);
        // A hyperbola's cone has the same signature as a circle's (a real ellipse's cone cut
        // by another plane), but its axis is not in front of the camera here: either way, no
        // panic and no NaN.
        if let Ok(ch) = chen_huang(&cone, 1.0) {
            assert!(ch.candidates.iter().all(CirclePose::is_finite));
        }
        let imaginary = Conic::from_coefficients([1.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        assert!(chen_huang(&viewing_cone(&cam, &imaginary), 1.0).is_err());
        assert!(closed_form(&viewing_cone(&cam, &imaginary), 1.0).is_err());
        assert!(closed_form(&viewing_cone(&cam, &imaginary), -1.0).is_err());
    }
}
