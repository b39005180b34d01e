//! The end-to-end measurement (DESIGN §1): image + drogue box → network input → MPDCNN →
//! 48 landmarks in pixels (equations 5–6) → the geometry of `drogue-geometry` → position.

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{
    Baselines, BoundingBox, Camera, DrogueGeometry, DrogueLandmarks, DrogueMeasurement, Ellipse,
    INNER_LANDMARKS, MeasureConfig, baselines, measure, measure_contours,
};
use drogue_landmarks::{Network, Workspace, denormalise};
use drogue_nn::box_input;
use image::GrayImage;
use thiserror::Error;

mod contours;
mod detect;
mod experiments;
mod find_config;
mod measure_refined;
mod refinement;
mod snap;
mod track;
mod washed;

pub use contours::{Contour, Contours, CovarianceCalibration};
pub use detect::{Finder, FinderWorkspace, Finding, Found, NoDrogue};
pub use find_config::{FindConfig, GivenBoxes};
pub use refinement::{
    CloserLook, CoarseRetry, MAX_STAGES, Refinement, StagePasses, Verification, verified_score,
};
pub use snap::{MAX_SNAP_RAYS, RimSnap, snap_rim};
pub use track::{
    FilterConfig, FilterOutcome, FreshLook, PositionFilter, Recheck, TrackFrame, TrackStatus,
    Tracker, TrackerConfig,
};
pub use washed::{WashedCanopy, rim_from_hub, washed_out_hub};

pub use experiments::{
    CLOSE_RANGE_M, METHODS, MeasuredFrame, Method, MethodErrors, MethodPositions, PlatformFrame,
    PlatformRun, SWEEP_CASES, SequenceLandmarks, best_threshold_range, method_errors,
    sequence_landmarks,
};

/// Why a frame could not be measured (the other frames of a batch still are).
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The box is unusable for this image.
    #[error("box {x:.1}, {y:.1}, {w:.1}, {h:.1}: {why}")]
    Box {
        /// Box left.
        x: f64,
        /// Box top.
        y: f64,
        /// Box width.
        w: f64,
        /// Box height.
        h: f64,
        /// What is wrong.
        why: String,
    },
    /// The network must predict both contours.
    #[error(
        "the model `{0}` does not predict all 48 landmarks (sc1 and sc2 predict one contour each)"
    )]
    IncompleteModel(String),
    /// What the network saw is not a drogue filling the box.
    #[error("no drogue found in the box: {0}")]
    NoDrogue(String),
    /// A dataset could not be used.
    #[error("{0}")]
    Data(String),
    /// The network failed.
    #[error(transparent)]
    Network(#[from] drogue_nn::NnError),
    /// The geometry failed (e.g. neither circle usable).
    #[error(transparent)]
    Geometry(#[from] drogue_geometry::GeometryError),
    /// A setting is out of its range, or a configuration file cannot be used (the file,
    /// the field and what was expected).
    #[error("{0}")]
    Config(String),
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, PipelineError>;

/// Smallest box side the network can read, pixels.
pub const MIN_BOX_PX: f64 = 8.0;

/// The least share of a box inside the image. In the last metres the rim runs past the
/// frame's edge while the hub is still inside: a hub box just inside a corner leaves about
/// half of the rim's box inside, a little less with tilt (`docking` frames down to 48 %).
pub const MIN_INSIDE_SHARE: f64 = 0.25;

/// Everything needed to measure frames: the landmark network, the camera, the drogue's
/// geometry and the measurement settings. The networks are shared (`Arc`): a copy with
/// another camera, geometry or setting copies no weights.
#[derive(Debug, Clone)]
pub struct Pipeline {
    network: std::sync::Arc<Network>,
    camera: Camera,
    geometry: DrogueGeometry,
    config: MeasureConfig,
    drogue_check: Option<DrogueCheck>,
    /// The full-resolution contour stage's settings; `None`: the network's landmarks are
    /// the contours ([`Pipeline::with_contours`]).
    contours: Option<drogue_contour::ContourConfig>,
    /// The joint fit's settings; `None`: eq. 11's position is the headline
    /// ([`Pipeline::with_joint_fit`]).
    joint_fit: Option<drogue_geometry::JointFitConfig>,
    /// The contours' systematic errors added to the joint fit's covariance.
    calibration: CovarianceCalibration,
}

/// The image evidence a box must show to count as a drogue. The network draws a drogue in
/// any box, so the pipeline looks at the image under its ellipses: the hub must be darker
/// than the canopy ([`hub_contrast`]) and the rim must be an edge ([`rim_edge`]).
///
/// The defaults were chosen with `examples/no_drogue_study.rs` on the shipped model (the
/// figures: docs/CHOICES.md). `"drogue_check": false` in `--config` turns the check off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrogueCheck {
    /// Least [`hub_contrast`]. Default 0.05.
    pub min_hub_contrast: f64,
    /// Least [`rim_edge`]. Default 0.03.
    pub min_rim_edge: f64,
}

impl Default for DrogueCheck {
    fn default() -> Self {
        Self {
            min_hub_contrast: 0.05,
            min_rim_edge: 0.03,
        }
    }
}

impl DrogueCheck {
    /// The check for boxes the detector found, whose score has already passed a threshold
    /// calibrated for false alarms (`drogue detect --calibrate`): a weaker rim edge is
    /// enough: the faint canopies against bright cloud that the default rejects are real
    /// drogues there. Chosen with the shipped detector on calibration frames
    /// (docs/CHOICES.md).
    ///
    /// ```
    /// let c = drogue_pipeline::DrogueCheck::after_detector();
    /// assert!(c.min_rim_edge < drogue_pipeline::DrogueCheck::default().min_rim_edge);
    /// ```
    pub fn after_detector() -> Self {
        Self {
            min_rim_edge: 0.015,
            ..Self::default()
        }
    }
}

/// One measured frame: the predicted landmarks, the measurement and both baselines.
#[derive(Debug, Clone)]
pub struct FrameMeasurement {
    /// The 48 landmarks, observed pixels of the frame.
    pub landmarks: DrogueLandmarks,
    /// The two-circle measurement.
    pub measurement: DrogueMeasurement,
    /// Martinez and Yin on the same fitted ellipses.
    pub baselines: Baselines,
    /// Notes on the frame itself (e.g. a box partly outside the image).
    pub notes: Vec<String>,
    /// The hub's ellipse (pixels) when the canopy was washed out and the box measured in
    /// is the rim drawn from it ([`Refinement::washed_canopy`]); `None` otherwise.
    pub washed_hub: Option<Ellipse>,
    /// The points each contour was measured from: refined in the image, or the
    /// network's landmarks ([`Pipeline::with_contours`]).
    pub contours: Contours,
    /// The joint fit of both circles to those points, when it ran and succeeded.
    pub joint: Option<drogue_geometry::JointFit>,
    /// The position to report: the joint fit's, or eq. 11's with why
    /// ([`drogue_geometry::headline`]).
    pub headline: drogue_geometry::Headline,
}

impl Pipeline {
    /// A pipeline; the network (owned or already shared) must predict all 48 landmarks.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default());
    /// assert!(p.is_ok());
    /// let sc1 = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
    /// assert!(drogue_pipeline::Pipeline::new(sc1, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).is_err());
    /// ```
    pub fn new(
        network: impl Into<std::sync::Arc<Network>>,
        camera: Camera,
        geometry: DrogueGeometry,
        config: MeasureConfig,
    ) -> Result<Self> {
        let network = network.into();
        let arch = network.config().arch;
        if !(arch.predicts_inner() && arch.predicts_outer()) {
            return Err(PipelineError::IncompleteModel(arch.name().to_string()));
        }
        config.validate()?;
        Ok(Self {
            network,
            camera,
            geometry,
            config,
            drogue_check: Some(DrogueCheck::default()),
            contours: Some(drogue_contour::ContourConfig::default()),
            joint_fit: Some(drogue_geometry::JointFitConfig::default()),
            calibration: CovarianceCalibration::default(),
        })
    }

    /// A copy whose joint-fit covariances carry `calibration`'s systematic contour errors.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let c = drogue_pipeline::CovarianceCalibration { refined_px: 0.1, refined_rms_share: 0.5, network_px: 1.0 };
    /// assert_eq!(p.with_calibration(c).calibration(), c);
    /// ```
    pub fn with_calibration(&self, calibration: CovarianceCalibration) -> Self {
        Self {
            calibration,
            ..self.clone()
        }
    }

    /// The covariance calibration ([`Pipeline::with_calibration`]).
    pub fn calibration(&self) -> CovarianceCalibration {
        self.calibration
    }

    /// A copy that fits both circles together ([`drogue_geometry::fit_joint`], to the
    /// contours' points, from eq. 11's branches) for the headline position and its
    /// covariance with `joint_fit`'s settings (the default), or with `None` reports eq. 11's.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert!(p.joint_fit().is_some());
    /// assert!(p.with_joint_fit(None).joint_fit().is_none());
    /// ```
    pub fn with_joint_fit(&self, joint_fit: Option<drogue_geometry::JointFitConfig>) -> Self {
        Self {
            joint_fit,
            ..self.clone()
        }
    }

    /// The joint fit's settings ([`Pipeline::with_joint_fit`]).
    pub fn joint_fit(&self) -> Option<&drogue_geometry::JointFitConfig> {
        self.joint_fit.as_ref()
    }

    /// A copy that measures each contour in the full-resolution image with `contours`'
    /// settings ([`drogue_contour::refine_contour`], the default), or with `None` from the
    /// network's landmarks alone (the paper's method).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert!(p.contours().is_some());
    /// assert!(p.with_contours(None).contours().is_none());
    /// ```
    pub fn with_contours(&self, contours: Option<drogue_contour::ContourConfig>) -> Self {
        Self {
            contours,
            ..self.clone()
        }
    }

    /// The contour stage's settings ([`Pipeline::with_contours`]).
    pub fn contours(&self) -> Option<&drogue_contour::ContourConfig> {
        self.contours.as_ref()
    }

    /// A copy with another image-evidence check, or none (`None`: every box is taken to
    /// hold a drogue).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert!(p.drogue_check().is_some());
    /// assert!(p.with_drogue_check(None).drogue_check().is_none());
    /// ```
    pub fn with_drogue_check(&self, check: Option<DrogueCheck>) -> Self {
        Self {
            drogue_check: check,
            ..self.clone()
        }
    }

    /// The image-evidence check in use.
    pub fn drogue_check(&self) -> Option<DrogueCheck> {
        self.drogue_check
    }

    /// The camera.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert_eq!(p.camera().intrinsics().cx, 639.5);
    /// ```
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The drogue geometry.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert_eq!(p.geometry().depth(), 0.25);
    /// ```
    pub fn geometry(&self) -> &DrogueGeometry {
        &self.geometry
    }

    /// A copy measuring with other settings (e.g. another fusion threshold).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let q = p.with_config(drogue_geometry::MeasureConfig { threshold_px: 3.0, ..Default::default() }).unwrap();
    /// assert_eq!(q.config().threshold_px, 3.0);
    /// ```
    pub fn with_config(&self, config: MeasureConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            ..self.clone()
        })
    }

    /// A copy for another camera (a dataset's images each carry their own).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let cam = drogue_geometry::Camera::new(drogue_geometry::Intrinsics { fx: 500.0, fy: 500.0, cx: 47.5, cy: 47.5 }, None).unwrap();
    /// assert_eq!(p.with_camera(cam).camera().intrinsics().fx, 500.0);
    /// ```
    pub fn with_camera(&self, camera: Camera) -> Self {
        Self {
            camera,
            ..self.clone()
        }
    }

    /// A copy for another drogue geometry.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let g = drogue_geometry::DrogueGeometry::new(0.04, 0.1, 0.08).unwrap();
    /// assert_eq!(p.with_geometry(g).geometry(), &g);
    /// ```
    pub fn with_geometry(&self, geometry: DrogueGeometry) -> Self {
        Self {
            geometry,
            ..self.clone()
        }
    }

    /// The measurement settings.
    pub fn config(&self) -> &MeasureConfig {
        &self.config
    }

    /// Check a box against the image: finite, at least [`MIN_BOX_PX`] on each side, and at
    /// least [`MIN_INSIDE_SHARE`] of it inside the image. A box partly outside is allowed with a note (its
    /// outside pixels repeat the image's edge).
    fn check_box(image: &GrayImage, b: &BoundingBox) -> Result<Vec<String>> {
        let fail = |why: String| PipelineError::Box {
            x: b.x,
            y: b.y,
            w: b.width,
            h: b.height,
            why,
        };
        if b.width < MIN_BOX_PX || b.height < MIN_BOX_PX {
            return Err(fail(format!(
                "smaller than {MIN_BOX_PX} px on a side: too few pixels to find landmarks"
            )));
        }
        let (w, h) = (image.width() as f64, image.height() as f64);
        let ix = (b.x + b.width).min(w - 0.5) - b.x.max(-0.5);
        let iy = (b.y + b.height).min(h - 0.5) - b.y.max(-0.5);
        let inside = ix.max(0.0) * iy.max(0.0) / (b.width * b.height);
        if inside <= 0.0 {
            return Err(fail(format!("entirely outside the {w}×{h} image")));
        }
        if inside < MIN_INSIDE_SHARE {
            return Err(fail(format!(
                "only {:.0} % inside the {w}×{h} image",
                100.0 * inside
            )));
        }
        // Half a pixel past the edge (a box drawn on pixel edges rather than centres) is
        // not worth a note.
        Ok(if inside < 0.99 {
            vec![format!(
                "the box is {:.0} % inside the image; the rest repeats the image's edge",
                100.0 * inside
            )]
        } else {
            Vec::new()
        })
    }

    /// The 48 landmarks of the drogue in `bbox` (observed pixels of the frame).
    pub fn landmarks(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        workspace: &mut Workspace,
    ) -> Result<DrogueLandmarks> {
        let input = box_input(image, bbox, self.network.config().input);
        let out = self.network.forward(&input, 1, workspace)?;
        let points = denormalise(&out.values, bbox);
        let inner: Vec<Point2<f64>> = points[..INNER_LANDMARKS].to_vec();
        let outer: Vec<Point2<f64>> = points[INNER_LANDMARKS..].to_vec();
        Ok(DrogueLandmarks::new(inner, outer)?)
    }

    /// Measure the drogue in `bbox` of a grey frame.
    ///
    /// Fails (for this frame only) on a box that is too small or mostly outside the image,
    /// and when what the network sees is not a drogue: the rim's fitted ellipse must fill
    /// the box (its tight box overlapping the given one by IoU ≥ 0.4) and contain the hub's.
    ///
    /// ```no_run
    /// # let (p, frame, bbox): (drogue_pipeline::Pipeline, image::GrayImage, drogue_geometry::BoundingBox) = todo!();
    /// let m = p.measure(&frame, &bbox, &mut drogue_landmarks::Workspace::default()).unwrap();
    /// println!("drogue at {:?} m", m.measurement.position);
    /// ```
    pub fn measure(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        workspace: &mut Workspace,
    ) -> Result<FrameMeasurement> {
        self.measure_checking(image, bbox, workspace, Evidence::Full)
    }

    /// A note when the camera states an image size other than `image`'s: its intrinsics
    /// then describe another image (a crop or a scaled frame needs its own camera), and the
    /// position is off by the scale between them.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let crop = image::GrayImage::new(96, 96);
    /// assert!(p.camera_size_note(&crop).unwrap().contains("1280×960"));
    /// assert!(p.camera_size_note(&image::GrayImage::new(1280, 960)).is_none());
    /// ```
    pub fn camera_size_note(&self, image: &GrayImage) -> Option<String> {
        let [w, h] = self.camera.image_size()?;
        (image.dimensions() != (w, h)).then(|| {
            format!(
                "the camera is calibrated for {w}×{h} images but this one is {}×{}: the \
                 position is right only if this image has that camera's intrinsics (give \
                 the crop's or the scaled frame's own camera)",
                image.width(),
                image.height()
            )
        })
    }

    /// [`Pipeline::measure`] with the no-drogue check's image evidence as `evidence` says.
    pub(crate) fn measure_checking(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        workspace: &mut Workspace,
        evidence: Evidence,
    ) -> Result<FrameMeasurement> {
        let mut notes = Self::check_box(image, bbox)?;
        if let Some(note) = self.camera_size_note(image) {
            notes.push(note);
        }
        let landmarks = self.landmarks(image, bbox, workspace)?;
        let measurement = measure(&self.camera, &self.geometry, &self.config, &landmarks, bbox)?;
        if let Ok(outer) = &measurement.outer {
            let rim = BoundingBox::around_ellipse(&outer.fit.ellipse);
            let iou = box_iou(&rim, bbox);
            if iou < 0.4 {
                return Err(PipelineError::NoDrogue(format!(
                    "the predicted rim does not fill the box (IoU {iou:.2} with it)"
                )));
            }
            if let Ok(inner) = &measurement.inner {
                // The normalised conic is negative inside the ellipse.
                if outer.fit.conic.evaluate(inner.fit.ellipse.centre()) > 0.0 {
                    return Err(PipelineError::NoDrogue(
                        "the predicted hub lies outside the predicted rim".into(),
                    ));
                }
            }
            if let Some(check) = self.drogue_check.filter(|_| evidence != Evidence::Off) {
                let edge = rim_edge(image, &outer.fit.ellipse).unwrap_or(0.0);
                if evidence == Evidence::Full && edge < check.min_rim_edge {
                    return Err(PipelineError::NoDrogue(format!(
                        "no edge along the predicted rim (rim edge {edge:.3} < {})",
                        check.min_rim_edge
                    )));
                }
                if let Ok(inner) = &measurement.inner {
                    let contrast =
                        hub_contrast(image, &inner.fit.ellipse, &outer.fit.ellipse).unwrap_or(0.0);
                    if contrast < check.min_hub_contrast {
                        return Err(PipelineError::NoDrogue(format!(
                            "the predicted hub is not darker than the canopy (hub contrast {contrast:.3} < {})",
                            check.min_hub_contrast
                        )));
                    }
                }
            }
        }
        // The contours measured in the image, once the network's prediction passed the
        // check: the geometry again on their points.
        let (measurement, contours) = match &self.contours {
            None => {
                let network = Contours::network(&landmarks, &measurement);
                (measurement, network)
            }
            Some(config) => {
                let refined = contours::refine(
                    image,
                    &self.camera,
                    &self.geometry,
                    &landmarks,
                    &measurement,
                    config,
                    &mut notes,
                );
                if refined.any_refined() {
                    match measure_contours(
                        &self.camera,
                        &self.geometry,
                        &self.config,
                        &refined.inner.points,
                        &refined.outer.points,
                        bbox,
                    ) {
                        Ok(m) => (m, refined),
                        Err(e) => {
                            notes.push(format!(
                                "the refined contours gave no measurement ({e}): measured from the network's landmarks"
                            ));
                            let network = Contours::network(&landmarks, &measurement);
                            (measurement, network)
                        }
                    }
                } else {
                    (measurement, refined)
                }
            }
        };
        let baselines = baselines(&self.camera, &self.geometry, &measurement);
        let (joint, headline) = self.headline(&measurement, &contours);
        Ok(FrameMeasurement {
            landmarks,
            measurement,
            baselines,
            notes,
            washed_hub: None,
            contours,
            joint,
            headline,
        })
    }
}

impl Pipeline {
    /// The joint fit of `contours` from `measurement`'s branches, and the headline it
    /// gives (eq. 11's, with a note, without a joint fit).
    pub(crate) fn headline(
        &self,
        measurement: &DrogueMeasurement,
        contours: &Contours,
    ) -> (Option<drogue_geometry::JointFit>, drogue_geometry::Headline) {
        drogue_geometry::joint_headline(
            &self.camera,
            &self.geometry,
            measurement,
            (&contours.inner.points, &contours.outer.points),
            self.joint_fit.as_ref(),
            [
                self.calibration.of(&contours.inner),
                self.calibration.of(&contours.outer),
            ],
        )
    }
}

/// Which of the no-drogue check's image evidence a measurement asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Evidence {
    /// The hub's contrast and the rim's edge.
    Full,
    /// The hub's contrast alone (a rim drawn from a washed-out canopy's hub has no edge to
    /// show).
    NoRimEdge,
    /// None: a verifier decides instead ([`Verification::replaces_check`]).
    Off,
}

/// How much darker the hub is than the canopy around it, from the fitted ellipses:
/// `(canopy − hub) / (canopy + hub + 16)` on median grey values, where `hub` is the region
/// inside 0.7 × the hub ellipse and `canopy` the ring from 1.3 × the hub ellipse to 0.9 × the
/// rim ellipse. The drogue's hub is black, so a drogue gives a clearly positive value and
/// a box of sky, wall or tanker skin, where the network still draws a drogue, about zero.
/// `None` when either region has fewer than 8 pixels in the image.
///
/// ```
/// use drogue_geometry::{Ellipse, nalgebra::Point2};
/// let mut img = image::GrayImage::from_pixel(100, 100, image::Luma([200]));
/// let hub = Ellipse::new(Point2::new(50.0, 50.0), 10.0, 10.0, 0.0).unwrap();
/// let rim = Ellipse::new(Point2::new(50.0, 50.0), 30.0, 30.0, 0.0).unwrap();
/// assert!(drogue_pipeline::hub_contrast(&img, &hub, &rim).unwrap().abs() < 1e-9);
/// for (x, y, p) in img.enumerate_pixels_mut() {
///     if (x as f64 - 50.0).hypot(y as f64 - 50.0) < 10.0 { p.0 = [20]; }
/// }
/// assert!(drogue_pipeline::hub_contrast(&img, &hub, &rim).unwrap() > 0.7);
/// ```
pub fn hub_contrast(image: &GrayImage, hub: &Ellipse, rim: &Ellipse) -> Option<f64> {
    let (hub_radius2, rim_radius2) = (Radius2::of(hub), Radius2::of(rim));
    let area = BoundingBox::around_ellipse(rim);
    let x0 = area.x.floor().max(0.0) as u32;
    let y0 = area.y.floor().max(0.0) as u32;
    let x1 = ((area.x + area.width).ceil().max(0.0) as u32).min(image.width());
    let y1 = ((area.y + area.height).ceil().max(0.0) as u32).min(image.height());
    // Every `stride`-th pixel, 96 to 192 samples a side on boxes over 96 pixels: medians
    // need no more, and a near drogue's box can hold a million pixels.
    let stride = ((area.width.max(area.height) / 96.0).floor() as usize).max(1);
    // Grey levels are bytes: the medians from counts, not from sorting the samples.
    let (mut inside, mut ring) = ([0u32; 256], [0u32; 256]);
    let width = image.width() as usize;
    let pixels = image.as_raw();
    for y in (y0..y1).step_by(stride) {
        let (hub_row, rim_row) = (hub_radius2.row(f64::from(y)), rim_radius2.row(f64::from(y)));
        let row = &pixels[y as usize * width..][..width];
        for x in (x0..x1).step_by(stride) {
            let fx = f64::from(x);
            let h = hub_row.at(fx);
            let value = usize::from(row[x as usize]);
            if h <= 0.49 {
                inside[value] += 1;
            } else if h >= 1.69 && rim_row.at(fx) <= 0.81 {
                ring[value] += 1;
            }
        }
    }
    // The middle sample's level (the `len / 2`-th smallest, counting from 0).
    let median = |counts: &[u32; 256]| {
        let n: u32 = counts.iter().sum();
        if n < 8 {
            return None;
        }
        let mut below = 0;
        counts.iter().position(|&c| {
            below += c;
            below > n / 2
        })
    };
    let (hub_level, canopy) = (median(&inside)? as f64, median(&ring)? as f64);
    Some((canopy - hub_level) / (canopy + hub_level + 16.0))
}

/// The squared normalised radius of a point in an ellipse (1 on the ellipse) as a quadratic
/// form in the offset from its centre, so that a row of pixels costs a few multiply–adds
/// each rather than a rotation and two divisions.
struct Radius2 {
    centre: (f64, f64),
    /// `xx dx² + xy dx dy + yy dy²`.
    xx: f64,
    xy: f64,
    yy: f64,
}

/// [`Radius2`] along one row: `xx dx² + linear dx + constant`.
struct Radius2Row {
    centre_x: f64,
    xx: f64,
    linear: f64,
    constant: f64,
}

impl Radius2 {
    fn of(e: &Ellipse) -> Self {
        let (s, c) = e.angle().sin_cos();
        let (a2, b2) = (e.semi_major().powi(2), e.semi_minor().powi(2));
        Self {
            centre: (e.centre().x, e.centre().y),
            xx: c * c / a2 + s * s / b2,
            xy: 2.0 * c * s * (1.0 / a2 - 1.0 / b2),
            yy: s * s / a2 + c * c / b2,
        }
    }

    fn row(&self, y: f64) -> Radius2Row {
        let dy = y - self.centre.1;
        Radius2Row {
            centre_x: self.centre.0,
            xx: self.xx,
            linear: self.xy * dy,
            constant: self.yy * dy * dy,
        }
    }
}

impl Radius2Row {
    fn at(&self, x: f64) -> f64 {
        let dx = x - self.centre_x;
        (self.xx * dx + self.linear) * dx + self.constant
    }
}

/// How sharply the image changes across the rim ellipse: the median over 64 points of the
/// rim of `|I(1.15·r) − I(0.85·r)| / 255` (radii from the ellipse's centre). A drogue's rim
/// is an edge against the background; an empty box has none there. `None` when fewer than
/// 16 of the points fall inside the image.
///
/// ```
/// use drogue_geometry::{Ellipse, nalgebra::Point2};
/// let mut img = image::GrayImage::from_pixel(100, 100, image::Luma([40]));
/// let rim = Ellipse::new(Point2::new(50.0, 50.0), 30.0, 30.0, 0.0).unwrap();
/// assert!(drogue_pipeline::rim_edge(&img, &rim).unwrap() < 1e-9);
/// for (x, y, p) in img.enumerate_pixels_mut() {
///     if (x as f64 - 50.0).hypot(y as f64 - 50.0) < 30.0 { p.0 = [200]; }
/// }
/// assert!(drogue_pipeline::rim_edge(&img, &rim).unwrap() > 0.6);
/// ```
pub fn rim_edge(image: &GrayImage, rim: &Ellipse) -> Option<f64> {
    let (s, c) = rim.angle().sin_cos();
    let centre = rim.centre();
    let at = |x: f64, y: f64| -> Option<f64> {
        let (xi, yi) = (x.round(), y.round());
        (xi >= 0.0 && yi >= 0.0 && xi < image.width() as f64 && yi < image.height() as f64)
            .then(|| image.get_pixel(xi as u32, yi as u32).0[0] as f64)
    };
    let mut steps: Vec<f64> = (0..64)
        .filter_map(|k| {
            let t = k as f64 * std::f64::consts::TAU / 64.0;
            let (u, v) = (rim.semi_major() * t.cos(), rim.semi_minor() * t.sin());
            let (dx, dy) = (c * u - s * v, s * u + c * v);
            let outside = at(centre.x + 1.15 * dx, centre.y + 1.15 * dy)?;
            let inside = at(centre.x + 0.85 * dx, centre.y + 0.85 * dy)?;
            Some((outside - inside).abs() / 255.0)
        })
        .collect();
    if steps.len() < 16 {
        return None;
    }
    let mid = steps.len() / 2;
    Some(*steps.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1)
}

/// Intersection over union of two boxes.
///
/// ```
/// use drogue_geometry::BoundingBox;
/// let a = BoundingBox::new(0.0, 0.0, 10.0, 10.0).unwrap();
/// let b = BoundingBox::new(5.0, 0.0, 10.0, 10.0).unwrap();
/// assert!((drogue_pipeline::box_iou(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
/// ```
pub fn box_iou(a: &BoundingBox, b: &BoundingBox) -> f64 {
    a.iou(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use drogue_geometry::nalgebra::Point2;
    use rand::{RngExt, SeedableRng};

    /// The rotation-and-division form the quadratic form replaces.
    fn rotated_radius2(e: &Ellipse, x: f64, y: f64) -> f64 {
        let (s, c) = e.angle().sin_cos();
        let (dx, dy) = (x - e.centre().x, y - e.centre().y);
        let u = (c * dx + s * dy) / e.semi_major();
        let v = (-s * dx + c * dy) / e.semi_minor();
        u * u + v * v
    }

    fn random_ellipse(rng: &mut impl rand::Rng, size: f64) -> Ellipse {
        let a = rng.random_range(2.0..size);
        let b = a * rng.random_range(0.2..1.0);
        let centre = Point2::new(rng.random_range(0.0..size), rng.random_range(0.0..size));
        Ellipse::new(centre, a, b, rng.random_range(-3.2..3.2)).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_box_is_measured_down_to_a_quarter_inside_the_image() {
        let image = GrayImage::new(1280, 960);
        // A docking frame's rim box: the hub inside near a corner, half the rim box out.
        let half = BoundingBox::new(-300.0, -250.0, 700.0, 650.0).unwrap_or_else(|e| panic!("{e}"));
        let notes = Pipeline::check_box(&image, &half).unwrap_or_else(|e| panic!("{e}"));
        assert!(notes[0].contains("% inside the image"), "{notes:?}");
        let sliver =
            BoundingBox::new(-500.0, -400.0, 700.0, 650.0).unwrap_or_else(|e| panic!("{e}"));
        let e = Pipeline::check_box(&image, &sliver)
            .unwrap_err()
            .to_string();
        assert!(e.contains("only 11 % inside"), "{e}");
        let whole = BoundingBox::new(100.0, 100.0, 300.0, 300.0).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            Pipeline::check_box(&image, &whole)
                .unwrap_or_else(|e| panic!("{e}"))
                .is_empty()
        );
    }

    #[test]
    fn the_quadratic_form_is_the_normalised_radius() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let e = random_ellipse(&mut rng, 100.0);
            let form = Radius2::of(&e);
            for _ in 0..20 {
                let (x, y) = (
                    rng.random_range(-50.0..150.0),
                    rng.random_range(-50.0..150.0),
                );
                let (got, want) = (form.row(y).at(x), rotated_radius2(&e, x, y));
                assert!(
                    (got - want).abs() <= 1e-9 * want.max(1.0),
                    "{got} vs {want}"
                );
            }
        }
    }

    /// `hub_contrast` against the straightforward version: rotated radii, sorted samples.
    #[test]
    fn hub_contrast_is_the_contrast_of_the_sample_medians() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let mut checked = 0;
        for _ in 0..100 {
            let size = rng.random_range(40..300u32);
            let img = GrayImage::from_fn(size, size, |_, _| image::Luma([rng.random::<u8>()]));
            let rim = random_ellipse(&mut rng, f64::from(size));
            let hub = Ellipse::new(
                rim.centre() + drogue_geometry::nalgebra::Vector2::new(1.5, -0.5),
                rim.semi_major() * 0.4,
                rim.semi_minor() * 0.4,
                rim.angle(),
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let area = BoundingBox::around_ellipse(&rim);
            let stride = ((area.width.max(area.height) / 96.0).floor() as usize).max(1);
            let (x0, y0) = (
                area.x.floor().max(0.0) as u32,
                area.y.floor().max(0.0) as u32,
            );
            let x1 = ((area.x + area.width).ceil().max(0.0) as u32).min(size);
            let y1 = ((area.y + area.height).ceil().max(0.0) as u32).min(size);
            let (mut inside, mut ring) = (Vec::new(), Vec::new());
            for y in (y0..y1).step_by(stride) {
                for x in (x0..x1).step_by(stride) {
                    let (fx, fy) = (f64::from(x), f64::from(y));
                    let v = img.get_pixel(x, y).0[0];
                    let h = rotated_radius2(&hub, fx, fy);
                    if h <= 0.49 {
                        inside.push(v);
                    } else if h >= 1.69 && rotated_radius2(&rim, fx, fy) <= 0.81 {
                        ring.push(v);
                    }
                }
            }
            let want = (inside.len() >= 8 && ring.len() >= 8).then(|| {
                inside.sort_unstable();
                ring.sort_unstable();
                let (h, c) = (
                    f64::from(inside[inside.len() / 2]),
                    f64::from(ring[ring.len() / 2]),
                );
                (c - h) / (c + h + 16.0)
            });
            checked += usize::from(want.is_some());
            assert_eq!(hub_contrast(&img, &hub, &rim), want);
        }
        assert!(checked > 50, "only {checked} cases had both regions");
    }
}
