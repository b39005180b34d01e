//! Evaluation (equations 16–17, DESIGN §4): per-landmark errors in Table II's layout, the
//! mean e, the scheme-free point-to-ellipse error, and a breakdown by scene condition.

use serde::{Deserialize, Serialize};

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{BoundingBox, INNER_LANDMARKS};

use crate::data::LabelledDrogue;
use crate::net::Network;
use crate::train::predict_all;
use drogue_nn::Result;

/// Errors of one group of images (fractions of the box width).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GroupErrors {
    /// Images in the group.
    pub images: usize,
    /// e of equation 16 over the landmarks the network predicts.
    pub landmark_error: f64,
    /// The scheme-free error: mean distance of predicted points to the true ellipse.
    pub ellipse_error: f64,
}

/// A network's evaluation on a set of images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Architecture name.
    pub arch: String,
    /// Images evaluated.
    pub images: usize,
    /// e of equation 16 (a fraction; × 100 for Table II's %).
    pub landmark_error: f64,
    /// The scheme-free error (a fraction).
    pub ellipse_error: f64,
    /// Mean of δi over the 16 hub landmarks, if predicted.
    pub inner_error: Option<f64>,
    /// Mean of δi over the 32 rim landmarks, if predicted.
    pub outer_error: Option<f64>,
    /// δi of equation 17 per landmark (16 hub, then 32 rim); `None` where not predicted.
    pub per_landmark: Vec<Option<f64>>,
    /// Breakdown by condition: `(condition, group, errors)`.
    pub by_condition: Vec<(String, String, GroupErrors)>,
}

/// The condition groups an image falls in, from its annotation's `conditions`.
fn groups(conditions: &serde_json::Value) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let number = |k: &str| conditions.get(k).and_then(|v| v.as_f64());
    let flag = |k: &str| conditions.get(k).and_then(|v| v.as_bool());
    if let Some(o) = number("occluded") {
        out.push((
            "occlusion",
            if o > 0.0 {
                "occluded".to_string()
            } else {
                "clear".to_string()
            },
        ));
    }
    if let Some(s) = number("self_occluded") {
        out.push((
            "self-occlusion",
            if s > 0.0 {
                "hub partly hidden".to_string()
            } else {
                "none".to_string()
            },
        ));
    }
    if let Some(t) = number("tilt_deg") {
        let band = if t < 15.0 {
            "0–15°"
        } else if t < 30.0 {
            "15–30°"
        } else {
            "30–45°"
        };
        out.push(("tilt", band.to_string()));
    }
    if let Some(d) = number("distance_m") {
        let band = if d < 8.0 {
            "near (< 8 m)"
        } else if d < 16.0 {
            "mid (8–16 m)"
        } else {
            "far (≥ 16 m)"
        };
        out.push(("scale", band.to_string()));
    }
    if let Some(g) = flag("glare") {
        out.push((
            "glare",
            if g {
                "glare".to_string()
            } else {
                "none".to_string()
            },
        ));
    }
    if let Some(l) = flag("low_light") {
        out.push((
            "low light",
            if l {
                "low light".to_string()
            } else {
                "normal".to_string()
            },
        ));
    }
    out
}

/// Evaluate `network` on `drogues` (their annotated boxes, no augmentation).
///
/// ```no_run
/// # let (net, drogues): (drogue_landmarks::Network, Vec<drogue_landmarks::LabelledDrogue>) = todo!();
/// let e = drogue_landmarks::evaluate(&net, &drogues).unwrap();
/// println!("e = {:.2} %", 100.0 * e.landmark_error);
/// ```
pub fn evaluate(network: &Network, drogues: &[LabelledDrogue]) -> Result<Evaluation> {
    let arch = network.config().arch;
    let predictions = predict_all(network, drogues)?;
    evaluate_predictions(
        arch.name(),
        [arch.predicts_inner(), arch.predicts_outer()],
        &predictions,
        drogues,
    )
}

/// Evaluate any detector's predictions (48 points in pixels and the box they are
/// normalised by, one per drogue, as [`predict_all`] gives them) against `drogues`' labels.
/// `predicts` says whether the hub's and the rim's landmarks are predicted.
///
/// ```
/// # use drogue_landmarks::evaluate_predictions;
/// let e = evaluate_predictions("none", [true, true], &[], &[]).unwrap_err();
/// assert!(e.to_string().contains("0 predictions"));
/// ```
pub fn evaluate_predictions(
    name: &str,
    predicts: [bool; 2],
    predictions: &[(Vec<Point2<f64>>, BoundingBox)],
    drogues: &[LabelledDrogue],
) -> Result<Evaluation> {
    if predictions.is_empty() || predictions.len() != drogues.len() {
        return Err(drogue_nn::NnError::Shape(format!(
            "{} predictions for {} drogues",
            predictions.len(),
            drogues.len()
        )));
    }
    let predicted = |i: usize| {
        if i < INNER_LANDMARKS {
            predicts[0]
        } else {
            predicts[1]
        }
    };
    let mut sums = [0.0f64; 48];
    let mut per_image: Vec<(f64, f64)> = Vec::with_capacity(drogues.len());
    for (d, (points, bbox)) in drogues.iter().zip(predictions) {
        let (mut lm, mut el, mut n) = (0.0, 0.0, 0usize);
        for (i, (p, l)) in points.iter().zip(&d.landmarks).enumerate() {
            if !predicted(i) {
                continue;
            }
            let delta = (p - l).norm() / bbox.width;
            sums[i] += delta;
            lm += delta;
            let ellipse = if i < INNER_LANDMARKS {
                &d.inner
            } else {
                &d.outer
            };
            el += ellipse.distance_to(*p) / bbox.width;
            n += 1;
        }
        per_image.push((lm / n.max(1) as f64, el / n.max(1) as f64));
    }
    let count = drogues.len().max(1) as f64;
    let per_landmark: Vec<Option<f64>> = (0..48)
        .map(|i| predicted(i).then(|| sums[i] / count))
        .collect();
    let mean = |range: std::ops::Range<usize>| {
        let v: Vec<f64> = per_landmark[range].iter().flatten().copied().collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let all: Vec<f64> = per_landmark.iter().flatten().copied().collect();
    let landmark_error = all.iter().sum::<f64>() / all.len().max(1) as f64;
    let ellipse_error = per_image.iter().map(|e| e.1).sum::<f64>() / count;
    let mut table: Vec<(String, String, GroupErrors)> = Vec::new();
    for (d, (lm, el)) in drogues.iter().zip(&per_image) {
        for (condition, group) in groups(&d.conditions) {
            let entry = match table
                .iter_mut()
                .find(|(c, g, _)| c == condition && *g == group)
            {
                Some(e) => e,
                None => {
                    table.push((condition.to_string(), group.clone(), GroupErrors::default()));
                    let last = table.len() - 1;
                    &mut table[last]
                }
            };
            entry.2.images += 1;
            entry.2.landmark_error += lm;
            entry.2.ellipse_error += el;
        }
    }
    for (_, _, g) in &mut table {
        g.landmark_error /= g.images.max(1) as f64;
        g.ellipse_error /= g.images.max(1) as f64;
    }
    table.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
    Ok(Evaluation {
        arch: name.to_string(),
        images: drogues.len(),
        landmark_error,
        ellipse_error,
        inner_error: mean(0..INNER_LANDMARKS),
        outer_error: mean(INNER_LANDMARKS..48),
        per_landmark,
        by_condition: table,
    })
}
