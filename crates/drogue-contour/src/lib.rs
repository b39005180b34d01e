//! Full-resolution contours of the drogue (issue 22): the hub's and the rim's edges
//! measured in the image itself, to sub-pixel, starting from the landmark network's
//! ellipses.
//!
//! Every landmark of the network comes from a 64 × 64 view of the box, so its precision
//! does not grow as the drogue comes closer; both contours are edges hundreds of pixels
//! long in the frame. This stage, between the network and the geometry, has no network
//! inside:
//!
//! 1. **Edge samples** ([`profile`]): along normals of the current ellipse (one every
//!    [`ContourConfig::spacing_px`] of perimeter, at least [`ContourConfig::min_normals`]),
//!    the grey image is sampled bilinearly in light (grey levels through the display gamma)
//!    over a band of a few pixels. Lens distortion is handled by mapping the sample points
//!    (the ellipse lives in ideal pixels), not by resampling the image.
//! 2. **Sub-pixel edge location**: the centroid of the gradient around its strongest peak
//!    of the expected polarity ([`Polarity`]: the hub is dark inside; the rim is the canopy
//!    against whatever lies behind it, its polarity decided per arc), with a strength test
//!    and a correction of the blurred curved edge's inward bias (σ² / 2R, Mendonça et al.,
//!    "Bias in the localization of curved edges").
//! 3. **Robust refit** ([`refine`]): Tukey-weighted refits of the ellipse on the first-order
//!    (Sampson) distance, then the band narrowed around the fit and the search repeated;
//!    points of the probe, the hose, glare and the frame's edge are left out, and a rim
//!    partly outside the frame is fitted from its visible arc.
//!
//! ```
//! use drogue_contour::{ContourConfig, Polarity, refine_contour};
//! use drogue_geometry::{Camera, Ellipse, nalgebra::Point2};
//! // A dark disc of radius 40.3 px centred at (100.2, 90.7) on a bright ground (its edge
//! // pixels mixed in light, then gamma-encoded).
//! let img = image::GrayImage::from_fn(200, 180, |x, y| {
//!     let r = (x as f64 - 100.2).hypot(y as f64 - 90.7);
//!     let light = 10.0 + 180.0 * (r - 40.3 + 0.5).clamp(0.0, 1.0);
//!     image::Luma([(255.0 * (light / 255.0).powf(1.0 / 2.2)).round() as u8])
//! });
//! let camera = Camera::platform_default();
//! // The network's ellipse, 2 px off in centre and under a pixel in size.
//! let start = Ellipse::new(Point2::new(101.5, 89.2), 41.0, 40.6, 0.0).unwrap();
//! let c = refine_contour(&img, &camera, &start, Polarity::DarkInside, &ContourConfig::default()).unwrap();
//! assert!((c.ellipse.centre() - Point2::new(100.2, 90.7)).norm() < 0.05, "{:?}", c.ellipse);
//! assert!((c.ellipse.semi_major() - 40.3).abs() < 0.1);
//! assert!(c.arc_deg > 350.0 && c.inlier_share > 0.9);
//! ```

pub mod profile;
pub mod refine;

use serde::{Deserialize, Serialize};

pub use profile::{Edge, LinearLight, Pick, Polarity};
pub use refine::{RefinedContour, refine_contour};

/// Why a contour could not be refined (the caller keeps the network's, with a note).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContourError {
    /// A setting out of its range: the field and what it must be.
    #[error("contour setting {field}: must be {expected}")]
    Setting {
        /// The field of [`ContourConfig`].
        field: &'static str,
        /// What it must be.
        expected: &'static str,
    },
    /// The starting ellipse is too small, not finite, or outside the image.
    #[error("no contour to refine: {0}")]
    Start(String),
    /// Too few edge points were found or kept.
    #[error(
        "too few edge points: {found} of {normals} normals found an edge, {inliers} kept (need {needed})"
    )]
    TooFewPoints {
        /// Normals searched.
        normals: usize,
        /// Normals that found an edge.
        found: usize,
        /// Points kept by the robust fit.
        inliers: usize,
        /// The least number to keep.
        needed: usize,
    },
    /// The kept points span too short an arc for the ellipse to be trusted.
    #[error("the edge found covers {arc_deg:.0}° of the contour (need {min_deg:.0}°)")]
    ArcTooShort {
        /// The arc covered, degrees.
        arc_deg: f64,
        /// The least arc, degrees.
        min_deg: f64,
    },
    /// The refined ellipse moved too far from the start: another edge was followed.
    #[error(
        "the refined ellipse moved {moved_px:.1} px from the network's (at most {max_px:.1} px)"
    )]
    MovedTooFar {
        /// How far its centre or a semi-axis moved, pixels.
        moved_px: f64,
        /// The most allowed, pixels.
        max_px: f64,
    },
    /// A semi-axis of the refined ellipse differs from the start's by more than allowed.
    #[error(
        "the refined ellipse's size differs by {changed_px:.2} px from the network's (at most {max_px:.2} px): another edge"
    )]
    SizeChanged {
        /// The larger semi-axis change, pixels.
        changed_px: f64,
        /// The most allowed, pixels.
        max_px: f64,
    },
    /// The kept points scatter too much about the fit.
    #[error("the edge is noisy: {rms_px:.2} px RMS about the fit (at most {max_px:.2} px)")]
    Noisy {
        /// Their RMS distance to the fit, pixels.
        rms_px: f64,
        /// The most allowed, pixels.
        max_px: f64,
    },
    /// The ellipse fit of the edge points failed.
    #[error("the edge points fit no ellipse: {0}")]
    Fit(String),
}

/// Settings of the contour refinement; the defaults were measured on the project's
/// renderer (docs/CONTOURS.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContourConfig {
    /// Spacing of the normals along the contour, pixels of perimeter. Default 2.5.
    pub spacing_px: f64,
    /// The fewest normals of a contour. Default 64.
    pub min_normals: usize,
    /// The most normals of a contour (a contour filling a 4K frame needs no more).
    /// Default 720.
    pub max_normals: usize,
    /// Half-width of the first search band, as a share of the contour's semi-major axis
    /// (how far off the network's ellipse can be), clamped to
    /// [`band_min_px`, `band_max_px`]. Default 0.06.
    pub band_share: f64,
    /// The narrowest first band, pixels. Default 3.
    pub band_min_px: f64,
    /// The widest first band, pixels. Default 24.
    pub band_max_px: f64,
    /// Step of the samples along a normal, pixels. Default 0.5.
    pub step_px: f64,
    /// The display gamma that encoded the grey levels; edges are located in light, where
    /// a blurred edge's gradient is symmetric. Default 2.2.
    pub gamma: f64,
    /// The least gradient of an edge, grey levels (in light, 0–255) per pixel. Default 3.
    pub min_gradient: f64,
    /// Rounds of edge search and refit; the band is narrowed around the fit after each.
    /// Default 3.
    pub rounds: usize,
    /// The narrowed band: this many robust standard deviations of the residuals, at least
    /// `narrow_min_px`. Default 4.
    pub narrow_sigmas: f64,
    /// The narrowest narrowed band, pixels. Default 1.5.
    pub narrow_min_px: f64,
    /// Tukey's biweight constant, in robust standard deviations. Default 4.685.
    pub tukey: f64,
    /// A point is kept when its distance to the fit is within this many robust standard
    /// deviations, at least `inlier_min_px`. Default 3.
    pub inlier_sigmas: f64,
    /// The least inlier distance, pixels. Default 0.25.
    pub inlier_min_px: f64,
    /// The fewest kept points. Default 20.
    pub min_inliers: usize,
    /// The least visible arc the kept points must cover, degrees. Default 90.
    pub min_arc_deg: f64,
    /// How far the refined centre or a semi-axis may move from the start, as a share of the
    /// start's semi-major axis (plus 2 px). Default 0.2.
    pub max_move_share: f64,
    /// How much each semi-axis may change from the start's, pixels (or
    /// `max_axis_change_share` of it, whichever is larger): the network's semi-axes are
    /// seldom more than a pixel off, its centre more often, and an edge that changes the
    /// size more is another edge (a painted band inside the rim, the hub's face). Default 2.
    pub max_axis_change_px: f64,
    /// See `max_axis_change_px`; a share of the start's semi-axis. Default 0.04.
    pub max_axis_change_share: f64,
    /// The smallest semi-minor axis refined, pixels: smaller contours' edges are too few
    /// pixels from their neighbours' (the hub's face, the band) to tell apart, and the
    /// network's are kept. Default 12.
    pub min_semi_minor_px: f64,
    /// The largest RMS distance of the kept points to the fit, pixels: a noisier edge (heavy
    /// noise, blur, glare) is no better than the network's. Default 0.5.
    pub max_rms_px: f64,
    /// Correct the inward bias of a blurred curved edge (σ² / 2R). Default true.
    pub curvature_correction: bool,
    /// On a contour of either polarity (the rim, a silhouette), the edge is the outermost
    /// gradient peak of at least this share of the strongest on its normal: the rim's
    /// painted band, just inside it, is often the stronger edge. Default 0.3.
    pub silhouette_share: f64,
}

impl Default for ContourConfig {
    fn default() -> Self {
        Self {
            spacing_px: 2.5,
            min_normals: 64,
            max_normals: 720,
            band_share: 0.06,
            band_min_px: 3.0,
            band_max_px: 24.0,
            step_px: 0.5,
            gamma: 2.2,
            min_gradient: 3.0,
            rounds: 3,
            narrow_sigmas: 4.0,
            narrow_min_px: 1.5,
            tukey: 4.685,
            inlier_sigmas: 3.0,
            inlier_min_px: 0.25,
            min_inliers: 20,
            min_arc_deg: 90.0,
            max_move_share: 0.2,
            max_axis_change_px: 2.0,
            max_axis_change_share: 0.04,
            min_semi_minor_px: 12.0,
            max_rms_px: 0.5,
            curvature_correction: true,
            silhouette_share: 0.3,
        }
    }
}

impl ContourConfig {
    /// Check every value's range, naming the field of the first one out of it.
    ///
    /// ```
    /// let mut c = drogue_contour::ContourConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.step_px = 0.0;
    /// assert!(c.validate().unwrap_err().to_string().contains("step_px"));
    /// ```
    pub fn validate(&self) -> Result<(), ContourError> {
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ContourError::Setting {
                    field,
                    expected: "a positive number",
                })
            }
        };
        positive("spacing_px", self.spacing_px)?;
        positive("band_share", self.band_share)?;
        positive("band_min_px", self.band_min_px)?;
        positive("band_max_px", self.band_max_px)?;
        positive("step_px", self.step_px)?;
        positive("gamma", self.gamma)?;
        positive("narrow_sigmas", self.narrow_sigmas)?;
        positive("narrow_min_px", self.narrow_min_px)?;
        positive("tukey", self.tukey)?;
        positive("inlier_sigmas", self.inlier_sigmas)?;
        positive("inlier_min_px", self.inlier_min_px)?;
        positive("max_move_share", self.max_move_share)?;
        positive("max_axis_change_px", self.max_axis_change_px)?;
        positive("max_axis_change_share", self.max_axis_change_share)?;
        positive("min_semi_minor_px", self.min_semi_minor_px)?;
        positive("max_rms_px", self.max_rms_px)?;
        let bad = |field, expected| Err(ContourError::Setting { field, expected });
        if !(self.silhouette_share.is_finite() && (0.0..=1.0).contains(&self.silhouette_share)) {
            return bad("silhouette_share", "0 to 1");
        }
        if !(self.min_gradient.is_finite() && self.min_gradient >= 0.0) {
            return bad("min_gradient", "a number ≥ 0");
        }
        if self.band_min_px > self.band_max_px {
            return bad("band_min_px", "at most band_max_px");
        }
        if self.step_px > 0.5 * self.band_min_px.min(self.narrow_min_px) {
            return bad(
                "step_px",
                "at most half the narrowest band (band_min_px, narrow_min_px)",
            );
        }
        if !(8..=100_000).contains(&self.min_normals) || self.max_normals < self.min_normals {
            return bad(
                "min_normals",
                "8 to 100000, and max_normals at least min_normals",
            );
        }
        if self.max_normals > 100_000 {
            return bad("max_normals", "at most 100000");
        }
        if !(1..=10).contains(&self.rounds) {
            return bad("rounds", "1 to 10");
        }
        if self.min_inliers < 6 {
            return bad("min_inliers", "at least 6");
        }
        if !(self.min_arc_deg.is_finite() && (0.0..=360.0).contains(&self.min_arc_deg)) {
            return bad("min_arc_deg", "0 to 360 degrees");
        }
        Ok(())
    }
}
