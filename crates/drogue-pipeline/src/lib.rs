//! The end-to-end measurement (DESIGN §1): image + drogue box → network input → MPDCNN →
//! 48 landmarks in pixels (equations 5–6) → the geometry of `drogue-geometry` → position.

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{
    Baselines, BoundingBox, Camera, DrogueGeometry, DrogueLandmarks, DrogueMeasurement,
    INNER_LANDMARKS, MeasureConfig, baselines, measure,
};
use drogue_nn::{Network, Workspace, box_input, denormalise};
use image::GrayImage;
use thiserror::Error;

mod experiments;

pub use experiments::{
    METHODS, MethodErrors, MethodPositions, PlatformFrame, PlatformRun, SWEEP_CASES,
    SequenceLandmarks, best_threshold_range, method_errors, sequence_landmarks,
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
    #[error("the model `{0}` does not predict all 48 landmarks (use mpdcnn, flownet or smnet)")]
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
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, PipelineError>;

/// Smallest box side the network can read, pixels.
pub const MIN_BOX_PX: f64 = 8.0;

/// Everything needed to measure frames: the landmark network, the camera, the drogue's
/// geometry and the measurement settings.
#[derive(Debug, Clone)]
pub struct Pipeline {
    network: Network,
    camera: Camera,
    geometry: DrogueGeometry,
    config: MeasureConfig,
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
}

impl Pipeline {
    /// A pipeline; the network must predict all 48 landmarks.
    ///
    /// ```
    /// use drogue_nn::{Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default());
    /// assert!(p.is_ok());
    /// let sc1 = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
    /// assert!(drogue_pipeline::Pipeline::new(sc1, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).is_err());
    /// ```
    pub fn new(
        network: Network,
        camera: Camera,
        geometry: DrogueGeometry,
        config: MeasureConfig,
    ) -> Result<Self> {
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
        })
    }

    /// The camera.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert_eq!(p.camera().intrinsics().cx, 639.5);
    /// ```
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The drogue geometry.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// assert_eq!(p.geometry().depth(), 0.25);
    /// ```
    pub fn geometry(&self) -> &DrogueGeometry {
        &self.geometry
    }

    /// A copy measuring with other settings (e.g. another fusion threshold).
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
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
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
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

    /// The measurement settings.
    pub fn config(&self) -> &MeasureConfig {
        &self.config
    }

    /// Check a box against the image: finite, at least [`MIN_BOX_PX`] on each side, and at
    /// least half of it inside the image. A box partly outside is allowed with a note (its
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
        if inside < 0.5 {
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
    /// let m = p.measure(&frame, &bbox, &mut drogue_nn::Workspace::default()).unwrap();
    /// println!("drogue at {:?} m", m.measurement.position);
    /// ```
    pub fn measure(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        workspace: &mut Workspace,
    ) -> Result<FrameMeasurement> {
        let notes = Self::check_box(image, bbox)?;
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
        }
        let baselines = baselines(&self.camera, &self.geometry, &measurement);
        Ok(FrameMeasurement {
            landmarks,
            measurement,
            baselines,
            notes,
        })
    }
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
    let ix = (a.x + a.width).min(b.x + b.width) - a.x.max(b.x);
    let iy = (a.y + a.height).min(b.y + b.height) - a.y.max(b.y);
    let inter = ix.max(0.0) * iy.max(0.0);
    inter / (a.width * a.height + b.width * b.height - inter)
}
