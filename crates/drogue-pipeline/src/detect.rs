//! Finding the drogue in a whole frame (issue 7): the detector's coarse box, refined by a
//! closer look with the landmark network (the tight box of the rim ellipse fitted to its
//! 32 rim landmarks), then measured with that box.

use drogue_detect::{Detection, Detector, DetectorWorkspace, Verifier};
use drogue_geometry::{BoundingBox, INNER_LANDMARKS, fit_ellipse};
use drogue_landmarks::{Network, Workspace, denormalise};
use drogue_nn::box_input;
use image::GrayImage;

use crate::{
    Evidence, FrameMeasurement, Pipeline, PipelineError, Refinement, Result, Verification,
    snap_rim, verified_score,
};

/// A drogue found in a frame.
#[derive(Debug, Clone)]
pub struct Found {
    /// The detector's coarse box and score.
    pub coarse: Detection,
    /// The refined rim box (equal to the coarse one when refinement was off or failed).
    pub bbox: BoundingBox,
    /// The detector's score, 0–1.
    pub score: f32,
    /// The verified score ([`Finder::with_verifier`], [`verified_score`]: the detector's
    /// and the verifier's odds multiplied; 0 when the verifier's drogue is elsewhere), or
    /// `None` without a verifier.
    pub verified_score: Option<f32>,
    /// The measurement in the refined box, or why there is none (the geometry failed).
    pub measurement: std::result::Result<FrameMeasurement, String>,
}

/// What looking for the drogue in a frame gave.
#[derive(Debug, Clone)]
pub enum Finding {
    /// A drogue.
    Found(Box<Found>),
    /// No drogue, and why.
    NoDrogue(NoDrogue),
}

/// Why a frame has no drogue.
#[derive(Debug, Clone, PartialEq)]
pub enum NoDrogue {
    /// The detector's best score (0 when it gave no box at all) is below its threshold.
    BelowThreshold {
        /// The best score.
        score: f32,
        /// The detector's threshold.
        threshold: f32,
    },
    /// The image under the refined box's ellipses is not a drogue ([`crate::DrogueCheck`]).
    NotADrogue {
        /// The detector's score.
        score: f32,
        /// What the check found.
        why: String,
    },
    /// The verified score of the refined box ([`verified_score`]) is below the verifier's
    /// threshold ([`Finder::with_verifier`]).
    NotVerified {
        /// The detector's score.
        score: f32,
        /// The verified score (0 when the verifier's drogue was elsewhere than the box).
        verified_score: f32,
        /// The verifier's threshold.
        threshold: f32,
    },
}

impl std::fmt::Display for NoDrogue {
    /// Scores are given to two decimals, or as many more as tell them from the threshold.
    ///
    /// ```
    /// let n = drogue_pipeline::NoDrogue::BelowThreshold { score: 0.2, threshold: 0.43 };
    /// assert_eq!(n.to_string(), "the detector's best score 0.20 is below its threshold 0.43");
    /// let close = drogue_pipeline::NoDrogue::BelowThreshold { score: 0.4331, threshold: 0.4335 };
    /// assert_eq!(close.to_string(), "the detector's best score 0.4331 is below its threshold 0.4335");
    /// ```
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoDrogue::BelowThreshold { score, threshold } => {
                let mut digits = 2;
                while digits < 6 && format!("{score:.digits$}") == format!("{threshold:.digits$}") {
                    digits += 1;
                }
                write!(
                    f,
                    "the detector's best score {score:.digits$} is below its threshold {threshold:.digits$}"
                )
            }
            NoDrogue::NotADrogue { score, why } => {
                write!(
                    f,
                    "the detector's box (score {score:.2}) shows no drogue: {why}"
                )
            }
            NoDrogue::NotVerified {
                score,
                verified_score,
                threshold,
            } => {
                let mut digits = 2;
                while digits < 6
                    && format!("{verified_score:.digits$}") == format!("{threshold:.digits$}")
                {
                    digits += 1;
                }
                write!(
                    f,
                    "the detector's box (score {score:.2}) is not verified: its verified score \
                     {verified_score:.digits$} is below the verifier's threshold {threshold:.digits$}"
                )
            }
        }
    }
}

impl Finding {
    /// The drogue, if one was found.
    ///
    /// ```
    /// let none = drogue_pipeline::NoDrogue::BelowThreshold { score: 0.1, threshold: 0.4 };
    /// assert!(drogue_pipeline::Finding::NoDrogue(none).found().is_none());
    /// ```
    pub fn found(&self) -> Option<&Found> {
        match self {
            Finding::Found(f) => Some(f),
            Finding::NoDrogue(_) => None,
        }
    }
}

/// The box a detection was measured in and its measurement, or why there is none.
type Measured = Result<(BoundingBox, FrameMeasurement)>;

/// Buffers of detection and measurement, reused across frames.
#[derive(Debug, Default)]
pub struct FinderWorkspace {
    /// The landmark network's.
    pub network: Workspace,
    /// Each box refiner's, in the pipeline's order (its own, so that no network's buffers
    /// are resized for another's on every call); grown as needed.
    pub refiners: Vec<Workspace>,
    /// The detector's.
    pub detector: DetectorWorkspace,
    /// The verifier's (its input is a region's, not a frame's).
    pub verifier: DetectorWorkspace,
}

/// Finds the drogue in whole frames: the detector, the ordered chain of box refiners and
/// the verifier, around the [`Pipeline`] that measures the drogue in the box they find.
/// Its networks are shared (`Arc`): a clone, or a copy with another camera
/// ([`Finder::with_camera`]), copies no weights.
#[derive(Debug, Clone)]
pub struct Finder {
    pipeline: Pipeline,
    detector: std::sync::Arc<Detector>,
    /// The box refiners, in order: each refines the box the one before it left (its rim
    /// landmarks' ellipse), each trained on boxes closer than the one before; none: the
    /// landmark network refines ([`Finder::with_refiners`]).
    refiners: Vec<std::sync::Arc<Network>>,
    /// The detector trained on regions around candidate boxes that checks the refined box
    /// of every detection ([`Finder::with_verifier`]); `None`: no such check.
    verifier: Option<std::sync::Arc<Verifier>>,
}

impl Finder {
    /// A finder of `detector`'s boxes, measured by `pipeline`, without box refiners (the
    /// landmark network refines) or a verifier.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let det = drogue_detect::Detector::new(Default::default()).unwrap();
    /// let finder = drogue_pipeline::Finder::new(p, det);
    /// assert_eq!(finder.refinement_stages(), 0);
    /// assert!(!finder.has_verifier());
    /// ```
    pub fn new(pipeline: Pipeline, detector: Detector) -> Self {
        Self {
            pipeline,
            detector: std::sync::Arc::new(detector),
            refiners: Vec::new(),
            verifier: None,
        }
    }

    /// The pipeline that measures the drogue in the boxes found.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// The detector.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// A copy that measures with `pipeline` (another camera, geometry or check), with the
    /// same detector, refiners and verifier (shared, not copied).
    pub fn with_pipeline(&self, pipeline: Pipeline) -> Self {
        Self {
            pipeline,
            ..self.clone()
        }
    }

    /// A copy for images of another camera ([`Pipeline::with_camera`]); no weights are
    /// copied.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// # let finder = drogue_pipeline::Finder::new(p, drogue_detect::Detector::new(Default::default()).unwrap());
    /// let cam = drogue_geometry::Camera::new(drogue_geometry::Intrinsics { fx: 500.0, fy: 500.0, cx: 47.5, cy: 47.5 }, None).unwrap();
    /// assert_eq!(finder.with_camera(cam).pipeline().camera().intrinsics().fx, 500.0);
    /// ```
    pub fn with_camera(&self, camera: drogue_geometry::Camera) -> Self {
        self.with_pipeline(self.pipeline.with_camera(camera))
    }

    /// A copy that refines detector boxes with `refiners` in turn ([`Refinement::passes`]
    /// says how many passes each makes): networks predicting the rim's landmarks, each
    /// trained on boxes closer than the one before (the shipped chain: SC2 trained with a
    /// box jitter of 0.3, fine-tuned with 0.15, then with 0.08: `drogue train --arch sc2
    /// --jitter 0.3`, `--fine-tune … --jitter 0.15`, …). None: the landmark network itself
    /// refines, with the first stage's passes.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// # let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// # let p = drogue_pipeline::Finder::new(p, drogue_detect::Detector::new(Default::default()).unwrap());
    /// let sc2 = || Network::new(NetConfig::preset(Arch::Sc2)).unwrap();
    /// assert_eq!(p.with_refiners(vec![sc2(), sc2()]).unwrap().refinement_stages(), 2);
    /// let sc1 = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
    /// assert!(p.with_refiners(vec![sc2(), sc1]).is_err()); // no rim landmarks
    /// assert!(p.with_refiners((0..5).map(|_| sc2()).collect()).is_err()); // too many
    /// ```
    pub fn with_refiners(&self, refiners: Vec<Network>) -> Result<Self> {
        if refiners.len() > crate::MAX_STAGES {
            return Err(PipelineError::IncompleteModel(format!(
                "{} box refiners: at most {} stages",
                refiners.len(),
                crate::MAX_STAGES
            )));
        }
        for r in &refiners {
            if !r.config().arch.predicts_outer() {
                return Err(PipelineError::IncompleteModel(format!(
                    "{} (a box refiner must predict the rim's landmarks)",
                    r.config().arch.name()
                )));
            }
        }
        Ok(Self {
            refiners: refiners.into_iter().map(std::sync::Arc::new).collect(),
            ..self.clone()
        })
    }

    /// How many box refiners the pipeline has ([`Finder::with_refiners`]).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// # let p = drogue_pipeline::Finder::new(p, drogue_detect::Detector::new(Default::default()).unwrap());
    /// assert_eq!(p.refinement_stages(), 0);
    /// ```
    pub fn refinement_stages(&self) -> usize {
        self.refiners.len()
    }

    /// A copy that checks every detection with `verifier` ([`Verification`]; `None`: no
    /// verifier), a detector trained on regions around candidate boxes (`drogue
    /// train-detector --regions`).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// # let p = drogue_pipeline::Finder::new(p, drogue_detect::Detector::new(Default::default()).unwrap());
    /// let det = drogue_detect::Detector::new(drogue_detect::DetectorConfig { downscale: 1, ..Default::default() }).unwrap();
    /// let v = drogue_detect::Verifier::new(det, Default::default()).unwrap();
    /// assert!(p.with_verifier(Some(v)).has_verifier());
    /// ```
    pub fn with_verifier(&self, verifier: Option<Verifier>) -> Self {
        Self {
            verifier: verifier.map(std::sync::Arc::new),
            ..self.clone()
        }
    }

    /// Whether detections are checked by a verifier ([`Finder::with_verifier`]).
    pub fn has_verifier(&self) -> bool {
        self.verifier.is_some()
    }

    /// The verifier ([`Finder::with_verifier`]).
    pub fn verifier(&self) -> Option<&Verifier> {
        self.verifier.as_deref()
    }

    /// What `refinement` does with this pipeline's networks, in words (e.g. "1 refiner
    /// pass, 3 fine passes, polish, rim snap").
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// # let p = drogue_pipeline::Finder::new(p, drogue_detect::Detector::new(Default::default()).unwrap());
    /// // No refiner: the landmark network refines, and there is neither a fine stage nor a polish.
    /// assert_eq!(
    ///     p.describe_refinement(Default::default()),
    ///     "1 landmark-network pass, rim snap, washed-out canopies, \
    ///      a second try from the detector's box above score 0.6"
    /// );
    /// ```
    pub fn describe_refinement(&self, refinement: Refinement) -> String {
        let passes =
            |n: usize, what: &str| format!("{n} {what} pass{}", if n == 1 { "" } else { "es" });
        const NAMES: [&str; crate::MAX_STAGES] = ["refiner", "fine", "finer", "fourth-stage"];
        let mut parts = if self.refiners.is_empty() {
            vec![passes(refinement.passes.get(0), "landmark-network")]
        } else {
            (0..self.refiners.len())
                .map(|k| passes(refinement.passes.get(k), NAMES[k]))
                .collect()
        };
        if refinement.polish && !self.refiners.is_empty() {
            parts.push("polish".into());
        }
        if refinement.snap.is_some() {
            parts.push("rim snap".into());
        }
        if refinement.washed_canopy.is_some() {
            parts.push("washed-out canopies".into());
        }
        if let Some(retry) = refinement.coarse_retry {
            parts.push(format!(
                "a second try from the detector's box above score {}",
                retry.min_score
            ));
        }
        if let (Some(v), Some(_)) = (refinement.verification, &self.verifier) {
            parts.push(format!(
                "verified (detections from score {})",
                v.min_detector_score
            ));
        }
        parts.join(", ")
    }

    /// Replace `bbox` by the tight box of the rim ellipse fitted to each refiner's (see
    /// [`Finder::with_refiners`]) rim landmarks in it, in turn, as many times as
    /// `refinement.passes` says for its stage (the landmark network's, for the first
    /// stage, when there is no refiner), then (with `polish` and a refiner) once the
    /// landmark network's. A pass whose fit fails, or whose box would
    /// be unusable, stops the refinement and keeps the box so far. Last, with
    /// `refinement.snap`, the last pass's rim is snapped to the image's edge (kept as it
    /// is when the snap finds no rim edge).
    ///
    /// ```no_run
    /// # let (p, frame, coarse): (drogue_pipeline::Finder, image::GrayImage, drogue_geometry::BoundingBox) = todo!();
    /// let b = p.refine_box(&frame, &coarse, Default::default(), &mut Default::default());
    /// ```
    pub fn refine_box(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        refinement: Refinement,
        workspace: &mut FinderWorkspace,
    ) -> BoundingBox {
        refine_with(
            &self.pipeline,
            &self.refiners,
            image,
            bbox,
            refinement,
            workspace,
        )
    }

    /// Find the drogue in a grey frame: the detector's best cell if it reaches the
    /// detector's threshold, refined, then measured in the refined box; a box whose image
    /// is not a drogue (the pipeline's no-drogue check, unless turned off) is no drogue.
    /// With a verifier, the verified score decides, and a best cell verified poorly
    /// brings the detector's next peaks in ([`Verification`]).
    ///
    /// ```no_run
    /// # let (p, frame): (drogue_pipeline::Finder, image::GrayImage) = todo!();
    /// if let Some(found) = p.find(&frame, Default::default(), &mut Default::default()).unwrap().found() {
    ///     println!("drogue at {:?}, score {:.2}", found.bbox, found.score);
    /// }
    /// ```
    pub fn find(
        &self,
        image: &GrayImage,
        refinement: Refinement,
        workspace: &mut FinderWorkspace,
    ) -> Result<Finding> {
        let detector = &*self.detector;
        let input = detector.input(image, detector.config().downscale);
        let verifier = self.verifier.as_deref().zip(refinement.verification);
        let threshold = match verifier {
            Some((_, v)) => v.min_detector_score.min(detector.config().score_threshold),
            None => detector.config().score_threshold,
        };
        let peaks = verifier.map_or(1, |(_, v)| v.peaks.max(1));
        let mut candidates = detector
            .detect_candidates(&input, peaks, threshold, &mut workspace.detector)?
            .into_iter();
        let first = candidates.next();
        let closer = match (&refinement.closer_look, &first) {
            (Some(look), Some(f)) => {
                look.look(detector, image, &f.bbox, &mut workspace.detector)?
            }
            _ => None,
        };
        let mut coarse = match closer.or(first) {
            Some(c) if c.score >= threshold => c,
            best => {
                return Ok(Finding::NoDrogue(NoDrogue::BelowThreshold {
                    score: best.map_or(0.0, |b| b.score),
                    threshold,
                }));
            }
        };
        let (refined, found, verified) = match verifier {
            None => {
                let (refined, found) =
                    self.measure_detection(image, &coarse, refinement, Evidence::Full, workspace);
                (refined, found, None)
            }
            Some((v, settings)) => {
                let (mut refined, mut found, mut s) =
                    self.measure_and_verify(v, settings, image, &coarse, refinement, workspace)?;
                // The best cell may be a glint or the hose's end: the next peaks too.
                if settings.other_peaks_below > 0.0
                    && (found.is_err() || s < settings.other_peaks_below)
                {
                    for other in candidates {
                        let (r, f, t) = self.measure_and_verify(
                            v, settings, image, &other, refinement, workspace,
                        )?;
                        if f.is_ok() && (found.is_err() || t > s) {
                            (refined, found, s, coarse) = (r, f, t, other);
                        }
                    }
                }
                // A box the check rejected stays a `NotADrogue`.
                if !matches!(found, Err(PipelineError::NoDrogue(_)))
                    && s < v.detector().config().score_threshold
                {
                    return Ok(Finding::NoDrogue(NoDrogue::NotVerified {
                        score: coarse.score,
                        verified_score: s,
                        threshold: v.detector().config().score_threshold,
                    }));
                }
                (refined, found, Some(s))
            }
        };
        let (bbox, measurement) = match found {
            Ok((b, m)) => (b, Ok(m)),
            Err(PipelineError::NoDrogue(why)) => {
                return Ok(Finding::NoDrogue(NoDrogue::NotADrogue {
                    score: coarse.score,
                    why,
                }));
            }
            Err(e) => (refined, Err(e.to_string())),
        };
        Ok(Finding::Found(Box::new(Found {
            coarse,
            bbox,
            score: coarse.score,
            verified_score: verified,
            measurement,
        })))
    }

    /// A detection refined and measured ([`Finder::measure_detection`]) and then
    /// verified ([`Finder::verify`]): the refined box, the measurement and its verified
    /// score.
    fn measure_and_verify(
        &self,
        verifier: &Verifier,
        settings: Verification,
        image: &GrayImage,
        coarse: &Detection,
        refinement: Refinement,
        workspace: &mut FinderWorkspace,
    ) -> Result<(BoundingBox, Measured, f32)> {
        let evidence = settings.evidence();
        let (refined, found) =
            self.measure_detection(image, coarse, refinement, evidence, workspace);
        let (found, s) = self.verify(
            verifier,
            settings,
            coarse.score,
            image,
            refined,
            found,
            refinement,
            workspace,
        )?;
        Ok((refined, found, s))
    }

    /// The verifier's look at a measured detection ([`Verification`]): the measurement
    /// to report (perhaps from the verifier's own box) and its verifier score. A box the
    /// check rejected keeps its error unless the verifier's box gives a measurement.
    #[allow(clippy::too_many_arguments)]
    fn verify(
        &self,
        verifier: &Verifier,
        settings: Verification,
        detector_score: f32,
        image: &GrayImage,
        refined: BoundingBox,
        found: Measured,
        refinement: Refinement,
        workspace: &mut FinderWorkspace,
    ) -> Result<(Measured, f32)> {
        let looked = match &found {
            Ok((b, _)) => *b,
            Err(_) => refined,
        };
        let look = verifier.look(image, &looked, &mut workspace.verifier)?;
        // The verified score of the box `b` the verifier looked around, where its box
        // agrees with `b`.
        let verified_at = |look: Option<Detection>, b: &BoundingBox| {
            look.filter(|l| l.bbox.iou(b) >= settings.min_iou)
                .map(|l| verified_score(detector_score, l.score))
        };
        let first = found.is_ok().then(|| verified_at(look, &looked)).flatten();
        // A rim drawn from a washed-out canopy's hub is not the refiners' to mend.
        let drawn = matches!(&found, Ok((_, m)) if m.washed_hub.is_some());
        let close = look.is_some_and(|l| l.bbox.iou(&looked) >= settings.second_opinion_below);
        if let Some(s) = first
            && (drawn || close)
        {
            return Ok((found, s));
        }
        if let Some(l) = look.filter(|l| l.score >= settings.retry_min_score) {
            let again = self.refine_box(
                image,
                &l.bbox,
                refinement.precise_end(self.refiners.len()),
                workspace,
            );
            let washed = refinement.washed_canopy.as_ref();
            if let Ok((b, m)) = self.pipeline.measure_refined_with(
                image,
                &again,
                washed,
                settings.evidence(),
                &mut workspace.network,
            ) {
                let second = verifier.look(image, &b, &mut workspace.verifier)?;
                let s = verified_at(second, &b).unwrap_or(0.0);
                if first.is_none_or(|f| s > f) {
                    return Ok((Ok((b, m)), s));
                }
            }
        }
        Ok((found, first.unwrap_or(0.0)))
    }

    /// The detector's box refined and measured ([`Finder::find`] after the threshold),
    /// with the second try of [`Refinement::coarse_retry`]. Gives the refined box (for
    /// errors other than no drogue) and the box measured with its measurement.
    fn measure_detection(
        &self,
        image: &GrayImage,
        coarse: &Detection,
        refinement: Refinement,
        evidence: Evidence,
        workspace: &mut FinderWorkspace,
    ) -> (BoundingBox, Measured) {
        let refined = self.refine_box(image, &coarse.bbox, refinement, workspace);
        let washed = refinement.washed_canopy.as_ref();
        let found = self.pipeline.measure_refined_with(
            image,
            &refined,
            washed,
            evidence,
            &mut workspace.network,
        );
        let precise = refinement.precise_end(self.refiners.len());
        // A chain without loose passes would only repeat itself.
        if let (Err(PipelineError::NoDrogue(_)), Some(retry)) = (&found, refinement.coarse_retry)
            && coarse.score >= retry.min_score
            && precise != refinement
        {
            let again = self.refine_box(image, &coarse.bbox, precise, workspace);
            if let Ok(m) = self.pipeline.measure_refined_with(
                image,
                &again,
                washed,
                evidence,
                &mut workspace.network,
            ) {
                return (refined, Ok(m));
            }
        }
        (refined, found)
    }

    /// Find and measure the drogue of a frame without a given box; the found box's centre
    /// feeds equation 10. `Err(NoDrogue)` when the detector finds none.
    ///
    /// ```no_run
    /// # let (p, frame): (drogue_pipeline::Finder, image::GrayImage) = todo!();
    /// let (found, m) = p.find_and_measure(&frame, Default::default(), &mut Default::default()).unwrap();
    /// println!("{:?} m", m.measurement.position);
    /// ```
    pub fn find_and_measure(
        &self,
        image: &GrayImage,
        refinement: Refinement,
        workspace: &mut FinderWorkspace,
    ) -> Result<(Found, FrameMeasurement)> {
        match self.find(image, refinement, workspace)? {
            Finding::NoDrogue(why) => Err(PipelineError::NoDrogue(why.to_string())),
            Finding::Found(found) => {
                let m = found
                    .measurement
                    .clone()
                    .map_err(|why| PipelineError::Box {
                        x: found.bbox.x,
                        y: found.bbox.y,
                        w: found.bbox.width,
                        h: found.bbox.height,
                        why,
                    })?;
                Ok((*found, m))
            }
        }
    }
}

impl Pipeline {
    /// A given box (another detector's) snapped to the drogue's rim: one landmark-network
    /// pass in the box, then its rim snapped to the image's edge (`snap`), as a finder
    /// without box refiners refines ([`Finder::refine_box`]); the pass's box where the rim
    /// shows no edge, the given box where the pass fails.
    ///
    /// ```no_run
    /// # let (p, frame, given): (drogue_pipeline::Pipeline, image::GrayImage, drogue_geometry::BoundingBox) = todo!();
    /// let snapped = p.snap_box(&frame, &given, &Default::default(), &mut Default::default());
    /// ```
    pub fn snap_box(
        &self,
        image: &GrayImage,
        given: &BoundingBox,
        snap: &crate::RimSnap,
        workspace: &mut FinderWorkspace,
    ) -> BoundingBox {
        let once = Refinement {
            passes: crate::StagePasses::from_array([1, 0, 0, 0]),
            polish: false,
            closer_look: None,
            snap: Some(*snap),
            washed_canopy: None,
            coarse_retry: None,
            verification: None,
        };
        refine_with(self, &[], image, given, once, workspace)
    }
}

/// [`Finder::refine_box`] with `refiners` in the finder's place.
fn refine_with(
    pipeline: &Pipeline,
    refiners: &[std::sync::Arc<Network>],
    image: &GrayImage,
    bbox: &BoundingBox,
    refinement: Refinement,
    workspace: &mut FinderWorkspace,
) -> BoundingBox {
    let mut current = *bbox;
    // Which network makes a pass: a refiner (by stage) or the landmark network.
    let mut schedule: Vec<(Option<usize>, usize)> = if refiners.is_empty() {
        vec![(None, refinement.passes.get(0))]
    } else {
        (0..refiners.len())
            .map(|k| (Some(k), refinement.passes.get(k)))
            .collect()
    };
    if refinement.polish && !refiners.is_empty() {
        schedule.push((None, 1));
    }
    if workspace.refiners.len() < refiners.len() {
        workspace
            .refiners
            .resize_with(refiners.len(), Workspace::default);
    }
    let passes = schedule
        .into_iter()
        .flat_map(|(stage, n)| std::iter::repeat_n(stage, n));
    let mut last_rim = None;
    for stage in passes {
        let (network, workspace) = match stage {
            Some(k) => (&*refiners[k], &mut workspace.refiners[k]),
            None => (&*pipeline.network, &mut workspace.network),
        };
        if Pipeline::check_box(image, &current).is_err() {
            break;
        }
        let Ok(rim) = rim_points(network, image, &current, workspace) else {
            break;
        };
        let Ok(fit) = fit_ellipse(&rim) else {
            break;
        };
        let next = BoundingBox::around_ellipse(&fit.ellipse);
        // A refined box far from the detector's is the network drawing a drogue where
        // there is none: keep the detector's.
        if !(next.width.is_finite() && next.height.is_finite()) || next.iou(&current) < 0.2 {
            break;
        }
        current = next;
        last_rim = Some(fit.ellipse);
    }
    let snapped = refinement
        .snap
        .zip(last_rim)
        .and_then(|(snap, rim)| snap_rim(image, &rim, &snap));
    if let Some(rim) = snapped {
        current = BoundingBox::around_ellipse(&rim);
    }
    current
}

/// The rim landmarks the refiner (or the landmark network) finds in `bbox`.
fn rim_points(
    network: &Network,
    image: &GrayImage,
    bbox: &BoundingBox,
    workspace: &mut Workspace,
) -> Result<Vec<drogue_geometry::nalgebra::Point2<f64>>> {
    let input = box_input(image, bbox, network.config().input);
    let out = network.forward(&input, 1, workspace)?;
    Ok(denormalise(&out.values[2 * INNER_LANDMARKS..], bbox))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CloserLook, CoarseRetry, RimSnap, StagePasses};
    use drogue_landmarks::{Arch, NetConfig};
    use drogue_nn::ParamSet;

    /// A network that ignores its image and draws circles centred in the box: the rim of
    /// radius `rim` (a share of the box side), the hub of half that.
    fn circles(arch: Arch, rim: f32) -> Network {
        let mut net = Network::new(NetConfig::preset(arch)).unwrap_or_else(|e| panic!("{e}"));
        let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
        for (name, values) in names.iter().zip(net.tensors_mut()) {
            if name.ends_with("fc2.bias") {
                let radius = if values.len() == 2 * INNER_LANDMARKS {
                    rim / 2.0
                } else {
                    rim
                };
                let n = values.len() / 2;
                for (i, xy) in values.chunks_exact_mut(2).enumerate() {
                    let a = std::f32::consts::TAU * i as f32 / n as f32;
                    xy[0] = 0.5 + radius * a.cos();
                    xy[1] = 0.5 + radius * a.sin();
                }
            } else if name.ends_with("fc2.weight") {
                values.fill(0.0);
            }
        }
        net
    }

    /// A pipeline whose landmark network shrinks a box by 0.95 a pass and whose refiners
    /// by twice their `radii` (0.45: 0.9, 0.4: 0.8, 0.35: 0.7), so the final size tells
    /// which passes ran.
    fn shrinking(radii: &[f32]) -> Finder {
        let p = Pipeline::new(
            circles(Arch::Mpdcnn, 0.475),
            drogue_geometry::Camera::platform_default(),
            Default::default(),
            Default::default(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        untrained_finder(p)
            .with_refiners(radii.iter().map(|&r| circles(Arch::Sc2, r)).collect())
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// A finder of `pipeline` with an untrained detector (the tests give it boxes).
    fn untrained_finder(pipeline: Pipeline) -> Finder {
        let detector = Detector::new(Default::default()).unwrap_or_else(|e| panic!("{e}"));
        Finder::new(pipeline, detector)
    }

    /// A finder whose landmark network draws the rim filling its box ([`circles`]).
    fn circles_pipeline() -> Result<Finder> {
        Pipeline::new(
            circles(Arch::Mpdcnn, 0.5),
            drogue_geometry::Camera::platform_default(),
            Default::default(),
            Default::default(),
        )
        .map(untrained_finder)
    }

    /// A 640 × 480 frame of a drogue-like disc on grey: a black hub (radius 24) in a white
    /// canopy (radius 60) at the centre.
    fn disc_drogue() -> GrayImage {
        GrayImage::from_fn(640, 480, |x, y| {
            let r = (f64::from(x) - 320.0).hypot(f64::from(y) - 240.0);
            image::Luma([if r < 24.0 {
                20
            } else if r < 60.0 {
                230
            } else {
                128
            }])
        })
    }

    fn refined_side(p: &Finder, passes: &[usize], polish: bool) -> f64 {
        let image = GrayImage::from_pixel(640, 480, image::Luma([128]));
        let start = BoundingBox::new(220.0, 140.0, 200.0, 200.0).unwrap_or_else(|e| panic!("{e}"));
        let refinement = Refinement {
            passes: StagePasses::new(passes).unwrap_or_else(|e| panic!("{e}")),
            polish,
            closer_look: None,
            snap: Some(RimSnap::default()),
            washed_canopy: None,
            coarse_retry: None,
            verification: None,
        };
        let b = p.refine_box(&image, &start, refinement, &mut Default::default());
        // Every pass keeps the centre.
        assert!((b.centre().x - 320.0).abs() < 0.5 && (b.centre().y - 240.0).abs() < 0.5);
        b.width / 200.0
    }

    #[test]
    fn the_closer_look_boxes_in_frame_pixels_inside_its_region() {
        let det = Detector::new(drogue_detect::DetectorConfig {
            pad: 8,
            ..Default::default()
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let frame = GrayImage::from_fn(1280, 960, |x, y| {
            image::Luma([((x * 7 + y * 3) % 251) as u8])
        });
        let look = CloserLook::default();
        let side = f64::from(look.region_input * look.downscale);
        let mut ws = DetectorWorkspace::default();
        // Well inside the frame, and at its corner (the region is shifted to stay inside).
        for (first, x0, y0) in [
            ((1000.0, 700.0, 30.0, 30.0), 887.0, 587.0),
            ((1260.0, 940.0, 15.0, 15.0), 1280.0 - side, 960.0 - side),
        ] {
            let b = BoundingBox::new(first.0, first.1, first.2, first.3)
                .unwrap_or_else(|e| panic!("{e}"));
            let closer = look
                .look(&det, &frame, &b, &mut ws)
                .unwrap_or_else(|e| panic!("{e}"))
                .unwrap_or_else(|| panic!("no box"));
            let c = closer.bbox.centre();
            assert!(
                (x0..x0 + side).contains(&c.x) && (y0..y0 + side).contains(&c.y),
                "{c:?} outside the region at ({x0}, {y0})"
            );
        }
        // No closer look at large drogues, nor at the detector's own scale.
        let large = BoundingBox::new(500.0, 400.0, 64.0, 64.0).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            look.look(&det, &frame, &large, &mut ws)
                .unwrap_or_else(|e| panic!("{e}"))
                .is_none()
        );
        let coarse = CloserLook {
            downscale: det.config().downscale,
            ..look
        };
        let small = BoundingBox::new(500.0, 400.0, 20.0, 20.0).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            coarse
                .look(&det, &frame, &small, &mut ws)
                .unwrap_or_else(|e| panic!("{e}"))
                .is_none()
        );
    }

    /// A dark hub (radius 24) on a bright canopy (radius 60) on grey, centred at (320, 240):
    /// a refiner that halves the box loses the rim, and the no-drogue check rejects the
    /// refined box; the second try from the detector's exact box with the precise stages
    /// (a finer refiner and the polish that keep it) finds the drogue there, for confident
    /// detections only.
    #[test]
    fn a_rejected_refinement_is_tried_again_from_a_confident_detectors_box() {
        let image = disc_drogue();
        let pipeline = circles_pipeline()
            .and_then(|p| p.with_refiners(vec![circles(Arch::Sc2, 0.25), circles(Arch::Sc2, 0.5)]))
            .unwrap_or_else(|e| panic!("{e}"));
        let exact = BoundingBox::new(260.0, 180.0, 120.0, 120.0).unwrap_or_else(|e| panic!("{e}"));
        let refinement = Refinement {
            passes: StagePasses::new(&[1, 1]).unwrap_or_else(|e| panic!("{e}")),
            polish: true,
            closer_look: None,
            snap: None,
            washed_canopy: None,
            coarse_retry: Some(CoarseRetry { min_score: 0.6 }),
            verification: None,
        };
        let mut ws = FinderWorkspace::default();
        let mut measure = |score: f32, refinement: Refinement| {
            let coarse = Detection { bbox: exact, score };
            pipeline.measure_detection(&image, &coarse, refinement, Evidence::Full, &mut ws)
        };
        let (refined, found) = measure(0.8, refinement);
        assert!(
            (refined.width - 60.0).abs() < 1.0,
            "the refiner halves: {refined:?}"
        );
        let (b, _) = found.unwrap_or_else(|e| panic!("the second try failed: {e}"));
        assert!(b.iou(&exact) > 0.95, "{b:?}");
        // Without the second try, or below its score, the rejection stands.
        let without = Refinement {
            coarse_retry: None,
            ..refinement
        };
        for (score, r) in [(0.8, without), (0.5, refinement)] {
            match measure(score, r).1 {
                Err(PipelineError::NoDrogue(why)) => assert!(why.contains("edge"), "{why}"),
                other => panic!("score {score}: {:?}", other.map(|(b, _)| b)),
            }
        }
    }

    #[test]
    fn an_unconvinced_verifier_scores_a_measured_drogue_zero_and_keeps_its_measurement() {
        let image = disc_drogue();
        let pipeline = circles_pipeline().unwrap_or_else(|e| panic!("{e}"));
        let exact = BoundingBox::new(260.0, 180.0, 120.0, 120.0).unwrap_or_else(|e| panic!("{e}"));
        let refinement = Refinement {
            passes: StagePasses::default(),
            snap: None,
            washed_canopy: None,
            coarse_retry: None,
            ..Default::default()
        };
        let mut ws = FinderWorkspace::default();
        let coarse = Detection {
            bbox: exact,
            score: 0.9,
        };
        let (refined, found) =
            pipeline.measure_detection(&image, &coarse, refinement, Evidence::Full, &mut ws);
        assert!(found.is_ok());
        // An untrained detector scores about 0.01 everywhere: below the retry's score, and
        // its box is not the drogue's.
        let untrained = Detector::new(drogue_detect::DetectorConfig {
            downscale: 1,
            ..Default::default()
        })
        .and_then(|d| Verifier::new(d, Default::default()))
        .unwrap_or_else(|e| panic!("{e}"));
        let (kept, score) = pipeline
            .verify(
                &untrained,
                Verification::default(),
                0.9,
                &image,
                refined,
                found,
                refinement,
                &mut ws,
            )
            .unwrap_or_else(|e| panic!("{e}"));
        let (b, _) = kept.unwrap_or_else(|e| panic!("the measurement was dropped: {e}"));
        assert!(b.iou(&exact) > 0.95, "{b:?}");
        assert!(score < 0.05, "{score}");
        let why = NoDrogue::NotVerified {
            score: 0.9,
            verified_score: score,
            threshold: 0.5,
        };
        assert!(
            why.to_string()
                .contains("below the verifier's threshold 0.50"),
            "{why}"
        );
    }

    #[test]
    fn refinement_runs_each_network_its_number_of_passes() {
        let close = |got: f64, want: f64| assert!((got - want).abs() < 0.01, "{got} vs {want}");
        let all = shrinking(&[0.45, 0.4, 0.35]);
        close(
            refined_side(&all, &[2, 2, 1], true),
            0.9 * 0.9 * 0.8 * 0.8 * 0.7 * 0.95,
        );
        close(refined_side(&all, &[1, 1, 0], false), 0.9 * 0.8);
        close(refined_side(&all, &[0, 0, 2], false), 0.7 * 0.7);
        close(refined_side(&all, &[0, 0, 0], false), 1.0);
        assert_eq!(
            all.describe_refinement(Default::default()),
            "1 refiner pass, 2 fine passes, 2 finer passes, polish, rim snap, washed-out canopies, \
             a second try from the detector's box above score 0.6"
        );
        // Passes of stages the pipeline lacks are skipped.
        close(
            refined_side(&shrinking(&[0.45]), &[2, 2, 2], true),
            0.9 * 0.9 * 0.95,
        );
        close(
            refined_side(&shrinking(&[0.45, 0.4]), &[1, 1, 2], false),
            0.9 * 0.8,
        );
        // A chain of other networks: each stage is its own.
        close(
            refined_side(&shrinking(&[0.4, 0.35]), &[2, 1], true),
            0.8 * 0.8 * 0.7 * 0.95,
        );
        // Without a refiner the landmark network makes the first stage's passes, and
        // there is no polish.
        close(refined_side(&shrinking(&[]), &[2, 1], true), 0.95 * 0.95);
    }
}
