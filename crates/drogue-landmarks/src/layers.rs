//! The layers of a landmark network and their training-path forward and backward products.

use drogue_nn::matmul::{View, matmul};
use drogue_nn::ops;

/// A convolution layer: `weight[O][C·k·k]` (c, ky, kx order), `bias[O]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv {
    /// Weights.
    pub weight: Vec<f32>,
    /// Biases.
    pub bias: Vec<f32>,
    pub(crate) inputs: usize,
    pub(crate) outputs: usize,
    pub(crate) kernel: usize,
}

/// A fully connected layer: `weight[O][I]`, `bias[O]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Weights.
    pub weight: Vec<f32>,
    /// Biases.
    pub bias: Vec<f32>,
    pub(crate) inputs: usize,
    pub(crate) outputs: usize,
}

pub(crate) fn gather(
    features: &[f32],
    width: usize,
    per_branch: usize,
    sources: &[usize],
    n: usize,
    out: &mut Vec<f32>,
) {
    let w = per_branch * sources.len();
    out.resize(n * w, 0.0);
    for i in 0..n {
        for (k, b) in sources.iter().enumerate() {
            let src = i * width + b * per_branch;
            out[i * w + k * per_branch..i * w + (k + 1) * per_branch]
                .copy_from_slice(&features[src..src + per_branch]);
        }
    }
}

pub(crate) fn scatter_add(
    d: &[f32],
    sources: &[usize],
    per_branch: usize,
    width: usize,
    n: usize,
    out: &mut [f32],
) {
    let w = per_branch * sources.len();
    for i in 0..n {
        for (k, b) in sources.iter().enumerate() {
            let dst = i * width + b * per_branch;
            for (o, v) in out[dst..dst + per_branch]
                .iter_mut()
                .zip(&d[i * w + k * per_branch..i * w + (k + 1) * per_branch])
            {
                *o += v;
            }
        }
    }
}

pub(crate) fn dense_forward(layer: &Dense, x: &[f32], n: usize, y: &mut Vec<f32>) {
    y.resize(n * layer.outputs, 0.0);
    matmul(
        y,
        n,
        layer.outputs,
        layer.inputs,
        View::rows(x, layer.inputs),
        View::transposed(&layer.weight, layer.inputs),
        false,
    );
    ops::add_column_bias(y, &layer.bias);
}

/// Accumulate the layer's gradients; write `dx = dy · W` if asked.
pub(crate) fn dense_backward(
    layer: &Dense,
    grad: &mut Dense,
    x: &[f32],
    dy: &[f32],
    n: usize,
    dx: Option<&mut Vec<f32>>,
) {
    matmul(
        &mut grad.weight,
        layer.outputs,
        layer.inputs,
        n,
        View::transposed(dy, layer.outputs),
        View::rows(x, layer.inputs),
        true,
    );
    for row in dy.chunks_exact(layer.outputs) {
        for (g, d) in grad.bias.iter_mut().zip(row) {
            *g += d;
        }
    }
    if let Some(dx) = dx {
        dx.resize(n * layer.inputs, 0.0);
        matmul(
            dx,
            n,
            layer.inputs,
            layer.outputs,
            View::rows(dy, layer.outputs),
            View::rows(&layer.weight, layer.inputs),
            false,
        );
    }
}
