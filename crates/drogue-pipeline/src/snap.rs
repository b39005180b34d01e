//! Snapping a rim ellipse to the image's edge: the landmark networks place the rim where
//! the box says it is (a box 8 % too large gives a rim about 7 % too large), so the box's
//! scale error becomes the measurement's depth error. The rim is an edge against the sky
//! wherever a dark canopy panel meets it; along rays from the ellipse's centre the
//! strongest step near the predicted rim marks it, and an ellipse fitted to those steps
//! corrects the scale.

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{Ellipse, fit_ellipse};
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Settings of [`snap_rim`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RimSnap {
    /// Search band along each ray, as a share of the predicted rim's radius on that ray:
    /// the edge is looked for from `1 − band` to `1 + band` of it. Default 0.15 (the
    /// refiners' boxes are within about 10 % of the rim's size).
    pub band: f64,
    /// Rays from the centre. Default 64.
    pub rays: usize,
    /// The least step, in grey levels per pixel, that counts as an edge. Default 4.
    pub min_step: f64,
    /// The least share of the rays that must find an edge on the fitted ellipse (within
    /// `max_residual`) for the snap to be used. Default 0.4.
    pub min_share: f64,
    /// Largest distance, in pixels, of an edge point from the fitted ellipse for it to
    /// count (at least; it grows by 2 % of the rim's radius). Default 1.0.
    pub max_residual: f64,
    /// The display gamma that encoded the grey levels; steps are looked for in light.
    /// A blurred edge is steepest at its true place in light, not in gamma-encoded grey,
    /// where the steepest point moves towards the dark side (for a dark canopy on bright
    /// sky, inside the rim). Default 2.2 (1: the grey levels are light).
    pub gamma: f64,
}

impl RimSnap {
    /// The defaults, as a constant (for constant refinement settings).
    ///
    /// ```
    /// assert_eq!(drogue_pipeline::RimSnap::DEFAULT, Default::default());
    /// ```
    pub const DEFAULT: Self = Self {
        band: 0.15,
        rays: 64,
        min_step: 4.0,
        min_share: 0.4,
        max_residual: 1.0,
        gamma: DEFAULT_GAMMA,
    };
}

impl Default for RimSnap {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The most rays a snap casts: each is a few hundred samples; more only costs time.
pub const MAX_SNAP_RAYS: usize = 4096;

impl RimSnap {
    /// Checks every value's range; `Err` names the first field out of it (relative to the
    /// settings) and what it must be.
    ///
    /// ```
    /// use drogue_pipeline::RimSnap;
    /// assert!(RimSnap::DEFAULT.validate().is_ok());
    /// let e = RimSnap { rays: 0, ..RimSnap::DEFAULT }.validate().unwrap_err();
    /// assert!(e.starts_with("rays: must be 8 to 4096"), "{e}");
    /// assert!(RimSnap { band: -1.0, ..RimSnap::DEFAULT }.validate().unwrap_err().starts_with("band"));
    /// ```
    pub fn validate(&self) -> Result<(), String> {
        let bad = |field: &str, expected: &str, got: String| {
            Err(format!("{field}: must be {expected}, got {got}"))
        };
        if !(self.band.is_finite() && self.band > 0.0 && self.band < 1.0) {
            return bad(
                "band",
                "above 0 and below 1 (a share of the radius)",
                drogue_data::readable(self.band),
            );
        }
        if !(8..=MAX_SNAP_RAYS).contains(&self.rays) {
            return bad(
                "rays",
                &format!("8 to {MAX_SNAP_RAYS}"),
                self.rays.to_string(),
            );
        }
        if !(self.min_step.is_finite() && self.min_step >= 0.0) {
            return bad(
                "min_step",
                "a number ≥ 0 (grey levels per pixel)",
                drogue_data::readable(self.min_step),
            );
        }
        if !(self.min_share.is_finite() && (0.0..=1.0).contains(&self.min_share)) {
            return bad(
                "min_share",
                "in [0, 1]",
                drogue_data::readable(self.min_share),
            );
        }
        if !(self.max_residual.is_finite() && self.max_residual > 0.0) {
            return bad(
                "max_residual",
                "a positive number of pixels",
                drogue_data::readable(self.max_residual),
            );
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0 && self.gamma <= 10.0) {
            return bad(
                "gamma",
                "above 0 and at most 10",
                drogue_data::readable(self.gamma),
            );
        }
        Ok(())
    }
}

/// Grey levels back to light on the 0–255 scale, for a display gamma `gamma`.
fn linear_table(gamma: f64) -> [f64; 256] {
    let mut table = [0.0; 256];
    for (v, t) in table.iter_mut().enumerate() {
        *t = 255.0 * (v as f64 / 255.0).powf(gamma);
    }
    table
}

/// The default gamma's table, made once (256 powers cost a tenth of a snap).
static DEFAULT_LINEAR: std::sync::LazyLock<[f64; 256]> =
    std::sync::LazyLock::new(|| linear_table(DEFAULT_GAMMA));

/// [`RimSnap::gamma`]'s default.
const DEFAULT_GAMMA: f64 = 2.2;

/// Bilinear value at `(x, y)` in light (grey levels through `linear`), `None` outside the
/// image.
fn sample(image: &GrayImage, linear: &[f64; 256], x: f64, y: f64) -> Option<f64> {
    let (w, h) = (image.width() as f64, image.height() as f64);
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (xi, yi) = (x0 as u32, y0 as u32);
    let x1 = (xi + 1).min(image.width() - 1);
    let y1 = (yi + 1).min(image.height() - 1);
    let p = |x: u32, y: u32| linear[usize::from(image.get_pixel(x, y).0[0])];
    let top = p(xi, yi) * (1.0 - fx) + p(x1, yi) * fx;
    let bottom = p(xi, y1) * (1.0 - fx) + p(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

/// The strongest step along each ray near `rim`, as image points.
fn edge_points(image: &GrayImage, rim: &Ellipse, snap: &RimSnap) -> Vec<Point2<f64>> {
    let own;
    let linear = if snap.gamma == DEFAULT_GAMMA {
        &*DEFAULT_LINEAR
    } else {
        own = linear_table(snap.gamma);
        &own
    };
    let centre = rim.centre();
    let mut points = Vec::with_capacity(snap.rays);
    let mut profile = Vec::new();
    for k in 0..snap.rays {
        let on_rim = rim.point_at_parameter(k as f64 * std::f64::consts::TAU / snap.rays as f64);
        let d = on_rim - centre;
        let radius = d.norm();
        if radius < 2.0 {
            continue;
        }
        // Half-pixel steps along the ray, at most 32 (a near drogue's rim is a wide
        // edge: coarser steps find it as well, and cost no more than a far one's).
        let step = 0.5 / radius;
        let n = ((2.0 * snap.band / step).ceil() as usize).clamp(6, 32);
        let s0 = 1.0 - snap.band;
        let ds = 2.0 * snap.band / n as f64;
        profile.clear();
        profile.extend((0..=n).map_while(|i| {
            let s = s0 + i as f64 * ds;
            sample(image, linear, centre.x + s * d.x, centre.y + s * d.y)
        }));
        if profile.len() != n + 1 {
            continue;
        }
        // Central differences, in grey levels per pixel.
        let per_pixel = 1.0 / (2.0 * ds * radius);
        let grad = |i: usize| (profile[i + 1] - profile[i - 1]) * per_pixel;
        let Some((best, g)) = (1..n)
            .map(|i| (i, grad(i).abs()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            continue;
        };
        if g < snap.min_step {
            continue;
        }
        // Sub-sample peak of the step (a parabola through the three gradients).
        let offset = if best > 1 && best + 1 < n {
            let (a, b, c) = (grad(best - 1).abs(), g, grad(best + 1).abs());
            let denominator = a - 2.0 * b + c;
            if denominator < 0.0 {
                (0.5 * (a - c) / denominator).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        } else {
            0.0
        };
        let s = s0 + (best as f64 + offset) * ds;
        points.push(Point2::new(centre.x + s * d.x, centre.y + s * d.y));
    }
    points
}

/// The rim ellipse snapped to the image's edge near `rim`, or `None` when too few rays
/// find an edge that one ellipse explains (a washed-out or occluded rim), the snapped
/// ellipse leaves the search band, or the settings are out of range (`band` in (0, 1),
/// at least 6 rays, `gamma` > 0).
///
/// ```
/// use drogue_geometry::{Ellipse, nalgebra::Point2};
/// let mut img = image::GrayImage::from_pixel(120, 120, image::Luma([220]));
/// for (x, y, p) in img.enumerate_pixels_mut() {
///     if (x as f64 - 60.0).hypot(y as f64 - 60.0) < 30.0 { p.0 = [90]; }
/// }
/// // A rim predicted 8 % too large snaps back to the disc's edge.
/// let predicted = Ellipse::new(Point2::new(60.0, 60.0), 32.4, 32.4, 0.0).unwrap();
/// let snapped = drogue_pipeline::snap_rim(&img, &predicted, &Default::default()).unwrap();
/// assert!((snapped.semi_major() - 30.0).abs() < 0.8, "{snapped:?}");
/// ```
pub fn snap_rim(image: &GrayImage, rim: &Ellipse, snap: &RimSnap) -> Option<Ellipse> {
    if !(snap.band > 0.0 && snap.band < 1.0 && snap.rays >= 6 && snap.gamma > 0.0) {
        return None;
    }
    let mut points = edge_points(image, rim, snap);
    let needed = (snap.min_share * snap.rays as f64).ceil() as usize;
    let tolerance = snap.max_residual + 0.02 * rim.semi_major();
    // Fit, drop the points far from the fit (the hose, a wing edge), fit again.
    let mut snapped = None;
    for _ in 0..4 {
        if points.len() < needed.max(6) {
            return None;
        }
        let fit = fit_ellipse(&points).ok()?;
        let before = points.len();
        // Sampson's first-order distance: exact enough this near the curve, and a
        // fraction of the cost of the exact one.
        points.retain(|p| fit.conic.sampson_distance(*p) <= tolerance);
        if points.len() == before {
            snapped = Some(fit.ellipse);
            break;
        }
    }
    let snapped = snapped?;
    let size = |e: &Ellipse| (e.semi_major() * e.semi_minor()).sqrt();
    let scale = size(&snapped) / size(rim);
    let shift = (snapped.centre() - rim.centre()).norm() / size(rim);
    ((scale - 1.0).abs() <= snap.band && shift <= snap.band).then_some(snapped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dark disc of radius `r` on bright sky, blurred over about `blur` pixels in light
    /// and gamma-encoded (2.2) as a camera would.
    fn disc(r: f64, blur: f64, size: u32) -> GrayImage {
        let c = f64::from(size) / 2.0;
        GrayImage::from_fn(size, size, |x, y| {
            let d = (f64::from(x) - c).hypot(f64::from(y) - c) - r;
            let outside = 0.5 * (1.0 + (d / blur).tanh());
            let light = 0.05 + 0.9 * outside;
            image::Luma([(255.0 * light.powf(1.0 / 2.2)).round() as u8])
        })
    }

    fn circle(c: f64, r: f64) -> Ellipse {
        Ellipse::new(Point2::new(c, c), r, r, 0.0).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_blurred_edge_is_found_in_light_not_in_grey() {
        let img = disc(40.0, 2.0, 128);
        let start = circle(64.0, 43.0);
        let in_light =
            snap_rim(&img, &start, &RimSnap::default()).unwrap_or_else(|| panic!("no snap"));
        assert!((in_light.semi_major() - 40.0).abs() < 0.3, "{in_light:?}");
        let in_grey = snap_rim(
            &img,
            &start,
            &RimSnap {
                gamma: 1.0,
                ..Default::default()
            },
        )
        .unwrap_or_else(|| panic!("no snap"));
        assert!(in_grey.semi_major() < 39.5, "{in_grey:?}");
    }

    #[test]
    fn a_hose_across_the_rim_is_left_out() {
        let mut img = disc(30.0, 1.0, 100);
        for y in 0..100 {
            for x in 48..53 {
                img.put_pixel(x, y, image::Luma([30]));
            }
        }
        let snapped = snap_rim(&img, &circle(50.0, 28.0), &RimSnap::default())
            .unwrap_or_else(|| panic!("no snap"));
        assert!((snapped.semi_major() - 30.0).abs() < 0.4, "{snapped:?}");
        assert!((snapped.semi_minor() - 30.0).abs() < 0.4, "{snapped:?}");
    }

    #[test]
    fn no_edge_or_bad_settings_give_none() {
        let sky = GrayImage::from_pixel(100, 100, image::Luma([250]));
        assert!(snap_rim(&sky, &circle(50.0, 30.0), &RimSnap::default()).is_none());
        let img = disc(30.0, 1.0, 100);
        // The edge is outside the band: no snap rather than a wrong one.
        assert!(snap_rim(&img, &circle(50.0, 22.0), &RimSnap::default()).is_none());
        for bad in [
            RimSnap {
                band: 0.0,
                ..Default::default()
            },
            RimSnap {
                rays: 3,
                ..Default::default()
            },
            RimSnap {
                gamma: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(snap_rim(&img, &circle(50.0, 30.0), &bad).is_none());
        }
    }
}
