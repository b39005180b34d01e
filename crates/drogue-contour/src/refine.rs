//! One contour refined: edge search along the normals of the current ellipse, a robust
//! refit, the band narrowed, repeated.

use drogue_geometry::nalgebra::{Point2, Vector2};
use drogue_geometry::{Camera, Ellipse, fit_ellipse_weighted};
use image::GrayImage;

use crate::profile::{Edge, LinearLight, Pick, Polarity, Profile, round_index};
use crate::{ContourConfig, ContourError};

/// A contour measured in the image.
#[derive(Debug, Clone, PartialEq)]
pub struct RefinedContour {
    /// The ellipse fitted to the kept edge points, ideal (undistorted) pixels.
    pub ellipse: Ellipse,
    /// The kept edge points, observed pixels of the image (what the geometry measures).
    pub points: Vec<Point2<f64>>,
    /// Normals searched in the last round.
    pub normals: usize,
    /// Share of the last round's normals whose edge point was kept.
    pub inlier_share: f64,
    /// RMS distance of the kept points to the ellipse, pixels.
    pub rms_px: f64,
    /// The arc of the contour the kept points cover, degrees (360 less the widest gap).
    pub arc_deg: f64,
}

/// An observed pixel for an ideal one (the camera's distortion applied).
fn observed(camera: &Camera, ideal: Point2<f64>) -> Point2<f64> {
    match camera.distortion() {
        Some(d) => camera.ideal_from_normalized(d.distort(camera.normalize_ideal(ideal))),
        None => ideal,
    }
}

/// An ellipse's points, outward normals and radii of curvature by parameter.
#[derive(Debug, Clone, Copy)]
struct Frames {
    centre: Point2<f64>,
    a: f64,
    b: f64,
    /// The sine and cosine of the ellipse's angle.
    sa: f64,
    ca: f64,
}

impl Frames {
    fn new(e: &Ellipse) -> Self {
        let (sa, ca) = e.angle().sin_cos();
        Self {
            centre: e.centre(),
            a: e.semi_major(),
            b: e.semi_minor(),
            sa,
            ca,
        }
    }

    /// The point at parameter `t`, its outward unit normal and its radius of curvature.
    #[inline]
    fn at(&self, t: f64) -> (Point2<f64>, Vector2<f64>, f64) {
        let Self { a, b, sa, ca, .. } = *self;
        let (s, c) = t.sin_cos();
        let rotate = |x: f64, y: f64| Vector2::new(ca * x - sa * y, sa * x + ca * y);
        let point = self.centre + rotate(a * c, b * s);
        let normal = rotate(b * c, a * s);
        let length = normal.norm();
        let q = a * a * s * s + b * b * c * c;
        let radius = q.powf(1.5) / (a * b);
        (point, normal / length, radius)
    }
}

/// The ellipse's perimeter (Ramanujan's second approximation).
fn perimeter(e: &Ellipse) -> f64 {
    let (a, b) = (e.semi_major(), e.semi_minor());
    let h = ((a - b) / (a + b)).powi(2);
    std::f64::consts::PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()))
}

/// The median of `v` (the upper of the middle two), 0 for none; `keys` is scratch.
fn median(v: &[f64], keys: &mut Vec<i64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    // `f64::total_cmp`'s order, as integers.
    let key = |x: f64| {
        let bits = x.to_bits() as i64;
        bits ^ (((bits >> 63) as u64) >> 1) as i64
    };
    let unkey = |k: i64| f64::from_bits((k ^ (((k >> 63) as u64) >> 1) as i64) as u64);
    keys.clear();
    keys.extend(v.iter().map(|&x| key(x)));
    let mid = keys.len() / 2;
    let (_, m, _) = keys.select_nth_unstable(mid);
    unkey(*m)
}

/// One edge point of a round: where, the parameter of its normal, and the edge's blur.
#[derive(Debug, Clone, Copy)]
struct Found {
    ideal: Point2<f64>,
    t: f64,
    sigma: f64,
}

/// Of a silhouette's two edges on a normal (brighter and darker outward), the one to
/// follow: in the first round the outer one, later the one nearer the fit, when it is at
/// least `share` of the stronger; otherwise the other. A painted band just inside the rim
/// steps the other way from the rim against the background, and is often the stronger
/// edge in grey.
fn either(a: Edge, b: Edge, first: bool, share: f64) -> Edge {
    let preferred_is_a = if first {
        a.offset >= b.offset
    } else {
        a.offset.abs() <= b.offset.abs()
    };
    let (preferred, other) = if preferred_is_a { (a, b) } else { (b, a) };
    let strongest = a.strength.abs().max(b.strength.abs());
    if preferred.strength.abs() >= share * strongest {
        preferred
    } else {
        other
    }
}

/// Search the normals of `ellipse`, `spacing` apart, within `band` for the edge of
/// `polarity`, sampling `tails` further for the blurred edge's gradient: the number of
/// normals, the edges found in `found`.
fn search(
    light: &LinearLight,
    camera: &Camera,
    ellipse: &Ellipse,
    polarity: Polarity,
    (band, tails, spacing, first): (f64, f64, f64, bool),
    config: &ContourConfig,
    (profile, found): (&mut Profile, &mut Vec<Found>),
) -> usize {
    let normals =
        round_index(perimeter(ellipse) / spacing).clamp(config.min_normals, config.max_normals);
    let distortion = camera.distortion();
    let map = |p: Point2<f64>| match &distortion {
        Some(d) => camera.ideal_from_normalized(d.distort(camera.normalize_ideal(p))),
        None => p,
    };
    let to_image: Option<&dyn Fn(Point2<f64>) -> Point2<f64>> = match distortion {
        Some(_) => Some(&map),
        None => None,
    };
    // The rim is the drogue's silhouette: its outermost strong edge; the hub's opening its
    // strongest. After the first round, the edge nearest the fit (the one it follows).
    let share = config.silhouette_share;
    let pick = match (polarity, first) {
        (Polarity::Either, true) => Pick::Outermost { share },
        (_, true) => Pick::Strongest,
        (_, false) => Pick::Nearest { share },
    };
    // The peak is looked for within the band; the samples reach past it by the blurred
    // edge's tails, so that its centroid is whole wherever the peak lies.
    let reach = band + tails;
    let (step, min_gradient) = (config.step_px, config.min_gradient);
    let frames = Frames::new(ellipse);
    found.clear();
    for k in 0..normals {
        let t = k as f64 * std::f64::consts::TAU / normals as f64;
        let (origin, normal, radius) = frames.at(t);
        if !profile.sample(light, origin, normal, reach, step, to_image) {
            continue;
        }
        let correct = |e: Option<Edge>| {
            e.map(|mut e| {
                if config.curvature_correction {
                    // The blurred curved edge's gradient sits σ²/2R towards the
                    // centre of curvature.
                    e.offset += e.sigma * e.sigma / (2.0 * radius.max(1.0));
                }
                e
            })
        };
        let edge = match polarity {
            Polarity::DarkInside => {
                correct(profile.edge(1.0, reach, band, step, min_gradient, pick))
            }
            Polarity::BrightInside => {
                correct(profile.edge(-1.0, reach, band, step, min_gradient, pick))
            }
            Polarity::Either => {
                let (a, b) = profile.edges(reach, band, step, min_gradient, pick);
                match (correct(a), correct(b)) {
                    (Some(a), Some(b)) => Some(either(a, b, first, share)),
                    (a, b) => a.or(b),
                }
            }
        };
        if let Some(edge) = edge {
            found.push(Found {
                ideal: origin + normal * edge.offset,
                t,
                sigma: edge.sigma,
            });
        }
    }
    normals
}

/// Buffers of the robust fit, reused between rounds.
#[derive(Debug, Default)]
struct FitBuffers {
    weights: Vec<f64>,
    keys: Vec<i64>,
}

/// Tukey-weighted refits of an ellipse to `points`, starting from `start`'s distances:
/// the fit and the robust standard deviation, each point's distance to the fit in
/// `residuals`.
fn robust_fit(
    points: &[Point2<f64>],
    start: &Ellipse,
    config: &ContourConfig,
    residuals: &mut Vec<f64>,
    buffers: &mut FitBuffers,
) -> Result<(Ellipse, f64), ContourError> {
    let mut conic = start.conic();
    let mut ellipse = *start;
    let weights = &mut buffers.weights;
    weights.clear();
    weights.resize(points.len(), 1.0);
    residuals.clear();
    residuals.resize(points.len(), 0.0);
    let mut sigma = f64::INFINITY;
    for _ in 0..4 {
        for (r, p) in residuals.iter_mut().zip(points) {
            *r = conic.sampson_distance(*p);
        }
        // Robust σ from the median distance (1.4826 × MAD of a distance centred on 0),
        // never below a hundredth of a pixel (exact points).
        sigma = (1.4826 * median(residuals, &mut buffers.keys)).max(0.01);
        let c = config.tukey * sigma;
        for (w, r) in weights.iter_mut().zip(residuals.iter()) {
            let u = r / c;
            *w = if u < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 };
        }
        let fit =
            fit_ellipse_weighted(points, weights).map_err(|e| ContourError::Fit(e.to_string()))?;
        conic = fit.conic;
        ellipse = fit.ellipse;
    }
    for (r, p) in residuals.iter_mut().zip(points) {
        *r = conic.sampson_distance(*p);
    }
    Ok((ellipse, sigma))
}

/// The arc covered by points at parameters `t` (radians, any order): 360° less the widest
/// gap, degrees.
fn arc_deg(mut t: Vec<f64>) -> f64 {
    if t.len() < 2 {
        return 0.0;
    }
    t.sort_by(f64::total_cmp);
    let tau = std::f64::consts::TAU;
    let mut widest = t[0] + tau - t[t.len() - 1];
    for w in t.windows(2) {
        widest = widest.max(w[1] - w[0]);
    }
    (tau - widest).to_degrees()
}

/// The contour near `start` (an ellipse in ideal pixels, e.g. fitted to the network's
/// landmarks) measured in `image`: edge points along its normals, a robust refit, the band
/// narrowed and the search repeated ([`ContourConfig::rounds`]). Errors when too few points
/// are kept, they cover too short an arc, or the ellipse moves too far from `start`; the
/// caller then keeps the network's contour.
///
/// ```
/// use drogue_contour::{ContourConfig, Polarity, refine_contour};
/// use drogue_geometry::{Camera, Ellipse, nalgebra::Point2};
/// let blank = image::GrayImage::from_pixel(100, 100, image::Luma([128]));
/// let start = Ellipse::new(Point2::new(50.0, 50.0), 30.0, 20.0, 0.3).unwrap();
/// let e = refine_contour(&blank, &Camera::platform_default(), &start, Polarity::Either, &ContourConfig::default());
/// assert!(e.unwrap_err().to_string().contains("too few edge points"));
/// ```
pub fn refine_contour(
    image: &GrayImage,
    camera: &Camera,
    start: &Ellipse,
    polarity: Polarity,
    config: &ContourConfig,
) -> Result<RefinedContour, ContourError> {
    config.validate()?;
    let (a, b) = (start.semi_major(), start.semi_minor());
    if !(b >= config.min_semi_minor_px
        && a.is_finite()
        && start.centre().x.is_finite()
        && start.centre().y.is_finite())
    {
        return Err(ContourError::Start(format!(
            "an ellipse of semi-axes {a:.1} × {b:.1} px (at least {} px)",
            config.min_semi_minor_px
        )));
    }
    if image.width() < 4 || image.height() < 4 {
        return Err(ContourError::Start(format!(
            "a {}×{} image",
            image.width(),
            image.height()
        )));
    }
    let light = LinearLight::new(image, config.gamma);
    let mut profile = Profile::default();
    let mut found = Vec::new();
    let mut points = Vec::new();
    let mut residuals = Vec::new();
    let mut kept: Vec<usize> = Vec::new();
    let mut scratch = Vec::new();
    let mut buffers = FitBuffers::default();
    let mut band = (config.band_share * a).clamp(config.band_min_px, config.band_max_px);
    let mut ellipse = *start;
    let mut last_normals = None;
    // How far a blurred edge's gradient reaches past its peak: 3 of its σ (from the
    // round before; at first a blur of 1 px), at least 1.5 px.
    let mut tails = 3.0;
    for round in 0..config.rounds {
        // The first round, in the widest band, only brings the ellipse within a pixel or
        // so: a quarter of the normals do.
        let spacing = if round == 0 && config.rounds > 1 {
            4.0 * config.spacing_px
        } else {
            config.spacing_px
        };
        let normals = search(
            &light,
            camera,
            &ellipse,
            polarity,
            (band, tails, spacing, round == 0),
            config,
            (&mut profile, &mut found),
        );
        if found.len() < config.min_inliers {
            return Err(ContourError::TooFewPoints {
                normals,
                found: found.len(),
                inliers: 0,
                needed: config.min_inliers,
            });
        }
        points.clear();
        points.extend(found.iter().map(|f| f.ideal));
        let (fit, sigma) = robust_fit(&points, &ellipse, config, &mut residuals, &mut buffers)?;
        let keep = (config.inlier_sigmas * sigma).max(config.inlier_min_px);
        kept.clear();
        kept.extend((0..points.len()).filter(|&i| residuals[i] <= keep));
        if kept.len() < config.min_inliers {
            return Err(ContourError::TooFewPoints {
                normals,
                found: found.len(),
                inliers: kept.len(),
                needed: config.min_inliers,
            });
        }
        band = (config.narrow_sigmas * sigma)
            .max(config.narrow_min_px)
            .min(band);
        scratch.clear();
        scratch.extend(kept.iter().map(|&i| found[i].sigma));
        tails = (3.0 * median(&scratch, &mut buffers.keys)).clamp(1.5, 12.0);
        ellipse = fit;
        last_normals = Some(normals);
    }
    // The buffers hold the last round's normals, points and distances.
    let Some(normals) = last_normals else {
        return Err(ContourError::Setting {
            field: "rounds",
            expected: "at least 1",
        });
    };
    let arc = arc_deg(kept.iter().map(|&i| found[i].t).collect());
    if arc < config.min_arc_deg {
        return Err(ContourError::ArcTooShort {
            arc_deg: arc,
            min_deg: config.min_arc_deg,
        });
    }
    let moved = [
        (ellipse.centre() - start.centre()).norm(),
        (ellipse.semi_major() - a).abs(),
        (ellipse.semi_minor() - b).abs(),
    ]
    .into_iter()
    .fold(0.0, f64::max);
    let max_px = config.max_move_share * a + 2.0;
    if !(moved <= max_px) {
        return Err(ContourError::MovedTooFar {
            moved_px: moved,
            max_px,
        });
    }
    let rms = (kept.iter().map(|&i| residuals[i].powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    if !(rms <= config.max_rms_px) {
        return Err(ContourError::Noisy {
            rms_px: rms,
            max_px: config.max_rms_px,
        });
    }
    let allowed = |axis: f64| {
        config
            .max_axis_change_px
            .max(config.max_axis_change_share * axis)
    };
    let changes = [
        ((ellipse.semi_major() - a).abs(), allowed(a)),
        ((ellipse.semi_minor() - b).abs(), allowed(b)),
    ];
    for (changed, max_px) in changes {
        if !(changed <= max_px) {
            return Err(ContourError::SizeChanged {
                changed_px: changed,
                max_px,
            });
        }
    }
    Ok(RefinedContour {
        ellipse,
        points: kept.iter().map(|&i| observed(camera, points[i])).collect(),
        normals,
        inlier_share: kept.len() as f64 / normals as f64,
        rms_px: rms,
        arc_deg: arc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_of_a_circle_points_out_with_its_radius() {
        let e =
            Ellipse::new(Point2::new(10.0, 20.0), 5.0, 5.0, 0.7).unwrap_or_else(|e| panic!("{e}"));
        for t in [0.0, 1.0, 2.5, 4.0] {
            let (p, n, r) = Frames::new(&e).at(t);
            assert!(((p - e.centre()).norm() - 5.0).abs() < 1e-12);
            assert!(((p - e.centre()).normalize() - n).norm() < 1e-12);
            assert!((r - 5.0).abs() < 1e-12);
        }
        // An ellipse's curvature radius: b²/a at the major axis' end, a²/b at the minor's.
        let e =
            Ellipse::new(Point2::new(0.0, 0.0), 4.0, 2.0, 0.0).unwrap_or_else(|e| panic!("{e}"));
        assert!((Frames::new(&e).at(0.0).2 - 1.0).abs() < 1e-12);
        assert!((Frames::new(&e).at(std::f64::consts::FRAC_PI_2).2 - 8.0).abs() < 1e-12);
        assert!((perimeter(&e) - 19.376_8).abs() < 1e-3);
    }

    #[test]
    fn the_arc_is_360_less_the_widest_gap() {
        let quarter: Vec<f64> = (0..=90).map(|d| f64::from(d).to_radians()).collect();
        assert!((arc_deg(quarter) - 90.0).abs() < 1e-9);
        let whole: Vec<f64> = (0..360).map(|d| f64::from(d).to_radians()).collect();
        assert!((arc_deg(whole) - 359.0).abs() < 1e-9);
        assert_eq!(arc_deg(vec![1.0]), 0.0);
    }
}
