//! How a detection's box is refined, measured and verified: the refinement chain's
//! settings ([`Refinement`]), the verifier's use ([`Verification`], [`verified_score`]),
//! the second try from the detector's box ([`CoarseRetry`]) and the closer look at a small
//! drogue ([`CloserLook`]).

use drogue_detect::{Detection, Detector, DetectorWorkspace};
use drogue_geometry::BoundingBox;
use drogue_geometry::nalgebra::Point2;
use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::{Evidence, Result, RimSnap, WashedCanopy};

/// The most refinement stages (box refiners) a chain may have.
pub const MAX_STAGES: usize = 4;

/// How many passes each refinement stage makes, in the order of the pipeline's box
/// refiners ([`crate::Finder::with_refiners`]): at most [`MAX_STAGES`], a stage left
/// out makes none. In JSON a list, e.g. `[1, 2, 2]`.
///
/// ```
/// use drogue_pipeline::StagePasses;
/// let p = StagePasses::new(&[1, 2]).unwrap();
/// assert_eq!((p.get(0), p.get(1), p.get(2), p.get(9)), (1, 2, 0, 0));
/// assert_eq!(p.as_slice(), [1, 2]);
/// assert!(StagePasses::new(&[1, 1, 1, 1, 1]).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StagePasses([usize; MAX_STAGES]);

impl StagePasses {
    /// Passes of the first `passes.len()` stages; an error past [`MAX_STAGES`].
    pub fn new(passes: &[usize]) -> std::result::Result<Self, String> {
        if passes.len() > MAX_STAGES {
            return Err(format!(
                "at most {MAX_STAGES} refinement stages, got {}",
                passes.len()
            ));
        }
        let mut all = [0; MAX_STAGES];
        all[..passes.len()].copy_from_slice(passes);
        Ok(Self(all))
    }

    /// Passes of every stage.
    ///
    /// ```
    /// use drogue_pipeline::StagePasses;
    /// let p = StagePasses::from_array([0, 1, 0, 0]);
    /// assert_eq!(p, StagePasses::new(&[0, 1]).unwrap());
    /// assert_eq!(serde_json::to_string(&p).unwrap(), "[0,1]");
    /// ```
    pub const fn from_array(passes: [usize; MAX_STAGES]) -> Self {
        Self(passes)
    }

    /// The passes of stage `stage` (0 past the list).
    pub fn get(&self, stage: usize) -> usize {
        self.0.get(stage).copied().unwrap_or(0)
    }

    /// The passes up to the last stage that makes any.
    ///
    /// ```
    /// let p = drogue_pipeline::StagePasses::new(&[2, 0, 1, 0]).unwrap();
    /// assert_eq!(p.as_slice(), [2, 0, 1]);
    /// assert!(drogue_pipeline::StagePasses::default().as_slice().is_empty());
    /// ```
    pub fn as_slice(&self) -> &[usize] {
        let used = self.0.iter().rposition(|&n| n > 0).map_or(0, |i| i + 1);
        &self.0[..used]
    }

    /// The same with every stage but `keep` making no pass.
    fn only(&self, keep: usize) -> Self {
        let mut all = [0; MAX_STAGES];
        if keep < MAX_STAGES {
            all[keep] = self.0[keep];
        }
        Self(all)
    }
}

impl Serialize for StagePasses {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.as_slice().serialize(s)
    }
}

impl<'de> Deserialize<'de> for StagePasses {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let passes = Vec::<usize>::deserialize(d)?;
        StagePasses::new(&passes).map_err(serde::de::Error::custom)
    }
}

/// How the detector's box is refined.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Refinement {
    /// Passes of each box refiner of the pipeline in turn ([`StagePasses`]; the landmark
    /// network takes the first stage's when the pipeline has no refiner). Each pass
    /// replaces the box by the tight box of the fitted rim ellipse; a stage the pipeline
    /// lacks makes none. The shipped chain is the refiner (trained with a box jitter of
    /// 0.3), the fine refiner (0.15) and the finer one (0.08).
    pub passes: StagePasses,
    /// Then one pass of the landmark network (trained on boxes within 5 %, it is the most
    /// precise once the box is close), when the pipeline has a refiner.
    pub polish: bool,
    /// Before all that, for a small drogue, a second look by the detector at the region
    /// around its first box at a finer scale (`None`: none). Used by [`crate::Finder::find`].
    /// It makes the detector's boxes much better but not the refined ones, which the
    /// refiners had already made as good: worth it without refinement (docs/CHOICES.md).
    pub closer_look: Option<CloserLook>,
    /// Last, the rim ellipse of the last pass snapped to the image's edge, and the box
    /// made its tight box ([`crate::snap_rim`]; `None`: no snap). The networks place the rim
    /// where the box says it is, so a box that settles a few per cent too large or small
    /// (scene-dependent) gives a depth as many per cent off; the image's edge does not
    /// share that error.
    pub snap: Option<RimSnap>,
    /// Try the refined box as the hub of a drogue whose canopy is washed out
    /// ([`crate::washed_out_hub`]) before measuring it, and, when the no-drogue check rejects it,
    /// its middle (a track's rim-sized box): a hub found becomes the rim drawn from it
    /// ([`crate::rim_from_hub`]), measured without the rim-edge check (`None`: no such try).
    /// Against the sun the canopy clips to the sky's white and the networks box the hub
    /// alone.
    pub washed_canopy: Option<WashedCanopy>,
    /// When the no-drogue check rejects the refined box of a confident detection, refine
    /// the detector's box again with the chain's precise end alone (its last stage's
    /// passes, polish and snap) and measure that (`None`: no second try). Used by
    /// [`crate::Finder::find`]. The loose stages sometimes pull a good coarse box off a faint
    /// or dark canopy (onto the hose, the probe, a wing edge), and the check then rejects
    /// a drogue the detector had found.
    pub coarse_retry: Option<CoarseRetry>,
    /// How a pipeline with a verifier ([`crate::Finder::with_verifier`]) uses it (`None`: it
    /// does not). Used by [`crate::Finder::find`].
    pub verification: Option<Verification>,
}

/// The verified score of a detection: the detector's score `detector` and the verifier's
/// `verifier` combined as independent evidence, their odds multiplied (logits added).
/// Either alone can carry a detection the other is unsure of, and neither at 0.5 moves the
/// other.
///
/// ```
/// use drogue_pipeline::verified_score;
/// assert!((verified_score(0.5, 0.8) - 0.8).abs() < 1e-6);
/// assert!((verified_score(0.8, 0.8) - 16.0 / 17.0).abs() < 1e-6);
/// assert_eq!(verified_score(0.9, 0.0), 0.0);
/// ```
pub fn verified_score(detector: f32, verifier: f32) -> f32 {
    let (d, v) = (detector.clamp(0.0, 1.0), verifier.clamp(0.0, 1.0));
    let odds = d * v;
    let against = (1.0 - d) * (1.0 - v);
    if odds + against <= 0.0 {
        // One certain each way: undecided.
        return 0.5;
    }
    odds / (odds + against)
}

/// How [`crate::Finder::find`] uses a verifier: detections from `min_detector_score` (instead
/// of the detector's threshold) are refined and measured, and the verifier looks at the
/// region around the box measured. Its best cell's score, when its box overlaps the
/// measured one by at least `min_iou`, combined with the detector's ([`verified_score`]),
/// is the detection's verified score, and a detection whose verified score reaches the
/// verifier's threshold is the drogue. When the
/// verifier's drogue is elsewhere (or the no-drogue check rejected the box) and its score
/// is at least `retry_min_score`, its box is refined by the chain's precise end, measured
/// and verified in turn: the refiners sometimes box the hub of a faint canopy, which
/// the verifier sees around it. When it agrees only roughly (overlap below
/// `second_opinion_below`), its box is refined and measured too, and the more verified of
/// the two measurements is kept. When the best cell's detection is verified below
/// `other_peaks_below`, the detector's next peaks (up to `peaks` in all) are refined,
/// measured and verified too, and the most verified detection is kept: the best cell is
/// sometimes a glint on the sky or the hose's end while the drogue is the next peak.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Verification {
    /// The least detector score looked at.
    pub min_detector_score: f32,
    /// The least overlap (IoU) of the verifier's box with the measured one for its score
    /// to count.
    pub min_iou: f64,
    /// The least verifier score for which its own box is refined and measured when it
    /// disagrees with the measured one.
    pub retry_min_score: f32,
    /// The verifier decides alone: the no-drogue check's image evidence (hub contrast, rim
    /// edge; [`crate::DrogueCheck`]) is not asked of detections (the measurement's own
    /// checks, a rim that fills the box around the hub, stay). The check rejects faint,
    /// glared and dark drogues that the verifier, seeing the region around them, passes.
    pub replaces_check: bool,
    /// Below this overlap (IoU) of an agreeing verifier's box with the measured one, the
    /// verifier's box is refined and measured as well (a second opinion), and of the two
    /// the one with the higher verified score is kept (`min_iou` or less: never; above 1:
    /// always).
    pub second_opinion_below: f64,
    /// How many of the detector's peaks may be refined and verified (the best cell and
    /// the next ones from `min_detector_score`; 1: the best cell only).
    pub peaks: usize,
    /// Below this verified score of the best cell's detection (or when it gives no
    /// measurement), the next peaks are looked at (0 or less: never; above 1: always).
    pub other_peaks_below: f32,
}

impl Default for Verification {
    /// Detections from score 0.2; overlap 0.5; a second try from the verifier's box from
    /// its score 0.3; the verifier in place of the no-drogue check; a second opinion below
    /// an overlap of 0.9; the detector's second peak looked at below a verified score of
    /// 0.9 (chosen on the calibration frames: docs/DETECTION.md).
    fn default() -> Self {
        Self {
            min_detector_score: 0.2,
            min_iou: 0.5,
            retry_min_score: 0.3,
            replaces_check: true,
            second_opinion_below: 0.9,
            peaks: 2,
            other_peaks_below: 0.9,
        }
    }
}

/// The second try of [`Refinement::coarse_retry`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoarseRetry {
    /// The least detector score for the second try: below it a rejected box is more often
    /// no drogue than a drogue the chain lost.
    pub min_score: f32,
}

impl Default for CoarseRetry {
    /// A score of 0.6 (chosen on the calibration frames: docs/DETECTION.md).
    fn default() -> Self {
        Self { min_score: 0.6 }
    }
}

/// A second look by the detector at the region around a small drogue's first box, at a
/// finer scale than the whole frame's: a drogue a few cells wide in the frame's input is
/// several times wider there, and its box and score are the closer look's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloserLook {
    /// Look closer when the first box's longer side is below this, frame pixels.
    pub below_px: f64,
    /// The factor from frame to detector pixels of the closer look (finer than the
    /// detector's own).
    pub downscale: u32,
    /// Side of the region looked at, detector input pixels (the region is this many times
    /// `downscale` frame pixels a side).
    pub region_input: u32,
}

impl Default for CloserLook {
    /// Drogues under 64 px, at twice the shipped detector's resolution, in a 128-pixel
    /// input (a 256-pixel region).
    fn default() -> Self {
        Self {
            below_px: 64.0,
            downscale: 2,
            region_input: 128,
        }
    }
}

impl CloserLook {
    /// The closer look at `first` (frame pixels) in `frame`: the detector's best box in the
    /// region around it, in frame pixels, with its score; `None` when `first` is not small
    /// enough, the look would be no finer than the detector's own, or gives no box.
    ///
    /// ```
    /// use drogue_pipeline::CloserLook;
    /// let det = drogue_detect::Detector::new(Default::default()).unwrap();
    /// let frame = image::GrayImage::from_pixel(640, 480, image::Luma([128]));
    /// let small = drogue_geometry::BoundingBox::new(300.0, 200.0, 30.0, 30.0).unwrap();
    /// let look = CloserLook::default();
    /// let closer = look.look(&det, &frame, &small, &mut Default::default()).unwrap();
    /// assert!(closer.is_some()); // an untrained detector's best cell, with a low score
    /// let large = drogue_geometry::BoundingBox::new(200.0, 100.0, 200.0, 200.0).unwrap();
    /// assert!(look.look(&det, &frame, &large, &mut Default::default()).unwrap().is_none());
    /// ```
    pub fn look(
        &self,
        detector: &Detector,
        frame: &GrayImage,
        first: &BoundingBox,
        workspace: &mut DetectorWorkspace,
    ) -> Result<Option<Detection>> {
        if first.width.max(first.height) >= self.below_px
            || self.downscale == 0
            || self.downscale >= detector.config().downscale
        {
            return Ok(None);
        }
        let region = SquareRegion::around(
            frame,
            first.centre(),
            f64::from(self.region_input * self.downscale),
        );
        let input = detector.input_region(frame, region.pixels(), self.downscale, true);
        Ok(detector
            .detect_input(&input, workspace)?
            .map(|d| Detection {
                bbox: region.in_frame(&d.bbox),
                score: d.score,
            }))
    }
}

/// A square region of a frame that the detector looks at (the closer look, the tracker's
/// look around its predicted box).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SquareRegion {
    /// Left edge, whole frame pixels.
    pub x0: f64,
    /// Top edge, whole frame pixels.
    pub y0: f64,
    /// Side, frame pixels (at most the frame's shorter side).
    pub side: f64,
}

impl SquareRegion {
    /// The region of `side` pixels (at most the frame's shorter side) centred on `centre`,
    /// moved to lie inside the frame.
    pub fn around(frame: &GrayImage, centre: Point2<f64>, side: f64) -> Self {
        let (fw, fh) = (f64::from(frame.width()), f64::from(frame.height()));
        let side = side.min(fw.min(fh));
        Self {
            x0: (centre.x - side / 2.0)
                .clamp(0.0, (fw - side).max(0.0))
                .floor(),
            y0: (centre.y - side / 2.0)
                .clamp(0.0, (fh - side).max(0.0))
                .floor(),
            side,
        }
    }

    /// `[x, y, width, height]` for [`Detector::input_region`].
    pub fn pixels(&self) -> [u32; 4] {
        let side = self.side as u32;
        [self.x0 as u32, self.y0 as u32, side, side]
    }

    /// A box found in the region, in frame pixels.
    pub fn in_frame(&self, b: &BoundingBox) -> BoundingBox {
        BoundingBox {
            x: b.x + self.x0,
            y: b.y + self.y0,
            ..*b
        }
    }
}

impl Refinement {
    /// The chain's precise end alone, for a pipeline of `stages` refiners: only the last
    /// stage's passes (the second tries from another box).
    pub(crate) fn precise_end(self, stages: usize) -> Refinement {
        Refinement {
            passes: match stages.checked_sub(1) {
                Some(last) => self.passes.only(last),
                None => StagePasses::default(),
            },
            ..self
        }
    }
}

impl Verification {
    /// The no-drogue check's image evidence asked of detections.
    pub(crate) fn evidence(&self) -> Evidence {
        if self.replaces_check {
            Evidence::Off
        } else {
            Evidence::Full
        }
    }
}

impl Default for Refinement {
    /// One refiner pass, two fine passes, two finer passes, a polish and the rim snap, no
    /// closer look, the washed-out canopy's hub and the second try from the detector's box
    /// (chosen on calibration frames: see docs/DETECTION.md).
    fn default() -> Self {
        Self {
            passes: StagePasses::from_array([1, 2, 2, 0]),
            polish: true,
            closer_look: None,
            snap: Some(RimSnap::default()),
            washed_canopy: Some(WashedCanopy::default()),
            coarse_retry: Some(CoarseRetry::default()),
            verification: Some(Verification::default()),
        }
    }
}
