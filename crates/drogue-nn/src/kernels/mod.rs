//! Direct convolutions for batch-1 inference, chosen at run time: AVX-512 ([`avx512`]) or
//! AVX2 + FMA ([`avx2`]) register blocks, the only files of the workspace's networks with
//! `unsafe` code (with `matmul`'s one call into the gemm crate).
//!
//! Every activation is stored channel-major (`[C][H][W]`), as on the training path. The
//! convolutions are direct, in register blocks sized for the layers:
//!
//! * *spatial* blocks (wide maps) put 16 neighbouring output pixels of a row in a vector,
//!   two rows (one pooling window high) and up to four vectors wide, for up to six output
//!   channels, each weight broadcast;
//! * *channel* blocks (small maps) put 16 output channels in a vector, for up to 2 × 6
//!   pixels, each input pixel broadcast.
//!
//! The AVX2 kernels (CPUs without AVX-512: 16 vector registers of 8 lanes) have smaller
//! blocks: spatial ones of two rows × 8 pixels × up to 6 channels, channel ones of 8 output
//! channels a vector, 2 vectors × 2 × 2 pixels pooled or 2 × 2 × 3 unpooled (at most 12
//! accumulators), whose vectors are stored lane by lane (AVX2 has no scatter).
//!
//! Each block ends in the fused stage: bias (the accumulators start from it), |·|, 2 × 2
//! max-pooling, then tanh of the pooled values only — tanh is odd and increasing, so
//! `max |tanh z| = tanh max |z|` and a quarter of the tanh evaluations are needed. Dense
//! layers are matrix–vector products over rows of eight ([`dense`]).
//!
//! A [`Packing`] holds one convolution's weights laid out for one kind of block, a
//! [`MapSize`] the input map's size at run time, so any map shape runs: the landmark
//! networks (drogue-landmarks) and the drogue detector (drogue-detect) pack their layers
//! here, each into a [`FastCache`] of its own.

use std::fmt;
use std::sync::{Arc, OnceLock};

use crate::error::NnError;

/// Which kernels a batch-1 inference path runs (more may come: match with a wildcard arm).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Kernels {
    /// Direct convolutions fused with |·|, pooling and tanh, on AVX-512F (x86_64).
    Avx512,
    /// The same direct convolutions in 8-lane vectors, on AVX2 and FMA (for x86_64 CPUs
    /// without AVX-512).
    Avx2,
    /// The training path's forward pass (im2col and the gemm crate): any CPU.
    Portable,
}

impl Kernels {
    /// The fastest kernels this CPU runs (checked at run time).
    ///
    /// ```
    /// let k = drogue_nn::Kernels::detect();
    /// assert!(k.is_available());
    /// ```
    pub fn detect() -> Self {
        [Kernels::Avx512, Kernels::Avx2]
            .into_iter()
            .find(|k| k.is_available())
            .unwrap_or(Kernels::Portable)
    }

    /// The direct-convolution kernels this CPU runs, fastest first (none: only
    /// [`Kernels::Portable`]).
    ///
    /// ```
    /// let fast = drogue_nn::Kernels::simd_available();
    /// assert!(fast.iter().all(|k| k.is_available() && *k != drogue_nn::Kernels::Portable));
    /// ```
    pub fn simd_available() -> Vec<Kernels> {
        [Kernels::Avx512, Kernels::Avx2]
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }

    /// What the CPU needs for these kernels, for messages.
    ///
    /// ```
    /// assert_eq!(drogue_nn::Kernels::Avx2.requires(), "AVX2 and FMA");
    /// ```
    pub fn requires(self) -> &'static str {
        match self {
            Kernels::Avx512 => "AVX-512F",
            Kernels::Avx2 => "AVX2 and FMA",
            Kernels::Portable => "nothing",
        }
    }

    /// The error for kernels this CPU does not run.
    pub fn unavailable(self) -> NnError {
        NnError::Config(format!(
            "this CPU has no {}: use Kernels::detect() or Kernels::Portable",
            self.requires()
        ))
    }

    /// The slot of these kernels' packed weights in a [`FastCache`] (`None`: portable).
    fn slot(self) -> Option<usize> {
        match self {
            Kernels::Avx512 => Some(0),
            Kernels::Avx2 => Some(1),
            Kernels::Portable => None,
        }
    }

    /// Whether this CPU runs these kernels.
    ///
    /// ```
    /// assert!(drogue_nn::Kernels::Portable.is_available());
    /// ```
    pub fn is_available(self) -> bool {
        match self {
            Kernels::Portable => true,
            Kernels::Avx512 => avx512_detected(),
            Kernels::Avx2 => avx2_detected(),
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx512_detected() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

#[cfg(target_arch = "x86_64")]
fn avx2_detected() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx512_detected() -> bool {
    false
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_detected() -> bool {
    false
}

/// A model's packed weights, one slot per SIMD kernel set, each built on first use (only
/// where its kernels run) and shared by the model's clones; every method that can change
/// a weight drops them (the landmark network's and the detector's).
pub struct FastCache<T>([OnceLock<Option<Arc<T>>>; 2]);

impl<T> Clone for FastCache<T> {
    fn clone(&self) -> Self {
        Self(self.0.clone())
    }
}

impl<T> Default for FastCache<T> {
    fn default() -> Self {
        Self([OnceLock::new(), OnceLock::new()])
    }
}

impl<T> FastCache<T> {
    /// Drop every packed copy (a weight changed).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The packed weights for `kernels`, built by `pack` on first use (`None`: portable
    /// kernels, or ones that do not run here).
    pub fn get_or(&self, kernels: Kernels, pack: impl FnOnce() -> Option<T>) -> Option<&Arc<T>> {
        let slot = self.0.get(kernels.slot()?)?;
        slot.get_or_init(|| pack().map(Arc::new)).as_ref()
    }

    /// Whether any packed weights are built.
    pub fn is_built(&self) -> bool {
        self.0.iter().any(|s| matches!(s.get(), Some(Some(_))))
    }
}

impl<T> PartialEq for FastCache<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<T> fmt::Debug for FastCache<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = |s: &OnceLock<Option<Arc<T>>>| match s.get() {
            None => "not built",
            Some(None) => "unavailable",
            Some(Some(_)) => "packed",
        };
        write!(
            f,
            "FastCache(AVX-512 {}, AVX2 {})",
            state(&self.0[0]),
            state(&self.0[1])
        )
    }
}

/// Floats after every buffer a spatial block reads, for its vectors that reach past the
/// last row (their lanes are discarded).
pub const PAD: usize = 128;

/// Spatial blocks are at most this many vectors of 16 pixels wide.
pub const MAX_NX: usize = 4;

/// Output channels of a spatial block, by its width in vectors (two rows × `nx` vectors ×
/// channels accumulators, at most 24 of the 32 vector registers).
pub fn spatial_channels(nx: usize) -> usize {
    match nx {
        4 => 3,
        3 => 4,
        _ => 6,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
/// How a convolution's outputs are blocked in registers (see the module notes).
pub enum BlockKind {
    /// Neighbouring output pixels of a row in a vector (wide maps).
    Spatial,
    /// Output channels in a vector (small maps).
    Channel,
}

/// A run of output channels packed together: `count` channels (spatial) or vectors of 16
/// (channel; 8 on AVX2) from `first`, weights from `weights`, biases from `bias`.
#[derive(Debug, Clone, Copy)]
struct Block {
    first: usize,
    count: usize,
    weights: usize,
    bias: usize,
}

/// A convolution's weights packed for one kind of kernel (no map size: [`MapSize`] gives
/// it at run time).
#[derive(Debug)]
pub struct Packing {
    /// The SIMD kernels it is packed for (never [`Kernels::Portable`]); spatial blocks are
    /// AVX-512 only.
    kernels: Kernels,
    kind: BlockKind,
    /// Input channels, output channels, kernel side.
    inputs: usize,
    outputs: usize,
    kernel: usize,
    pool: bool,
    /// AVX-512 channel blocks only: pooled blocks of up to three vectors of channels and
    /// `24 / (2 · vectors)` pixels a row (24 accumulators), else two vectors and 6 pixels.
    wide: bool,
    weights: Vec<f32>,
    bias: Vec<f32>,
    blocks: Vec<Block>,
}

/// A convolution's input map: `rows × cols` per channel (any shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapSize {
    /// Rows of each channel.
    pub rows: usize,
    /// Columns of each channel.
    pub cols: usize,
}

/// Vectors of channels in an AVX2 channel block (at most 12 accumulators: 2 vectors ×
/// 2 × 3 pixels, or 1 × 2 × 6; with 3 vectors × 2 × 2 the 16 registers overflow and the
/// compiler spills in the inner loop).
const AVX2_VECTORS: usize = 2;

/// Output channels of an AVX2 spatial block: two rows × one vector of 8 pixels × 6
/// channels is 12 accumulators, with the two input vectors and a weight, 15 registers.
pub const AVX2_SPATIAL_CHANNELS: usize = 6;

/// An AVX2 spatial packing's channels a block for `o` outputs: as even as blocks of at
/// most [`AVX2_SPATIAL_CHANNELS`] allow (20 as 5 + 5 + 5 + 5, not 6 + 6 + 6 + 2).
pub fn avx2_spatial_per(o: usize) -> usize {
    let blocks = o.div_ceil(AVX2_SPATIAL_CHANNELS).max(1);
    o.div_ceil(blocks).max(1)
}

impl Packing {
    /// `weight[O][C·k·k]`, `bias[O]` packed for `kind` on `kernels`; a spatial packing
    /// puts `per` channels in a block (at most [`spatial_channels`] of the widest block it
    /// will run), an AVX-512 channel packing with `per == 3` is [`Packing::wide`] where
    /// pooled (the detector's), any other `per` the landmark networks' plan; an AVX2
    /// channel packing is blocks of [`AVX2_VECTORS`] (`per` unused), an AVX2 spatial one
    /// blocks of `per` ≤ [`AVX2_SPATIAL_CHANNELS`] channels.
    pub fn new(
        conv: (&[f32], &[f32]),
        (c, o, k): (usize, usize, usize),
        (kind, kernels): (BlockKind, Kernels),
        pool: bool,
        per: usize,
    ) -> Self {
        let avx2 = kernels == Kernels::Avx2;
        let lanes = if avx2 { 8 } else { 16 };
        let (weight, conv_bias) = conv;
        let taps = c * k * k;
        let mut weights = Vec::new();
        let mut bias = Vec::new();
        let mut blocks = Vec::new();
        match kind {
            BlockKind::Spatial => {
                // [block][c][ky][kx][channel of the block]
                let mut first = 0;
                while first < o {
                    let count = per.min(o - first);
                    blocks.push(Block {
                        first,
                        count,
                        weights: weights.len(),
                        bias: first,
                    });
                    for t in 0..taps {
                        for j in 0..count {
                            weights.push(weight[(first + j) * taps + t]);
                        }
                    }
                    first += count;
                }
                bias.extend_from_slice(conv_bias);
            }
            BlockKind::Channel => {
                // [block][c][ky][kx][lanes × vectors of the block], zero past the last
                // channel.
                let per = match (avx2, pool && per != 3) {
                    (true, _) => AVX2_VECTORS,
                    (false, true) => 2,
                    (false, false) => 3,
                };
                let nvec = o.div_ceil(lanes);
                let mut v = 0;
                while v < nvec {
                    let count = per.min(nvec - v);
                    let first = lanes * v;
                    blocks.push(Block {
                        first,
                        count,
                        weights: weights.len(),
                        bias: bias.len(),
                    });
                    for t in 0..taps {
                        for lane in 0..lanes * count {
                            let ch = first + lane;
                            weights.push(if ch < o { weight[ch * taps + t] } else { 0.0 });
                        }
                    }
                    for lane in 0..lanes * count {
                        let ch = first + lane;
                        bias.push(if ch < o { conv_bias[ch] } else { 0.0 });
                    }
                    v += count;
                }
            }
        }
        Self {
            kernels,
            kind,
            inputs: c,
            outputs: o,
            kernel: k,
            pool,
            wide: !avx2 && kind == BlockKind::Channel && pool && per == 3,
            weights,
            bias,
            blocks,
        }
    }

    /// Convolution output (rows, columns) of an input map, before pooling.
    pub fn conv_out(&self, g: MapSize) -> (usize, usize) {
        (g.rows + 1 - self.kernel, g.cols + 1 - self.kernel)
    }

    /// Values of the output map.
    pub fn output_len(&self, g: MapSize) -> usize {
        let (r, c) = self.conv_out(g);
        if self.pool {
            self.outputs * (r / 2) * (c / 2)
        } else {
            self.outputs * r * c
        }
    }

    /// Values the kernels may read from the input buffer.
    pub fn input_len(&self, g: MapSize) -> usize {
        self.inputs * g.rows * g.cols
            + match self.kind {
                // A vector's overhang past the last row (16 lanes or 8).
                BlockKind::Spatial => 16 + self.kernel,
                BlockKind::Channel => 0,
            }
    }

    /// Whether the kernels run this packing on `g` (the map fits the kernel, and a
    /// spatial block's channels fit its registers).
    pub fn runs_on(&self, g: MapSize) -> bool {
        if g.rows < self.kernel || g.cols < self.kernel {
            return false;
        }
        let (r, c) = self.conv_out(g);
        match self.kind {
            BlockKind::Spatial => {
                let most = match self.kernels {
                    Kernels::Avx2 => AVX2_SPATIAL_CHANNELS,
                    _ => spatial_channels((2 * (c / 2)).div_ceil(16).min(MAX_NX)),
                };
                self.pool && r >= 2 && c >= 2 && self.blocks.iter().all(|b| b.count <= most)
            }
            BlockKind::Channel => {
                let per = match self.kernels {
                    Kernels::Avx2 => AVX2_VECTORS,
                    _ if self.pool && !self.wide => 2,
                    _ => 3,
                };
                self.blocks.iter().all(|b| b.count <= per)
            }
        }
    }
}

/// The kernel kind on `kernels` for a convolution output of `cols` columns: spatial
/// blocks for wide, pooled maps (from 24 columns on AVX-512, [`AVX2_SPATIAL_MIN_COLS`] on
/// AVX2), channel blocks otherwise.
pub fn kind_for(kernels: Kernels, pool: bool, cols: usize) -> BlockKind {
    let wide = match kernels {
        Kernels::Avx2 => AVX2_SPATIAL_MIN_COLS,
        _ => 24,
    };
    if pool && cols >= wide {
        BlockKind::Spatial
    } else {
        BlockKind::Channel
    }
}

/// Convolution output columns from which a pooled AVX2 layer runs on spatial blocks (the
/// landmark networks' conv1 and conv2; conv3 on spatial blocks measured slower:
/// docs/CHOICES.md).
const AVX2_SPATIAL_MIN_COLS: usize = 16;

impl Packing {
    /// The packed convolution with its fused stage on an input map of `g`, `input` at
    /// least [`Packing::input_len`] values, `output` at least [`Packing::output_len`].
    ///
    /// # Panics
    ///
    /// Where the buffers are too small or the packing does not run on `g`
    /// ([`Packing::runs_on`]): a caller's sizing bug, never a user's input.
    pub fn run(&self, g: MapSize, input: &[f32], output: &mut [f32]) {
        assert!(
            self.runs_on(g)
                && input.len() >= self.input_len(g)
                && output.len() >= self.output_len(g),
            "inference buffers too small for the layer"
        );
        match self.kernels {
            #[cfg(target_arch = "x86_64")]
            Kernels::Avx512 => avx512::layer(self, g, input, output),
            #[cfg(target_arch = "x86_64")]
            Kernels::Avx2 => avx2::layer(self, g, input, output),
            _ => unreachable!("a packing exists only for detected SIMD kernels"),
        }
    }
}

/// `y = W·x + b` for a row-major `W` of `y.len()` rows of `x.len()` values, on SIMD
/// `kernels` (ones this CPU runs: a packing's).
///
/// # Panics
///
/// Where `weight` or `bias` is smaller than `y` and `x` need, or `kernels` do not run here.
///
/// ```
/// use drogue_nn::kernels::dense;
/// let k = drogue_nn::Kernels::detect();
/// if k != drogue_nn::Kernels::Portable {
///     let mut y = [0.0; 2];
///     dense(k, &[1.0, 2.0, 3.0, 4.0], &[0.5, -0.5], &[1.0, 1.0], &mut y);
///     assert_eq!(y, [3.5, 6.5]);
/// }
/// ```
pub fn dense(kernels: Kernels, weight: &[f32], bias: &[f32], x: &[f32], y: &mut [f32]) {
    assert!(
        weight.len() >= y.len() * x.len() && bias.len() >= y.len(),
        "dense layer smaller than its input"
    );
    match kernels {
        #[cfg(target_arch = "x86_64")]
        Kernels::Avx512 => avx512::dense_rows(weight, x, y),
        #[cfg(target_arch = "x86_64")]
        Kernels::Avx2 => avx2::dense_rows(weight, x, y),
        _ => unreachable!("dense runs only on a packing's SIMD kernels"),
    }
    for (v, b) in y.iter_mut().zip(bias) {
        *v += b;
    }
}

/// A call of the register block `$f::<K…>` that the run-time `$key` names, from a list of
/// the blocks a plan makes.
#[cfg(target_arch = "x86_64")]
macro_rules! dispatch {
    ($f:ident, $key:expr, [$(($($k:literal),+)),+ $(,)?], $args:tt) => {
        match $key {
            $( ($($k),+) => $f::<$($k),+> $args, )+
            // The plan (Layer::new) makes only the blocks listed above.
            _ => unreachable!("no kernel for block {:?}", $key),
        }
    };
}

/// A spatial layer's sizes, as its blocks read them (both kernel sets).
#[cfg(target_arch = "x86_64")]
struct Shape {
    plane: usize,
    w: usize,
    k: usize,
    c: usize,
    /// Values of one pooled output plane.
    plane_out: usize,
}

/// Where a spatial block reads and writes.
#[cfg(target_arch = "x86_64")]
struct Spot {
    x: *const f32,
    w: *const f32,
    b: *const f32,
    y: *mut f32,
    /// Pooled columns left in the row from this block's first.
    valid: usize,
}

/// Where a channel block reads and writes.
#[cfg(target_arch = "x86_64")]
struct CSpot {
    /// The input at the block's first pixel (row y0, column x0) of channel 0.
    x: *const f32,
    w: *const f32,
    b: *const f32,
    y: *mut f32,
    first: usize,
    y0: usize,
    x0: usize,
}

#[cfg(target_arch = "x86_64")]
impl CSpot {
    /// Block `b` of `l` at input pixel (`y0`, `x0`) of a map `w` columns wide, input `x`
    /// and output `y` (the pointers are only offset here, not read).
    fn new(
        l: &Packing,
        b: &Block,
        (x, y): (*const f32, *mut f32),
        w: usize,
        (y0, x0): (usize, usize),
    ) -> Self {
        Self {
            x: x.wrapping_add(y0 * w + x0),
            w: l.weights.as_ptr().wrapping_add(b.weights),
            b: l.bias.as_ptr().wrapping_add(b.bias),
            y,
            first: b.first,
            y0,
            x0,
        }
    }
}

// After the `dispatch` macro, which they use.
#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops;

    use crate::ops::max_abs_difference as worst;

    /// A valid `k × k` convolution, tanh, then |·| and the 2 × 2 max-pool (floor) where
    /// `pool`, in scalars: `[C][rows][cols]` in, `[O][..][..]` out.
    fn reference_conv(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        (c, o, k): (usize, usize, usize),
        (rows, cols): (usize, usize),
        pool: bool,
    ) -> Vec<f32> {
        let (or, oc) = (rows + 1 - k, cols + 1 - k);
        let mut z = vec![0.0f32; o * or * oc];
        for oi in 0..o {
            for y in 0..or {
                for xx in 0..oc {
                    let mut s = b[oi];
                    for ci in 0..c {
                        for ky in 0..k {
                            for kx in 0..k {
                                s += w[((oi * c + ci) * k + ky) * k + kx]
                                    * x[(ci * rows + y + ky) * cols + xx + kx];
                            }
                        }
                    }
                    z[(oi * or + y) * oc + xx] = ops::tanh(s);
                }
            }
        }
        if !pool {
            return z;
        }
        let (ph, pw) = (or / 2, oc / 2);
        let mut out = vec![0.0f32; o * ph * pw];
        for oi in 0..o {
            for y in 0..ph {
                for xx in 0..pw {
                    let at =
                        |dy: usize, dx: usize| z[(oi * or + 2 * y + dy) * oc + 2 * xx + dx].abs();
                    out[(oi * ph + y) * pw + xx] =
                        at(0, 0).max(at(0, 1)).max(at(1, 0)).max(at(1, 1));
                }
            }
        }
        out
    }

    #[test]
    fn every_block_kind_runs_rectangular_maps() {
        let simd = Kernels::simd_available();
        // (rows, cols): wide, tall, odd either way, a spatial segment of one vector.
        let sizes = [(30, 70), (57, 41), (26, 36), (41, 100), (9, 27), (33, 19)];
        for (i, &(c, o)) in [(4, 16), (5, 17), (16, 32)].iter().enumerate() {
            let w: Vec<f32> = (0..o * c * 9)
                .map(|j| ((j * 37 + i) % 101) as f32 / 300.0 - 0.17)
                .collect();
            let b: Vec<f32> = (0..o).map(|j| (j % 7) as f32 * 0.1 - 0.3).collect();
            for &(rows, cols) in &sizes {
                let g = MapSize { rows, cols };
                let x: Vec<f32> = (0..c * rows * cols + PAD)
                    .map(|j| ((j * 7919) % 997) as f32 / 997.0)
                    .collect();
                for pool in [true, false] {
                    let want = reference_conv(&x, &w, &b, (c, o, 3), (rows, cols), pool);
                    // AVX-512: spatial blocks, the landmark networks' channel blocks, the
                    // detector's; AVX2: spatial blocks of 6 and 5 channels (remainders of
                    // 1 … 4), its one plan of channel blocks.
                    let three = spatial_channels(MAX_NX);
                    for (kind, kernels, per) in [
                        (BlockKind::Spatial, Kernels::Avx512, three),
                        (BlockKind::Channel, Kernels::Avx512, 0),
                        (BlockKind::Channel, Kernels::Avx512, 3),
                        (BlockKind::Spatial, Kernels::Avx2, AVX2_SPATIAL_CHANNELS),
                        (BlockKind::Spatial, Kernels::Avx2, 5),
                        (BlockKind::Channel, Kernels::Avx2, 0),
                    ] {
                        if !simd.contains(&kernels) {
                            continue;
                        }
                        let p = Packing::new((&w, &b), (c, o, 3), (kind, kernels), pool, per);
                        if !p.runs_on(g) {
                            assert!(kind == BlockKind::Spatial && !pool);
                            continue;
                        }
                        let mut y = vec![f32::NAN; p.output_len(g)];
                        p.run(g, &x, &mut y);
                        let d = worst(&y, &want);
                        assert!(
                            d < 1e-5,
                            "{kernels:?} {kind:?}/{per} {c}→{o} {rows}×{cols} pool {pool}: {d}"
                        );
                    }
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_tanh_is_accurate() {
        /// The worst absolute and relative errors of `tanh_n` over [−10, 10) in steps of
        /// 1e-5, `N` lanes a call.
        fn errors<const N: usize>(tanh_n: impl Fn(&[f32; N]) -> [f32; N]) -> (f64, f64) {
            let (mut abs, mut rel) = (0.0f64, 0.0f64);
            let mut x = [0.0f32; N];
            let count = 2_000_000 / N * N;
            for i in 0..count {
                let k = i % N;
                x[k] = (i as f32 - 1_000_000.0) * 1e-5;
                if k == N - 1 {
                    let t = tanh_n(&x);
                    for (a, b) in x.iter().zip(&t) {
                        let exact = f64::from(*a).tanh();
                        let e = (f64::from(*b) - exact).abs();
                        abs = abs.max(e);
                        if exact != 0.0 {
                            rel = rel.max(e / exact.abs());
                        }
                    }
                }
            }
            let t = tanh_n(&[100.0; N]);
            assert!(t.iter().all(|v| (v - 1.0).abs() < 1e-6));
            (abs, rel)
        }
        if Kernels::Avx512.is_available() {
            let (abs, rel) = errors(avx512::tanh_lanes);
            assert!(abs < 6e-7 && rel < 2e-6, "AVX-512: abs {abs:e} rel {rel:e}");
        }
        if Kernels::Avx2.is_available() {
            let (abs, rel) = errors(avx2::tanh_lanes);
            assert!(abs < 6e-7 && rel < 2e-6, "AVX2: abs {abs:e} rel {rel:e}");
        }
    }
}
