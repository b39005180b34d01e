//! The full-resolution contour stage in the pipeline (issue 22): between the network's
//! landmarks and the geometry, each contour's edge is measured in the image itself
//! ([`drogue_contour::refine_contour`], started from the ellipse fitted to the network's
//! landmarks); where that fails its checks, the network's landmarks are kept, with a note.

use drogue_contour::{ContourConfig, Polarity, refine_contour};
use drogue_data::{ContourRecord, ContourSource, ContoursRecord};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{Camera, CircleMeasurement, DrogueLandmarks, DrogueMeasurement, Result};
use image::GrayImage;

/// The systematic error of a contour by where its points came from, pixels: what the
/// joint fit's residuals cannot see (a contour off as a whole), added to its covariance
/// ([`drogue_geometry::with_systematic_error`]). The defaults were calibrated on held-out
/// `platform`, `flight` and `hard` frames (docs/CONTOURS.md, "Covariance").
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CovarianceCalibration {
    /// A refined contour's, pixels. Default 0.2.
    pub refined_px: f64,
    /// The network's landmarks', pixels. Default 0.6.
    pub network_px: f64,
}

impl Default for CovarianceCalibration {
    fn default() -> Self {
        Self {
            refined_px: 0.2,
            network_px: 0.6,
        }
    }
}

impl CovarianceCalibration {
    /// The systematic error of a contour from `source`, pixels.
    ///
    /// ```
    /// let c = drogue_pipeline::CovarianceCalibration::default();
    /// assert_eq!(c.of(drogue_data::ContourSource::Network), 0.6);
    /// ```
    pub fn of(&self, source: ContourSource) -> f64 {
        match source {
            ContourSource::Refined => self.refined_px,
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

/// The contours of a frame measured from the network's `landmarks` (`m`): each refined in
/// `image` from its fitted ellipse, or the network's where that fails (with a note in
/// `notes`).
pub(crate) fn refine(
    image: &GrayImage,
    camera: &Camera,
    landmarks: &DrogueLandmarks,
    m: &DrogueMeasurement,
    config: &ContourConfig,
    notes: &mut Vec<String>,
) -> Contours {
    let mut one = |name: &str,
                   points: &[Point2<f64>],
                   circle: &Result<CircleMeasurement>,
                   polarity: Polarity| {
        let Ok(c) = circle else {
            return Contour::network(points, circle);
        };
        match refine_contour(image, camera, &c.fit.ellipse, polarity, config) {
            Ok(r) => Contour {
                source: ContourSource::Refined,
                searched: r.normals,
                rms_px: r.rms_px,
                arc_deg: r.arc_deg,
                points: r.points,
            },
            Err(e) => {
                notes.push(format!("{name} contour from the network's landmarks ({e})"));
                Contour::network(points, circle)
            }
        }
    };
    Contours {
        inner: one("hub", landmarks.inner(), &m.inner, Polarity::DarkInside),
        outer: one("rim", landmarks.outer(), &m.outer, Polarity::Either),
    }
}
