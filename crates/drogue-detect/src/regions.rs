//! The second look of a verifier: a detector trained on square regions around candidate
//! boxes rather than on whole frames. The region is a few times the candidate's size and
//! resampled to a fixed input, so that every drogue is seen at about the same scale and
//! with its surroundings (a hub box shows its canopy around it; a probe's tip shows the
//! probe's body). Training regions are drawn around the true rim box, around the hub's,
//! and around the whole-frame detector's best box (on drogue-free frames, its false
//! alarms: the negatives that matter).

use std::path::Path;

use image::GrayImage;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use drogue_geometry::BoundingBox;

use drogue_nn::{NnError, Result, box_input};

use crate::config::{MIN_INPUT, Shape};
use crate::detector::{Detection, Detector, DetectorWorkspace};
use crate::input::DetectorInput;
use crate::training::{DetectorFrame, frames_of_dataset};

/// The region a verifier looks at around a candidate box (saved as `region.json` beside
/// the verifier's weights).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionConfig {
    /// Side of the square region as a multiple of the candidate box's longer side.
    pub context: f64,
    /// Side of the network's input, pixels (the region is resampled to it).
    pub input: usize,
}

impl Default for RegionConfig {
    /// Four times the box, at 128 pixels: a rim box's drogue spans a quarter of the input
    /// (32 pixels, inside the detector's 76-pixel receptive field), a hub box's whole
    /// drogue (2.5 times the hub) about two thirds.
    fn default() -> Self {
        Self {
            context: 4.0,
            input: 128,
        }
    }
}

impl RegionConfig {
    /// Check the values.
    ///
    /// ```
    /// let mut c = drogue_detect::RegionConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.input = 40;
    /// assert!(c.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        if !(self.context.is_finite() && (1.0..=16.0).contains(&self.context)) {
            return Err(NnError::Config(format!(
                "region context {} must be within 1–16",
                self.context
            )));
        }
        if !(Shape::of_input(self.input / 2, self.input / 2).is_some()
            && self.input.is_multiple_of(2)
            && self.input <= 512)
        {
            return Err(NnError::Config(format!(
                "region input {} must be even, at most 512 and at least {}",
                self.input,
                2 * MIN_INPUT
            )));
        }
        Ok(())
    }

    /// The square region (frame pixels) around `candidate`: `context` times its longer
    /// side, on its centre.
    ///
    /// ```
    /// let b = drogue_geometry::BoundingBox::new(100.0, 100.0, 40.0, 20.0).unwrap();
    /// let r = drogue_detect::RegionConfig::default().region(&b);
    /// assert_eq!((r.bbox.x, r.bbox.y, r.bbox.width), (40.0, 30.0, 160.0));
    /// ```
    pub fn region(&self, candidate: &BoundingBox) -> Region {
        self.region_of_side(
            candidate,
            self.context * candidate.width.max(candidate.height),
        )
    }

    fn region_of_side(&self, candidate: &BoundingBox, side: f64) -> Region {
        let c = candidate.centre();
        Region {
            bbox: BoundingBox {
                x: c.x - side / 2.0,
                y: c.y - side / 2.0,
                width: side,
                height: side,
            },
            input: self.input,
        }
    }
}

/// A square region of a frame and the input it is resampled to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// The region, frame pixels (it may reach past the frame: the frame's edge pixels are
    /// repeated there, as [`box_input`] does).
    pub bbox: BoundingBox,
    /// Side of the input, pixels.
    pub input: usize,
}

impl Region {
    fn scale(&self) -> f64 {
        self.bbox.width / self.input as f64
    }

    /// The region's input values in [0, 1], `input × input`, row-major ([`box_input`]).
    pub fn pixels(&self, frame: &GrayImage) -> Vec<f32> {
        box_input(frame, &self.bbox, self.input)
    }

    /// A frame box in the input's pixels (input pixel `i`'s centre is frame coordinate
    /// `x + (i + 0.5)·s − 0.5`, as [`box_input`] samples).
    ///
    /// ```
    /// use drogue_geometry::BoundingBox;
    /// let r = drogue_detect::Region { bbox: BoundingBox::new(100.0, 50.0, 256.0, 256.0).unwrap(), input: 128 };
    /// let b = BoundingBox::new(150.0, 80.0, 40.0, 30.0).unwrap();
    /// let back = r.to_frame(&r.to_input(&b));
    /// assert!((back.x - b.x).abs() < 1e-9 && (back.height - b.height).abs() < 1e-9);
    /// ```
    pub fn to_input(&self, b: &BoundingBox) -> BoundingBox {
        let s = self.scale();
        BoundingBox {
            x: (b.x - self.bbox.x + 0.5) / s - 0.5,
            y: (b.y - self.bbox.y + 0.5) / s - 0.5,
            width: b.width / s,
            height: b.height / s,
        }
    }

    /// A box in the input's pixels in frame pixels (the inverse of [`Region::to_input`]).
    pub fn to_frame(&self, b: &BoundingBox) -> BoundingBox {
        let s = self.scale();
        BoundingBox {
            x: (b.x + 0.5) * s - 0.5 + self.bbox.x,
            y: (b.y + 0.5) * s - 0.5 + self.bbox.y,
            width: b.width * s,
            height: b.height * s,
        }
    }
}

/// How training regions are drawn from a full-frame dataset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSampling {
    /// The region around each candidate.
    pub region: RegionConfig,
    /// Regions around the true rim box, jittered, per drogue frame.
    pub rim_draws: usize,
    /// Regions around the hub's box (the rim box scaled by `hub_scale`), jittered, per
    /// drogue frame: what the refiners sometimes box when the canopy is faint.
    pub hub_draws: usize,
    /// The hub's box as a share of the rim's.
    pub hub_scale: f64,
    /// A region around the whole-frame detector's best box, per frame (with or without a
    /// drogue): its false alarms are the negatives that matter.
    pub detector_draws: usize,
    /// Regions around random boxes (16–320 pixels, anywhere), per drogue-free frame.
    pub random_draws: usize,
    /// The candidate's centre moves by up to this share of its size.
    pub shift: f64,
    /// The region's side is scaled by a factor drawn log-uniformly within `1/scale` to
    /// `scale` (the refined boxes are not exact).
    pub scale: f64,
}

impl Default for RegionSampling {
    /// Two rim regions, one hub region, one detector region per frame and one random one per
    /// drogue-free frame; shift 25 %, scale 1.3.
    fn default() -> Self {
        Self {
            region: RegionConfig::default(),
            rim_draws: 2,
            hub_draws: 1,
            hub_scale: 0.4,
            detector_draws: 1,
            random_draws: 1,
            shift: 0.25,
            scale: 1.3,
        }
    }
}

impl RegionSampling {
    /// Check the values.
    pub fn validate(&self) -> Result<()> {
        self.region.validate()?;
        let bad = |m: String| Err(NnError::Config(m));
        if !(self.hub_scale.is_finite() && (0.05..=1.0).contains(&self.hub_scale)) {
            return bad(format!(
                "hub_scale {} must be within 0.05–1",
                self.hub_scale
            ));
        }
        if !(self.shift.is_finite() && (0.0..=1.0).contains(&self.shift)) {
            return bad(format!("shift {} must be within 0–1", self.shift));
        }
        if !(self.scale.is_finite() && (1.0..=4.0).contains(&self.scale)) {
            return bad(format!("scale {} must be within 1–4", self.scale));
        }
        if self.rim_draws + self.hub_draws + self.detector_draws + self.random_draws == 0 {
            return bad("no regions to draw".into());
        }
        Ok(())
    }

    /// The regions of one frame: `(region, the drogue's box in the input's pixels when
    /// its centre lies in the region)`.
    fn draw(
        &self,
        frame: &GrayImage,
        truth: Option<&BoundingBox>,
        detected: Option<&BoundingBox>,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Vec<(Region, Option<BoundingBox>)> {
        let mut candidates: Vec<BoundingBox> = Vec::new();
        let mut jittered = |b: &BoundingBox, rng: &mut rand_chacha::ChaCha8Rng| {
            let c = b.centre();
            let (dx, dy) = (
                rng.random_range(-self.shift..=self.shift) * b.width,
                rng.random_range(-self.shift..=self.shift) * b.height,
            );
            candidates.push(BoundingBox {
                x: c.x + dx - b.width / 2.0,
                y: c.y + dy - b.height / 2.0,
                ..*b
            });
        };
        if let Some(t) = truth {
            for _ in 0..self.rim_draws {
                jittered(t, rng);
            }
            let c = t.centre();
            let (w, h) = (t.width * self.hub_scale, t.height * self.hub_scale);
            let hub = BoundingBox {
                x: c.x - w / 2.0,
                y: c.y - h / 2.0,
                width: w,
                height: h,
            };
            for _ in 0..self.hub_draws {
                jittered(&hub, rng);
            }
        }
        if let Some(d) = detected {
            for _ in 0..self.detector_draws {
                jittered(d, rng);
            }
        }
        if truth.is_none() {
            let (fw, fh) = (f64::from(frame.width()), f64::from(frame.height()));
            for _ in 0..self.random_draws {
                let side = (rng.random_range(16f64.ln()..320f64.ln())).exp();
                let (x, y) = (
                    rng.random_range(0.0..fw.max(1.0)),
                    rng.random_range(0.0..fh.max(1.0)),
                );
                candidates.push(BoundingBox {
                    x: x - side / 2.0,
                    y: y - side / 2.0,
                    width: side,
                    height: side,
                });
            }
        }
        candidates
            .iter()
            .map(|c| {
                let factor = rng.random_range(-self.scale.ln()..=self.scale.ln()).exp();
                let side = self.region.context * c.width.max(c.height) * factor;
                let region = self.region.region_of_side(c, side);
                let label = truth.map(|t| region.to_input(t)).filter(|t| {
                    let c = t.centre();
                    let n = self.region.input as f64;
                    c.x >= 0.0 && c.y >= 0.0 && c.x <= n && c.y <= n
                });
                (region, label)
            })
            .collect()
    }
}

/// Training regions of a full-frame dataset for a verifier (see the module notes), as
/// detector frames of `sampling.region.input` pixels a side (downscale 1) that keep their
/// image's id (so that the splits follow the images). `detector` is the whole-frame
/// detector whose best boxes give the mined regions. The same seed gives the same regions.
/// An image that cannot be read or used is reported in the second list and skipped.
///
/// ```no_run
/// let det = drogue_detect::Detector::load("models/detector".as_ref()).unwrap();
/// let (regions, skipped) = drogue_detect::load_region_frames(
///     "data/det/flight_401".as_ref(), &det, &Default::default(), 1).unwrap();
/// ```
pub fn load_region_frames(
    dir: &Path,
    detector: &Detector,
    sampling: &RegionSampling,
    seed: u64,
) -> Result<(Vec<DetectorFrame>, Vec<String>)> {
    sampling.validate()?;
    let n = sampling.region.input;
    frames_of_dataset(dir, |image, ws| {
        let input = detector.input(image.frame, detector.config().downscale);
        let detected = detector
            .detect_input(&input, ws)
            .map_err(|e| format!("{}: {e}", image.source))?
            .map(|d| d.bbox);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ image.id,
        );
        Ok(sampling
            .draw(
                image.frame,
                image.bbox.as_ref(),
                detected.as_ref(),
                &mut rng,
            )
            .into_iter()
            .enumerate()
            .map(|(k, (region, label))| DetectorFrame {
                source: format!("{}#{k}", image.source),
                image_id: image.id,
                pixels: region.pixels(image.frame),
                width: n,
                height: n,
                bbox: label,
                frame_bbox: label,
            })
            .collect())
    })
}

/// The file beside a verifier's weights that says its region.
pub const REGION_FILE: &str = "region.json";

/// A verifier: a detector trained on regions around candidate boxes
/// ([`load_region_frames`]; `drogue train-detector --regions`) and the region it looks at.
#[derive(Debug, Clone)]
pub struct Verifier {
    detector: Detector,
    region: RegionConfig,
}

impl Verifier {
    /// A verifier of `detector` (trained at downscale 1 on regions of `region`).
    ///
    /// ```
    /// let det = drogue_detect::Detector::new(drogue_detect::DetectorConfig { downscale: 1, ..Default::default() }).unwrap();
    /// assert!(drogue_detect::Verifier::new(det, Default::default()).is_ok());
    /// ```
    pub fn new(detector: Detector, region: RegionConfig) -> Result<Self> {
        region.validate()?;
        if detector.config().downscale != 1 || detector.config().pad != 0 {
            return Err(NnError::Config(format!(
                "a verifier's detector works on its region's input as it is (downscale 1, no padding), not downscale {} and pad {}",
                detector.config().downscale,
                detector.config().pad
            )));
        }
        Ok(Self { detector, region })
    }

    /// The detector.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// The detector, to set its threshold.
    pub fn detector_mut(&mut self) -> &mut Detector {
        &mut self.detector
    }

    /// The region it looks at.
    pub fn region(&self) -> &RegionConfig {
        &self.region
    }

    /// Save the weights, `detector.json` and `region.json` into `dir` (atomically).
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.detector.save(dir)?;
        drogue_data::write_json_atomic(&dir.join(REGION_FILE), &self.region)?;
        Ok(())
    }

    /// Load a verifier folder; errors name the file.
    ///
    /// ```no_run
    /// let v = drogue_detect::Verifier::load("models/verifier".as_ref()).unwrap();
    /// ```
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(REGION_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| NnError::Io {
            path: path.clone(),
            source,
        })?;
        let region: RegionConfig = serde_json::from_str(&text).map_err(|e| NnError::Model {
            path: path.clone(),
            message: e.to_string(),
        })?;
        region.validate().map_err(|e| NnError::Model {
            path,
            message: e.to_string(),
        })?;
        Self::new(Detector::load(dir)?, region)
    }

    /// The verifier's best cell in the region around `candidate` (frame pixels): its box
    /// in frame pixels and its score, whatever the score (`None` only for a degenerate
    /// box).
    ///
    /// ```
    /// let det = drogue_detect::Detector::new(drogue_detect::DetectorConfig { downscale: 1, ..Default::default() }).unwrap();
    /// let v = drogue_detect::Verifier::new(det, Default::default()).unwrap();
    /// let frame = image::GrayImage::from_pixel(640, 480, image::Luma([128]));
    /// let b = drogue_geometry::BoundingBox::new(300.0, 200.0, 30.0, 30.0).unwrap();
    /// let best = v.look(&frame, &b, &mut Default::default()).unwrap().unwrap();
    /// assert!(best.score < 0.1); // untrained
    /// ```
    pub fn look(
        &self,
        frame: &GrayImage,
        candidate: &BoundingBox,
        workspace: &mut DetectorWorkspace,
    ) -> Result<Option<Detection>> {
        let region = self.region.region(candidate);
        let n = self.region.input;
        let input = DetectorInput::of_downscaled(&region.pixels(frame), n, n, 1);
        Ok(self
            .detector
            .detect_input(&input, workspace)?
            .map(|d| Detection {
                bbox: region.to_frame(&d.bbox),
                score: d.score,
            }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_maps_into_the_region_where_box_input_samples_it() {
        // A bright square in a dark frame: its box in the input covers the bright input
        // pixels.
        let mut frame = GrayImage::new(400, 300);
        for y in 120..160 {
            for x in 200..240 {
                frame.put_pixel(x, y, image::Luma([255]));
            }
        }
        let square = BoundingBox::new(199.5, 119.5, 40.0, 40.0).unwrap_or_else(|e| panic!("{e}"));
        let config = RegionConfig {
            context: 3.2,
            input: 64,
        };
        let region = config.region(&square);
        let b = region.to_input(&square);
        let pixels = region.pixels(&frame);
        let bright: Vec<(usize, usize)> = (0..64 * 64)
            .filter(|i| pixels[*i] > 0.5)
            .map(|i| (i % 64, i / 64))
            .collect();
        let (x0, x1) = (
            bright.iter().map(|p| p.0).min().unwrap_or(0),
            bright.iter().map(|p| p.0).max().unwrap_or(0),
        );
        // 40 frame pixels at 2 frame pixels an input pixel: 20 input pixels, centred.
        assert_eq!(x1 - x0 + 1, 20);
        assert!((b.width - 20.0).abs() < 1e-9);
        assert!((b.x + 0.5 - x0 as f64).abs() <= 0.5, "{} against {x0}", b.x);
        let back = region.to_frame(&b);
        assert!((back.x - square.x).abs() < 1e-9 && (back.y - square.y).abs() < 1e-9);
    }

    #[test]
    fn drawn_regions_label_the_drogue_only_when_its_centre_is_inside() {
        let frame = GrayImage::new(640, 480);
        let truth = BoundingBox::new(300.0, 200.0, 50.0, 50.0).unwrap_or_else(|e| panic!("{e}"));
        let far = BoundingBox::new(10.0, 10.0, 20.0, 20.0).unwrap_or_else(|e| panic!("{e}"));
        let sampling = RegionSampling::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let drawn = sampling.draw(&frame, Some(&truth), Some(&far), &mut rng);
        // 2 rim + 1 hub + 1 detector region; no random one on a drogue frame.
        assert_eq!(drawn.len(), 4);
        for (region, label) in &drawn[..3] {
            let l = label.unwrap_or_else(|| panic!("rim or hub region without its drogue"));
            let back = region.to_frame(&l);
            assert!((back.x - truth.x).abs() < 1e-6 && (back.width - truth.width).abs() < 1e-6);
        }
        // The hub region is about 4 × 0.4 = 1.6 rims wide.
        let hub_side = drawn[2].0.bbox.width / truth.width;
        assert!(hub_side > 1.6 / 1.31 && hub_side < 1.6 * 1.31, "{hub_side}");
        // The far detector box's region (about 80 px) does not reach the drogue.
        assert!(drawn[3].1.is_none());
        let empty = sampling.draw(&frame, None, Some(&far), &mut rng);
        assert_eq!(empty.len(), 2);
        assert!(empty.iter().all(|d| d.1.is_none()));
    }
}
