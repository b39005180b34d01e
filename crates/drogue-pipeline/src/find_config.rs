//! One configuration of every expert setting of finding and following the drogue, shared
//! by `drogue detect`, `drogue measure --detect` and `drogue track`: read from a JSON file
//! (`--config FILE`), printed whole with `--print-config`. A file need only name what it
//! changes; every other setting keeps its default.

use std::path::Path;

use serde::{Deserialize, Serialize};

use drogue_geometry::{FitMethod, MeasureConfig};

use crate::{PipelineError, Refinement, Result, TrackerConfig};

/// Every expert setting of finding the drogue in whole frames and following it through a
/// sequence.
///
/// ```
/// use drogue_pipeline::FindConfig;
/// let c = FindConfig::from_json(r#"{"refinement": {"passes": [2, 1], "snap": null}}"#).unwrap();
/// assert_eq!(c.refinement.passes.as_slice(), [2, 1]); // a list replaces the whole list
/// assert!(c.refinement.snap.is_none());
/// assert_eq!(c.refinement.polish, FindConfig::default().refinement.polish);
/// // A nested setting named alone keeps its siblings' own defaults.
/// let t = FindConfig::from_json(r#"{"tracking": {"track_refinement": {"snap": null}}}"#).unwrap();
/// let d = FindConfig::default().tracking.track_refinement;
/// assert_eq!(t.tracking.track_refinement.passes, d.passes);
/// let many = FindConfig::from_json(r#"{"refinement": {"passes": [1, 1, 1, 1, 1]}}"#).unwrap_err();
/// assert!(many.to_string().contains("refinement.passes") && many.to_string().contains("at most 4"), "{many}");
/// let e = FindConfig::from_json(r#"{"refinement": {"pases": 2}}"#).unwrap_err();
/// assert!(e.to_string().contains("refinement"), "{e}");
/// // The measurement's settings: a RANSAC fit named with only its seed.
/// let m = FindConfig::from_json(r#"{"measurement": {"fit": {"ransac": {"seed": 3}}}}"#).unwrap();
/// assert_eq!(
///     m.measurement.fit,
///     drogue_geometry::FitMethod::Ransac { config: Default::default(), seed: 3 }
/// );
/// assert_eq!(m.measurement.threshold_px, 10.0);
/// assert_eq!(FindConfig::from_json(&m.to_json()).unwrap(), m);
/// // The check and the given boxes' snap.
/// let g = FindConfig::from_json(r#"{"drogue_check": false, "given_boxes": {"snap": true}}"#).unwrap();
/// assert!(!g.drogue_check && g.given_boxes.snap && FindConfig::default().drogue_check);
/// // The paper's contours (the network's landmarks) instead of the image's edges.
/// assert!(FindConfig::from_json(r#"{"contours": null}"#).unwrap().contours.is_none());
/// let bad = FindConfig::from_json(r#"{"contours": {"rounds": 0}}"#).unwrap_err();
/// assert!(bad.to_string().contains("contours") && bad.to_string().contains("rounds"), "{bad}");
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FindConfig {
    /// The detector's score threshold (0–1); `null`: the detector's own, chosen on its
    /// validation frames. With a verifier, detections from the lower of this and
    /// `refinement.verification.min_detector_score` are looked at.
    pub threshold: Option<f32>,
    /// With a verifier: its threshold on the verified score (0–1); `null`: the verifier's
    /// own, set by `drogue detect --calibrate`.
    pub verifier_threshold: Option<f32>,
    /// How a detection's box is refined, measured and verified: in whole frames
    /// (`drogue detect`, `measure --detect`) and when a track detects or re-detects.
    pub refinement: Refinement,
    /// How a sequence is followed (`drogue track`): the position filter, the refinement of
    /// the tracked box, how often the detector looks around it, gaps and losses.
    pub tracking: TrackerConfig,
    /// How each drogue's landmarks become its position (eq. 10–14), in every command
    /// that measures (`measure`, `detect`, `track`): the fusion threshold t of eq. 12–14
    /// (`threshold_px`), the smallest usable ellipse (`min_semi_minor_px`), the ellipse
    /// fit (`"direct"` or `{"ransac": {"config": {"inlier_threshold": 1.5}, "seed": 0}}`)
    /// and the coaxial choice's weight.
    pub measurement: MeasureConfig,
    /// Whether the image under each box's predicted ellipses must look like a drogue (a
    /// hub darker than the canopy, an edge along the rim: [`crate::DrogueCheck`]) before
    /// it is measured; `false`: every box is measured as a drogue (the detector's too, so
    /// that then only its threshold and the verifier decide).
    pub drogue_check: bool,
    /// How the boxes given to `drogue measure` (`--boxes`, a dataset's annotations) are
    /// used.
    pub given_boxes: GivenBoxes,
    /// The full-resolution contour stage: each contour's edge measured in the image from
    /// the network's ellipse (`drogue_contour::ContourConfig`: normals, bands, the robust
    /// refit's checks); `null`: the contours are the network's landmarks, as in the paper.
    pub contours: Option<drogue_contour::ContourConfig>,
    /// The joint fit of both circles for the reported position and its covariance
    /// (`drogue_geometry::JointFitConfig`: iterations, tolerance, robust loss); `null`:
    /// the reported position is eq. 11's.
    pub joint_fit: Option<drogue_geometry::JointFitConfig>,
    /// The contours' systematic errors added to the joint fit's covariance, pixels, by
    /// where their points came from (`refined_px`, `network_px`).
    pub covariance: crate::CovarianceCalibration,
}

impl Default for FindConfig {
    fn default() -> Self {
        Self {
            threshold: None,
            verifier_threshold: None,
            refinement: Refinement::default(),
            tracking: TrackerConfig::default(),
            measurement: MeasureConfig::default(),
            drogue_check: true,
            given_boxes: GivenBoxes::default(),
            contours: Some(drogue_contour::ContourConfig::default()),
            joint_fit: Some(drogue_geometry::JointFitConfig::default()),
            covariance: crate::CovarianceCalibration::default(),
        }
    }
}

/// How boxes given by the user (another detector's, or a dataset's annotations) are used.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GivenBoxes {
    /// Snap each given box to the drogue's rim before measuring: one landmark-network pass
    /// in the box, its rim ellipse snapped to the image's edge, and the measurement in the
    /// snapped rim's tight box ([`crate::Pipeline::snap_box`]). For boxes from another
    /// detector: the network places the rim where the box says it is, so a box's scale
    /// error otherwise becomes the depth's (docs/DETECTION.md). Where the rim shows no
    /// edge the measurement is in the network pass's box. Default `false` (the detector's
    /// own boxes are always snapped, by `refinement.snap`).
    pub snap: bool,
}

/// The most RANSAC subsets a frame may draw (each costs microseconds; more is a typo).
const MAX_RANSAC_ITERATIONS: usize = 1_000_000;

/// `over` written onto `base`: objects field by field, anything else replaced.
fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// A setting out of its range: the field's path and what it must be.
fn bad(field: &str, expected: &str) -> PipelineError {
    PipelineError::Config(format!("{field}: must be {expected}"))
}

fn unit(field: &str, v: f32) -> Result<()> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(bad(
            field,
            &format!("in [0, 1], got {}", drogue_data::readable(f64::from(v))),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(
            field,
            &format!("a positive number, got {}", drogue_data::readable(v)),
        ))
    }
}

fn passes(field: &str, v: usize) -> Result<()> {
    if v <= 4 {
        Ok(())
    } else {
        Err(bad(field, &format!("0 to 4 passes, got {v}")))
    }
}

/// The largest side, in pixels, of the detector's input for a region (a side of 2048
/// is 16 MiB of input; the defaults are 128).
const MAX_REGION_INPUT: u32 = 2048;

fn refinement(prefix: &str, r: &Refinement) -> Result<()> {
    for (k, &n) in r.passes.as_slice().iter().enumerate() {
        passes(&format!("{prefix}.passes[{k}]"), n)?;
    }
    if let Some(c) = &r.closer_look {
        if !(c.below_px.is_finite() && c.below_px >= 0.0) {
            return Err(bad(&format!("{prefix}.closer_look.below_px"), "≥ 0 pixels"));
        }
        if c.downscale == 0 {
            return Err(bad(
                &format!("{prefix}.closer_look.downscale"),
                "at least 1",
            ));
        }
        if !(1..=64).contains(&c.downscale) {
            return Err(bad(
                &format!("{prefix}.closer_look.downscale"),
                &format!("1 to 64, got {}", c.downscale),
            ));
        }
        if !(16..=MAX_REGION_INPUT).contains(&c.region_input) {
            return Err(bad(
                &format!("{prefix}.closer_look.region_input"),
                &format!("16 to {MAX_REGION_INPUT} pixels, got {}", c.region_input),
            ));
        }
    }
    if let Some(v) = &r.verification {
        let p = format!("{prefix}.verification");
        unit(&format!("{p}.min_detector_score"), v.min_detector_score)?;
        if !(v.min_iou.is_finite() && (0.0..=1.0).contains(&v.min_iou)) {
            return Err(bad(&format!("{p}.min_iou"), "in [0, 1]"));
        }
        if !(v.retry_min_score.is_finite() && v.retry_min_score >= 0.0) {
            return Err(bad(&format!("{p}.retry_min_score"), "≥ 0 (above 1: never)"));
        }
        if !(v.second_opinion_below.is_finite() && v.second_opinion_below >= 0.0) {
            return Err(bad(
                &format!("{p}.second_opinion_below"),
                "≥ 0 (0.5 or less: never; above 1: always)",
            ));
        }
        if !(1..=16).contains(&v.peaks) {
            return Err(bad(&format!("{p}.peaks"), "1 to 16"));
        }
        if !(v.other_peaks_below.is_finite() && v.other_peaks_below >= 0.0) {
            return Err(bad(&format!("{p}.other_peaks_below"), "≥ 0"));
        }
    }
    if let Some(c) = &r.coarse_retry {
        unit(&format!("{prefix}.coarse_retry.min_score"), c.min_score)?;
    }
    if let Some(s) = &r.snap {
        s.validate()
            .map_err(|e| PipelineError::Config(format!("{prefix}.snap.{e}")))?;
    }
    if let Some(w) = &r.washed_canopy {
        w.validate()
            .map_err(|e| PipelineError::Config(format!("{prefix}.washed_canopy.{e}")))?;
    }
    Ok(())
}

impl FindConfig {
    /// A configuration from JSON text: the settings it names over the defaults, every
    /// value checked ([`FindConfig::validate`]). Unknown fields are refused with their path.
    pub fn from_json(text: &str) -> Result<Self> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let changes: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| PipelineError::Config(format!("not JSON: {e}")))?;
        if !changes.is_object() {
            return Err(PipelineError::Config(
                "expected a JSON object of settings, e.g. {\"refinement\": {\"passes\": [2, 2, 2]}}".into(),
            ));
        }
        // The changes over the defaults, object by object: a nested setting named alone
        // keeps its siblings' defaults (the tracker's own refinement defaults included).
        let mut merged = serde_json::to_value(FindConfig::default())
            .map_err(|e| PipelineError::Config(e.to_string()))?;
        merge(&mut merged, changes);
        let config: FindConfig = serde_path_to_error::deserialize(merged).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            PipelineError::Config(if path == "." {
                inner.to_string()
            } else {
                format!("{path}: {inner}")
            })
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Read a configuration file (JSON); errors name the file, the field and what was
    /// expected.
    ///
    /// ```
    /// let e = drogue_pipeline::FindConfig::load("no/such.json".as_ref()).unwrap_err();
    /// assert!(e.to_string().contains("no/such.json"));
    /// ```
    pub fn load(path: &Path) -> Result<Self> {
        let named = |why: String| PipelineError::Config(format!("{}: {why}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| named(format!("cannot read: {e}")))?;
        Self::from_json(&text).map_err(|e| match e {
            PipelineError::Config(why) => named(why),
            other => other,
        })
    }

    /// Check every value's range, naming the field of the first one out of it.
    ///
    /// ```
    /// let mut c = drogue_pipeline::FindConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.refinement.passes = drogue_pipeline::StagePasses::new(&[1, 9]).unwrap();
    /// assert!(c.validate().unwrap_err().to_string().contains("refinement.passes[1]"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if let Some(t) = self.threshold {
            unit("threshold", t)?;
        }
        if let Some(t) = self.verifier_threshold {
            unit("verifier_threshold", t)?;
        }
        refinement("refinement", &self.refinement)?;
        self.measurement
            .validate()
            .map_err(|e| PipelineError::Config(format!("measurement: {e}")))?;
        if let FitMethod::Ransac { config, .. } = &self.measurement.fit
            && config.max_iterations > MAX_RANSAC_ITERATIONS
        {
            return Err(bad(
                "measurement.fit.ransac.config.max_iterations",
                &format!("at most {MAX_RANSAC_ITERATIONS}"),
            ));
        }
        if let Some(c) = &self.contours {
            c.validate()
                .map_err(|e| PipelineError::Config(format!("contours: {e}")))?;
        }
        if let Some(j) = &self.joint_fit {
            j.validate()
                .map_err(|e| PipelineError::Config(format!("joint_fit: {e}")))?;
        }
        for (field, v) in [
            ("covariance.refined_px", self.covariance.refined_px),
            ("covariance.network_px", self.covariance.network_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    field,
                    &format!("a number ≥ 0 (pixels), got {}", drogue_data::readable(v)),
                ));
            }
        }
        let t = &self.tracking;
        refinement("tracking.track_refinement", &t.track_refinement)?;
        positive("tracking.region_input", t.region_input)?;
        if t.region_input > f64::from(MAX_REGION_INPUT) {
            return Err(bad(
                "tracking.region_input",
                &format!(
                    "at most {MAX_REGION_INPUT} pixels, got {}",
                    drogue_data::readable(t.region_input)
                ),
            ));
        }
        positive("tracking.max_gap", t.max_gap)?;
        let f = &t.filter;
        positive(
            "tracking.filter.lateral_acceleration",
            f.lateral_acceleration,
        )?;
        positive("tracking.filter.depth_acceleration", f.depth_acceleration)?;
        positive("tracking.filter.lateral_noise", f.lateral_noise)?;
        positive("tracking.filter.depth_noise", f.depth_noise)?;
        positive("tracking.filter.initial_speed", f.initial_speed)?;
        positive("tracking.filter.gate", f.gate)?;
        positive("tracking.filter.max_speed", f.max_speed)?;
        if !(f.max_agility.is_finite() && f.max_agility >= 1.0) {
            return Err(bad(
                "tracking.filter.max_agility",
                &format!("a number ≥ 1, got {}", f.max_agility),
            ));
        }
        for (field, v) in [
            ("tracking.filter.covariance_floor", f.covariance_floor),
            ("tracking.filter.network_rim_floor", f.network_rim_floor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    field,
                    &format!("a number ≥ 0, got {}", drogue_data::readable(v)),
                ));
            }
        }
        Ok(())
    }

    /// The tracker's settings: `tracking`, with `refinement` for its detections.
    ///
    /// ```
    /// let mut c = drogue_pipeline::FindConfig::default();
    /// c.refinement.polish = false;
    /// assert!(!c.tracker().refinement.polish);
    /// ```
    pub fn tracker(&self) -> TrackerConfig {
        TrackerConfig {
            refinement: self.refinement,
            ..self.tracking
        }
    }

    /// `pipeline` with these settings' measuring stages: the contour stage, the joint fit,
    /// the covariance calibration and the no-drogue check (its measurement settings are
    /// the pipeline's own, given to [`crate::Pipeline::new`]).
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// # let p = drogue_pipeline::Pipeline::new(net, drogue_geometry::Camera::platform_default(), Default::default(), Default::default()).unwrap();
    /// let c = drogue_pipeline::FindConfig::from_json(r#"{"contours": null, "drogue_check": false}"#).unwrap();
    /// let q = c.configure(&p);
    /// assert!(q.contours().is_none() && q.drogue_check().is_none() && q.joint_fit().is_some());
    /// ```
    pub fn configure(&self, pipeline: &crate::Pipeline) -> crate::Pipeline {
        let configured = pipeline
            .with_contours(self.contours)
            .with_joint_fit(self.joint_fit)
            .with_calibration(self.covariance);
        if self.drogue_check {
            configured
        } else {
            configured.with_drogue_check(None)
        }
    }

    /// The configuration as pretty JSON (what `--print-config` prints; a file of it reads
    /// back to the same configuration).
    ///
    /// ```
    /// let c = drogue_pipeline::FindConfig::default();
    /// assert_eq!(drogue_pipeline::FindConfig::from_json(&c.to_json()).unwrap(), c);
    /// ```
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(json: &str) -> String {
        match FindConfig::from_json(json) {
            Ok(_) => panic!("{json} was accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn every_section_is_checked_with_its_path_named() {
        // Each was accepted before: 4e9 rays aborted on a 64 GB allocation; 0 rays and a
        // negative band made detection silently worse.
        for (json, path) in [
            (
                r#"{"refinement": {"snap": {"rays": 4000000000}}}"#,
                "refinement.snap.rays",
            ),
            (
                r#"{"refinement": {"snap": {"rays": 0}}}"#,
                "refinement.snap.rays",
            ),
            (
                r#"{"refinement": {"snap": {"band": -1}}}"#,
                "refinement.snap.band",
            ),
            (
                r#"{"refinement": {"snap": {"gamma": 0}}}"#,
                "refinement.snap.gamma",
            ),
            (
                r#"{"refinement": {"washed_canopy": {"snap": {"rays": 3}}}}"#,
                "refinement.washed_canopy.snap.rays",
            ),
            (
                r#"{"refinement": {"washed_canopy": {"ring": [2.3, 1.4]}}}"#,
                "refinement.washed_canopy.ring",
            ),
            (
                r#"{"refinement": {"washed_canopy": {"min_roundness": 2}}}"#,
                "refinement.washed_canopy.min_roundness",
            ),
            (
                r#"{"tracking": {"track_refinement": {"snap": {"min_share": 1.5}}}}"#,
                "tracking.track_refinement.snap.min_share",
            ),
            (
                r#"{"refinement": {"closer_look": {"region_input": 4000000000}}}"#,
                "refinement.closer_look.region_input",
            ),
            (
                r#"{"refinement": {"closer_look": {"downscale": 100000}}}"#,
                "refinement.closer_look.downscale",
            ),
            (
                r#"{"tracking": {"region_input": 1e9}}"#,
                "tracking.region_input",
            ),
        ] {
            let e = refused(json);
            assert!(e.starts_with(&format!("{path}: must be")), "{json}: {e}");
        }
        // The defaults of every section pass, and a sound change is kept.
        let c = FindConfig::from_json(r#"{"refinement": {"snap": {"rays": 128}}}"#)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.refinement.snap.map(|s| s.rays), Some(128));
    }
}
