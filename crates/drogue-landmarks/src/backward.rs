//! The training path's backward pass: equation 1's loss and its gradients, data-parallel.

use rayon::prelude::*;

use drogue_geometry::INNER_LANDMARKS;
use drogue_nn::{NnError, ParamSet, Result, ops};

use crate::config::{Part, Readout};
use crate::heatmap;

use crate::layers::{dense_backward, scatter_add};
use crate::net::{Network, Workspace};

impl Network {
    /// Loss of equation 1 (the sum of the parts' Euclidean losses, `1/(2N)·Σ‖p − p̂‖²` each;
    /// plus a fully convolutional head's score-map regulariser, [`crate::heatmap`]) over a
    /// batch, and its gradient added into `grads` (scaled for a batch of `total` samples, of
    /// which these `count` are a share).
    fn loss_and_backward(
        &self,
        images: &[f32],
        targets: &[f32],
        count: usize,
        total: usize,
        ws: &mut Workspace,
        grads: &mut Network,
    ) -> f64 {
        grads.fast.reset();
        self.forward_into(images, count, ws);
        let s = &self.shape;
        let per_branch = s.per_branch;
        let width = per_branch * self.branches.len();
        ws.d_features.clear();
        ws.d_features.resize(count * width, 0.0);
        let mut loss = 0.0f64;
        let scale = 1.0 / total as f32;
        for (hi, h) in self.layout.heads.iter().enumerate() {
            let cache = &mut ws.heads[hi];
            let offset = match h.part {
                Part::Outer => 2 * INNER_LANDMARKS,
                _ => 0,
            };
            // d output = (p̂ − p) / N.
            let d_out = &mut ws.scratch;
            d_out.resize(count * h.outputs, 0.0);
            for n in 0..count {
                for j in 0..h.outputs {
                    let diff = cache.output[n * h.outputs + j] - targets[n * 96 + offset + j];
                    loss += 0.5 * f64::from(diff) * f64::from(diff) / total as f64;
                    d_out[n * h.outputs + j] = diff * scale;
                }
            }
            let [fc1, fc2] = &self.heads[hi];
            let [g1, g2] = &mut grads.heads[hi];
            match h.readout {
                Readout::Dense => {
                    // fc2.
                    let d_hidden = &mut ws.scratch2;
                    dense_backward(fc2, g2, &cache.hidden, d_out, count, Some(d_hidden));
                    ops::through_tanh(d_hidden, &cache.hidden);
                    // fc1, into this head's input features.
                    dense_backward(
                        fc1,
                        g1,
                        &cache.input,
                        d_hidden,
                        count,
                        Some(&mut ws.d_input),
                    );
                }
                Readout::Heatmap(map) => {
                    let head_targets = &mut ws.scratch2;
                    head_targets.clear();
                    for n in 0..count {
                        let at = n * 96 + offset;
                        head_targets.extend_from_slice(&targets[at..at + h.outputs]);
                    }
                    loss += heatmap::backward(
                        (fc1, fc2),
                        (g1, g2),
                        map,
                        count,
                        (&cache.output, d_out),
                        (head_targets, scale),
                        &mut cache.heatmap,
                        &mut ws.d_input,
                    );
                }
            }
            scatter_add(
                &ws.d_input,
                &h.sources,
                per_branch,
                width,
                count,
                &mut ws.d_features,
            );
        }
        for (bi, (b, cache)) in self.branches.iter().zip(ws.branches.iter_mut()).enumerate() {
            let g = &mut grads.branches[bi];
            for (i, d) in cache.d_output.iter_mut().enumerate() {
                let len = b[i].outputs * count * s.area(i);
                d.clear();
                d.resize(len, 0.0);
            }
            // The heads' gradients into the tapped stages' outputs.
            for tap in &s.taps {
                ops::from_rows_add(
                    &ws.d_features,
                    width,
                    bi * per_branch + tap.offset,
                    tap.channels,
                    count,
                    tap.area,
                    &mut cache.d_output[tap.conv],
                );
            }
            let mut pooled_dz = Vec::new();
            for i in (0..b.len()).rev() {
                let conv = &b[i];
                let side = s.sides[i];
                let out = side - conv.kernel + 1;
                // d conv output (before tanh) from d stage output: through the pooling
                // into a buffer, or through tanh in place (the stage's gradient is not
                // read again).
                let dz: &[f32] = if s.pools[i] {
                    ops::tanh_abs_pool_backward(
                        &cache.d_output[i],
                        &cache.t[i],
                        &cache.argmax[i],
                        conv.outputs * count,
                        out,
                        out,
                        &mut pooled_dz,
                    );
                    &pooled_dz
                } else {
                    ops::through_tanh(&mut cache.d_output[i], &cache.t[i]);
                    &cache.d_output[i]
                };
                // d input, added to the previous stage's output gradient below.
                let extra = &mut ws.scratch2;
                let gi = &mut g[i];
                ops::conv_layer_backward(
                    dz,
                    conv.inputs,
                    count,
                    (side, side),
                    conv.kernel,
                    &conv.weight,
                    &cache.cols[i],
                    (&mut gi.weight, &mut gi.bias),
                    &mut ws.scratch,
                    (i > 0).then_some(&mut *extra),
                );
                if i == 0 {
                    break; // no gradient for the input image
                }
                for (a, b) in cache.d_output[i - 1].iter_mut().zip(extra.iter()) {
                    *a += b;
                }
            }
        }
        loss
    }
}

/// Samples per forward–backward pass within a thread: small enough for the pass's buffers
/// to stay in cache, large enough for efficient matrix products.
const MICRO_BATCH: usize = 8;

/// One batch's loss and gradients, computed data-parallel over `workspaces.len()` threads.
///
/// `images` holds `count` grey images of the network's input size; `targets` `count × 96`
/// normalised landmark values (the parts an architecture does not predict are ignored).
pub fn loss_and_gradients(
    network: &Network,
    images: &[f32],
    targets: &[f32],
    count: usize,
    workspaces: &mut [Workspace],
    grads: &mut [Network],
) -> Result<f64> {
    let side = network.config.input;
    if images.len() != count * side * side || targets.len() != count * 96 {
        return Err(NnError::Shape(format!(
            "{} image values and {} targets for {count} samples",
            images.len(),
            targets.len()
        )));
    }
    if workspaces.is_empty() || workspaces.len() != grads.len() {
        return Err(NnError::Shape(
            "one workspace and one gradient buffer per thread".into(),
        ));
    }
    let threads = workspaces.len().min(count.max(1));
    let chunk = count.div_ceil(threads);
    for g in grads.iter_mut() {
        for p in g.tensors_mut() {
            p.fill(0.0);
        }
    }
    let losses: Vec<f64> = workspaces
        .par_iter_mut()
        .zip(grads.par_iter_mut())
        .enumerate()
        .map(|(t, (ws, g))| {
            let start = (t * chunk).min(count);
            let end = ((t + 1) * chunk).min(count);
            if start == end {
                return 0.0;
            }
            // Micro-batches keep every buffer of a pass in cache; gradients accumulate.
            let mut loss = 0.0;
            let mut s = start;
            while s < end {
                let e = (s + MICRO_BATCH).min(end);
                loss += network.loss_and_backward(
                    &images[s * side * side..e * side * side],
                    &targets[s * 96..e * 96],
                    e - s,
                    count,
                    ws,
                    g,
                );
                s = e;
            }
            loss
        })
        .collect();
    // Sum the threads' gradients into the first.
    let (first, rest) = grads.split_at_mut(1);
    for other in rest.iter() {
        let sources: Vec<&[f32]> = other.parameters().into_iter().map(|(_, p)| p).collect();
        for (p, source) in first[0].tensors_mut().into_iter().zip(sources) {
            for (a, b) in p.iter_mut().zip(source) {
                *a += b;
            }
        }
    }
    let loss: f64 = losses.iter().sum();
    if !loss.is_finite() {
        return Err(NnError::NonFiniteLoss(loss));
    }
    Ok(loss)
}
