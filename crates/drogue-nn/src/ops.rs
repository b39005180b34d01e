//! The numerical kernels of the landmark networks: im2col convolution lowering, the fused
//! tanh → |·| → 2×2 max-pool stage, a vectorisable tanh, and layout changes.
//!
//! Activations of convolution layers are stored channel-major, `[C][N][H][W]`, so that a
//! convolution is one matrix product `Z[O, N·H·W] = W[O, C·k·k] · cols[C·k·k, N·H·W]`.

use crate::matmul::{View, matmul};

/// `tanh` as a rational function (the [13/6] approximation used by Eigen), accurate to a few
/// ulp in f32 and written so that the compiler vectorises loops over it.
#[inline]
#[allow(clippy::excessive_precision)] // the published coefficients, as printed
pub fn tanh(x: f32) -> f32 {
    let x = x.clamp(-TANH_CLAMP, TANH_CLAMP);
    let x2 = x * x;
    let mut p = TANH_P[0];
    for c in &TANH_P[1..] {
        p = x2 * p + c;
    }
    let mut q = TANH_Q[0];
    for c in &TANH_Q[1..] {
        q = x2 * q + c;
    }
    x * p / q
}

/// [`tanh`] is `x·P(x²) / Q(x²)` for |x| ≤ this (and ±1 beyond, to f32).
pub const TANH_CLAMP: f32 = 7.905_311;

/// The coefficients of [`tanh`]'s P, highest power first (Horner's order; the inference
/// kernels' vector versions read them too).
#[allow(clippy::excessive_precision)] // the published coefficients, as printed
pub const TANH_P: [f32; 7] = [
    -2.760_768_5e-16,
    2.000_187_9e-13,
    -8.604_671_5e-11,
    5.122_297e-8,
    1.485_722_4e-5,
    6.372_619e-4,
    4.893_524_6e-3,
];

/// The coefficients of [`tanh`]'s Q, highest power first.
#[allow(clippy::excessive_precision)]
pub const TANH_Q: [f32; 4] = [1.198_258_4e-6, 1.185_347_1e-4, 2.268_434_6e-3, 4.893_525e-3];

/// Apply [`tanh`] in place (compiled for AVX-512, AVX2+FMA and the baseline, chosen at run
/// time).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn tanh_in_place(values: &mut [f32]) {
    for v in values {
        *v = tanh(*v);
    }
}

/// `dst.copy_from_slice(src)` for the short rows of the small layers: in fixed blocks of
/// four, which compile to plain moves, instead of a call to `memcpy` per row (a tenth of a
/// batch-1 forward pass was spent in those calls).
#[inline]
fn copy_short(dst: &mut [f32], src: &[f32]) {
    let mut d = dst.chunks_exact_mut(4);
    let mut s = src.chunks_exact(4);
    for (a, b) in (&mut d).zip(&mut s) {
        // Element by element: a length known only at run time would become a memcpy call.
        a[0] = b[0];
        a[1] = b[1];
        a[2] = b[2];
        a[3] = b[3];
    }
    for (a, b) in d.into_remainder().iter_mut().zip(s.remainder()) {
        *a = *b;
    }
}

/// Lower a `[C][N][H][W]` activation to the `[C·k·k][N·Ho·Wo]` matrix of a valid, stride-1
/// `k × k` convolution (`Ho = H − k + 1`).
pub fn im2col(x: &[f32], c: usize, n: usize, h: usize, w: usize, k: usize, cols: &mut Vec<f32>) {
    let (ho, wo) = (h + 1 - k, w + 1 - k);
    let plane = n * ho * wo;
    cols.resize(c * k * k * plane, 0.0);
    for ci in 0..c {
        for ky in 0..k {
            for kx in 0..k {
                let row = ((ci * k + ky) * k + kx) * plane;
                for ni in 0..n {
                    let src = (ci * n + ni) * h * w;
                    let dst = row + ni * ho * wo;
                    for y in 0..ho {
                        let s = src + (y + ky) * w + kx;
                        let d = dst + y * wo;
                        copy_short(&mut cols[d..d + wo], &x[s..s + wo]);
                    }
                }
            }
        }
    }
}

/// The adjoint of [`im2col`]: accumulate `[C·k·k][N·Ho·Wo]` back into `[C][N][H][W]`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn col2im(cols: &[f32], c: usize, n: usize, h: usize, w: usize, k: usize, x: &mut [f32]) {
    let (ho, wo) = (h + 1 - k, w + 1 - k);
    let plane = n * ho * wo;
    x[..c * n * h * w].fill(0.0);
    for ci in 0..c {
        for ky in 0..k {
            for kx in 0..k {
                let row = ((ci * k + ky) * k + kx) * plane;
                for ni in 0..n {
                    let dst = (ci * n + ni) * h * w;
                    let src = row + ni * ho * wo;
                    for y in 0..ho {
                        let d = dst + (y + ky) * w + kx;
                        let s = src + y * wo;
                        for (o, v) in x[d..d + wo].iter_mut().zip(&cols[s..s + wo]) {
                            *o += v;
                        }
                    }
                }
            }
        }
    }
}

/// The fused stage after a convolution: `t = tanh(z)` (kept for the backward pass, in
/// place of `z`), `|t|`, then 2 × 2 max pooling with stride 2 (a trailing odd row or column
/// is dropped). `argmax` records the winner of each window (0–3).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn tanh_abs_pool(
    z: &mut [f32],
    planes: usize,
    h: usize,
    w: usize,
    pooled: &mut Vec<f32>,
    argmax: &mut Vec<u8>,
) {
    tanh_in_place(&mut z[..planes * h * w]);
    let (ph, pw) = (h / 2, w / 2);
    pooled.resize(planes * ph * pw, 0.0);
    argmax.resize(planes * ph * pw, 0);
    for p in 0..planes {
        let plane = &z[p * h * w..(p + 1) * h * w];
        for y in 0..ph {
            let top = &plane[2 * y * w..2 * y * w + 2 * pw];
            let bottom = &plane[(2 * y + 1) * w..(2 * y + 1) * w + 2 * pw];
            let o = (p * ph + y) * pw;
            let out = &mut pooled[o..o + pw];
            let idx = &mut argmax[o..o + pw];
            for x in 0..pw {
                // Branch-free max and argmax of the 2 × 2 window of |t|.
                let (a, b) = (top[2 * x].abs(), top[2 * x + 1].abs());
                let (c, d) = (bottom[2 * x].abs(), bottom[2 * x + 1].abs());
                let (ab, iab) = if b > a { (b, 1u8) } else { (a, 0u8) };
                let (cd, icd) = if d > c { (d, 3u8) } else { (c, 2u8) };
                let (m, i) = if cd > ab { (cd, icd) } else { (ab, iab) };
                out[x] = m;
                idx[x] = i;
            }
        }
    }
}

/// Backward of [`tanh_abs_pool`]: from the pooled gradient to the gradient of `z`, given the
/// kept `t = tanh(z)`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn tanh_abs_pool_backward(
    d_pooled: &[f32],
    t: &[f32],
    argmax: &[u8],
    planes: usize,
    h: usize,
    w: usize,
    dz: &mut Vec<f32>,
) {
    let (ph, pw) = (h / 2, w / 2);
    dz.clear();
    dz.resize(planes * h * w, 0.0);
    for p in 0..planes {
        let base = p * h * w;
        for y in 0..ph {
            for x in 0..pw {
                let o = (p * ph + y) * pw + x;
                let a = argmax[o] as usize;
                let i = base + (2 * y + a / 2) * w + 2 * x + a % 2;
                let ti = t[i];
                let sign = if ti >= 0.0 { 1.0 } else { -1.0 };
                dz[i] = d_pooled[o] * sign * (1.0 - ti * ti);
            }
        }
    }
}

/// `d *= 1 − t²`: through tanh, given its output `t`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn through_tanh(d: &mut [f32], t: &[f32]) {
    for (d, t) in d.iter_mut().zip(t) {
        *d *= 1.0 - t * t;
    }
}

/// Add `bias[r]` to every value of row `r` of a row-major matrix with rows of `width`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn add_row_bias(values: &mut [f32], width: usize, bias: &[f32]) {
    for (row, b) in values.chunks_exact_mut(width).zip(bias) {
        for v in row {
            *v += b;
        }
    }
}

/// The backward pass of [`conv_layer_forward`] below the activation: from `dz`, the loss's
/// gradient on the pre-activation `z`, accumulate the weight and bias gradients (using
/// the forward pass's `cols`) and, with `d_input`, write the gradient on the layer's input
/// `x` (`[inputs][n][h][w]`; `d_cols` is scratch).
#[allow(clippy::too_many_arguments)]
pub fn conv_layer_backward(
    dz: &[f32],
    inputs: usize,
    n: usize,
    (h, w): (usize, usize),
    kernel: usize,
    weight: &[f32],
    cols: &[f32],
    (d_weight, d_bias): (&mut [f32], &mut [f32]),
    d_cols: &mut Vec<f32>,
    d_input: Option<&mut Vec<f32>>,
) {
    let outputs = d_bias.len();
    let p = n * (h + 1 - kernel) * (w + 1 - kernel);
    let k = inputs * kernel * kernel;
    // dW += dz · colsᵀ, db += Σ dz.
    matmul(
        d_weight,
        outputs,
        k,
        p,
        View::rows(dz, p),
        View::transposed(cols, p),
        true,
    );
    for (o, row) in dz.chunks_exact(p).enumerate() {
        d_bias[o] += row.iter().sum::<f32>();
    }
    // dx = col2im(Wᵀ · dz).
    if let Some(d_input) = d_input {
        d_cols.resize(k * p, 0.0);
        matmul(
            d_cols,
            k,
            p,
            outputs,
            View::transposed(weight, k),
            View::rows(dz, p),
            false,
        );
        d_input.resize(inputs * n * h * w, 0.0);
        col2im(d_cols, inputs, n, h, w, kernel, d_input);
    }
}

/// One valid `kernel × kernel` convolution layer of the training path, forward: `x`
/// (`[inputs][n][h][w]`) through [`im2col`] into `cols`, `z = weight · cols + bias`
/// (`[outputs][n·ho·wo]`, kept for the backward pass), then tanh → |·| → 2×2 max-pool into
/// `pool`'s buffers (the pooled values and the argmax the backward pass needs) or, without
/// `pool`, tanh in place. The detector's and the landmark networks' layers share it.
#[allow(clippy::too_many_arguments)]
pub fn conv_layer_forward(
    x: &[f32],
    inputs: usize,
    n: usize,
    (h, w): (usize, usize),
    kernel: usize,
    (weight, bias): (&[f32], &[f32]),
    cols: &mut Vec<f32>,
    z: &mut Vec<f32>,
    pool: Option<(&mut Vec<f32>, &mut Vec<u8>)>,
) {
    let outputs = bias.len();
    let (ho, wo) = (h + 1 - kernel, w + 1 - kernel);
    let p = n * ho * wo;
    let k = inputs * kernel * kernel;
    im2col(x, inputs, n, h, w, kernel, cols);
    z.resize(outputs * p, 0.0);
    matmul(
        z,
        outputs,
        p,
        k,
        View::rows(weight, k),
        View::rows(cols, p),
        false,
    );
    add_row_bias(z, p, bias);
    match pool {
        Some((pooled, argmax)) => tanh_abs_pool(z, outputs * n, ho, wo, pooled, argmax),
        None => tanh_in_place(z),
    }
}

/// Add `bias[c]` to column `c` of every row (rows of `bias.len()` values).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn add_column_bias(values: &mut [f32], bias: &[f32]) {
    for row in values.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

/// `[C][N][S]` → `[N][C·S]` (per-sample feature vectors, channel-major within a sample),
/// written into columns `offset..offset + C·S` of rows of width `row`.
pub fn to_rows(
    x: &[f32],
    c: usize,
    n: usize,
    s: usize,
    out: &mut [f32],
    row: usize,
    offset: usize,
) {
    for ci in 0..c {
        for ni in 0..n {
            let src = (ci * n + ni) * s;
            let dst = ni * row + offset + ci * s;
            out[dst..dst + s].copy_from_slice(&x[src..src + s]);
        }
    }
}

/// The adjoint of [`to_rows`]: add columns `offset..offset + C·S` of `rows` into `[C][N][S]`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
pub fn from_rows_add(
    rows: &[f32],
    row: usize,
    offset: usize,
    c: usize,
    n: usize,
    s: usize,
    x: &mut [f32],
) {
    for ci in 0..c {
        for ni in 0..n {
            let dst = (ci * n + ni) * s;
            let src = ni * row + offset + ci * s;
            for (o, v) in x[dst..dst + s].iter_mut().zip(&rows[src..src + s]) {
                *o += v;
            }
        }
    }
}

/// The largest absolute difference between two outputs of one layout, a NaN (a part a
/// network does not predict) matching a NaN; infinite where the lengths or the NaNs'
/// places differ. How an inference path is checked against its reference.
///
/// ```
/// use drogue_nn::ops::max_abs_difference;
/// assert_eq!(max_abs_difference(&[1.0, f32::NAN], &[1.5, f32::NAN]), 0.5);
/// assert!(max_abs_difference(&[1.0], &[f32::NAN]).is_infinite());
/// ```
pub fn max_abs_difference(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| match (x.is_nan(), y.is_nan()) {
            (true, true) => 0.0,
            (false, false) => (x - y).abs(),
            _ => f32::INFINITY,
        })
        .fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_is_accurate() {
        let mut worst = 0.0f32;
        for i in -20000..=20000 {
            let x = i as f32 * 0.001;
            worst = worst.max((tanh(x) - x.tanh()).abs());
        }
        assert!(worst < 5e-7, "{worst}");
        assert_eq!(tanh(100.0), tanh(7.905_311));
        assert!((tanh(100.0) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn col2im_is_the_adjoint_of_im2col() {
        // <im2col(x), y> = <x, col2im(y)> for random x, y.
        let (c, n, h, w, k) = (2, 3, 6, 5, 3);
        let x: Vec<f32> = (0..c * n * h * w)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let mut cols = Vec::new();
        im2col(&x, c, n, h, w, k, &mut cols);
        let y: Vec<f32> = (0..cols.len())
            .map(|i| ((i * 53 % 97) as f32 / 48.0) - 1.0)
            .collect();
        let mut back = vec![0.0; x.len()];
        col2im(&y, c, n, h, w, k, &mut back);
        let lhs: f64 = cols
            .iter()
            .zip(&y)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum();
        let rhs: f64 = x
            .iter()
            .zip(&back)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum();
        assert!((lhs - rhs).abs() < 1e-3, "{lhs} {rhs}");
    }

    #[test]
    fn rows_round_trip() {
        let (c, n, s) = (3, 2, 4);
        let x: Vec<f32> = (0..c * n * s).map(|i| i as f32).collect();
        let mut rows = vec![0.0; n * 20];
        to_rows(&x, c, n, s, &mut rows, 20, 5);
        // Sample 1, channel 2, element 3.
        assert_eq!(rows[20 + 5 + 2 * 4 + 3], x[(2 * n + 1) * s + 3]);
        let mut back = vec![0.0; x.len()];
        from_rows_add(&rows, 20, 5, c, n, s, &mut back);
        assert_eq!(back, x);
    }
}
