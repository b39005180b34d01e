//! The two-circle position measurement (section V-B, equations 9–14, Algorithm 1).
//!
//! Landmarks → two ellipse fits → two pairs of candidate poses → the coaxial pair →
//! the hub centre measured directly (`1O`) and through the rim (`1O' = 2O − d·2n`,
//! equation 9) → fusion by the box-centre errors `e1`, `e2` and the threshold `t`
//! (equations 10–14).

use std::fmt;

use nalgebra::{Point2, Vector3};
use rand::SeedableRng;

use crate::camera::Camera;
use crate::error::{GeometryError, Result, require_finite, require_positive};
use crate::fit::{EllipseFit, RansacConfig, fit_ellipse, fit_ellipse_ransac};
use crate::pose::{CirclePose, chen_huang, viewing_cone};
use crate::scheme::{INNER_LANDMARKS, OUTER_LANDMARKS};

/// The drogue's known shape (DESIGN §2): two coaxial circles `depth` apart.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DrogueGeometry {
    inner_radius: f64,
    outer_radius: f64,
    depth: f64,
}

impl DrogueGeometry {
    /// A drogue with hub radius r1, rim radius r2 and the distance d between the two circle
    /// planes, in metres; requires `0 < r1 < r2` and `d ≥ 0`.
    ///
    /// ```
    /// use drogue_geometry::DrogueGeometry;
    /// let g = DrogueGeometry::new(0.12, 0.30, 0.25).unwrap();
    /// assert_eq!(g.outer_radius(), 0.30);
    /// assert!(DrogueGeometry::new(0.3, 0.3, 0.25).is_err()); // r1 ≥ r2
    /// assert!(DrogueGeometry::new(0.1, 0.3, -0.1).is_err()); // negative depth
    /// ```
    pub fn new(inner_radius: f64, outer_radius: f64, depth: f64) -> Result<Self> {
        require_positive("inner_radius", inner_radius)?;
        require_positive("outer_radius", outer_radius)?;
        require_finite("depth", depth)?;
        if depth < 0.0 {
            return Err(GeometryError::InvalidParameter {
                name: "depth",
                value: depth,
                expected: "a finite number ≥ 0",
            });
        }
        if inner_radius >= outer_radius {
            return Err(GeometryError::InconsistentParameters(format!(
                "inner_radius ({inner_radius} m) must be smaller than outer_radius ({outer_radius} m)"
            )));
        }
        Ok(Self {
            inner_radius,
            outer_radius,
            depth,
        })
    }

    /// Hub (inner circle) radius r1, metres.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::DrogueGeometry::default().inner_radius(), 0.12);
    /// ```
    pub fn inner_radius(&self) -> f64 {
        self.inner_radius
    }

    /// Canopy rim (outer circle) radius r2, metres.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::DrogueGeometry::default().outer_radius(), 0.30);
    /// ```
    pub fn outer_radius(&self) -> f64 {
        self.outer_radius
    }

    /// Distance d from the hub's plane to the rim's plane along the axis, metres.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::DrogueGeometry::default().depth(), 0.25);
    /// ```
    pub fn depth(&self) -> f64 {
        self.depth
    }

    /// The same drogue scaled by `factor` (the platform experiment uses 1/3).
    ///
    /// ```
    /// use drogue_geometry::DrogueGeometry;
    /// let small = DrogueGeometry::default().scaled(1.0 / 3.0).unwrap();
    /// assert!((small.outer_radius() - 0.1).abs() < 1e-15);
    /// ```
    pub fn scaled(&self, factor: f64) -> Result<Self> {
        require_positive("scale factor", factor)?;
        Self::new(
            self.inner_radius * factor,
            self.outer_radius * factor,
            self.depth * factor,
        )
    }
}

impl Default for DrogueGeometry {
    /// The full-size drogue of DESIGN §2: r1 = 0.12 m, r2 = 0.30 m, d = 0.25 m.
    fn default() -> Self {
        Self {
            inner_radius: 0.12,
            outer_radius: 0.30,
            depth: 0.25,
        }
    }
}

/// An axis-aligned box `(x, y, w, h)` in pixels, `(x, y)` the top-left corner (DESIGN §2).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BoundingBox {
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width, > 0.
    pub width: f64,
    /// Height, > 0.
    pub height: f64,
}

impl BoundingBox {
    /// A box; width and height must be positive and every value finite.
    ///
    /// ```
    /// use drogue_geometry::BoundingBox;
    /// let b = BoundingBox::new(10.0, 20.0, 100.0, 50.0).unwrap();
    /// assert_eq!(b.centre(), nalgebra::Point2::new(60.0, 45.0));
    /// assert!(BoundingBox::new(0.0, 0.0, 0.0, 10.0).is_err());
    /// ```
    pub fn new(x: f64, y: f64, width: f64, height: f64) -> Result<Self> {
        require_finite("box x", x)?;
        require_finite("box y", y)?;
        require_positive("box width", width)?;
        require_positive("box height", height)?;
        Ok(Self {
            x,
            y,
            width,
            height,
        })
    }

    /// A box of the given size centred on `centre`; as [`BoundingBox::new`], the size must
    /// be positive and every value finite.
    ///
    /// ```
    /// use drogue_geometry::{BoundingBox, nalgebra::Point2};
    /// let b = BoundingBox::centred(Point2::new(60.0, 45.0), 100.0, 50.0).unwrap();
    /// assert_eq!((b.x, b.y), (10.0, 20.0));
    /// assert_eq!(b.centre(), Point2::new(60.0, 45.0));
    /// assert!(BoundingBox::centred(Point2::new(0.0, 0.0), -1.0, 10.0).is_err());
    /// ```
    pub fn centred(centre: Point2<f64>, width: f64, height: f64) -> Result<Self> {
        Self::new(
            centre.x - width / 2.0,
            centre.y - height / 2.0,
            width,
            height,
        )
    }

    /// The box centre `Ob` of equation 10.
    ///
    /// ```
    /// use drogue_geometry::BoundingBox;
    /// assert_eq!(BoundingBox::new(0.0, 0.0, 4.0, 2.0).unwrap().centre(), nalgebra::Point2::new(2.0, 1.0));
    /// ```
    pub fn centre(&self) -> Point2<f64> {
        Point2::new(self.x + 0.5 * self.width, self.y + 0.5 * self.height)
    }

    /// Intersection over union with another box (0 when they do not overlap).
    ///
    /// ```
    /// use drogue_geometry::BoundingBox;
    /// let a = BoundingBox::new(0.0, 0.0, 10.0, 10.0).unwrap();
    /// let b = BoundingBox::new(5.0, 0.0, 10.0, 10.0).unwrap();
    /// assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
    /// ```
    pub fn iou(&self, other: &BoundingBox) -> f64 {
        let ix = (self.x + self.width).min(other.x + other.width) - self.x.max(other.x);
        let iy = (self.y + self.height).min(other.y + other.height) - self.y.max(other.y);
        let inter = ix.max(0.0) * iy.max(0.0);
        inter / (self.width * self.height + other.width * other.height - inter)
    }

    /// The tight box around an ellipse (the ground-truth drogue box is the rim's).
    ///
    /// ```
    /// use drogue_geometry::{BoundingBox, Ellipse};
    /// use nalgebra::Point2;
    /// let e = Ellipse::new(Point2::new(50.0, 40.0), 20.0, 10.0, 0.0).unwrap();
    /// let b = BoundingBox::around_ellipse(&e);
    /// assert!((b.x - 30.0).abs() < 1e-12 && (b.height - 20.0).abs() < 1e-12);
    /// ```
    pub fn around_ellipse(ellipse: &crate::Ellipse) -> Self {
        let [hw, hh] = ellipse.half_extents();
        let c = ellipse.centre();
        Self {
            x: c.x - hw,
            y: c.y - hh,
            width: 2.0 * hw,
            height: 2.0 * hh,
        }
    }
}

/// The 48 landmarks of one drogue in observed pixels: 16 on the hub, 32 on the rim.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DrogueLandmarks {
    inner: Vec<Point2<f64>>,
    outer: Vec<Point2<f64>>,
}

impl DrogueLandmarks {
    /// Landmarks from the 16 inner and 32 outer points; counts are checked.
    ///
    /// ```
    /// use drogue_geometry::DrogueLandmarks;
    /// use nalgebra::Point2;
    /// let ok = DrogueLandmarks::new(vec![Point2::origin(); 16], vec![Point2::origin(); 32]);
    /// assert!(ok.is_ok());
    /// assert!(DrogueLandmarks::new(vec![Point2::origin(); 15], vec![Point2::origin(); 32]).is_err());
    /// ```
    pub fn new(inner: Vec<Point2<f64>>, outer: Vec<Point2<f64>>) -> Result<Self> {
        if inner.len() != INNER_LANDMARKS {
            return Err(GeometryError::WrongLandmarkCount {
                set: "inner",
                expected: INNER_LANDMARKS,
                got: inner.len(),
            });
        }
        if outer.len() != OUTER_LANDMARKS {
            return Err(GeometryError::WrongLandmarkCount {
                set: "outer",
                expected: OUTER_LANDMARKS,
                got: outer.len(),
            });
        }
        Ok(Self { inner, outer })
    }

    /// The 16 hub landmarks.
    ///
    /// ```
    /// # use drogue_geometry::DrogueLandmarks; use nalgebra::Point2;
    /// let l = DrogueLandmarks::new(vec![Point2::origin(); 16], vec![Point2::origin(); 32]).unwrap();
    /// assert_eq!(l.inner().len(), 16);
    /// ```
    pub fn inner(&self) -> &[Point2<f64>] {
        &self.inner
    }

    /// The 32 rim landmarks.
    ///
    /// ```
    /// # use drogue_geometry::DrogueLandmarks; use nalgebra::Point2;
    /// let l = DrogueLandmarks::new(vec![Point2::origin(); 16], vec![Point2::origin(); 32]).unwrap();
    /// assert_eq!(l.outer().len(), 32);
    /// ```
    pub fn outer(&self) -> &[Point2<f64>] {
        &self.outer
    }
}

/// How each contour's ellipse is fitted.
///
/// In JSON: `"direct"`, or `{"ransac": {"config": {…}, "seed": 0}}` (fields left out keep
/// their defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(rename_all = "snake_case", deny_unknown_fields)
)]
pub enum FitMethod {
    /// The direct least-squares fit on all landmarks (the paper's).
    Direct,
    /// RANSAC with a fixed seed (deterministic per frame), for occluded landmarks.
    Ransac {
        /// RANSAC settings.
        #[cfg_attr(feature = "serde", serde(default))]
        config: RansacConfig,
        /// Seed of the per-frame random stream.
        #[cfg_attr(feature = "serde", serde(default))]
        seed: u64,
    },
}

/// Settings of [`measure`]. Every field has a documented default.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct MeasureConfig {
    /// The threshold t of equations 12–14 in pixels. Default 10 px, inside the range
    /// 9.1–12.7 px where the paper's Fig. 10 has its lowest error.
    pub threshold_px: f64,
    /// A circle whose fitted ellipse has a smaller semi-minor axis than this (pixels) is
    /// unusable. Default 2 px: below it a half-pixel landmark error changes the apparent
    /// tilt by tens of degrees.
    pub min_semi_minor_px: f64,
    /// How the ellipses are fitted. Default: the direct fit.
    pub fit: FitMethod,
    /// Weight of the axial-offset term against the normal-angle term when choosing the
    /// coaxial pair of candidates (see [`measure`]).
    pub coaxial_offset_weight: f64,
}

/// Default weight of the coaxial choice's offset term (see [`MeasureConfig`]).
///
/// Chosen by measurement (docs/GEOMETRY.md, docs/CHOICES.md): the wrong pair's normals are
/// often nearly parallel while its offset is not.
pub const COAXIAL_OFFSET_WEIGHT: f64 = 10.0;

impl Default for MeasureConfig {
    fn default() -> Self {
        Self {
            threshold_px: 10.0,
            min_semi_minor_px: 2.0,
            fit: FitMethod::Direct,
            coaxial_offset_weight: COAXIAL_OFFSET_WEIGHT,
        }
    }
}

impl MeasureConfig {
    /// Check every value.
    ///
    /// ```
    /// use drogue_geometry::MeasureConfig;
    /// assert!(MeasureConfig::default().validate().is_ok());
    /// assert!(MeasureConfig { threshold_px: -1.0, ..Default::default() }.validate().is_err());
    /// assert!(MeasureConfig { min_semi_minor_px: -2.0, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        let non_negative = |name: &'static str, value: f64, expected: &'static str| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(GeometryError::InvalidParameter {
                    name,
                    value,
                    expected,
                })
            }
        };
        non_negative(
            "threshold_px",
            self.threshold_px,
            "a finite number ≥ 0 (pixels)",
        )?;
        non_negative(
            "min_semi_minor_px",
            self.min_semi_minor_px,
            "a finite number ≥ 0 (pixels)",
        )?;
        if let FitMethod::Ransac { config, .. } = &self.fit {
            crate::fit::validate_ransac_config(config)?;
        }
        non_negative(
            "coaxial_offset_weight",
            self.coaxial_offset_weight,
            "a finite number ≥ 0",
        )?;
        Ok(())
    }
}

/// One circle's measurement: its ellipse (ideal pixels), both candidate poses, the chosen one.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CircleMeasurement {
    /// The ellipse fitted to the undistorted landmarks.
    pub fit: EllipseFit,
    /// Both candidate poses (Chen–Huang).
    pub candidates: [CirclePose; 2],
    /// The candidate chosen by the coaxial constraint (or the single-circle prior).
    pub pose: CirclePose,
    /// True when the two candidates coincide (a head-on view: nothing to resolve).
    pub candidates_merged: bool,
}

/// Which term of equation 11 gave the position, or which fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum FusionCase {
    /// `u = 1`: both errors ≤ t, the mean of `1O` and `1O'`.
    Average,
    /// `v = 1`: the hub's own measurement `1O`.
    Inner,
    /// `w = 1`: the hub through the rim, `1O' = 2O − d·2n`.
    Outer,
    /// The rim was unusable; `1O` alone.
    InnerFallback,
    /// The hub was unusable; `1O'` alone.
    OuterFallback,
}

impl FusionCase {
    /// The name used in outputs.
    ///
    /// ```
    /// assert_eq!(drogue_geometry::FusionCase::OuterFallback.name(), "outer-fallback");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Self::Average => "average",
            Self::Inner => "inner",
            Self::Outer => "outer",
            Self::InnerFallback => "inner-fallback",
            Self::OuterFallback => "outer-fallback",
        }
    }
}

impl fmt::Display for FusionCase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How well the chosen pair of candidates satisfies the coaxial constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CoaxialResidual {
    /// Angle between the two circles' normals, radians.
    pub normal_angle: f64,
    /// `|2O − 1O − d·n̄|`, metres.
    pub offset: f64,
}

/// The drogue's measured position and everything that led to it.
#[derive(Debug, Clone, PartialEq)]
pub struct DrogueMeasurement {
    /// The drogue's position O: the hub centre in the camera frame, metres.
    pub position: Vector3<f64>,
    /// The drogue's axis n (+Z_D, hub towards rim, facing the camera), unit.
    pub axis: Vector3<f64>,
    /// Which case of equation 11 (or which fallback) fired.
    pub case: FusionCase,
    /// The hub's own measurement `1O`, if the hub was usable.
    pub inner_position: Option<Vector3<f64>>,
    /// The hub through the rim, `1O' = 2O − d·2n` (equation 9), if the rim was usable.
    pub inner_from_outer: Option<Vector3<f64>>,
    /// The hub circle's measurement, or why it is unusable.
    pub inner: std::result::Result<CircleMeasurement, GeometryError>,
    /// The rim circle's measurement, or why it is unusable.
    pub outer: std::result::Result<CircleMeasurement, GeometryError>,
    /// `e1 = |1Oe − Ob|` (equation 10), pixels, if the hub was usable.
    pub e1: Option<f64>,
    /// `e2 = |2Oe − Ob|` (equation 10), pixels, if the rim was usable.
    pub e2: Option<f64>,
    /// The coaxial residual of the chosen pair (both circles usable).
    pub coaxial: Option<CoaxialResidual>,
    /// Plain-language notes: fallbacks, unresolved ambiguities, merged candidates.
    pub notes: Vec<String>,
}

/// One circle from its landmarks: undistort, fit, check the size, Chen–Huang.
fn measure_circle(
    camera: &Camera,
    points: &[Point2<f64>],
    radius: f64,
    config: &MeasureConfig,
) -> Result<(EllipseFit, [CirclePose; 2])> {
    let ideal: Vec<Point2<f64>> = points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(GeometryError::NonFinitePoint {
                    index,
                    x: p.x,
                    y: p.y,
                });
            }
            camera.undistort_pixel(*p)
        })
        .collect::<Result<_>>()?;
    let fit = match config.fit {
        FitMethod::Direct => fit_ellipse(&ideal)?,
        FitMethod::Ransac { config, seed } => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            fit_ellipse_ransac(&ideal, &config, &mut rng)?.fit
        }
    };
    if fit.ellipse.semi_minor() < config.min_semi_minor_px {
        return Err(GeometryError::EllipseTooSmall {
            semi_minor_px: fit.ellipse.semi_minor(),
            min_px: config.min_semi_minor_px,
        });
    }
    let cone = viewing_cone(camera, &fit.conic);
    let poses = chen_huang(&cone, radius)?.candidates;
    Ok((fit, poses))
}

fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // atan2 form: accurate for small and large angles alike.
    a.cross(b).norm().atan2(a.dot(b))
}

/// Candidates closer than this (radians between normals) are one pose: a head-on view.
const MERGED_NORMALS: f64 = 1e-6;

/// The coaxial pair: the inner and outer candidates with (nearly) one normal and
/// `2O − 1O ≈ d·n`. Cost = angle between the normals (rad) + `offset_weight ·
/// |2O − 1O − d·n̄| / |1O|`.
fn coaxial_pair(
    inner: &[CirclePose; 2],
    outer: &[CirclePose; 2],
    depth: f64,
    offset_weight: f64,
) -> (usize, usize, CoaxialResidual) {
    let mut best = (
        0,
        0,
        f64::INFINITY,
        CoaxialResidual {
            normal_angle: f64::INFINITY,
            offset: f64::INFINITY,
        },
    );
    for (i, pi) in inner.iter().enumerate() {
        for (j, po) in outer.iter().enumerate() {
            let mean_normal = (pi.normal + po.normal).normalize();
            let normal_angle = angle_between(&pi.normal, &po.normal);
            let offset = (po.centre - pi.centre - mean_normal * depth).norm();
            let cost = normal_angle + offset_weight * offset / pi.centre.norm();
            if cost < best.2 {
                best = (
                    i,
                    j,
                    cost,
                    CoaxialResidual {
                        normal_angle,
                        offset,
                    },
                );
            }
        }
    }
    (best.0, best.1, best.3)
}

/// With one circle only the two-fold ambiguity has no geometric answer: take the candidate
/// whose axis is nearer the optical axis (the receiver flies towards the drogue, so its
/// camera's optical axis is roughly the drogue's).
fn single_circle_choice(poses: &[CirclePose; 2]) -> usize {
    if -poses[0].normal.z >= -poses[1].normal.z {
        0
    } else {
        1
    }
}

/// Equations 12–14: which term of equation 11 applies for errors `e1`, `e2` and threshold `t`.
///
/// ```
/// use drogue_geometry::{fusion_case, FusionCase};
/// assert_eq!(fusion_case(3.0, 4.0, 10.0), FusionCase::Average);
/// assert_eq!(fusion_case(3.0, 40.0, 10.0), FusionCase::Inner);
/// assert_eq!(fusion_case(30.0, 4.0, 10.0), FusionCase::Outer);
/// assert_eq!(fusion_case(30.0, 20.0, 10.0), FusionCase::Outer); // both large: the smaller
/// assert_eq!(fusion_case(20.0, 20.0, 10.0), FusionCase::Inner); // tie: v(x, y) holds
/// ```
pub fn fusion_case(e1: f64, e2: f64, threshold: f64) -> FusionCase {
    let u = e1 <= threshold && e2 <= threshold;
    let v = e1 <= e2 && e2 > threshold;
    if u {
        FusionCase::Average
    } else if v {
        FusionCase::Inner
    } else {
        // w(e1, e2) = 1: e1 > t and e2 < e1 (the remaining case of 12–14).
        FusionCase::Outer
    }
}

/// Measure the drogue's position from its 48 landmarks (Algorithm 1).
///
/// `landmarks` are observed pixels (undistorted here when the camera has distortion);
/// `bbox` is the drogue box whose centre enters equation 10. One unusable circle (too few
/// or degenerate points, a tiny ellipse, no pose) falls back to the other with a note;
/// both unusable is an error. No output is ever NaN.
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let axis = Vector3::new(0.2, -0.1, -1.0).normalize();
/// let hub = Vector3::new(0.3, 0.2, 8.0);
/// let inner = Circle3::new(hub, axis, g.inner_radius()).unwrap();
/// let outer = Circle3::new(hub + axis * g.depth(), axis, g.outer_radius()).unwrap();
/// let landmarks = DrogueLandmarks::new(
///     inner.project_points(&cam, 16, 0.0).unwrap(),
///     outer.project_points(&cam, 32, 0.0).unwrap(),
/// ).unwrap();
/// let rim = outer.image_conic(&cam).unwrap().to_ellipse().unwrap();
/// let bbox = BoundingBox::around_ellipse(&rim);
/// let m = measure(&cam, &g, &MeasureConfig::default(), &landmarks, &bbox).unwrap();
/// assert!((m.position - hub).norm() < 1e-9 * 8.0);
/// assert!((m.axis - axis).norm() < 1e-9);
/// ```
pub fn measure(
    camera: &Camera,
    geometry: &DrogueGeometry,
    config: &MeasureConfig,
    landmarks: &DrogueLandmarks,
    bbox: &BoundingBox,
) -> Result<DrogueMeasurement> {
    measure_contours(
        camera,
        geometry,
        config,
        landmarks.inner(),
        landmarks.outer(),
        bbox,
    )
}

/// Why a hub's and a rim's image ellipses cannot be one drogue's, if they cannot: the hub
/// is the smaller circle and sits inside the rim, whatever the view (the rim is the larger
/// circle and the nearer one). A hub not smaller than its rim is most often the two
/// contours swapped; a hub centred outside the rim another object taken for it.
///
/// ```
/// use drogue_geometry::{Ellipse, impossible_pair, nalgebra::Point2};
/// let rim = Ellipse::new(Point2::new(320.0, 240.0), 86.0, 80.0, 0.0).unwrap();
/// let hub = Ellipse::new(Point2::new(322.0, 241.0), 34.0, 32.0, 0.0).unwrap();
/// assert_eq!(impossible_pair(&hub, &rim), None);
/// assert!(impossible_pair(&rim, &hub).unwrap().contains("swapped"));
/// let far = Ellipse::new(Point2::new(710.0, 240.0), 34.0, 32.0, 0.0).unwrap();
/// assert!(impossible_pair(&far, &rim).unwrap().contains("outside the rim"));
/// ```
pub fn impossible_pair(hub: &crate::Ellipse, rim: &crate::Ellipse) -> Option<String> {
    if hub.semi_major() >= rim.semi_major() {
        return Some(format!(
            "the hub's ellipse (semi-major axis {:.1} px) is not smaller than the rim's ({:.1} px): are the hub and the rim swapped?",
            hub.semi_major(),
            rim.semi_major()
        ));
    }
    let apart = (hub.centre() - rim.centre()).norm();
    if apart > rim.semi_major() {
        return Some(format!(
            "the hub's centre is {apart:.1} px from the rim's, outside the rim (semi-major axis {:.1} px)",
            rim.semi_major()
        ));
    }
    None
}

/// [`measure`] from any number of points on each contour (observed pixels): the hub's
/// and the rim's edge points of the full-resolution contour stage, or the landmarks.
/// At least five points per contour (a contour with fewer is unusable, as in `measure`).
///
/// ```
/// use drogue_geometry::*;
/// use nalgebra::Vector3;
/// let cam = Camera::platform_default();
/// let g = DrogueGeometry::default();
/// let axis = Vector3::new(0.1, 0.2, -1.0).normalize();
/// let hub = Vector3::new(-0.2, 0.1, 6.0);
/// let inner = Circle3::new(hub, axis, g.inner_radius()).unwrap();
/// let outer = Circle3::new(hub + axis * g.depth(), axis, g.outer_radius()).unwrap();
/// let (i, o) = (inner.project_points(&cam, 90, 0.0).unwrap(), outer.project_points(&cam, 200, 0.0).unwrap());
/// let bbox = BoundingBox::around_ellipse(&outer.image_conic(&cam).unwrap().to_ellipse().unwrap());
/// let m = measure_contours(&cam, &g, &MeasureConfig::default(), &i, &o, &bbox).unwrap();
/// assert!((m.position - hub).norm() < 1e-9 * 6.0);
/// ```
pub fn measure_contours(
    camera: &Camera,
    geometry: &DrogueGeometry,
    config: &MeasureConfig,
    inner_points: &[Point2<f64>],
    outer_points: &[Point2<f64>],
    bbox: &BoundingBox,
) -> Result<DrogueMeasurement> {
    config.validate()?;
    let box_centre = camera.undistort_pixel(bbox.centre())?;
    let inner = measure_circle(camera, inner_points, geometry.inner_radius(), config);
    let outer = measure_circle(camera, outer_points, geometry.outer_radius(), config);
    let mut notes = Vec::new();
    let merged = |p: &[CirclePose; 2]| angle_between(&p[0].normal, &p[1].normal) < MERGED_NORMALS;

    let depth = geometry.depth();
    let through_rim = |c: &CircleMeasurement| c.pose.centre - c.pose.normal * depth;
    let offset_px = |c: &CircleMeasurement| (c.fit.ellipse.centre() - box_centre).norm();
    let single_note = |notes: &mut Vec<String>, poses: &[CirclePose; 2]| {
        if !merged(poses) {
            notes.push(
                "two-fold ambiguity unresolved: chose the axis nearer the optical axis".into(),
            );
        }
    };

    let (inner, outer, coaxial, position, axis, case) = match (inner, outer) {
        (Err(inner), Err(outer)) => {
            return Err(GeometryError::NoUsableCircle {
                inner: Box::new(inner),
                outer: Box::new(outer),
            });
        }
        (Ok((fi, pi)), Ok((fo, po))) => {
            if let Some(why) = impossible_pair(&fi.ellipse, &fo.ellipse) {
                return Err(GeometryError::InconsistentParameters(why));
            }
            let (i, j, residual) = coaxial_pair(&pi, &po, depth, config.coaxial_offset_weight);
            let ci = circle(fi, pi, i, merged(&pi));
            let co = circle(fo, po, j, merged(&po));
            if residual.normal_angle > 20f64.to_radians() {
                notes.push(format!(
                    "the two circles disagree: their normals differ by {:.1}°",
                    residual.normal_angle.to_degrees()
                ));
            }
            let (position, axis, case) =
                match fusion_case(offset_px(&ci), offset_px(&co), config.threshold_px) {
                    FusionCase::Average => (
                        0.5 * (ci.pose.centre + through_rim(&co)),
                        (ci.pose.normal + co.pose.normal).normalize(),
                        FusionCase::Average,
                    ),
                    FusionCase::Inner => (ci.pose.centre, ci.pose.normal, FusionCase::Inner),
                    _ => (through_rim(&co), co.pose.normal, FusionCase::Outer),
                };
            (Ok(ci), Ok(co), Some(residual), position, axis, case)
        }
        (Ok((fi, pi)), Err(e)) => {
            notes.push(format!("outer rim unusable ({e}); hub alone"));
            single_note(&mut notes, &pi);
            let ci = circle(fi, pi, single_circle_choice(&pi), merged(&pi));
            let (position, axis) = (ci.pose.centre, ci.pose.normal);
            (
                Ok(ci),
                Err(e),
                None,
                position,
                axis,
                FusionCase::InnerFallback,
            )
        }
        (Err(e), Ok((fo, po))) => {
            notes.push(format!("inner hub unusable ({e}); rim alone"));
            single_note(&mut notes, &po);
            let co = circle(fo, po, single_circle_choice(&po), merged(&po));
            let (position, axis) = (through_rim(&co), co.pose.normal);
            (
                Err(e),
                Ok(co),
                None,
                position,
                axis,
                FusionCase::OuterFallback,
            )
        }
    };
    for (name, c) in [("hub", &inner), ("rim", &outer)] {
        if let Ok(c) = c {
            if c.candidates_merged {
                notes.push(format!(
                    "{name}: head-on view, the two candidate poses coincide"
                ));
            }
        }
    }
    let inner_position = inner.as_ref().ok().map(|c| c.pose.centre);
    let inner_from_outer = outer.as_ref().ok().map(through_rim);
    let e1 = inner.as_ref().ok().map(offset_px);
    let e2 = outer.as_ref().ok().map(offset_px);
    if !(position.iter().chain(axis.iter()).all(|v| v.is_finite())) {
        return Err(GeometryError::NonFiniteResult("drogue position"));
    }
    Ok(DrogueMeasurement {
        position,
        axis,
        case,
        inner_position,
        inner_from_outer,
        inner,
        outer,
        e1,
        e2,
        coaxial,
        notes,
    })
}

fn circle(
    fit: EllipseFit,
    candidates: [CirclePose; 2],
    chosen: usize,
    merged: bool,
) -> CircleMeasurement {
    CircleMeasurement {
        fit,
        candidates,
        pose: candidates[chosen.min(1)],
        candidates_merged: merged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Circle3;

    fn scene(hub: Vector3<f64>, axis: Vector3<f64>) -> (DrogueLandmarks, BoundingBox) {
        let cam = Camera::platform_default();
        let g = DrogueGeometry::default();
        let axis = axis.normalize();
        let inner = Circle3::new(hub, axis, g.inner_radius()).unwrap();
        let outer = Circle3::new(hub + axis * g.depth(), axis, g.outer_radius()).unwrap();
        let l = DrogueLandmarks::new(
            inner.project_points(&cam, 16, 0.1).unwrap(),
            outer.project_points(&cam, 32, 0.2).unwrap(),
        )
        .unwrap();
        let rim = outer.image_conic(&cam).unwrap().to_ellipse().unwrap();
        (l, BoundingBox::around_ellipse(&rim))
    }

    /// The platform camera and the full-size drogue.
    fn measured(
        l: &DrogueLandmarks,
        b: &BoundingBox,
        config: &MeasureConfig,
    ) -> Result<DrogueMeasurement> {
        measure(
            &Camera::platform_default(),
            &DrogueGeometry::default(),
            config,
            l,
            b,
        )
    }

    #[test]
    fn fusion_cases_cover_equations_12_to_14() {
        assert_eq!(fusion_case(10.0, 10.0, 10.0), FusionCase::Average);
        assert_eq!(fusion_case(0.0, 10.1, 10.0), FusionCase::Inner);
        assert_eq!(fusion_case(10.1, 0.0, 10.0), FusionCase::Outer);
        assert_eq!(fusion_case(11.0, 12.0, 10.0), FusionCase::Inner);
        assert_eq!(fusion_case(12.0, 11.0, 10.0), FusionCase::Outer);
        assert_eq!(fusion_case(5.0, 5.0, 0.0), FusionCase::Inner);
    }

    #[test]
    fn tilted_drogue_picks_the_coaxial_pair() {
        let hub = Vector3::new(-0.4, 0.3, 5.0);
        let axis = Vector3::new(0.5, 0.3, -1.0);
        let (l, b) = scene(hub, axis);
        let m = measured(&l, &b, &MeasureConfig::default()).unwrap();
        assert!((m.position - hub).norm() < 1e-9 * 5.0);
        assert!((m.axis - axis.normalize()).norm() < 1e-9);
        let c = m.coaxial.unwrap();
        assert!(c.normal_angle < 1e-8 && c.offset < 1e-8);
        // The box is the rim's, so e2 = |rim ellipse centre − box centre| vanishes.
        assert!(m.e2.unwrap() < 1e-9);
        assert!(m.notes.is_empty(), "{:?}", m.notes);
    }

    #[test]
    fn unusable_hub_falls_back_to_the_rim_with_a_reason() {
        let hub = Vector3::new(0.1, 0.0, 6.0);
        let axis = Vector3::new(0.3, 0.0, -1.0);
        let (l, b) = scene(hub, axis);
        let collinear: Vec<_> = (0..16)
            .map(|i| Point2::new(i as f64, 2.0 * i as f64))
            .collect();
        let broken = DrogueLandmarks::new(collinear, l.outer().to_vec()).unwrap();
        let m = measured(&broken, &b, &MeasureConfig::default()).unwrap();
        assert_eq!(m.case, FusionCase::OuterFallback);
        assert!(m.inner.is_err());
        assert!(m.notes.iter().any(|n| n.contains("inner hub unusable")));
        assert!(m.position.iter().all(|v| v.is_finite()));
        // The ambiguity is unresolved with one circle; either candidate is near the truth.
        assert!((m.position - hub).norm() < 0.5);
    }

    #[test]
    fn tiny_rim_falls_back_to_the_hub_and_both_failing_is_an_error() {
        let hub = Vector3::new(0.0, 0.0, 6.0);
        let (l, b) = scene(hub, Vector3::new(0.0, 0.0, -1.0));
        let config = MeasureConfig {
            min_semi_minor_px: 40.0, // the hub (≈27 px) and the rim (≈ 62 px): only the rim passes
            ..Default::default()
        };
        let m = measured(&l, &b, &config).unwrap();
        assert_eq!(m.case, FusionCase::OuterFallback);
        assert!(matches!(
            m.inner,
            Err(GeometryError::EllipseTooSmall { .. })
        ));
        let config = MeasureConfig {
            min_semi_minor_px: 1000.0,
            ..Default::default()
        };
        assert!(matches!(
            measured(&l, &b, &config),
            Err(GeometryError::NoUsableCircle { .. })
        ));
    }

    #[test]
    fn head_on_view_is_measured_and_noted() {
        let hub = Vector3::new(0.0, 0.0, 10.0);
        let (l, b) = scene(hub, Vector3::new(0.0, 0.0, -1.0));
        let m = measured(&l, &b, &MeasureConfig::default()).unwrap();
        assert_eq!(m.case, FusionCase::Average);
        // Head-on the axis is determined only to √ε of the conic's rounding (≈1e-7 rad),
        // which the rim's depth d carries into 1O'; the position stays within 1e-8 relative.
        assert!((m.position - hub).norm() < 1e-8 * 10.0, "{m:?}");
        assert!(m.notes.iter().any(|n| n.contains("head-on")));
    }

    #[test]
    fn large_hub_offset_selects_the_rim_term() {
        // Strong tilt at close range: the hub's ellipse centre is far from the rim box centre.
        let hub = Vector3::new(0.0, 0.0, 2.5);
        let (l, b) = scene(hub, Vector3::new(0.6, 0.0, -1.0));
        let m = measured(&l, &b, &MeasureConfig::default()).unwrap();
        assert!(m.e1.unwrap() > 10.0);
        assert_eq!(m.case, FusionCase::Outer);
    }
}
