//! The kernels. Every function here requires AVX-512F (callers check) and raw
//! pointers valid for the ranges their callers checked.
#![allow(unsafe_code)] // std::arch kernels; each unsafe block says why it is sound
#![allow(clippy::needless_range_loop)] // register blocks read best indexed
use std::arch::x86_64::*;

use super::{BlockKind, CSpot, Kernels, MAX_NX, MapSize, Packing, Shape, Spot};
use crate::ops::{TANH_CLAMP, TANH_P, TANH_Q};

/// `tanh` as the rational function of [`crate::ops::tanh`], with the division done as a
/// reciprocal estimate and one Newton step (about 1 ulp).
#[inline]
#[target_feature(enable = "avx512f")]
fn tanh16(x: __m512) -> __m512 {
    let s = _mm512_set1_ps;
    let x = _mm512_min_ps(_mm512_max_ps(x, s(-TANH_CLAMP)), s(TANH_CLAMP));
    let x2 = _mm512_mul_ps(x, x);
    let mut p = s(TANH_P[0]);
    for c in &TANH_P[1..] {
        p = _mm512_fmadd_ps(x2, p, s(*c));
    }
    let p = _mm512_mul_ps(x, p);
    let mut q = s(TANH_Q[0]);
    for c in &TANH_Q[1..] {
        q = _mm512_fmadd_ps(x2, q, s(*c));
    }
    let r = _mm512_rcp14_ps(q);
    let r = _mm512_mul_ps(r, _mm512_fnmadd_ps(q, r, s(2.0)));
    _mm512_mul_ps(p, r)
}

/// [`tanh16`] from and to memory (for the accuracy test).
#[cfg(test)]
#[target_feature(enable = "avx512f")]
#[cfg(test)]
unsafe fn tanh_store(x: *const f32, y: *mut f32) {
    // SAFETY: the caller passes 16 readable and 16 writable values.
    unsafe { _mm512_storeu_ps(y, tanh16(_mm512_loadu_ps(x))) }
}

/// The lowest `n` of 16 lanes.
#[inline]
fn lanes(n: usize) -> __mmask16 {
    if n >= 16 { 0xffff } else { (1u16 << n) - 1 }
}

/// A spatial layer: `[C][H][W]` in (padded), pooled `[O][H/2][W/2]` out.
#[target_feature(enable = "avx512f")]
unsafe fn spatial_layer(l: &Packing, g: MapSize, x: *const f32, y: *mut f32) {
    debug_assert!(l.kind == BlockKind::Spatial && l.pool);
    let w = g.cols;
    let (or, oc) = l.conv_out(g);
    let (ph, pw) = (or / 2, oc / 2);
    let nvec = (2 * pw).div_ceil(16);
    let shape = Shape {
        plane: g.rows * w,
        w,
        k: l.kernel,
        c: l.inputs,
        plane_out: ph * pw,
    };
    for py in 0..ph {
        let mut seg = 0;
        while seg < nvec {
            let nx = (nvec - seg).min(MAX_NX);
            let x0 = 16 * seg;
            for b in &l.blocks {
                // SAFETY: the block reads rows 2·py … 2·py + k of every channel, from
                // column x0 to x0 + 16·nx + k − 2, within the caller's `input_len()`
                // (the padding covers the last row's overhang); its stores are masked
                // to the pooled map.
                unsafe {
                    let at = Spot {
                        x: x.add(2 * py * w + x0),
                        w: l.weights.as_ptr().add(b.weights),
                        b: l.bias.as_ptr().add(b.bias),
                        y: y.add(b.first * ph * pw + py * pw + x0 / 2),
                        valid: pw - x0 / 2,
                    };
                    spatial_dispatch(nx, b.count, &shape, &at);
                }
            }
            seg += MAX_NX;
        }
    }
}

#[target_feature(enable = "avx512f")]
unsafe fn spatial_dispatch(nx: usize, ob: usize, s: &Shape, at: &Spot) {
    // SAFETY: as the caller's.
    unsafe {
        dispatch!(
            spatial_block,
            (nx, ob),
            [
                (4, 1),
                (4, 2),
                (4, 3),
                (3, 1),
                (3, 2),
                (3, 3),
                (3, 4),
                (2, 1),
                (2, 2),
                (2, 3),
                (2, 4),
                (2, 5),
                (2, 6),
                (1, 1),
                (1, 2),
                (1, 3),
                (1, 4),
                (1, 5),
                (1, 6),
            ],
            (s, at)
        )
    }
}

/// Two conv rows × `NX` vectors of 16 pixels × `OB` output channels, then |·|, the 2 × 2
/// max-pool and tanh, stored into `OB` pooled rows.
#[target_feature(enable = "avx512f")]
unsafe fn spatial_block<const NX: usize, const OB: usize>(s: &Shape, at: &Spot) {
    let mut acc = [[[_mm512_setzero_ps(); NX]; 2]; OB];
    // SAFETY (whole body): reads and writes within the ranges the caller checked.
    unsafe {
        for (o, a) in acc.iter_mut().enumerate() {
            let b = _mm512_set1_ps(*at.b.add(o));
            *a = [[b; NX]; 2];
        }
        let mut wp = at.w;
        for ci in 0..s.c {
            let xc = at.x.add(ci * s.plane);
            for ky in 0..s.k {
                let r0 = xc.add(ky * s.w);
                for kx in 0..s.k {
                    let p0 = r0.add(kx);
                    let p1 = p0.add(s.w);
                    // The weights first, then one pair of input vectors at a time:
                    // 2·NX·OB accumulators + OB weights + 2 inputs fit the registers.
                    let mut wv = [_mm512_setzero_ps(); OB];
                    for (o, w) in wv.iter_mut().enumerate() {
                        *w = _mm512_set1_ps(*wp.add(o));
                    }
                    for v in 0..NX {
                        let v0 = _mm512_loadu_ps(p0.add(16 * v));
                        let v1 = _mm512_loadu_ps(p1.add(16 * v));
                        for o in 0..OB {
                            acc[o][0][v] = _mm512_fmadd_ps(v0, wv[o], acc[o][0][v]);
                            acc[o][1][v] = _mm512_fmadd_ps(v1, wv[o], acc[o][1][v]);
                        }
                    }
                    wp = wp.add(OB);
                }
            }
        }
        let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        let plane_out = s.plane_out;
        for (o, a) in acc.iter().enumerate() {
            let mut m = [_mm512_setzero_ps(); NX];
            for v in 0..NX {
                m[v] = _mm512_max_ps(_mm512_abs_ps(a[0][v]), _mm512_abs_ps(a[1][v]));
            }
            let mut v = 0;
            while v < NX {
                let lo = m[v];
                let hi = if v + 1 < NX {
                    m[v + 1]
                } else {
                    _mm512_setzero_ps()
                };
                let pooled = _mm512_max_ps(
                    _mm512_permutex2var_ps(lo, even, hi),
                    _mm512_permutex2var_ps(lo, odd, hi),
                );
                let col = 8 * v;
                if col < at.valid {
                    let t = tanh16(pooled);
                    _mm512_mask_storeu_ps(at.y.add(o * plane_out + col), lanes(at.valid - col), t);
                }
                v += 2;
            }
        }
    }
}

/// A channel layer: `[C][H][W]` in, `[O][H'][W']` out (pooled or not).
#[target_feature(enable = "avx512f")]
unsafe fn channel_layer(l: &Packing, g: MapSize, x: *const f32, y: *mut f32) {
    debug_assert!(l.kind == BlockKind::Channel);
    let w = g.cols;
    let (or, oc) = l.conv_out(g);
    let (oh, ow) = if l.pool { (or / 2, oc / 2) } else { (or, oc) };
    let plane_out = oh * ow;
    let shape = CShape {
        plane: g.rows * w,
        w,
        k: l.kernel,
        c: l.inputs,
        ow,
        outputs: l.outputs,
        scatter: _mm512_mullo_epi32(
            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
            _mm512_set1_epi32(plane_out as i32),
        ),
        plane_out,
    };
    for b in &l.blocks {
        // SAFETY (the loops): a block reads the k × k windows of its own output pixels,
        // all inside the input map, and scatters into its channels' planes of the
        // output map, lanes past the last channel masked off.
        let at = |y0: usize, x0: usize| CSpot::new(l, b, (x, y), w, (y0, x0));
        if l.pool {
            for py in 0..oh {
                let mut x0 = 0;
                // Pixels a row of the block: 24 accumulators where wide.
                let max_rw = if l.wide { 12 / b.count } else { 6 };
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
                                (1, 2, 8, true),
                                (1, 2, 10, true),
                                (1, 2, 12, true),
                                (2, 2, 2, true),
                                (2, 2, 4, true),
                                (2, 2, 6, true),
                                (3, 2, 2, true),
                                (3, 2, 4, true),
                            ],
                            (&shape, &at(2 * py, x0))
                        )
                    }
                    x0 += rw;
                }
            }
        } else {
            let mut y0 = 0;
            while y0 < oh {
                let rh = (oh - y0).min(2);
                let mut x0 = 0;
                while x0 < ow {
                    let rw = (ow - x0).min(4);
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
                                (1, 2, 1, false),
                                (1, 2, 2, false),
                                (1, 2, 3, false),
                                (1, 2, 4, false),
                                (2, 1, 1, false),
                                (2, 1, 2, false),
                                (2, 1, 3, false),
                                (2, 1, 4, false),
                                (2, 2, 1, false),
                                (2, 2, 2, false),
                                (2, 2, 3, false),
                                (2, 2, 4, false),
                                (3, 1, 1, false),
                                (3, 1, 2, false),
                                (3, 1, 3, false),
                                (3, 1, 4, false),
                                (3, 2, 1, false),
                                (3, 2, 2, false),
                                (3, 2, 3, false),
                                (3, 2, 4, false),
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

struct CShape {
    plane: usize,
    w: usize,
    k: usize,
    c: usize,
    /// Output row width and plane.
    ow: usize,
    plane_out: usize,
    outputs: usize,
    /// Lane i's offset in the output: i planes.
    scatter: __m512i,
}

/// `RH` rows × `RW` pixels × `OV` vectors of 16 output channels; with `POOL`, |·|,
/// the 2 × 2 max-pool (RH = 2) and tanh, else tanh; scattered into the output planes.
#[target_feature(enable = "avx512f")]
unsafe fn channel_block<const OV: usize, const RH: usize, const RW: usize, const POOL: bool>(
    s: &CShape,
    at: &CSpot,
) {
    // SAFETY (whole body): reads and writes within the ranges the caller checked.
    unsafe {
        let mut bias = [_mm512_setzero_ps(); OV];
        for (v, b) in bias.iter_mut().enumerate() {
            *b = _mm512_loadu_ps(at.b.add(16 * v));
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
                    let mut wv = [_mm512_setzero_ps(); OV];
                    for (v, w) in wv.iter_mut().enumerate() {
                        *w = _mm512_loadu_ps(wp.add(16 * v));
                    }
                    wp = wp.add(16 * OV);
                    for r in 0..RH {
                        for j in 0..RW {
                            let b = _mm512_set1_ps(*rows[r].add(j + kx));
                            for v in 0..OV {
                                acc[r][j][v] = _mm512_fmadd_ps(wv[v], b, acc[r][j][v]);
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
                    let m = _mm512_max_ps(
                        _mm512_max_ps(
                            _mm512_abs_ps(a[0][2 * j][v]),
                            _mm512_abs_ps(a[0][2 * j + 1][v]),
                        ),
                        _mm512_max_ps(
                            _mm512_abs_ps(a[1][2 * j][v]),
                            _mm512_abs_ps(a[1][2 * j + 1][v]),
                        ),
                    );
                    scatter(s, at, v, pos, tanh16(m));
                }
            }
        } else {
            for (r, row) in acc.iter().enumerate() {
                for (j, a) in row.iter().enumerate() {
                    let pos = (at.y0 + r) * s.ow + at.x0 + j;
                    for (v, z) in a.iter().enumerate() {
                        scatter(s, at, v, pos, tanh16(*z));
                    }
                }
            }
        }
    }
}

/// Vector `v` of a channel block's output pixel `pos`, into its 16 channels' planes.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn scatter(s: &CShape, at: &CSpot, v: usize, pos: usize, t: __m512) {
    let ch = at.first + 16 * v;
    if ch < s.outputs {
        // SAFETY: channels ch … outputs − 1 of pixel pos are inside the output map.
        unsafe {
            _mm512_mask_i32scatter_ps::<4>(
                at.y.add(ch * s.plane_out + pos),
                lanes(s.outputs - ch),
                s.scatter,
                t,
            );
        }
    }
}

/// `Σ_i w[r·stride + i]·x[i]` for the `R` rows `r` from `w`, of `n` values each.
#[target_feature(enable = "avx512f")]
unsafe fn rows_of<const R: usize>(
    w: *const f32,
    stride: usize,
    x: *const f32,
    n: usize,
) -> [f32; R] {
    let mut acc = [_mm512_setzero_ps(); R];
    let full = n / 16;
    // SAFETY: R rows of n values from w, n values of x (the tail masked).
    unsafe {
        for i in 0..full {
            let xv = _mm512_loadu_ps(x.add(16 * i));
            for (r, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(_mm512_loadu_ps(w.add(r * stride + 16 * i)), xv, *a);
            }
        }
        if !n.is_multiple_of(16) {
            let m = lanes(n % 16);
            let xv = _mm512_maskz_loadu_ps(m, x.add(16 * full));
            for (r, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(
                    _mm512_maskz_loadu_ps(m, w.add(r * stride + 16 * full)),
                    xv,
                    *a,
                );
            }
        }
    }
    let mut out = [0.0f32; R];
    for (o, a) in out.iter_mut().zip(&acc) {
        *o = _mm512_reduce_add_ps(*a);
    }
    out
}

/// `p` on an input map of `g` (checked here: the kernels detected, the blocks ones this file
/// has, the buffers large enough).
pub(super) fn layer(p: &Packing, g: MapSize, input: &[f32], output: &mut [f32]) {
    assert!(
        p.kernels == Kernels::Avx512
            && Kernels::Avx512.is_available()
            && p.runs_on(g)
            && input.len() >= p.input_len(g)
            && output.len() >= p.output_len(g),
        "a AVX-512F layer run with the wrong packing or buffers"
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
        Kernels::Avx512.is_available() && weight.len() >= rows * n,
        "a AVX-512F dense layer run without its kernels or weights"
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

/// `tanh` on 16 lanes, as [`crate::ops::tanh`] (for its accuracy test).
#[cfg(test)]
pub(super) fn tanh_lanes(x: &[f32; 16]) -> [f32; 16] {
    assert!(Kernels::Avx512.is_available());
    let mut out = [0.0f32; 16];
    // SAFETY: the kernels were detected (checked above); reads and writes 16 values
    // of arrays of 16.
    unsafe { tanh_store(x.as_ptr(), out.as_mut_ptr()) };
    out
}
