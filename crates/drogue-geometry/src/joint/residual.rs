//! The residual of the joint fit: the observations, the fitted state, the Sampson distance
//! to a circle's image conic and its exact gradient, and the [`Problem`] that holds them
//! (see the notes of the parent module).

use nalgebra::{Point2, Vector3, Vector5};

use super::PARAMETERS;
use crate::camera::Camera;
use crate::error::{GeometryError, Result};
use crate::measure::DrogueGeometry;
use crate::projection::orthonormal_basis;
use crate::truth::DroguePose;

/// Two poses closer than this (relative position, axis angle in radians) are one minimum.
const SAME_POSE: f64 = 1e-6;

/// One point, undistorted: the normalised ray `(x, y, 1)` and its squared length.
#[derive(Debug, Clone, Copy)]
pub(super) struct Observation {
    ray: [f64; 3],
    ray2: f64,
}

/// Undistort and check the points; `offset` is added to error indices.
pub(super) fn observations(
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
pub(super) fn usable(points: &[Observation], min_points: usize) -> Result<()> {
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
pub(super) struct State {
    pub(super) centre: [f64; 3],
    pub(super) axis: [f64; 3],
}

impl State {
    pub(super) fn from_pose(pose: &DroguePose) -> Self {
        let n = pose.axis.norm();
        Self {
            centre: [pose.position.x, pose.position.y, pose.position.z],
            axis: [pose.axis.x / n, pose.axis.y / n, pose.axis.z / n],
        }
    }

    pub(super) fn centre(&self) -> Vector3<f64> {
        Vector3::from(self.centre)
    }

    pub(super) fn axis(&self) -> Vector3<f64> {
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
    pub(super) fn stepped(&self, step: &Vector5<f64>, tangent: &[[f64; 3]; 2]) -> Self {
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

    pub(super) fn same_as(&self, other: &Self) -> bool {
        let (a, b) = (self.centre(), other.centre());
        (a - b).norm() <= SAME_POSE * a.norm() && angle(&self.axis(), &other.axis()) <= SAME_POSE
    }
}

pub(super) fn same_pose(a: &DroguePose, b: &DroguePose) -> bool {
    State::from_pose(a).same_as(&State::from_pose(b))
}

fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Two unit vectors spanning the plane tangent to the unit sphere at `axis`.
pub(super) fn tangent_basis(axis: &[f64; 3]) -> [[f64; 3]; 2] {
    let (t1, t2) = orthonormal_basis(&Vector3::from(*axis));
    [[t1.x, t1.y, t1.z], [t2.x, t2.y, t2.z]]
}

#[inline]
pub(super) fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The points of the circles in use and what is known of the drogue and the camera.
pub(super) struct Problem {
    pub(super) hub: Vec<Observation>,
    pub(super) rim: Vec<Observation>,
    /// `[1/fx, 1/fy]`: normalised to ideal pixel units.
    inv_f: [f64; 2],
    hub_radius2: f64,
    rim_radius2: f64,
    depth: f64,
}

impl Problem {
    pub(super) fn new(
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

    pub(super) fn count(&self) -> usize {
        self.hub.len() + self.rim.len()
    }

    /// Finite, each used circle in front of the camera and its plane not through it.
    pub(super) fn valid(&self, state: &State) -> bool {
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
    pub(super) fn residuals(&self, state: &State, out: &mut Vec<f64>) -> bool {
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
    pub(super) fn linearise(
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
