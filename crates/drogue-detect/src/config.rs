//! The detector's configuration and the sizes of its layers for one input.

use serde::{Deserialize, Serialize};

use drogue_nn::{NnError, Result};

/// The configuration file of a detector folder.
pub const DETECTOR_FILE: &str = "detector.json";

/// Outputs per cell: logit, offset x, offset y, log width, log height.
pub(crate) const HEAD_OUTPUTS: usize = 5;

/// The detector's sizes (saved as `detector.json` beside the weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// Area-averaging factor from the frame to the network's input (an integer: each input
    /// pixel is the mean of `downscale × downscale` frame pixels; leftover rows and columns
    /// at the right and bottom are dropped).
    pub downscale: u32,
    /// Channels of the four 3 × 3 convolutions.
    pub channels: [usize; 4],
    /// Cells whose drogue probability is below this are "no drogue" (set after training,
    /// from the validation frames).
    pub score_threshold: f32,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Downscaled pixels added on each side of the frame before the network, repeating its
    /// edge pixels: without them the first cell's centre lies `CELL_ORIGIN` pixels inside
    /// the frame, and drogues nearer its edge are found badly (measured:
    /// docs/DETECTION.md). Training draws its windows from frames padded the same way.
    /// Missing in a file: 0 (detectors trained before it existed).
    #[serde(default)]
    pub pad: u32,
}

impl Default for DetectorConfig {
    /// Factor 4, channels 12 / 24 / 32 / 32 (about 27 M multiply–adds for a 1280 × 960
    /// frame), threshold 0.5.
    fn default() -> Self {
        Self {
            downscale: 4,
            channels: [12, 24, 32, 32],
            score_threshold: 0.5,
            seed: 1,
            pad: 0,
        }
    }
}

impl DetectorConfig {
    /// Check the values.
    ///
    /// ```
    /// let mut c = drogue_detect::DetectorConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.downscale = 0;
    /// assert!(c.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        if !(1..=16).contains(&self.downscale) {
            return Err(NnError::Config(format!(
                "detector downscale {} must be within 1–16",
                self.downscale
            )));
        }
        if let Some(c) = self.channels.iter().find(|c| !(1..=512).contains(*c)) {
            return Err(NnError::Config(format!(
                "detector channels: {c} must be within 1–512"
            )));
        }
        if self.pad > 256 {
            return Err(NnError::Config(format!(
                "detector pad {} must be at most 256",
                self.pad
            )));
        }
        if !(self.score_threshold.is_finite() && (0.0..1.0).contains(&self.score_threshold)) {
            return Err(NnError::Config(format!(
                "detector score_threshold {} must be within [0, 1)",
                self.score_threshold
            )));
        }
        Ok(())
    }

    /// Multiply–adds of one forward pass over a `width × height` frame.
    ///
    /// ```
    /// let macs = drogue_detect::DetectorConfig::default().forward_macs(1280, 960).unwrap();
    /// assert!(macs > 20_000_000 && macs < 35_000_000);
    /// ```
    pub fn forward_macs(&self, width: u32, height: u32) -> Result<u64> {
        let shape = Shape::of(self, width, height)?;
        let mut macs = 0u64;
        let mut inputs = 4;
        for (i, &c) in self.channels.iter().enumerate() {
            let (h, w) = shape.conv_out[i];
            macs += (h * w * c * inputs * 9) as u64;
            inputs = c;
        }
        macs += (shape.grid.0 * shape.grid.1 * inputs * HEAD_OUTPUTS) as u64;
        Ok(macs)
    }
}

/// Sizes of every layer for one input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Shape {
    /// Space-to-depth input (rows, columns).
    pub(crate) input: (usize, usize),
    /// Input of each 3 × 3 convolution.
    pub(crate) conv_in: [(usize, usize); 4],
    /// Output of each 3 × 3 convolution (before pooling).
    pub(crate) conv_out: [(usize, usize); 4],
    /// Output cells (rows, columns).
    pub(crate) grid: (usize, usize),
}

impl Shape {
    /// For a frame of `width × height` pixels.
    pub(crate) fn of(config: &DetectorConfig, width: u32, height: u32) -> Result<Self> {
        let f = config.downscale.max(1);
        let pad = 2 * config.pad as usize;
        let (dw, dh) = ((width / f) as usize + pad, (height / f) as usize + pad);
        Self::of_input(dh / 2, dw / 2).ok_or_else(|| {
            NnError::Shape(format!(
                "a {width}×{height} frame is too small for the detector (at least {}×{} pixels)",
                MIN_INPUT * 2 * f as usize,
                MIN_INPUT * 2 * f as usize
            ))
        })
    }

    /// For a space-to-depth input of `h × w`.
    pub(crate) fn of_input(h: usize, w: usize) -> Option<Self> {
        if h < MIN_INPUT || w < MIN_INPUT {
            return None;
        }
        let mut conv_in = [(0, 0); 4];
        let mut conv_out = [(0, 0); 4];
        let (mut ch, mut cw) = (h, w);
        for i in 0..4 {
            conv_in[i] = (ch, cw);
            conv_out[i] = (ch - 2, cw - 2);
            (ch, cw) = if i < 3 {
                ((ch - 2) / 2, (cw - 2) / 2)
            } else {
                (ch - 2, cw - 2)
            };
            if ch == 0 || cw == 0 {
                return None;
            }
        }
        Some(Self {
            input: (h, w),
            conv_in,
            conv_out,
            grid: (ch, cw),
        })
    }
}

/// The smallest space-to-depth input side with at least one output cell.
pub(crate) const MIN_INPUT: usize = 38;

/// Output cell `c` (row or column) covers downscaled pixels centred at
/// `CELL * c + CELL_ORIGIN` (from the layer geometry: each valid 3 × 3 convolution shifts by
/// one, each 2 × 2 pool doubles and shifts by a half, space to depth doubles).
pub const CELL: f64 = 16.0;
/// See [`CELL`].
pub const CELL_ORIGIN: f64 = 37.5;
