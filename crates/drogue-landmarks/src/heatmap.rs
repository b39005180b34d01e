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

    /// Every cell's position, in cell order.
    fn grid(&self) -> Vec<(f32, f32)> {
        (0..self.area()).map(|a| self.cell(a)).collect()
    }
}

/// Transpose each of `n` row-major `rows × cols` blocks of `src` into `dst` (a sample's
/// channel-major map into rows of one cell, and back).
fn transpose_samples(src: &[f32], n: usize, (rows, cols): (usize, usize), dst: &mut Vec<f32>) {
    dst.resize(n * rows * cols, 0.0);
    for (from, to) in src
        .chunks_exact(rows * cols)
        .zip(dst.chunks_exact_mut(rows * cols))
    {
        for r in 0..rows {
            for c in 0..cols {
                to[c * rows + r] = from[r * cols + c];
            }
        }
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
    let grid = map.grid();
    transpose_samples(&input[..n * c * a], n, (c, a), &mut cache.rows);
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
            // Summed in f64: the regulariser's loss takes its logarithm.
            let mut sum = 0.0f64;
            for i in 0..a {
                let e = (z[i * l + k] - max).exp();
                p[i * l + k] = e;
                sum += f64::from(e);
            }
            cache.log_normaliser[s * l + k] = f64::from(max) + sum.ln();
            let sum = sum as f32;
            let (mut x, mut y) = (0.0, 0.0);
            for (i, (gx, gy)) in grid.iter().enumerate() {
                let w = p[i * l + k] / sum;
                p[i * l + k] = w;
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
    let grid = map.grid();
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
            for (i, (qi, (gx, gy))) in q.iter().zip(&grid).enumerate() {
                let at = (s * a + i) * l + k;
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
    transpose_samples(&cache.d_rows, n, (a, c), d_input);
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
        // Each entry of `analytic` against a central difference of `shifted(entry, step)`.
        let check = |what: &str, analytic: &[f32], shifted: &dyn Fn(usize, f32) -> f64| {
            let h = 1e-3f32;
            for (i, a) in analytic.iter().enumerate() {
                let numeric = (shifted(i, h) - shifted(i, -h)) / (2.0 * f64::from(h));
                assert!(
                    (f64::from(*a) - numeric).abs() < 2e-3 * (1.0 + numeric.abs()),
                    "{what}[{i}]: {a} against {numeric}"
                );
            }
        };
        check("pointwise1", &g1.weight, &|i, d| {
            let mut a = p1.clone();
            a.weight[i] += d;
            loss(&a, &p2, &input)
        });
        check("pointwise1 bias", &g1.bias, &|i, d| {
            let mut a = p1.clone();
            a.bias[i] += d;
            loss(&a, &p2, &input)
        });
        check("pointwise2", &g2.weight, &|i, d| {
            let mut a = p2.clone();
            a.weight[i] += d;
            loss(&p1, &a, &input)
        });
        check("pointwise2 bias", &g2.bias, &|i, d| {
            let mut a = p2.clone();
            a.bias[i] += d;
            loss(&p1, &a, &input)
        });
        check("input", &d_input, &|i, d| {
            let mut a = input.clone();
            a[i] += d;
            loss(&p1, &p2, &a)
        });
    }
}
