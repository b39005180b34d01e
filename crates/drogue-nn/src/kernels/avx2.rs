//! The AVX2 kernels: spatial and channel blocks of 8-lane vectors (16 registers: at
//! most 12 accumulators, beside them the inputs or weights of one step). Every function
//! here requires AVX2 and FMA (callers check) and raw pointers valid for the ranges
//! their callers checked.
#![allow(unsafe_code)] // std::arch kernels; each unsafe block says why it is sound
#![allow(clippy::needless_range_loop)] // register blocks read best indexed
use std::arch::x86_64::*;

use super::{BlockKind, CSpot, Kernels, MapSize, Packing, Shape, Spot};
use crate::ops::{TANH_CLAMP, TANH_P, TANH_Q};

/// `tanh` as the rational function of [`crate::ops::tanh`] (a true division: AVX2's
/// reciprocal estimate has 12 bits, and tanh runs on pooled values only).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn tanh8(x: __m256) -> __m256 {
    let s = _mm256_set1_ps;
    let x = _mm256_min_ps(_mm256_max_ps(x, s(-TANH_CLAMP)), s(TANH_CLAMP));
    let x2 = _mm256_mul_ps(x, x);
    let mut p = s(TANH_P[0]);
    for c in &TANH_P[1..] {
        p = _mm256_fmadd_ps(x2, p, s(*c));
    }
    let p = _mm256_mul_ps(x, p);
    let mut q = s(TANH_Q[0]);
    for c in &TANH_Q[1..] {
        q = _mm256_fmadd_ps(x2, q, s(*c));
    }
    _mm256_div_ps(p, q)
}

/// |x| (the sign bit cleared).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn abs8(x: __m256) -> __m256 {
    _mm256_andnot_ps(_mm256_set1_ps(-0.0), x)
}

/// [`tanh8`] from and to memory (for the accuracy test).
#[cfg(test)]
#[target_feature(enable = "avx2,fma")]
#[cfg(test)]
unsafe fn tanh_store(x: *const f32, y: *mut f32) {
    // SAFETY: the caller passes 8 readable and 8 writable values.
    unsafe { _mm256_storeu_ps(y, tanh8(_mm256_loadu_ps(x))) }
}

/// A spatial layer: `[C][H][W]` in (padded), pooled `[O][H/2][W/2]` out; blocks of two
/// conv rows × 8 pixels × up to 6 channels.
#[target_feature(enable = "avx2,fma")]
unsafe fn spatial_layer(l: &Packing, g: MapSize, x: *const f32, y: *mut f32) {
    debug_assert!(l.kind == BlockKind::Spatial && l.pool);
    let w = g.cols;
    let (or, oc) = l.conv_out(g);
    let (ph, pw) = (or / 2, oc / 2);
    let shape = Shape {
        plane: g.rows * w,
        w,
        k: l.kernel,
        c: l.inputs,
        plane_out: ph * pw,
    };
    for py in 0..ph {
        for x0 in (0..2 * pw).step_by(8) {
            for b in &l.blocks {
                // SAFETY: the block reads rows 2·py … 2·py + k of every channel, from
                // column x0 to x0 + 8 + k − 2, within the caller's `input_len()` (the
                // padding covers the last row's overhang); it stores the pooled
                // columns x0 / 2 … of its channels' rows, at most `valid`.
                unsafe {
                    let at = Spot {
                        x: x.add(2 * py * w + x0),
                        w: l.weights.as_ptr().add(b.weights),
                        b: l.bias.as_ptr().add(b.bias),
                        y: y.add(b.first * ph * pw + py * pw + x0 / 2),
                        valid: pw - x0 / 2,
                    };
                    match b.count {
                        1 => spatial_block::<1>(&shape, &at),
                        2 => spatial_block::<2>(&shape, &at),
                        3 => spatial_block::<3>(&shape, &at),
                        4 => spatial_block::<4>(&shape, &at),
                        5 => spatial_block::<5>(&shape, &at),
                        6 => spatial_block::<6>(&shape, &at),
                        // The packing makes blocks of 1 … 6 channels (`runs_on`).
                        n => unreachable!("no spatial block of {n} channels"),
                    }
                }
            }
        }
    }
}

/// Two conv rows × 8 pixels × `OB` output channels, then |·|, the 2 × 2 max-pool and
/// tanh (two channels' 4 pooled values to a vector), stored into `OB` pooled rows.
#[target_feature(enable = "avx2,fma")]
unsafe fn spatial_block<const OB: usize>(s: &Shape, at: &Spot) {
    let mut acc = [[_mm256_setzero_ps(); 2]; OB];
    // SAFETY (whole body): reads and writes within the ranges the caller checked.
    unsafe {
        for (o, a) in acc.iter_mut().enumerate() {
            let b = _mm256_broadcast_ss(&*at.b.add(o));
            *a = [b; 2];
        }
        let mut wp = at.w;
        for ci in 0..s.c {
            let xc = at.x.add(ci * s.plane);
            for ky in 0..s.k {
                let r0 = xc.add(ky * s.w);
                for kx in 0..s.k {
                    let v0 = _mm256_loadu_ps(r0.add(kx));
                    let v1 = _mm256_loadu_ps(r0.add(kx + s.w));
                    for (o, a) in acc.iter_mut().enumerate() {
                        let wv = _mm256_broadcast_ss(&*wp.add(o));
                        a[0] = _mm256_fmadd_ps(v0, wv, a[0]);
                        a[1] = _mm256_fmadd_ps(v1, wv, a[1]);
                    }
                    wp = wp.add(OB);
                }
            }
        }
        // Rows, then neighbouring columns: the pooled values in lanes 0, 2, 4, 6.
        let mut pooled = [_mm256_setzero_ps(); OB];
        for (p, a) in pooled.iter_mut().zip(&acc) {
            let m = _mm256_max_ps(abs8(a[0]), abs8(a[1]));
            *p = _mm256_max_ps(m, _mm256_permute_ps::<0b10_11_00_01>(m));
        }
        let valid = at.valid.min(4);
        let mut o = 0;
        while o < OB {
            let a = pooled[o];
            let b = if o + 1 < OB { pooled[o + 1] } else { a };
            // [a0 a2 b0 b2 | a4 a6 b4 b6] → tanh → [a0 a2 a4 a6 | b0 b2 b4 b6]
            let t = tanh8(_mm256_shuffle_ps::<0b10_00_10_00>(a, b));
            let t = _mm256_permutevar8x32_ps(t, _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7));
            let halves = [_mm256_castps256_ps128(t), _mm256_extractf128_ps::<1>(t)];
            for (h, half) in halves.iter().enumerate().take(OB - o) {
                let row = at.y.add((o + h) * s.plane_out);
                if valid == 4 {
                    _mm_storeu_ps(row, *half);
                } else {
                    let mut v = [0.0f32; 4];
                    _mm_storeu_ps(v.as_mut_ptr(), *half);
                    std::ptr::copy_nonoverlapping(v.as_ptr(), row, valid);
                }
            }
            o += 2;
        }
    }
}

struct CShape {
    plane: usize,
    w: usize,
    k: usize,
    c: usize,
    /// Output row width and plane.
    ow: usize,
    plane_out: usize,
    outputs: usize,
}

/// A channel layer: `[C][H][W]` in, `[O][H'][W']` out (pooled or not).
#[target_feature(enable = "avx2,fma")]
unsafe fn channel_layer(l: &Packing, g: MapSize, x: *const f32, y: *mut f32) {
    debug_assert!(l.kind == BlockKind::Channel);
    let w = g.cols;
    let (or, oc) = l.conv_out(g);
    let (oh, ow) = if l.pool { (or / 2, oc / 2) } else { (or, oc) };
    let shape = CShape {
        plane: g.rows * w,
        w,
        k: l.kernel,
        c: l.inputs,
        ow,
        plane_out: oh * ow,
        outputs: l.outputs,
    };
    for b in &l.blocks {
        // SAFETY (the loops): a block reads the k × k windows of its own output pixels,
        // all inside the input map, and stores into its channels' planes of the output
        // map, lanes past the last channel dropped.
        let at = |y0: usize, x0: usize| CSpot::new(l, b, (x, y), w, (y0, x0));
        if l.pool {
            // 12 accumulators for one vector of channels (2 × 6 pixels), else 2 × 2.
            let max_rw = if b.count == 1 { 6 } else { 2 };
            for py in 0..oh {
                let mut x0 = 0;
                while x0 < 2 * ow {
                    let rw = (2 * ow - x0).min(max_rw);
                    // SAFETY: see above.
                    unsafe {
                        dispatch!(
                            channel_block,
                            (b.count, 2usize, rw, true),
                            [
                                (1, 2, 2, true),
                                (1, 2, 4, true),
                                (1, 2, 6, true),
                                (2, 2, 2, true),
                            ],
                            (&shape, &at(2 * py, x0))
                        )
                    }
                    x0 += rw;
                }
            }
        } else {
            // A row in equal runs of at most 12 accumulators' pixels (a 4-pixel row
            // as 2 + 2, not 3 + 1: a lone column's 4 accumulators wait on the FMA
            // latency).
            let runs = ow.div_ceil(6 / b.count);
            let even_rw = ow.div_ceil(runs.max(1));
            let mut y0 = 0;
            while y0 < oh {
                let rh = (oh - y0).min(2);
                let mut x0 = 0;
                while x0 < ow {
                    let rw = (ow - x0).min(even_rw);
                    // SAFETY: see above.
                    unsafe {
                        dispatch!(
                            channel_block,
                            (b.count, rh, rw, false),
                            [
                                (1, 1, 1, false),
                                (1, 1, 2, false),
                                (1, 1, 3, false),
                                (1, 1, 4, false),
                                (1, 1, 5, false),
                                (1, 1, 6, false),
                                (1, 2, 1, false),
                                (1, 2, 2, false),
                                (1, 2, 3, false),
                                (1, 2, 4, false),
                                (1, 2, 5, false),
                                (1, 2, 6, false),
                                (2, 1, 1, false),
                                (2, 1, 2, false),
                                (2, 1, 3, false),
                                (2, 2, 1, false),
                                (2, 2, 2, false),
                                (2, 2, 3, false),
                            ],
                            (&shape, &at(y0, x0))
                        )
                    }
                    x0 += rw;
                }
                y0 += rh;
            }
        }
    }
}

/// `RH` rows × `RW` pixels × `OV` vectors of 8 output channels; with `POOL`, |·|,
/// the 2 × 2 max-pool (RH = 2) and tanh, else tanh; stored into the output planes.
#[target_feature(enable = "avx2,fma")]
unsafe fn channel_block<const OV: usize, const RH: usize, const RW: usize, const POOL: bool>(
    s: &CShape,
    at: &CSpot,
) {
    // SAFETY (whole body): reads and writes within the ranges the caller checked.
    unsafe {
        let mut bias = [_mm256_setzero_ps(); OV];
        for (v, b) in bias.iter_mut().enumerate() {
            *b = _mm256_loadu_ps(at.b.add(8 * v));
        }
        let mut acc = [[bias; RW]; RH];
        let mut wp = at.w;
        for ci in 0..s.c {
            let xc = at.x.add(ci * s.plane);
            for ky in 0..s.k {
                let mut rows = [xc; RH];
                for (r, p) in rows.iter_mut().enumerate() {
                    *p = xc.add((r + ky) * s.w);
                }
                for kx in 0..s.k {
                    let mut wv = [_mm256_setzero_ps(); OV];
                    for (v, w) in wv.iter_mut().enumerate() {
                        *w = _mm256_loadu_ps(wp.add(8 * v));
                    }
                    wp = wp.add(8 * OV);
                    for r in 0..RH {
                        for j in 0..RW {
                            let b = _mm256_broadcast_ss(&*rows[r].add(j + kx));
                            for v in 0..OV {
                                acc[r][j][v] = _mm256_fmadd_ps(wv[v], b, acc[r][j][v]);
                            }
                        }
                    }
                }
            }
        }
        if POOL {
            let py = at.y0 / 2;
            for j in 0..RW / 2 {
                let pos = py * s.ow + at.x0 / 2 + j;
                for v in 0..OV {
                    let a = &acc;
                    let m = _mm256_max_ps(
                        _mm256_max_ps(abs8(a[0][2 * j][v]), abs8(a[0][2 * j + 1][v])),
                        _mm256_max_ps(abs8(a[1][2 * j][v]), abs8(a[1][2 * j + 1][v])),
                    );
                    store(s, at, v, pos, tanh8(m));
                }
            }
        } else {
            for (r, row) in acc.iter().enumerate() {
                for (j, a) in row.iter().enumerate() {
                    let pos = (at.y0 + r) * s.ow + at.x0 + j;
                    for (v, z) in a.iter().enumerate() {
                        store(s, at, v, pos, tanh8(*z));
                    }
                }
            }
        }
    }
}

/// Vector `v` of a block's output pixel `pos`, lane by lane into its 8 channels' planes.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn store(s: &CShape, at: &CSpot, v: usize, pos: usize, t: __m256) {
    let ch = at.first + 8 * v;
    if ch < s.outputs {
        let mut lanes = [0.0f32; 8];
        // SAFETY: 8 values into an array of 8; channels ch … outputs − 1 of pixel pos
        // are inside the output map.
        unsafe {
            _mm256_storeu_ps(lanes.as_mut_ptr(), t);
            for (i, value) in lanes.iter().take(s.outputs - ch).enumerate() {
                *at.y.add((ch + i) * s.plane_out + pos) = *value;
            }
        }
    }
}

/// `Σ_i w[r·stride + i]·x[i]` for the `R` rows `r` from `w`, of `n` values each.
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_of<const R: usize>(
    w: *const f32,
    stride: usize,
    x: *const f32,
    n: usize,
) -> [f32; R] {
    let mut acc = [_mm256_setzero_ps(); R];
    let full = n / 8;
    let mut out = [0.0f32; R];
    // SAFETY: R rows of n values from w, n values of x.
    unsafe {
        for i in 0..full {
            let xv = _mm256_loadu_ps(x.add(8 * i));
            for (r, a) in acc.iter_mut().enumerate() {
                *a = _mm256_fmadd_ps(_mm256_loadu_ps(w.add(r * stride + 8 * i)), xv, *a);
            }
        }
        for (r, (o, a)) in out.iter_mut().zip(&acc).enumerate() {
            let half = _mm_add_ps(_mm256_castps256_ps128(*a), _mm256_extractf128_ps(*a, 1));
            let pair = _mm_add_ps(half, _mm_movehl_ps(half, half));
            *o = _mm_cvtss_f32(_mm_add_ss(pair, _mm_shuffle_ps(pair, pair, 1)));
            for i in 8 * full..n {
                *o += *w.add(r * stride + i) * *x.add(i);
            }
        }
    }
    out
}

/// `p` on an input map of `g` (checked here: the kernels detected, the blocks ones this file
/// has, the buffers large enough).
pub(super) fn layer(p: &Packing, g: MapSize, input: &[f32], output: &mut [f32]) {
    assert!(
        p.kernels == Kernels::Avx2
            && Kernels::Avx2.is_available()
            && p.runs_on(g)
            && input.len() >= p.input_len(g)
            && output.len() >= p.output_len(g),
        "a AVX2 and FMA layer run with the wrong packing or buffers"
    );
    let (x, y) = (input.as_ptr(), output.as_mut_ptr());
    // SAFETY: the kernels were detected, the packing's blocks are ones they have
    // (`runs_on`), and they read at most `input_len(g)` values of `input` and write within
    // `output_len(g)` values of `output`, all checked above.
    unsafe {
        match p.kind {
            BlockKind::Spatial => spatial_layer(p, g, x, y),
            BlockKind::Channel => channel_layer(p, g, x, y),
        }
    }
}

/// `y = W·x` for a row-major `W` of `y.len()` rows of `x.len()` values: rows of eight at a
/// time (the weights read once, in order, eight streams), then one.
pub(super) fn dense_rows(weight: &[f32], x: &[f32], y: &mut [f32]) {
    let (rows, n) = (y.len(), x.len());
    assert!(
        Kernels::Avx2.is_available() && weight.len() >= rows * n,
        "a AVX2 and FMA dense layer run without its kernels or weights"
    );
    let (w, xp) = (weight.as_ptr(), x.as_ptr());
    let mut r = 0;
    while r < rows {
        let take = if rows - r >= 8 { 8 } else { 1 };
        let out = &mut y[r..r + take];
        // SAFETY: the kernels were detected (checked above); the kernel reads rows
        // r … r + take − 1 of `n` values of `weight` and `n` values of `x`, inside the
        // sizes checked above.
        unsafe {
            let at = w.add(r * n);
            if take == 8 {
                out.copy_from_slice(&rows_of::<8>(at, n, xp, n));
            } else {
                out[0] = rows_of::<1>(at, n, xp, n)[0];
            }
        }
        r += take;
    }
}

/// `tanh` on 8 lanes, as [`crate::ops::tanh`] (for its accuracy test).
#[cfg(test)]
pub(super) fn tanh_lanes(x: &[f32; 8]) -> [f32; 8] {
    assert!(Kernels::Avx2.is_available());
    let mut out = [0.0f32; 8];
    // SAFETY: the kernels were detected (checked above); reads and writes 8 values
    // of arrays of 8.
    unsafe { tanh_store(x.as_ptr(), out.as_mut_ptr()) };
    out
}
