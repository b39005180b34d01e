//! Drogues whose canopy is washed out: against the sun the sky and the canopy both clip to
//! white and only the black hub shows. The detector and the refiners then box the hub as
//! if it were the whole drogue, and the no-drogue check rejects that box (no canopy
//! around its "hub", no edge along its "rim"). The hub alone is still a circle of known
//! radius: when the box holds a dark disc with a sharp edge and clipped white all around,
//! where the canopy would be, the disc is taken for the hub and the rim is drawn from it
//! through the drogue's geometry (DESIGN §2).

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{BoundingBox, Camera, Circle3, DrogueGeometry, Ellipse, yin};
use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::{RimSnap, snap_rim};

/// Settings of [`washed_out_hub`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WashedCanopy {
    /// How the disc's edge is found from the box's ellipse ([`snap_rim`]). Default: the
    /// rim snap's settings with a band of 0.4 (the refiners' box of a lone hub is up to
    /// a quarter off its size, and its centre up to 0.4 of the hub's radius off the
    /// hub's) and at least 60 % of the rays on the edge (a hub is a whole disc; the hose
    /// and the probe cross a few rays).
    pub snap: RimSnap,
    /// The disc's edge is looked for from the box's ellipse scaled by each of these in
    /// turn. Default [1.0, 0.7]: the refiners' box of a near hub takes in the hub's light
    /// collar, up to 1.9 × the hub's size.
    pub box_scales: [f64; 2],
    /// Where the canopy would be, in hub radii from the hub's centre: from `ring[0]` to
    /// `ring[1]` (the rim is at 2.5–2.7 hub radii). Default [1.4, 2.3].
    pub ring: [f64; 2],
    /// Least grey level of the ring's darkest tenth for the canopy to count as washed
    /// out (clipped white). Default 240.
    pub min_ring_grey: u8,
    /// Least `(ring − hub) / (ring + hub + 16)` on median grey levels, the hub taken
    /// inside 0.7 of its ellipse. Default 0.1.
    pub min_contrast: f64,
    /// Largest spread of grey inside 0.8 of the disc, `(p90 − p10) / (median + 16)`: a
    /// hub is one even grey, a whole drogue on white a dark hub in a lighter canopy.
    /// Default 0.15 (36 of the 57 washed-out drogues in the training and calibration
    /// frames; whole drogues on white taken for hubs there: 0.25 and more).
    pub max_spread: f64,
    /// Least ratio of the disc's semi-minor to semi-major axis: a hub tilted by up to
    /// 37° (the `flight` preset's drogues tilt up to 35°); a probe's tip or a blob on the
    /// tanker is often longer. Default 0.8.
    pub min_roundness: f64,
}

impl Default for WashedCanopy {
    fn default() -> Self {
        Self {
            snap: RimSnap {
                band: 0.4,
                min_share: 0.6,
                ..RimSnap::DEFAULT
            },
            box_scales: [1.0, 0.7],
            ring: [1.4, 2.3],
            min_ring_grey: 240,
            min_contrast: 0.1,
            max_spread: 0.15,
            min_roundness: 0.8,
        }
    }
}

impl WashedCanopy {
    /// Checks every value's range; `Err` names the first field out of it (relative to the
    /// settings) and what it must be.
    ///
    /// ```
    /// use drogue_pipeline::WashedCanopy;
    /// assert!(WashedCanopy::default().validate().is_ok());
    /// let e = WashedCanopy { ring: [2.0, 1.0], ..Default::default() }.validate().unwrap_err();
    /// assert!(e.starts_with("ring"), "{e}");
    /// let mut w = WashedCanopy::default();
    /// w.snap.rays = 4_000_000_000;
    /// assert!(w.validate().unwrap_err().starts_with("snap.rays"));
    /// ```
    pub fn validate(&self) -> Result<(), String> {
        self.snap.validate().map_err(|e| format!("snap.{e}"))?;
        for (k, &s) in self.box_scales.iter().enumerate() {
            if !(s.is_finite() && s > 0.0 && s <= 4.0) {
                return Err(format!(
                    "box_scales[{k}]: must be above 0 and at most 4, got {s}"
                ));
            }
        }
        let [inner, outer] = self.ring;
        if !(inner.is_finite()
            && outer.is_finite()
            && inner > 0.0
            && inner < outer
            && outer <= 10.0)
        {
            return Err(format!(
                "ring: must be two radii, 0 < inner < outer ≤ 10 (hub radii), got [{inner}, {outer}]"
            ));
        }
        if !(self.min_contrast.is_finite() && (0.0..1.0).contains(&self.min_contrast)) {
            return Err(format!(
                "min_contrast: must be in [0, 1), got {}",
                self.min_contrast
            ));
        }
        if !(self.max_spread.is_finite() && self.max_spread >= 0.0) {
            return Err(format!(
                "max_spread: must be a number ≥ 0, got {}",
                self.max_spread
            ));
        }
        if !(self.min_roundness.is_finite() && (0.0..=1.0).contains(&self.min_roundness)) {
            return Err(format!(
                "min_roundness: must be in [0, 1], got {}",
                self.min_roundness
            ));
        }
        Ok(())
    }
}

/// Grey levels of `image` inside `e` scaled by `to`, on at most about 96 × 96 samples.
fn disc_levels(image: &GrayImage, e: &Ellipse, to: f64) -> Vec<u8> {
    let (s, c) = e.angle().sin_cos();
    let reach = to * e.semi_major();
    let centre = e.centre();
    let x0 = (centre.x - reach).floor().max(0.0) as u32;
    let y0 = (centre.y - reach).floor().max(0.0) as u32;
    let x1 = ((centre.x + reach).ceil().max(0.0) as u32).min(image.width());
    let y1 = ((centre.y + reach).ceil().max(0.0) as u32).min(image.height());
    let stride = ((2.0 * reach / 96.0).floor() as usize).max(1);
    let to2 = to * to;
    let mut levels = Vec::new();
    for y in (y0..y1).step_by(stride) {
        for x in (x0..x1).step_by(stride) {
            let (dx, dy) = (x as f64 - centre.x, y as f64 - centre.y);
            let u = (c * dx + s * dy) / e.semi_major();
            let v = (-s * dx + c * dy) / e.semi_minor();
            let r2 = u * u + v * v;
            if r2 <= to2 {
                levels.push(image.get_pixel(x, y).0[0]);
            }
        }
    }
    levels
}

/// The `q`-quantile (0–1) of `v`, `None` when empty.
fn quantile(v: &mut [u8], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    Some(f64::from(*v.select_nth_unstable(k).1))
}

/// The hub of a drogue whose canopy is washed out, from the box that the detector and
/// the refiners drew around it: the box's ellipse snapped to the dark disc's edge, if
/// the disc is clearly darker than clipped white all around it where the canopy would
/// be. `None` when the box shows anything else (a drogue with a visible canopy, sky,
/// the tanker).
///
/// ```
/// use drogue_geometry::BoundingBox;
/// use drogue_pipeline::{WashedCanopy, washed_out_hub};
/// // A grey hub of radius 10 on clipped white: the canopy is invisible.
/// let mut img = image::GrayImage::from_pixel(120, 120, image::Luma([255]));
/// for (x, y, p) in img.enumerate_pixels_mut() {
///     if (x as f64 - 60.0).hypot(y as f64 - 60.0) < 10.0 { p.0 = [150]; }
/// }
/// let b = BoundingBox::new(48.0, 48.0, 24.0, 24.0).unwrap();
/// let hub = washed_out_hub(&img, &b, &WashedCanopy::default()).unwrap();
/// assert!((hub.semi_major() - 10.0).abs() < 0.7, "{hub:?}");
/// // With a visible canopy around it, the disc is not a lone hub.
/// for (x, y, p) in img.enumerate_pixels_mut() {
///     let r = (x as f64 - 60.0).hypot(y as f64 - 60.0);
///     if (10.0..25.0).contains(&r) { p.0 = [200]; }
/// }
/// assert!(washed_out_hub(&img, &b, &WashedCanopy::default()).is_none());
/// ```
pub fn washed_out_hub(
    image: &GrayImage,
    bbox: &BoundingBox,
    settings: &WashedCanopy,
) -> Option<Ellipse> {
    let c = bbox.centre();
    settings.box_scales.iter().find_map(|&scale| {
        let disc = Ellipse::new(
            Point2::new(c.x, c.y),
            scale * bbox.width / 2.0,
            scale * bbox.height / 2.0,
            0.0,
        )
        .ok()?;
        hub_in(image, &disc, settings)
    })
}

/// [`washed_out_hub`] from one starting ellipse.
fn hub_in(image: &GrayImage, disc: &Ellipse, settings: &WashedCanopy) -> Option<Ellipse> {
    // Most frames have no clipped white around the box: say so before snapping (on the
    // ring's median: a box off in size or place puts a part of the hub's light collar or
    // of the disc itself into its ring).
    clipped_around(image, disc, settings, 0.5)?;
    // Snapped twice: from a start off the hub's centre, the first snap's rays cross the
    // edge obliquely on one side and its ellipse keeps some of the offset.
    let first = snap_rim(image, disc, &settings.snap)?;
    let hub = snap_rim(image, &first, &settings.snap).unwrap_or(first);
    if hub.semi_minor() < settings.min_roundness * hub.semi_major() {
        return None;
    }
    let ring_level = clipped_around(image, &hub, settings, 0.1)?;
    let hub_level = quantile(&mut disc_levels(image, &hub, 0.7), 0.5)?;
    let mut inside = disc_levels(image, &hub, 0.8);
    let spread = (quantile(&mut inside, 0.9)? - quantile(&mut inside, 0.1)?) / (hub_level + 16.0);
    let even = spread <= settings.max_spread;
    let contrast = (ring_level - hub_level) / (ring_level + hub_level + 16.0);
    (even && contrast >= settings.min_contrast).then_some(hub)
}

/// The median grey level of the ring around `hub` where the canopy would be, if the
/// ring is mostly in the image and clipped white (its `q`-quantile at least
/// `min_ring_grey`).
fn clipped_around(
    image: &GrayImage,
    hub: &Ellipse,
    settings: &WashedCanopy,
    q: f64,
) -> Option<f64> {
    let [from, to] = settings.ring;
    let mut ring = ring_samples(image, hub, from, to);
    if (ring.len() as f64) < 0.8 * f64::from(RING_ANGLES * RING_RADII) {
        return None;
    }
    let level = quantile(&mut ring, q)?;
    (level >= f64::from(settings.min_ring_grey)).then_some(quantile(&mut ring, 0.5)?)
}

/// Angles and radii of [`ring_samples`]' polar grid.
const RING_ANGLES: u32 = 90;
const RING_RADII: u32 = 4;

/// Grey levels of `image` on a polar grid over the ring of `e` scaled from `from` to `to`
/// (radii spaced for equal areas; the nearest pixel), leaving out points outside the
/// image. A few hundred samples whatever the size: the ring test runs on every box the
/// pipeline measures, and a pixel grid over a near drogue's ring costs 0.1 ms.
fn ring_samples(image: &GrayImage, e: &Ellipse, from: f64, to: f64) -> Vec<u8> {
    let (s, c) = e.angle().sin_cos();
    let centre = e.centre();
    let (w, h) = (f64::from(image.width()), f64::from(image.height()));
    let mut levels = Vec::with_capacity((RING_ANGLES * RING_RADII) as usize);
    // The angles by rotation, not by a sine and cosine each.
    let (step_sin, step_cos) = (std::f64::consts::TAU / f64::from(RING_ANGLES)).sin_cos();
    for k in 0..RING_RADII {
        let share = (f64::from(k) + 0.5) / f64::from(RING_RADII);
        let r = (from * from + share * (to * to - from * from)).sqrt();
        // Alternate radii start half a step round, so that the samples interleave.
        let start = std::f64::consts::PI * f64::from(k % 2) / f64::from(RING_ANGLES);
        let (mut sin_t, mut cos_t) = start.sin_cos();
        for _ in 0..RING_ANGLES {
            let (u, v) = (r * e.semi_major() * cos_t, r * e.semi_minor() * sin_t);
            (cos_t, sin_t) = (
                cos_t * step_cos - sin_t * step_sin,
                sin_t * step_cos + cos_t * step_sin,
            );
            let x = (centre.x + c * u - s * v).round();
            let y = (centre.y + s * u + c * v).round();
            if x >= 0.0 && y >= 0.0 && x < w && y < h {
                levels.push(image.get_pixel(x as u32, y as u32).0[0]);
            }
        }
    }
    levels
}

/// The rim ellipse of a drogue whose hub ellipse is `hub` (pixels), for a box to measure
/// in: the hub's centre from its size ([`yin`]: the hub taken as facing the image plane),
/// the rim's centre `depth` from it towards the camera (a drogue's axis points at the
/// receiver, DESIGN §2), and the rim the hub's ellipse scaled by the ratio of the two
/// circles' image sizes at their depths. The rim's image is not exact (a tilted drogue's
/// rim is offset along its axis by a few per cent of its size), but close enough for the
/// landmark network, which is trained on boxes within 5 %.
///
/// ```
/// use drogue_geometry::{Camera, Circle3, DrogueGeometry, nalgebra::Vector3};
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let centre = Vector3::new(0.4, -0.3, 12.0);
/// let axis = -centre.normalize();
/// let hub = Circle3::new(centre, axis, g.inner_radius()).unwrap();
/// let rim = Circle3::new(centre + g.depth() * axis, axis, g.outer_radius()).unwrap();
/// let hub_image = hub.image_conic(&cam).unwrap().to_ellipse().unwrap();
/// let truth = rim.image_conic(&cam).unwrap().to_ellipse().unwrap();
/// let drawn = drogue_pipeline::rim_from_hub(&cam, &g, &hub_image).unwrap();
/// assert!((drawn.centre() - truth.centre()).norm() < 0.05);
/// assert!((drawn.semi_major() / truth.semi_major() - 1.0).abs() < 0.01);
/// ```
pub fn rim_from_hub(
    camera: &Camera,
    geometry: &DrogueGeometry,
    hub: &Ellipse,
) -> crate::Result<Ellipse> {
    let centre = yin(camera, geometry, hub)?;
    let towards_camera = -centre.normalize();
    let rim_centre = centre + geometry.depth() * towards_camera;
    let rim = Circle3::new(rim_centre, towards_camera, geometry.outer_radius())?;
    let projected = rim.image_conic(camera)?.to_ellipse()?;
    let scale =
        (geometry.outer_radius() / rim_centre.norm()) / (geometry.inner_radius() / centre.norm());
    Ok(Ellipse::new(
        projected.centre(),
        scale * hub.semi_major(),
        scale * hub.semi_minor(),
        hub.angle(),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use drogue_geometry::nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A `size`-pixel frame of grey `background` with discs drawn on it: each
    /// `(centre x, centre y, semi-major, semi-minor, grey)`, the later over the earlier,
    /// edges blurred over about a pixel.
    fn frame(size: u32, background: u8, discs: &[(f64, f64, f64, f64, u8)]) -> GrayImage {
        GrayImage::from_fn(size, size, |x, y| {
            let mut level = f64::from(background);
            for &(cx, cy, a, b, grey) in discs {
                let (u, v) = ((f64::from(x) - cx) / a, (f64::from(y) - cy) / b);
                // Signed distance to the edge, in pixels, roughly.
                let d = (u.hypot(v) - 1.0) * a.min(b);
                let inside = 0.5 * (1.0 - (d / 0.7).tanh());
                level = inside * f64::from(grey) + (1.0 - inside) * level;
            }
            image::Luma([level.round() as u8])
        })
    }

    fn square(cx: f64, cy: f64, half: f64) -> BoundingBox {
        BoundingBox::new(cx - half, cy - half, 2.0 * half, 2.0 * half).unwrap_or_else(|e| {
            panic!("{e}");
        })
    }

    #[test]
    fn a_lone_hub_on_clipped_white_is_found_from_a_loose_box() {
        let settings = WashedCanopy::default();
        for (r, grey) in [(6.0, 140), (11.0, 170), (24.0, 120), (40.0, 200)] {
            let img = frame(240, 255, &[(118.3, 121.7, r, r, grey)]);
            // The refiners' box of a lone hub: off in size and place.
            // (Boxes half again the hub's size: near hubs with their light collar.)
            for (scale, shift) in [(0.8, 0.1), (1.0, 0.0), (1.2, -0.1), (1.5, 0.05)] {
                let dx = shift * r;
                let b = square(118.3 + dx, 121.7 - dx, scale * r);
                let hub = washed_out_hub(&img, &b, &settings)
                    .unwrap_or_else(|| panic!("r {r}, scale {scale}: no hub"));
                assert!((hub.semi_major() / r - 1.0).abs() < 0.08, "r {r}: {hub:?}");
                assert!(
                    (hub.centre() - Point2::new(118.3, 121.7)).norm() < 0.8 + 0.02 * r,
                    "{hub:?}"
                );
            }
        }
    }

    #[test]
    fn a_lone_hub_is_found_from_a_box_of_its_collar_off_its_centre() {
        // As on `flight` calibration frame 81 of seed 801: a hub of radius 36 pixels in a
        // faint collar on clipped white, boxed at 1.35 of the hub, the box's centre 0.4 of
        // the hub's radius off the hub's (a band of 0.3 found no edge from there).
        let (r, cx, cy) = (36.0, 150.2, 149.6);
        let img = frame(
            300,
            255,
            &[(cx, cy, 1.3 * r, 1.3 * r, 245), (cx, cy, r, 0.96 * r, 100)],
        );
        let b = square(cx + 0.24 * r, cy + 0.32 * r, 1.35 * r);
        let hub =
            washed_out_hub(&img, &b, &WashedCanopy::default()).unwrap_or_else(|| panic!("no hub"));
        assert!((hub.semi_major() / r - 1.0).abs() < 0.05, "{hub:?}");
        assert!((hub.centre() - Point2::new(cx, cy)).norm() < 1.0, "{hub:?}");
    }

    #[test]
    fn a_whole_drogue_on_white_is_not_taken_for_a_hub() {
        // A visible canopy (grey 200) around a dark hub, both on clipped sky, boxed whole:
        // the disc's grey is uneven.
        let img = frame(
            300,
            255,
            &[
                (150.0, 150.0, 40.0, 40.0, 200),
                (150.0, 150.0, 15.0, 15.0, 60),
            ],
        );
        let settings = WashedCanopy::default();
        assert!(washed_out_hub(&img, &square(150.0, 150.0, 40.0), &settings).is_none());
        // Boxed at its hub, the canopy around the hub is not clipped white.
        assert!(washed_out_hub(&img, &square(150.0, 150.0, 15.0), &settings).is_none());
    }

    #[test]
    fn dark_blobs_that_are_no_hub_are_rejected() {
        let settings = WashedCanopy::default();
        // Long (a probe's tip seen from the side): rejected by its roundness.
        let long = frame(200, 255, &[(100.0, 100.0, 16.0, 9.0, 120)]);
        assert!(washed_out_hub(&long, &square(100.0, 100.0, 14.0), &settings).is_none());
        // Round but on a sky that is not clipped.
        let dull = frame(200, 225, &[(100.0, 100.0, 12.0, 12.0, 120)]);
        assert!(washed_out_hub(&dull, &square(100.0, 100.0, 12.0), &settings).is_none());
        // Barely darker than the sky.
        let faint = frame(200, 255, &[(100.0, 100.0, 12.0, 12.0, 235)]);
        assert!(washed_out_hub(&faint, &square(100.0, 100.0, 12.0), &settings).is_none());
        // Too near the frame's edge for the ring to be seen.
        let edge = frame(200, 255, &[(12.0, 100.0, 10.0, 10.0, 120)]);
        assert!(washed_out_hub(&edge, &square(12.0, 100.0, 10.0), &settings).is_none());
        // Nothing at all: white sky.
        let sky = frame(200, 255, &[]);
        assert!(washed_out_hub(&sky, &square(100.0, 100.0, 10.0), &settings).is_none());
    }

    #[test]
    fn the_rim_drawn_from_a_facing_hub_matches_the_projected_rim() {
        let cam = Camera::platform_default();
        let g = DrogueGeometry::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let z = rng.random_range(2.5..40.0);
            let centre = Vector3::new(
                rng.random_range(-0.25..0.25) * z,
                rng.random_range(-0.2..0.2) * z,
                z,
            );
            let axis = -centre.normalize();
            let hub =
                Circle3::new(centre, axis, g.inner_radius()).unwrap_or_else(|e| panic!("{e}"));
            let rim = Circle3::new(centre + g.depth() * axis, axis, g.outer_radius())
                .unwrap_or_else(|e| panic!("{e}"));
            let project = |c: &Circle3| {
                c.image_conic(&cam)
                    .and_then(|q| q.to_ellipse())
                    .unwrap_or_else(|e| panic!("{e}"))
            };
            let (hub_image, truth) = (project(&hub), project(&rim));
            let drawn = rim_from_hub(&cam, &g, &hub_image).unwrap_or_else(|e| panic!("{e}"));
            let size = truth.semi_major();
            assert!(
                (drawn.centre() - truth.centre()).norm() < 0.01 * size,
                "z {z}"
            );
            assert!((drawn.semi_major() / size - 1.0).abs() < 0.02, "z {z}");
            assert!(
                (drawn.semi_minor() / truth.semi_minor() - 1.0).abs() < 0.02,
                "z {z}"
            );
        }
    }
}
