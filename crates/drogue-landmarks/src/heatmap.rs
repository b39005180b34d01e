//! The fully convolutional head of the cascaded FCN: two 1 × 1 convolutions over the last
//! feature map (the cascaded CNN's `fc1` and `fc2` as convolutions), one map of scores per
//! landmark, and a spatial soft-argmax that reads each map's expected position.
//!
//! The soft-argmax (Nibali et al., "Numerical coordinate regression with convolutional
//! neural networks", 2018) keeps the head differentiable and trained on equation 1's
//! coordinate loss like every other head. Cell `(row, col)` of a `side × side` map stands
//! for the point `((col + ½) / side, (row + ½) / side)` of the input, normalised as the
//! landmarks are: the grid spans the whole input (the trunk's valid convolutions leave the
//! cells' receptive-field centres in its middle half, where a landmark near the box's edge
//! could not be reached).

use crate::layers::{Dense, dense_backward, dense_forward};
use drogue_nn::ops;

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

    /// The normalised input position cell `a` stands for.
    pub(crate) fn cell(&self, a: usize) -> (f32, f32) {
        let s = self.side as f32;
        (
            (((a % self.side) as f32) + 0.5) / s,
            ((a / self.side) as f32 + 0.5) / s,
        )
    }
}

/// A heatmap head's values of one pass, kept for its backward pass.
#[derive(Debug, Default)]
pub(crate) struct HeatmapCache {
    /// The map as rows, one per cell: `[N·A][C]`.
    rows: Vec<f32>,
    /// tanh outputs of the first 1 × 1 convolution: `[N·A][H]`.
    hidden: Vec<f32>,
    /// Scores, then (in place) each landmark's softmax over the cells: `[N·A][L]`.
    probabilities: Vec<f32>,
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
    dense_forward(pointwise2, &cache.hidden, n * a, &mut cache.probabilities);
    out.clear();
    out.resize(n * 2 * l, 0.0);
    for s in 0..n {
        let p = &mut cache.probabilities[s * a * l..(s + 1) * a * l];
        for k in 0..l {
            let max = (0..a)
                .map(|i| p[i * l + k])
                .fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for i in 0..a {
                let e = (p[i * l + k] - max).exp();
                p[i * l + k] = e;
                sum += e;
            }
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

/// The backward pass of [`forward`]'s last call on `cache`: accumulates the two layers'
/// gradients and writes the gradient of the input map (same layout as `input`) to
/// `d_input`. `output` is that call's `out`, `d_output` the loss's gradient of it.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    (pointwise1, pointwise2): (&Dense, &Dense),
    (grad1, grad2): (&mut Dense, &mut Dense),
    map: MapShape,
    n: usize,
    output: &[f32],
    d_output: &[f32],
    cache: &mut HeatmapCache,
    d_input: &mut Vec<f32>,
) {
    let (c, a, l) = (map.channels, map.area(), pointwise2.outputs);
    // d score_i = p_i · ((gx_i − x)·dx + (gy_i − y)·dy).
    cache.d_scores.resize(n * a * l, 0.0);
    for s in 0..n {
        for k in 0..l {
            let (x, y) = (output[s * 2 * l + 2 * k], output[s * 2 * l + 2 * k + 1]);
            let (dx, dy) = (d_output[s * 2 * l + 2 * k], d_output[s * 2 * l + 2 * k + 1]);
            for i in 0..a {
                let at = (s * a + i) * l + k;
                let (gx, gy) = map.cell(i);
                cache.d_scores[at] = cache.probabilities[at] * ((gx - x) * dx + (gy - y) * dy);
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
        assert!((out[0] - 1.5 / 4.0).abs() < 1e-6, "{out:?}");
        assert!((out[1] - 2.5 / 4.0).abs() < 1e-6, "{out:?}");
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
        let loss = |p1: &Dense, p2: &Dense, input: &[f32]| {
            let (mut cache, mut out) = (HeatmapCache::default(), Vec::new());
            forward((p1, p2), map, input, n, &mut cache, &mut out);
            out.iter()
                .zip(&target)
                .map(|(o, t)| 0.5 * f64::from(o - t).powi(2))
                .sum::<f64>()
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
        backward(
            (&p1, &p2),
            (&mut g1, &mut g2),
            map,
            n,
            &out,
            &d_out,
            &mut cache,
            &mut d_input,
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
