//! The full-resolution contour stage in the pipeline (issue 22): between the network's
//! landmarks and the geometry, each contour's edge is measured in the image itself
//! ([`drogue_contour::refine_contour`], started from the ellipse fitted to the network's
//! landmarks); where that fails its checks, the network's landmarks are kept, with a note.

use drogue_contour::{ContourConfig, Polarity, RefinedContour, refine_contour};
use drogue_data::{ContourRecord, ContourSource, ContoursRecord};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{
    Camera, Circle3, CircleMeasurement, DrogueGeometry, DrogueLandmarks, DrogueMeasurement,
    Ellipse, Result, closed_form, viewing_cone,
};
use image::GrayImage;

/// The systematic error of a contour, pixels: what the joint fit's residuals cannot see
/// (a contour off as a whole), added to its covariance
/// ([`drogue_geometry::with_systematic_error`]). A refined contour's grows with its
/// points' scatter about their ellipse (an edge mixed with a rib, the band or the probe
/// is off by about as much as it scatters); the network's landmarks' is one figure. The
/// defaults were calibrated on `platform`, `flight` and `hard` frames used for nothing
/// else (docs/CONTOURS.md, "Covariance calibration").
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CovarianceCalibration {
    /// A refined contour's, pixels, besides `refined_rms_share` of its RMS residual.
    /// Default 0.05.
    pub refined_px: f64,
    /// A refined contour's systematic error per pixel of its RMS residual. Default 1.0.
    pub refined_rms_share: f64,
    /// The network's landmarks', pixels. Default 0.6.
    pub network_px: f64,
}

impl Default for CovarianceCalibration {
    fn default() -> Self {
        Self {
            refined_px: 0.05,
            refined_rms_share: 1.0,
            network_px: 0.6,
        }
    }
}

impl CovarianceCalibration {
    /// The systematic error of `contour`, pixels.
    ///
    /// ```
    /// use drogue_data::ContourSource;
    /// use drogue_pipeline::{Contour, CovarianceCalibration};
    /// let c = CovarianceCalibration::default();
    /// let mut contour = Contour { source: ContourSource::Network, points: vec![], searched: 32, rms_px: 0.9, arc_deg: 360.0 };
    /// assert_eq!(c.of(&contour), 0.6);
    /// contour.source = ContourSource::Refined;
    /// assert!((c.of(&contour) - 0.95).abs() < 1e-12);
    /// ```
    pub fn of(&self, contour: &Contour) -> f64 {
        match contour.source {
            ContourSource::Refined => self.refined_px + self.refined_rms_share * contour.rms_px,
            ContourSource::Network => self.network_px,
        }
    }
}

/// One contour's points, as the geometry measures them.
#[derive(Debug, Clone, PartialEq)]
pub struct Contour {
    /// Where they came from.
    pub source: ContourSource,
    /// The points, observed pixels of the frame.
    pub points: Vec<Point2<f64>>,
    /// Points looked for: the normals searched, or the network's landmarks.
    pub searched: usize,
    /// RMS distance of the points to their ellipse, pixels.
    pub rms_px: f64,
    /// The arc of the contour the points cover, degrees.
    pub arc_deg: f64,
}

impl Contour {
    /// The network's landmarks of a contour, with its fit's residual.
    fn network(points: &[Point2<f64>], circle: &Result<CircleMeasurement>) -> Self {
        Self {
            source: ContourSource::Network,
            points: points.to_vec(),
            searched: points.len(),
            rms_px: circle.as_ref().map_or(0.0, |c| c.fit.rms_residual),
            arc_deg: if circle.is_ok() { 360.0 } else { 0.0 },
        }
    }

    /// The record of the contour (DESIGN §7).
    ///
    /// ```
    /// let c = drogue_pipeline::Contour {
    ///     source: drogue_data::ContourSource::Refined,
    ///     points: vec![Default::default(); 300],
    ///     searched: 320,
    ///     rms_px: 0.04,
    ///     arc_deg: 359.0,
    /// };
    /// assert_eq!((c.record().points, c.record().inliers), (320, 300));
    /// ```
    pub fn record(&self) -> ContourRecord {
        ContourRecord {
            source: self.source,
            points: self.searched,
            inliers: self.points.len(),
            rms_px: self.rms_px,
            arc_deg: self.arc_deg,
        }
    }
}

/// The hub's and the rim's contours of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Contours {
    /// The hub's.
    pub inner: Contour,
    /// The rim's.
    pub outer: Contour,
}

impl Contours {
    /// The network's landmarks as both contours.
    ///
    /// ```
    /// # use drogue_geometry::*;
    /// # use drogue_geometry::nalgebra::Vector3;
    /// let cam = Camera::platform_default();
    /// let g = DrogueGeometry::default();
    /// let pose = DroguePose::new(Vector3::new(0.1, 0.0, 8.0), Vector3::new(0.2, 0.0, -1.0)).unwrap();
    /// let p = pose.project(&cam, &g, LandmarkScheme::MajorAxis).unwrap();
    /// let m = measure(&cam, &g, &MeasureConfig::default(), &p.landmarks, &p.bbox).unwrap();
    /// let c = drogue_pipeline::Contours::network(&p.landmarks, &m);
    /// assert_eq!(c.outer.points.len(), 32);
    /// assert!(!c.any_refined());
    /// ```
    pub fn network(landmarks: &DrogueLandmarks, m: &DrogueMeasurement) -> Self {
        Self {
            inner: Contour::network(landmarks.inner(), &m.inner),
            outer: Contour::network(landmarks.outer(), &m.outer),
        }
    }

    /// Whether either contour was refined.
    pub fn any_refined(&self) -> bool {
        self.inner.source == ContourSource::Refined || self.outer.source == ContourSource::Refined
    }

    /// The record of both (DESIGN §7).
    pub fn record(&self) -> ContoursRecord {
        ContoursRecord {
            inner: self.inner.record(),
            outer: self.outer.record(),
        }
    }
}

/// The hub's image ellipses that a rim measured as `rim` (ideal pixels) predicts through
/// the drogue's geometry, one per branch of the rim's pose: the hub circle lies `depth`
/// behind the rim's centre along its axis. Nearest `network_hub`'s centre first.
fn hub_from_rim(
    camera: &Camera,
    geometry: &DrogueGeometry,
    rim: &Ellipse,
    network_hub: Option<&Ellipse>,
) -> Vec<Ellipse> {
    let cone = viewing_cone(camera, &rim.conic());
    let Ok(branches) = closed_form(&cone, geometry.outer_radius()) else {
        return Vec::new();
    };
    let mut hubs: Vec<Ellipse> = branches
        .iter()
        .filter_map(|pose| {
            let centre = pose.centre - pose.normal * geometry.depth();
            let circle = Circle3::new(centre, pose.normal, geometry.inner_radius()).ok()?;
            circle.image_conic(camera).ok()?.to_ellipse().ok()
        })
        .collect();
    if let Some(n) = network_hub {
        hubs.sort_by(|a, b| {
            let d = |e: &Ellipse| (e.centre() - n.centre()).norm();
            d(a).total_cmp(&d(b))
        });
    }
    hubs
}

/// The contours of a frame measured from the network's `landmarks` (`m`): each refined in
/// `image` from its fitted ellipse, or the network's where that fails (with a note in
/// `notes`). The rim goes first: where the hub fails from the network's ellipse (close up
/// the network's hub is off by several pixels), it is searched again from the hub that the
/// refined rim predicts.
pub(crate) fn refine(
    image: &GrayImage,
    camera: &Camera,
    geometry: &DrogueGeometry,
    landmarks: &DrogueLandmarks,
    m: &DrogueMeasurement,
    config: &ContourConfig,
    notes: &mut Vec<String>,
) -> Contours {
    let refined = |r: RefinedContour| Contour {
        source: ContourSource::Refined,
        searched: r.normals,
        rms_px: r.rms_px,
        arc_deg: r.arc_deg,
        points: r.points,
    };
    let rim = m.outer.as_ref().map_err(|e| e.to_string()).and_then(|c| {
        refine_contour(image, camera, &c.fit.ellipse, Polarity::Either, config)
            .map_err(|e| e.to_string())
    });
    let network_hub = m.inner.as_ref().ok().map(|c| c.fit.ellipse);
    let hub = match &m.inner {
        Ok(c) => refine_contour(image, camera, &c.fit.ellipse, Polarity::DarkInside, config)
            .map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    };
    let hub = match (hub, &rim) {
        (Err(first), Ok(rim)) => hub_from_rim(camera, geometry, &rim.ellipse, network_hub.as_ref())
            .iter()
            .find_map(|start| {
                refine_contour(image, camera, start, Polarity::DarkInside, config).ok()
            })
            .ok_or(first),
        (hub, _) => hub,
    };
    let mut one = |name: &str,
                   result: std::result::Result<RefinedContour, String>,
                   points: &[Point2<f64>],
                   circle: &Result<CircleMeasurement>| match result {
        Ok(r) => refined(r),
        Err(e) => {
            // A contour the network gave none of has no note of its own here.
            if circle.is_ok() {
                notes.push(format!("{name} contour from the network's landmarks ({e})"));
            }
            Contour::network(points, circle)
        }
    };
    Contours {
        inner: one("hub", hub, landmarks.inner(), &m.inner),
        outer: one("rim", rim, landmarks.outer(), &m.outer),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drogue_geometry::nalgebra::Vector3;
    use drogue_geometry::{
        BoundingBox, DroguePose, LandmarkScheme, MeasureConfig, ProjectedDrogue, measure,
    };

    /// A head-on drogue 4 m ahead, slightly off-axis, and its exact ellipses.
    fn drogue() -> (Camera, DrogueGeometry, ProjectedDrogue) {
        let camera = Camera::platform_default();
        let geometry = DrogueGeometry::default();
        let pose = DroguePose::new(
            Vector3::new(0.05, -0.03, 4.0),
            Vector3::new(0.02, 0.01, -1.0),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let p = pose
            .project(&camera, &geometry, LandmarkScheme::MajorAxis)
            .unwrap_or_else(|e| panic!("{e}"));
        (camera, geometry, p)
    }

    #[test]
    fn the_rim_predicts_the_hub_through_the_geometry() {
        let (camera, geometry, p) = drogue();
        let hubs = hub_from_rim(&camera, &geometry, &p.outer_ellipse, Some(&p.inner_ellipse));
        assert_eq!(hubs.len(), 2);
        // The nearer the network's hub first: the true branch, exactly.
        let (h, t) = (&hubs[0], &p.inner_ellipse);
        assert!((h.centre() - t.centre()).norm() < 1e-6, "{h:?} vs {t:?}");
        assert!((h.semi_major() - t.semi_major()).abs() < 1e-6);
        assert!((h.semi_minor() - t.semi_minor()).abs() < 1e-6);
    }

    #[test]
    fn a_hub_the_network_misjudged_is_found_from_the_refined_rim() {
        let (camera, geometry, p) = drogue();
        // Dark opening, bright canopy, mid-grey behind (in light); edge pixels by 4 × 4
        // area samples.
        let inside = |e: &Ellipse, x: f64, y: f64| {
            let (s, c) = e.angle().sin_cos();
            let (dx, dy) = (x - e.centre().x, y - e.centre().y);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            (u / e.semi_major()).powi(2) + (v / e.semi_minor()).powi(2) < 1.0
        };
        let shade = |x: f64, y: f64| -> f64 {
            if inside(&p.inner_ellipse, x, y) {
                20.0
            } else if inside(&p.outer_ellipse, x, y) {
                200.0
            } else {
                90.0
            }
        };
        let image = GrayImage::from_fn(1280, 960, |x, y| {
            let (x, y) = (f64::from(x), f64::from(y));
            let mut sum = 0.0f64;
            for i in 0..4 {
                for j in 0..4 {
                    sum += shade(
                        x - 0.375 + 0.25 * f64::from(i),
                        y - 0.375 + 0.25 * f64::from(j),
                    );
                }
            }
            // Light averaged over the pixel, encoded with the display gamma the stage expects.
            image::Luma([(255.0 * (sum / 16.0 / 255.0).powf(1.0 / 2.2)).round() as u8])
        });
        let on = |e: &Ellipse, scale: f64, n: usize| -> Vec<Point2<f64>> {
            (0..n)
                .map(|k| {
                    let t = std::f64::consts::TAU * k as f64 / n as f64;
                    let q = e.point_at_parameter(t);
                    e.centre() + (q - e.centre()) * scale
                })
                .collect()
        };
        // The network's rim is right, its hub 15 % too small (the size check refuses the
        // edge found from it).
        let landmarks = DrogueLandmarks::new(
            on(&p.inner_ellipse, 0.85, 16),
            on(&p.outer_ellipse, 1.0, 32),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let bbox = BoundingBox::around_ellipse(&p.outer_ellipse);
        let m = measure(
            &camera,
            &geometry,
            &MeasureConfig::default(),
            &landmarks,
            &bbox,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let config = ContourConfig::default();
        let start = m
            .inner
            .as_ref()
            .map(|c| c.fit.ellipse)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            refine_contour(&image, &camera, &start, Polarity::DarkInside, &config).is_err(),
            "the network's hub alone must fail here, or the test shows nothing"
        );
        let mut notes = Vec::new();
        let c = refine(
            &image, &camera, &geometry, &landmarks, &m, &config, &mut notes,
        );
        assert_eq!(c.outer.source, ContourSource::Refined, "{notes:?}");
        assert_eq!(c.inner.source, ContourSource::Refined, "{notes:?}");
        assert!(notes.is_empty(), "{notes:?}");
        // Its points fit the exact hub.
        let fit = drogue_geometry::fit_ellipse(&c.inner.points).unwrap_or_else(|e| panic!("{e}"));
        let (e, t) = (&fit.ellipse, &p.inner_ellipse);
        let off = [
            (e.centre() - t.centre()).norm(),
            (e.semi_major() - t.semi_major()).abs(),
            (e.semi_minor() - t.semi_minor()).abs(),
        ];
        assert!(off.iter().all(|v| *v < 0.05), "{off:?} px");
    }
}
