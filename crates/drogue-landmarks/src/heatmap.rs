//! The fully convolutional head of the cascaded FCN: two 1 × 1 convolutions over the last
//! feature map (the cascaded CNN's `fc1` and `fc2` as convolutions), one map of scores per
//! landmark, and a spatial soft-argmax that reads each map's expected position.
//!
//! The soft-argmax (Nibali et al., "Numerical coordinate regression with convolutional
//! neural networks", 2018) keeps the head differentiable and trained on equation 1's
//! coordinate loss like every other head. The cells of a `side × side` map stand for
//! points of the input (normalised as the landmarks are) evenly spaced from `-MARGIN` to
//! `1 + MARGIN` in x and y: the grid spans the whole input and a little more (the trunk's
//! valid convolutions leave the cells' receptive-field centres in its middle, where a
//! landmark on the box's edge could not be reached).
//!
//! Trained on the coordinates alone, such a head learns slowly from scratch (validation e
//! 14 % after 500 steps where the cascaded CNN's first level had 3.2 %): nothing tells the
//! score maps where to peak until their expectations move. As Nibali et al. do, the maps
//! are regularised towards a target distribution: the loss adds `REGULARISER · KL(q ‖ p)`
//! per landmark, `p` the softmax, its gradient simply `p − q`. Their `q` is a Gaussian
//! about the true position; on maps of a few cells a Gaussian's mean is pulled inwards at
//! the grid's edges, against the coordinate loss, so `q` here is the bilinear split of the
//! true position over its four nearest cells (as Li et al.'s distribution focal loss splits
//! a target between two bins): its expected position is the true one, and both losses have
//! the same optimum.

use crate::layers::{Dense, dense_backward, dense_forward};
use drogue_nn::ops;

/// Weight of the score maps' regulariser against equation 1's coordinate loss (Nibali et
/// al.'s λ = 1).
pub(crate) const REGULARISER: f64 = 1.0;
/// How far past the input's edges the grid's outer cells sit, a fraction of its side:
/// a soft-argmax cannot leave its cells' hull, and the rim's landmarks lie on the box's
/// edges (a tenth of their coordinates within 0.026 of them).
pub(crate) const MARGIN: f32 = 0.1;

/// The size of the map a heatmap head reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct MapShape {
    /// Channels of the map (the first 1 × 1 convolution's inputs).
    pub(crate) channels: usize,
    /// Side of the square map, cells.
    pub(crate) side: usize,
}

impl MapShape {
    pub(crate) fn area(&self) -> usize {
        self.side * self.side
    }

    /// The normalised input position cell `a` stands for: the cells' centres run evenly
    /// from `-MARGIN` to `1 + MARGIN` (a single cell stands for the centre).
    pub(crate) fn cell(&self, a: usize) -> (f32, f32) {
        let at = |j: usize| {
            if self.side == 1 {
                0.5
            } else {
                -MARGIN + (1.0 + 2.0 * MARGIN) * j as f32 / (self.side - 1) as f32
            }
        };
        (at(a % self.side), at(a / self.side))
    }
}

/// A heatmap head's values of one pass, kept for its backward pass.
#[derive(Debug, Default)]
pub(crate) struct HeatmapCache {
    /// The map as rows, one per cell: `[N·A][C]`.
    rows: Vec<f32>,
    /// tanh outputs of the first 1 × 1 convolution: `[N·A][H]`.
    hidden: Vec<f32>,
    /// Scores: `[N·A][L]`.
    scores: Vec<f32>,
    /// Each landmark's softmax over the cells: `[N·A][L]`.
    probabilities: Vec<f32>,
    /// `ln Σ exp(score)` of each sample's landmark, in f64 for the regulariser's loss:
    /// `[N][L]`.
    log_normaliser: Vec<f64>,
    /// Gradients of the backward pass.
    d_scores: Vec<f32>,
    d_hidden: Vec<f32>,
    d_rows: Vec<f32>,
}

/// The head on `n` maps (`input`: per sample `C × A` values, channel-major, as the trunk
/// writes them) into `out`: per sample `2L` values, `(x, y)` of each landmark.
pub(crate) fn forward(
    (pointwise1, pointwise2): (&Dense, &Dense),
    map: MapShape,
    input: &[f32],
    n: usize,
    cache: &mut HeatmapCache,
    out: &mut Vec<f32>,
) {
    let (c, a, l) = (map.channels, map.area(), pointwise2.outputs);
    cache.rows.resize(n * a * c, 0.0);
    for s in 0..n {
        let sample = &input[s * c * a..(s + 1) * c * a];
        let rows = &mut cache.rows[s * a * c..(s + 1) * a * c];
        for ch in 0..c {
            for cell in 0..a {
                rows[cell * c + ch] = sample[ch * a + cell];
            }
        }
    }
    dense_forward(pointwise1, &cache.rows, n * a, &mut cache.hidden);
    ops::tanh_in_place(&mut cache.hidden);
    dense_forward(pointwise2, &cache.hidden, n * a, &mut cache.scores);
    cache.probabilities.resize(n * a * l, 0.0);
    cache.log_normaliser.resize(n * l, 0.0);
    out.clear();
    out.resize(n * 2 * l, 0.0);
    for s in 0..n {
        let z = &cache.scores[s * a * l..(s + 1) * a * l];
        let p = &mut cache.probabilities[s * a * l..(s + 1) * a * l];
        for k in 0..l {
            let max = (0..a)
                .map(|i| z[i * l + k])
                .fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            let mut sum64 = 0.0f64;
            for i in 0..a {
                let e = (z[i * l + k] - max).exp();
                p[i * l + k] = e;
                sum += e;
                sum64 += f64::from(z[i * l + k] - max).exp();
            }
            cache.log_normaliser[s * l + k] = f64::from(max) + sum64.ln();
            let (mut x, mut y) = (0.0, 0.0);
            for i in 0..a {
                let w = p[i * l + k] / sum;
                p[i * l + k] = w;
                let (gx, gy) = map.cell(i);
                x += w * gx;
                y += w * gy;
            }
            out[s * 2 * l + 2 * k] = x;
            out[s * 2 * l + 2 * k + 1] = y;
        }
    }
}

/// The target distribution of a landmark at `(x, y)` (normalised) over the cells, into
/// `q`: bilinear weights on the four cells around it, so that its expected position is
/// the landmark itself (a target outside the grid is moved onto its edge).
fn target_map(map: MapShape, (x, y): (f32, f32), q: &mut [f32]) {
    q.fill(0.0);
    let side = map.side;
    if side == 1 {
        q[0] = 1.0;
        return;
    }
    // Position in cell units along one axis: the lower cell and the upper one's weight.
    let split = |v: f32| {
        let u =
            ((v + MARGIN) / (1.0 + 2.0 * MARGIN) * (side - 1) as f32).clamp(0.0, (side - 1) as f32);
        let low = (u.floor() as usize).min(side - 2);
        (low, u - low as f32)
    };
    let ((cx, wx), (cy, wy)) = (split(x), split(y));
    for (dy, fy) in [(0, 1.0 - wy), (1, wy)] {
        for (dx, fx) in [(0, 1.0 - wx), (1, wx)] {
            q[(cy + dy) * side + cx + dx] += fy * fx;
        }
    }
}

/// The backward pass of [`forward`]'s last call on `cache`: accumulates the two layers'
/// gradients and writes the gradient of the input map (same layout as `input`) to
/// `d_input`. `output` is that call's `out`, `d_output` the coordinate loss's gradient of
/// it; `targets` (per sample `2L` values) place the regulariser's targets, and `scale`
/// (1 / the batch) weighs it as the coordinate loss is weighed. Returns the regulariser's
/// loss (`REGULARISER · Σ KL / batch`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    (pointwise1, pointwise2): (&Dense, &Dense),
    (grad1, grad2): (&mut Dense, &mut Dense),
    map: MapShape,
    n: usize,
    (output, d_output): (&[f32], &[f32]),
    (targets, scale): (&[f32], f32),
    cache: &mut HeatmapCache,
    d_input: &mut Vec<f32>,
) -> f64 {
    let (c, a, l) = (map.channels, map.area(), pointwise2.outputs);
    let mut loss = 0.0f64;
    let mut q = vec![0.0; a];
    // d score_i = p_i · ((gx_i − x)·dx + (gy_i − y)·dy) + λ·scale·(p_i − q_i).
    cache.d_scores.resize(n * a * l, 0.0);
    let weight = (REGULARISER * f64::from(scale)) as f32;
    for s in 0..n {
        for k in 0..l {
            let at = s * 2 * l + 2 * k;
            let (x, y) = (output[at], output[at + 1]);
            let (dx, dy) = (d_output[at], d_output[at + 1]);
            target_map(map, (targets[at], targets[at + 1]), &mut q);
            let log_normaliser = cache.log_normaliser[s * l + k];
            for (i, qi) in q.iter().enumerate() {
                let at = (s * a + i) * l + k;
                let (gx, gy) = map.cell(i);
                let p = cache.probabilities[at];
                if *qi > 0.0 {
                    let log_p = f64::from(cache.scores[at]) - log_normaliser;
                    loss += f64::from(*qi) * (f64::from(*qi).ln() - log_p);
                }
                cache.d_scores[at] = p * ((gx - x) * dx + (gy - y) * dy) + weight * (p - qi);
            }
        }
    }
    dense_backward(
        pointwise2,
        grad2,
        &cache.hidden,
        &cache.d_scores,
        n * a,
        Some(&mut cache.d_hidden),
    );
    ops::through_tanh(&mut cache.d_hidden, &cache.hidden);
    dense_backward(
        pointwise1,
        grad1,
        &cache.rows,
        &cache.d_hidden,
        n * a,
        Some(&mut cache.d_rows),
    );
    d_input.resize(n * c * a, 0.0);
    for s in 0..n {
        let rows = &cache.d_rows[s * a * c..(s + 1) * a * c];
        let sample = &mut d_input[s * c * a..(s + 1) * c * a];
        for ch in 0..c {
            for cell in 0..a {
                sample[ch * a + cell] = rows[cell * c + ch];
            }
        }
    }
    REGULARISER * f64::from(scale) * loss
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn layer(rng: &mut rand_chacha::ChaCha8Rng, inputs: usize, outputs: usize) -> Dense {
        Dense {
            weight: (0..inputs * outputs)
                .map(|_| rng.random_range(-0.8..0.8))
                .collect(),
            bias: (0..outputs).map(|_| rng.random_range(-0.5..0.5)).collect(),
            inputs,
            outputs,
        }
    }

    #[test]
    fn the_regulariser_target_has_the_landmark_as_its_expected_position() {
        let map = MapShape {
            channels: 1,
            side: 6,
        };
        let mut q = vec![0.0; 36];
        for (x, y) in [
            (0.0, 1.0),
            (0.5, 0.5),
            (0.013, 0.77),
            (-0.1, 1.1),
            (0.99, 0.2),
        ] {
            target_map(map, (x, y), &mut q);
            let sum: f32 = q.iter().sum();
            let (ex, ey) = (0..36).fold((0.0, 0.0), |(ex, ey), i| {
                let (gx, gy) = map.cell(i);
                (ex + q[i] * gx, ey + q[i] * gy)
            });
            assert!((sum - 1.0).abs() < 1e-6, "{sum}");
            assert!(
                (ex - x).abs() < 1e-5 && (ey - y).abs() < 1e-5,
                "({x}, {y}) → ({ex}, {ey})"
            );
            assert!(q.iter().filter(|v| **v > 0.0).count() <= 4);
        }
        // Outside the grid: onto its edge.
        target_map(map, (-0.5, 0.5), &mut q);
        let ex: f32 = (0..36).map(|i| q[i] * map.cell(i).0).sum();
        assert!((ex + 0.1).abs() < 1e-6, "{ex}");
    }

    #[test]
    fn a_peaked_map_reads_its_peak_and_a_flat_one_the_centre() {
        let map = MapShape {
            channels: 1,
            side: 4,
        };
        // Identity-like layers: score = 40 · tanh(input).
        let p1 = Dense {
            weight: vec![1.0],
            bias: vec![0.0],
            inputs: 1,
            outputs: 1,
        };
        let p2 = Dense {
            weight: vec![40.0],
            bias: vec![0.0],
            inputs: 1,
            outputs: 1,
        };
        let mut input = vec![0.0; 16];
        input[2 * 4 + 1] = 1.0; // row 2, col 1
        let (mut cache, mut out) = (HeatmapCache::default(), Vec::new());
        forward((&p1, &p2), map, &input, 1, &mut cache, &mut out);
        // Cells at −0.1, 0.3, 0.7, 1.1 of the input.
        assert!((out[0] - 0.3).abs() < 1e-6, "{out:?}");
        assert!((out[1] - 0.7).abs() < 1e-6, "{out:?}");
        forward((&p1, &p2), map, &[0.3; 16], 1, &mut cache, &mut out);
        assert!((out[0] - 0.5).abs() < 1e-6 && (out[1] - 0.5).abs() < 1e-6);
    }

    /// The gradients of `½‖out − t‖²` against central finite differences, for the layers'
    /// weights and the input map.
    #[test]
    fn the_gradients_match_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let map = MapShape {
            channels: 3,
            side: 3,
        };
        let (n, hidden, landmarks) = (2, 4, 2);
        let p1 = layer(&mut rng, map.channels, hidden);
        let p2 = layer(&mut rng, hidden, landmarks);
        let input: Vec<f32> = (0..n * map.channels * map.area())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let target: Vec<f32> = (0..n * 2 * landmarks)
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        // Equation 1's coordinate loss and the regulariser, as `backward` weighs them.
        let loss = |p1: &Dense, p2: &Dense, input: &[f32]| {
            let (mut cache, mut out) = (HeatmapCache::default(), Vec::new());
            forward((p1, p2), map, input, n, &mut cache, &mut out);
            let mut kl = 0.0;
            let mut q = vec![0.0; map.area()];
            for s in 0..n {
                for k in 0..landmarks {
                    let at = s * 2 * landmarks + 2 * k;
                    target_map(map, (target[at], target[at + 1]), &mut q);
                    for (i, qi) in q.iter().enumerate().filter(|(_, qi)| **qi > 0.0) {
                        let p = cache.probabilities[(s * map.area() + i) * landmarks + k];
                        kl += f64::from(*qi) * (f64::from(*qi).ln() - f64::from(p).ln());
                    }
                }
            }
            out.iter()
                .zip(&target)
                .map(|(o, t)| 0.5 * f64::from(o - t).powi(2))
                .sum::<f64>()
                + REGULARISER * kl
        };
        let (mut cache, mut out) = (HeatmapCache::default(), Vec::new());
        forward((&p1, &p2), map, &input, n, &mut cache, &mut out);
        let d_out: Vec<f32> = out.iter().zip(&target).map(|(o, t)| o - t).collect();
        let zero = |d: &Dense| Dense {
            weight: vec![0.0; d.weight.len()],
            bias: vec![0.0; d.bias.len()],
            ..d.clone()
        };
        let (mut g1, mut g2) = (zero(&p1), zero(&p2));
        let mut d_input = Vec::new();
        let regulariser = backward(
            (&p1, &p2),
            (&mut g1, &mut g2),
            map,
            n,
            (&out, &d_out),
            (&target, 1.0),
            &mut cache,
            &mut d_input,
        );
        let coordinates: f64 = d_out.iter().map(|d| 0.5 * f64::from(*d).powi(2)).sum();
        let total = loss(&p1, &p2, &input);
        assert!(
            regulariser > 0.0 && (coordinates + regulariser - total).abs() < 1e-4 * total,
            "{coordinates} + {regulariser} against {total}"
        );
        let h = 1e-3f32;
        let check = |analytic: f32, plus: f64, minus: f64, what: &str| {
            let numeric = (plus - minus) / (2.0 * f64::from(h));
            assert!(
                (f64::from(analytic) - numeric).abs() < 2e-3 * (1.0 + numeric.abs()),
                "{what}: {analytic} against {numeric}"
            );
        };
        for i in 0..p1.weight.len() {
            let (mut a, mut b) = (p1.clone(), p1.clone());
            a.weight[i] += h;
            b.weight[i] -= h;
            check(
                g1.weight[i],
                loss(&a, &p2, &input),
                loss(&b, &p2, &input),
                "pointwise1",
            );
        }
        for i in 0..p2.weight.len() {
            let (mut a, mut b) = (p2.clone(), p2.clone());
            a.weight[i] += h;
            b.weight[i] -= h;
            check(
                g2.weight[i],
                loss(&p1, &a, &input),
                loss(&p1, &b, &input),
                "pointwise2",
            );
        }
        for i in 0..p2.bias.len() {
            let (mut a, mut b) = (p2.clone(), p2.clone());
            a.bias[i] += h;
            b.bias[i] -= h;
            check(
                g2.bias[i],
                loss(&p1, &a, &input),
                loss(&p1, &b, &input),
                "pointwise2 bias",
            );
        }
        for i in 0..input.len() {
            let (mut a, mut b) = (input.clone(), input.clone());
            a[i] += h;
            b[i] -= h;
            check(d_input[i], loss(&p1, &p2, &a), loss(&p1, &p2, &b), "input");
        }
    }
}
