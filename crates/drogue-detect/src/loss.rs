//! The detector's training losses: CenterNet's focal loss on the heat map, smooth L1 on
//! the box regression, and the targets of one input.

use drogue_geometry::BoundingBox;

use crate::config::{CELL, CELL_ORIGIN};

/// The logit of a probability (±∞ at and beyond 0 and 1).
pub(crate) fn logit(p: f32) -> f32 {
    if p <= 0.0 {
        f32::NEG_INFINITY
    } else if p >= 1.0 {
        f32::INFINITY
    } else {
        (p / (1.0 - p)).ln()
    }
}

pub(crate) fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// `ln(1 + e^x)` without overflow.
pub(crate) fn softplus(x: f32) -> f32 {
    if x > 15.0 { x } else { x.exp().ln_1p() }
}

/// CenterNet's penalty-reduced focal loss (α = 2, β = 4) of one cell with logit `z` and
/// target `y` (1 at the drogue's cell, a Gaussian bump around it), and its derivative by `z`.
pub(crate) fn focal(z: f32, y: f32) -> (f32, f32) {
    let p = sigmoid(z);
    if y >= 1.0 {
        let log_p = -softplus(-z);
        let q = 1.0 - p;
        (-q * q * log_p, q * q * (2.0 * p * log_p - q))
    } else {
        let log_q = -softplus(z);
        let w = (1.0 - y).powi(4);
        (
            -w * p * p * log_q,
            w * p * p * (p - 2.0 * (1.0 - p) * log_q),
        )
    }
}

/// Smooth L1 (quadratic below 0.1) and its derivative.
pub(crate) fn smooth_l1(e: f32) -> (f32, f32) {
    const BETA: f32 = 0.1;
    if e.abs() < BETA {
        (0.5 * e * e / BETA, e / BETA)
    } else {
        (e.abs() - 0.5 * BETA, e.signum())
    }
}

/// The regression target at the drogue's cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Peak {
    pub(crate) cell: usize,
    /// Offset x, offset y (cells), log width, log height (log of cells).
    pub(crate) regression: [f32; 4],
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeatTarget {
    pub(crate) values: Vec<f32>,
    pub(crate) peak: Option<Peak>,
}

/// The heat map and regression targets of one input with `gh × gw` cells.
pub(crate) fn heat_target(target: Option<&BoundingBox>, gh: usize, gw: usize) -> HeatTarget {
    let mut values = vec![0.0f32; gh * gw];
    let Some(b) = target else {
        return HeatTarget { values, peak: None };
    };
    let c = b.centre();
    let (u, v) = ((c.x - CELL_ORIGIN) / CELL, (c.y - CELL_ORIGIN) / CELL);
    let col = u.round().clamp(0.0, (gw - 1) as f64) as usize;
    let row = v.round().clamp(0.0, (gh - 1) as f64) as usize;
    let sigma = (b.width.max(b.height) / CELL / 6.0).clamp(0.5, 2.0);
    for r in 0..gh {
        for q in 0..gw {
            let d2 = (q as f64 - u).powi(2) + (r as f64 - v).powi(2);
            values[r * gw + q] = (-d2 / (2.0 * sigma * sigma)).exp() as f32;
        }
    }
    let cell = row * gw + col;
    values[cell] = 1.0;
    // Other cells never reach 1 (they are negatives, down-weighted near the peak).
    for (i, v) in values.iter_mut().enumerate() {
        if i != cell {
            *v = v.min(0.999);
        }
    }
    HeatTarget {
        values,
        peak: Some(Peak {
            cell,
            regression: [
                (u - col as f64) as f32,
                (v - row as f64) as f32,
                (b.width / CELL).ln() as f32,
                (b.height / CELL).ln() as f32,
            ],
        }),
    }
}
