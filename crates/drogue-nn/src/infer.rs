//! The batch-1 inference path: the same network and weights as [`Network::forward`], without
//! the training caches, on AVX-512 or AVX2 kernels chosen at run time (the training path
//! elsewhere).
//!
//! Every activation is stored channel-major (`[C][H][W]`), as on the training path, so that
//! the features the heads read are the training path's own feature row and `fc1` reads the
//! network's weights as they are. The convolutions are direct, in register blocks sized for
//! the layers:
//!
//! * *spatial* blocks (conv1, conv2: wide maps) put 16 neighbouring output pixels of a row in
//!   a vector, two rows (one pooling window high) and up to four vectors wide, for up to six
//!   output channels, each weight broadcast;
//! * *channel* blocks (conv3, conv4: small maps) put 16 output channels in a vector, for up
//!   to 2 × 6 pixels, each input pixel broadcast.
//!
//! The AVX2 kernels (CPUs without AVX-512: 16 vector registers of 8 lanes) have smaller
//! blocks: spatial ones of two rows × 8 pixels × up to 6 channels (the landmark networks'
//! wide pooled maps, the detector's conv1), channel ones of 8 output channels a vector, 2
//! vectors × 2 × 2 pixels pooled or 2 × 2 × 3 unpooled (at most 12 accumulators), whose
//! vectors are stored lane by lane (AVX2 has no scatter).
//!
//! Each block ends in the fused stage: bias (the accumulators start from it), |·|, 2 × 2
//! max-pooling, then tanh of the pooled values only — tanh is odd and increasing, so
//! `max |tanh z| = tanh max |z|` and a quarter of the tanh evaluations are needed. The heads
//! are matrix–vector products over rows of eight (`fc1` streams its weights once per crop).
//!
//! The kernels take any map shape (rows × columns: a [`Packing`] holds the weights, a
//! [`Geometry`] the size at run time), so the drogue detector runs on them too
//! ([`run_detector`]: conv1 … conv3 fused as above, conv4 with tanh only, the 1 × 1 head as
//! a plain loop), with its packed weights in a [`FastCache`] of its own.
#![allow(unsafe_code)] // std::arch kernels; each unsafe block says why it is sound

use std::fmt;
use std::sync::{Arc, OnceLock};

use crate::error::{NnError, Result};
use crate::net::{Conv, Network, Workspace};
use crate::ops;

/// Which kernels an [`Inference`] runs (more may come: match with a wildcard arm).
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
    pub(crate) fn unavailable(self) -> NnError {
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

/// One crop at a time through a network: pre-packed weights and buffers allocated once, so
/// that a call allocates nothing (on [`Kernels::Avx512`] and [`Kernels::Avx2`]).
///
/// ```
/// use drogue_nn::{Arch, Inference, NetConfig, Network, Workspace};
/// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
/// let image = vec![0.5f32; 64 * 64];
/// let mut fast = Inference::new(&net);
/// let out = fast.run(&image).unwrap();
/// let reference = net.forward(&image, 1, &mut Workspace::default()).unwrap();
/// assert!(out.iter().zip(&reference.values).all(|(a, b)| (a - b).abs() < 1e-5));
/// ```
pub struct Inference<'a> {
    network: &'a Network,
    packed: Option<Arc<Packed>>,
    buffers: Buffers,
    workspace: Workspace,
    output: Vec<f32>,
}

impl fmt::Debug for Inference<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Inference")
            .field("arch", &self.network.config().arch)
            .field("kernels", &self.kernels())
            .finish()
    }
}

impl<'a> Inference<'a> {
    /// An inference path for `network` on the fastest kernels this CPU runs.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc2)).unwrap();
    /// let fast = drogue_nn::Inference::new(&net);
    /// assert_eq!(fast.kernels(), drogue_nn::Kernels::detect());
    /// ```
    pub fn new(network: &'a Network) -> Self {
        let packed = network.packed(Kernels::detect()).cloned();
        Self::build(network, packed)
    }

    /// An inference path on the given kernels; an error when this CPU does not run them.
    ///
    /// ```
    /// use drogue_nn::{Inference, Kernels};
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc1)).unwrap();
    /// let portable = Inference::with_kernels(&net, Kernels::Portable).unwrap();
    /// assert_eq!(portable.kernels(), Kernels::Portable);
    /// ```
    pub fn with_kernels(network: &'a Network, kernels: Kernels) -> Result<Self> {
        let packed = match kernels {
            Kernels::Portable => None,
            k => Some(network.packed(k).cloned().ok_or_else(|| k.unavailable())?),
        };
        Ok(Self::build(network, packed))
    }

    fn build(network: &'a Network, packed: Option<Arc<Packed>>) -> Self {
        let mut buffers = Buffers::default();
        if let Some(p) = &packed {
            buffers.fit(p);
        }
        Self {
            network,
            packed,
            buffers,
            workspace: Workspace::default(),
            output: vec![f32::NAN; 96],
        }
    }

    /// The kernels this path runs.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc1)).unwrap();
    /// let fast = drogue_nn::Inference::new(&net);
    /// assert!(fast.kernels().is_available());
    /// ```
    pub fn kernels(&self) -> Kernels {
        self.packed
            .as_ref()
            .map_or(Kernels::Portable, |p| p.kernels)
    }

    /// The network's output for one grey `input × input` image (row-major, values in
    /// [0, 1]): 96 normalised values laid out as [`Network::forward`]'s, NaN for the parts
    /// the architecture does not predict.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc2)).unwrap();
    /// let mut fast = drogue_nn::Inference::new(&net);
    /// let out = fast.run(&vec![0.2; 64 * 64]).unwrap();
    /// assert!(out[0].is_nan() && out[32].is_finite()); // SC2 predicts only the rim
    /// assert!(fast.run(&[0.0; 10]).is_err());
    /// ```
    pub fn run(&mut self, image: &[f32]) -> Result<&[f32]> {
        let side = self.network.config().input;
        if image.len() != side * side {
            return Err(NnError::Shape(format!(
                "{} input values for one {side}×{side} image",
                image.len()
            )));
        }
        match &self.packed {
            Some(p) => {
                self.output.fill(f32::NAN);
                run_packed(self.network, p, &mut self.buffers, image, &mut self.output);
            }
            None => {
                let out = self.network.forward_gemm(image, 1, &mut self.workspace)?;
                self.output.copy_from_slice(&out.values);
            }
        }
        Ok(&self.output)
    }
}

/// A network's packed weights, one slot per SIMD kernel set, each built on first use (only
/// where its kernels run) and shared by the network's clones; every method that can change
/// a weight drops them. The detector keeps one too (`FastCache<DetectorPacked>`).
pub(crate) struct FastCache<T = Packed>([OnceLock<Option<Arc<T>>>; 2]);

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
    pub(crate) fn reset(&mut self) {
        *self = Self::default();
    }

    /// The packed weights for `kernels`, built by `pack` on first use (`None`: portable
    /// kernels, or ones that do not run here).
    pub(crate) fn get_or(
        &self,
        kernels: Kernels,
        pack: impl FnOnce() -> Option<T>,
    ) -> Option<&Arc<T>> {
        let slot = self.0.get(kernels.slot()?)?;
        slot.get_or_init(|| pack().map(Arc::new)).as_ref()
    }

    /// Whether any packed weights are built.
    #[cfg(test)]
    pub(crate) fn is_built(&self) -> bool {
        self.0.iter().any(|s| matches!(s.get(), Some(Some(_))))
    }
}

impl FastCache<Packed> {
    pub(crate) fn get(&self, network: &Network, kernels: Kernels) -> Option<&Arc<Packed>> {
        self.get_or(kernels, || Packed::new(network, kernels))
    }
}

/// A cache, not part of the network's value.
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
const PAD: usize = 128;

/// Spatial blocks are at most this many vectors of 16 pixels wide.
const MAX_NX: usize = 4;

/// Output channels of a spatial block, by its width in vectors (two rows × `nx` vectors ×
/// channels accumulators, at most 24 of the 32 vector registers).
fn spatial_channels(nx: usize) -> usize {
    match nx {
        4 => 3,
        3 => 4,
        _ => 6,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Spatial,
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

/// A convolution's weights packed for one kind of kernel (no map size: [`Geometry`] gives
/// it at run time).
#[derive(Debug)]
struct Packing {
    /// The SIMD kernels it is packed for (never [`Kernels::Portable`]); spatial blocks are
    /// AVX-512 only.
    kernels: Kernels,
    kind: Kind,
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
struct Geometry {
    rows: usize,
    cols: usize,
}

/// Vectors of channels in an AVX2 channel block (at most 12 accumulators: 2 vectors ×
/// 2 × 3 pixels, or 1 × 2 × 6; with 3 vectors × 2 × 2 the 16 registers overflow and the
/// compiler spills in the inner loop).
const AVX2_VECTORS: usize = 2;

/// Output channels of an AVX2 spatial block: two rows × one vector of 8 pixels × 6
/// channels is 12 accumulators, with the two input vectors and a weight, 15 registers.
const AVX2_SPATIAL_CHANNELS: usize = 6;

/// An AVX2 spatial packing's channels a block for `o` outputs: as even as blocks of at
/// most [`AVX2_SPATIAL_CHANNELS`] allow (20 as 5 + 5 + 5 + 5, not 6 + 6 + 6 + 2).
fn avx2_spatial_per(o: usize) -> usize {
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
    fn new(
        conv: (&[f32], &[f32]),
        (c, o, k): (usize, usize, usize),
        (kind, kernels): (Kind, Kernels),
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
            Kind::Spatial => {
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
            Kind::Channel => {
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
            wide: !avx2 && kind == Kind::Channel && pool && per == 3,
            weights,
            bias,
            blocks,
        }
    }

    /// Convolution output (rows, columns) of an input map, before pooling.
    fn conv_out(&self, g: Geometry) -> (usize, usize) {
        (g.rows + 1 - self.kernel, g.cols + 1 - self.kernel)
    }

    /// Values of the output map.
    fn output_len(&self, g: Geometry) -> usize {
        let (r, c) = self.conv_out(g);
        if self.pool {
            self.outputs * (r / 2) * (c / 2)
        } else {
            self.outputs * r * c
        }
    }

    /// Values the kernels may read from the input buffer.
    fn input_len(&self, g: Geometry) -> usize {
        self.inputs * g.rows * g.cols
            + match self.kind {
                // A vector's overhang past the last row (16 lanes or 8).
                Kind::Spatial => 16 + self.kernel,
                Kind::Channel => 0,
            }
    }

    /// Whether the kernels run this packing on `g` (the map fits the kernel, and a
    /// spatial block's channels fit its registers).
    fn runs_on(&self, g: Geometry) -> bool {
        if g.rows < self.kernel || g.cols < self.kernel {
            return false;
        }
        let (r, c) = self.conv_out(g);
        match self.kind {
            Kind::Spatial => {
                let most = match self.kernels {
                    Kernels::Avx2 => AVX2_SPATIAL_CHANNELS,
                    _ => spatial_channels((2 * (c / 2)).div_ceil(16).min(MAX_NX)),
                };
                self.pool && r >= 2 && c >= 2 && self.blocks.iter().all(|b| b.count <= most)
            }
            Kind::Channel => {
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
fn kind_for(kernels: Kernels, pool: bool, cols: usize) -> Kind {
    let wide = match kernels {
        Kernels::Avx2 => AVX2_SPATIAL_MIN_COLS,
        _ => 24,
    };
    if pool && cols >= wide {
        Kind::Spatial
    } else {
        Kind::Channel
    }
}

/// Convolution output columns from which a pooled AVX2 layer runs on spatial blocks (the
/// landmark networks' conv1 and conv2; conv3's 12 columns on spatial blocks too measured
/// slower, SC2 336 → 363 µs, and conv2 on channel blocks the same).
const AVX2_SPATIAL_MIN_COLS: usize = 16;

/// A landmark network's layer: its packing for its one input size.
#[derive(Debug)]
struct Layer {
    packing: Packing,
    geometry: Geometry,
}

impl Layer {
    fn new(conv: &Conv, side: usize, pool: bool, kernels: Kernels) -> Self {
        let out = side + 1 - conv.kernel;
        let per = match kernels {
            Kernels::Avx2 => avx2_spatial_per(conv.outputs),
            _ => spatial_channels((2 * (out / 2)).div_ceil(16).min(MAX_NX)),
        };
        let kind = kind_for(kernels, pool, out);
        let packing = Packing::new(
            (&conv.weight, &conv.bias),
            (conv.inputs, conv.outputs, conv.kernel),
            (kind, kernels),
            pool,
            per,
        );
        Self {
            packing,
            geometry: Geometry {
                rows: side,
                cols: side,
            },
        }
    }

    fn output_len(&self) -> usize {
        self.packing.output_len(self.geometry)
    }

    fn input_len(&self) -> usize {
        self.packing.input_len(self.geometry)
    }
}

#[derive(Debug)]
struct HeadPlan {
    /// The head's input is `features[start..start + width]`.
    start: usize,
    width: usize,
    /// Where its values go in the 96.
    offset: usize,
}

/// A network's weights packed for the kernels, and the sizes of the buffers they need.
#[derive(Debug)]
pub(crate) struct Packed {
    kernels: Kernels,
    branches: Vec<[Layer; 4]>,
    heads: Vec<HeadPlan>,
    per_branch: usize,
    flat3: usize,
    input_len: usize,
    map_len: [usize; 2],
    features_len: usize,
    hidden_len: usize,
}

impl Packed {
    /// `None` for the portable kernels, where `kernels` do not run (no AVX-512F, no AVX2)
    /// or the layout is not one they handle (a head reading branches that are not side by
    /// side).
    fn new(network: &Network, kernels: Kernels) -> Option<Self> {
        if kernels == Kernels::Portable || !kernels.is_available() {
            return None;
        }
        let s = network.shape;
        let per_branch = s.flat3 + s.flat4;
        let branches: Vec<[Layer; 4]> = network
            .branches
            .iter()
            .map(|b| std::array::from_fn(|i| Layer::new(&b[i], s.sides[i], i < 3, kernels)))
            .collect();
        let mut heads = Vec::new();
        for (h, [fc1, _]) in network.layout.heads.iter().zip(&network.heads) {
            let first = *h.sources.first()?;
            if h.sources.iter().enumerate().any(|(i, b)| *b != first + i)
                || fc1.inputs != per_branch * h.sources.len()
            {
                return None;
            }
            heads.push(HeadPlan {
                start: first * per_branch,
                width: fc1.inputs,
                offset: h.offset(),
            });
        }
        let b0 = branches.first()?;
        let input_len = b0[0].input_len().max(1) + PAD;
        let map_len = [
            b0[0].output_len().max(b0[1].input_len()) + PAD,
            b0[1].output_len().max(b0[2].input_len()) + PAD,
        ];
        let hidden = network.config().hidden;
        Some(Self {
            kernels,
            heads,
            per_branch,
            flat3: s.flat3,
            input_len,
            map_len,
            features_len: per_branch * branches.len() + PAD,
            hidden_len: hidden * network.heads.len() + PAD,
            branches,
        })
    }
}

/// The inference path's buffers (one per thread, in its [`Workspace`]).
#[derive(Debug, Default)]
pub(crate) struct Buffers {
    input: Vec<f32>,
    maps: [Vec<f32>; 2],
    features: Vec<f32>,
    hidden: Vec<f32>,
}

impl Buffers {
    /// Allocate for `p` (a no-op once allocated). The padding stays zero: no kernel writes
    /// it, and the lanes that read it are discarded.
    fn fit(&mut self, p: &Packed) {
        let fit = |v: &mut Vec<f32>, n: usize| {
            if v.len() != n {
                v.clear();
                v.resize(n, 0.0);
            }
        };
        fit(&mut self.input, p.input_len);
        fit(&mut self.maps[0], p.map_len[0]);
        fit(&mut self.maps[1], p.map_len[1]);
        fit(&mut self.features, p.features_len);
        fit(&mut self.hidden, p.hidden_len);
    }
}

/// The network on one image, into `out` (96 values; the parts no head predicts are left as
/// they are). `packed` must be `network`'s.
pub(crate) fn run_packed(
    network: &Network,
    packed: &Packed,
    buffers: &mut Buffers,
    image: &[f32],
    out: &mut [f32],
) {
    buffers.fit(packed);
    buffers.input[..image.len()].copy_from_slice(image);
    let Buffers {
        input,
        maps,
        features,
        hidden,
    } = buffers;
    let [m0, m1] = maps;
    for (bi, layers) in packed.branches.iter().enumerate() {
        let slot = &mut features[bi * packed.per_branch..(bi + 1) * packed.per_branch];
        let (f3, f4) = slot.split_at_mut(packed.flat3);
        conv(&layers[0], input, m0);
        conv(&layers[1], m0, m1);
        conv(&layers[2], m1, f3);
        conv(&layers[3], f3, f4);
    }
    let units = network.config().hidden;
    for (i, (plan, [fc1, fc2])) in packed.heads.iter().zip(&network.heads).enumerate() {
        let h = &mut hidden[i * units..(i + 1) * units];
        let x = &features[plan.start..plan.start + plan.width];
        dense(packed.kernels, &fc1.weight, &fc1.bias, x, h);
        for v in h.iter_mut() {
            *v = ops::tanh(*v);
        }
        dense(
            packed.kernels,
            &fc2.weight,
            &fc2.bias,
            h,
            &mut out[plan.offset..plan.offset + fc2.outputs],
        );
    }
}

/// One convolution layer with its fused stage.
fn conv(layer: &Layer, input: &[f32], output: &mut [f32]) {
    conv_on(&layer.packing, layer.geometry, input, output);
}

/// A packed convolution with its fused stage on an input map of `g`.
fn conv_on(p: &Packing, g: Geometry, input: &[f32], output: &mut [f32]) {
    assert!(
        p.runs_on(g) && input.len() >= p.input_len(g) && output.len() >= p.output_len(g),
        "inference buffers too small for the layer"
    );
    let (x, y) = (input.as_ptr(), output.as_mut_ptr());
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a packing exists only where its kernels were detected (`Packed::new`,
    // `DetectorPacked::new`), its blocks are ones the kernels have (`runs_on`), and the
    // kernels read at most `input_len(g)` values of `input` and write within
    // `output_len(g)` values of `output`, both checked above.
    unsafe {
        match (p.kernels, p.kind) {
            (Kernels::Avx512, Kind::Spatial) => avx512::spatial_layer(p, g, x, y),
            (Kernels::Avx512, Kind::Channel) => avx512::channel_layer(p, g, x, y),
            (Kernels::Avx2, Kind::Spatial) => avx2::spatial_layer(p, g, x, y),
            (Kernels::Avx2, Kind::Channel) => avx2::channel_layer(p, g, x, y),
            (Kernels::Portable, _) => unreachable!("no packing for the portable kernels"),
        }
    }
}

/// `y = W·x + b` for a row-major `W` of `y.len()` rows of `x.len()` values, on the SIMD
/// `kernels` of the packing that calls it.
fn dense(kernels: Kernels, weight: &[f32], bias: &[f32], x: &[f32], y: &mut [f32]) {
    let (rows, n) = (y.len(), x.len());
    assert!(
        weight.len() >= rows * n && bias.len() >= rows,
        "dense layer smaller than its input"
    );
    // Rows of eight at a time (the weights read once, in order, eight streams), then one.
    #[cfg(target_arch = "x86_64")]
    {
        let (w, xp) = (weight.as_ptr(), x.as_ptr());
        let mut r = 0;
        while r < rows {
            let take = if rows - r >= 8 { 8 } else { 1 };
            let out = &mut y[r..r + take];
            // SAFETY: only reached with a `Packed` for `kernels` (so they were detected);
            // the kernel reads rows r … r + take − 1 of `n` values of `weight` and `n`
            // values of `x`, inside the sizes checked above.
            unsafe {
                let at = w.add(r * n);
                match (kernels, take) {
                    (Kernels::Avx512, 8) => out.copy_from_slice(&avx512::rows::<8>(at, n, xp, n)),
                    (Kernels::Avx512, _) => out[0] = avx512::rows::<1>(at, n, xp, n)[0],
                    (Kernels::Avx2, 8) => out.copy_from_slice(&avx2::rows::<8>(at, n, xp, n)),
                    (Kernels::Avx2, _) => out[0] = avx2::rows::<1>(at, n, xp, n)[0],
                    (Kernels::Portable, _) => unreachable!("no packing for the portable kernels"),
                }
            }
            r += take;
        }
    }
    for (v, b) in y.iter_mut().zip(bias) {
        *v += b;
    }
}

/// One of the detector's convolutions as the packer reads it: `weight[O][C·k·k]`,
/// `bias[O]`, (C, O, k).
pub(crate) struct ConvWeights<'a> {
    pub(crate) weight: &'a [f32],
    pub(crate) bias: &'a [f32],
    pub(crate) shape: (usize, usize, usize),
}

/// The detector's weights packed for the kernels: conv1 … conv3 (tanh → |·| → 2 × 2
/// max-pool, fused as |·| → pool → tanh), conv4 (tanh) and the 1 × 1 head (plain loops).
///
/// On AVX-512 the convolutions run on wide channel blocks ([`Packing::wide`]) at every
/// size. (Spatial blocks, the landmark network's choice for its wide maps, measured
/// 1.4–2.5× slower on a 1280 × 960 frame's conv1 … conv3 and no faster on a 384 × 384
/// region's conv1.) On AVX2, conv1 (four input channels) runs on spatial blocks and the
/// rest on channel blocks: the shipped detector on a 1280 × 960 frame's input measured
/// 1.53 ms so, against 1.59 ms on channel blocks only and 1.55 ms with conv2 spatial too.
#[derive(Debug)]
pub(crate) struct DetectorPacked {
    convs: [Packing; 4],
    head_weight: Vec<f32>,
    head_bias: Vec<f32>,
    head_inputs: usize,
}

impl DetectorPacked {
    /// `None` for the portable kernels, where `kernels` do not run or the layers are not
    /// 3 × 3-like convolutions chained as the detector's (`convs[i]` outputs feed
    /// `convs[i + 1]`).
    pub(crate) fn new(
        convs: &[ConvWeights<'_>; 4],
        head: &ConvWeights<'_>,
        kernels: Kernels,
    ) -> Option<Self> {
        if kernels == Kernels::Portable || !kernels.is_available() {
            return None;
        }
        let (hc, ho, hk) = head.shape;
        let chained = convs.windows(2).all(|p| p[0].shape.1 == p[1].shape.0);
        let sized = convs.iter().chain([head]).all(|c| {
            let (i, o, k) = c.shape;
            k >= 1 && c.weight.len() == o * i * k * k && c.bias.len() == o
        });
        if !chained || !sized || hk != 1 || ho == 0 || hc != convs[3].shape.1 {
            return None;
        }
        Some(Self {
            convs: std::array::from_fn(|i| {
                let c = &convs[i];
                let (kind, per) = match kernels {
                    Kernels::Avx2 if i == 0 => (Kind::Spatial, avx2_spatial_per(c.shape.1)),
                    _ => (Kind::Channel, 3),
                };
                Packing::new((c.weight, c.bias), c.shape, (kind, kernels), i < 3, per)
            }),
            head_weight: head.weight.to_vec(),
            head_bias: head.bias.to_vec(),
            head_inputs: hc,
        })
    }
}

/// The detector's inference buffers (in its workspace): they only grow, so that
/// alternating input sizes allocate nothing once the largest has run.
#[derive(Debug, Default)]
pub(crate) struct DetectorBuffers {
    input: Vec<f32>,
    maps: [Vec<f32>; 4],
}

fn grow(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

/// The detector on one input, `[4][rows][columns]` planes whose convolution inputs are
/// `conv_in` (rows, columns) and output cells `grid`: the head's `[5][cells]` into `head`.
/// `conv_in` must chain as the detector's layers do (each the previous one's output,
/// pooled after conv1 … conv3); the buffer sizes follow from it, and every kernel call
/// checks its buffers.
pub(crate) fn run_detector(
    packed: &DetectorPacked,
    planes: &[f32],
    conv_in: [(usize, usize); 4],
    grid: (usize, usize),
    buffers: &mut DetectorBuffers,
    head: &mut Vec<f32>,
) {
    let g = conv_in.map(|(rows, cols)| Geometry { rows, cols });
    let p = &packed.convs;
    let DetectorBuffers { input, maps } = buffers;
    // The first layer reads straight from the planes unless its blocks reach past them
    // (spatial blocks would).
    let need = p[0].input_len(g[0]);
    let x: &[f32] = if need > planes.len() {
        grow(input, need + PAD);
        input[..planes.len()].copy_from_slice(planes);
        &input[..]
    } else {
        planes
    };
    for i in 0..3 {
        grow(
            &mut maps[i],
            p[i].output_len(g[i]).max(p[i + 1].input_len(g[i + 1])) + PAD,
        );
    }
    grow(&mut maps[3], p[3].output_len(g[3]));
    let [m0, m1, m2, m3] = maps;
    conv_on(&p[0], g[0], x, m0);
    conv_on(&p[1], g[1], m0, m1);
    conv_on(&p[2], g[2], m1, m2);
    conv_on(&p[3], g[3], m2, m3);
    let cells = grid.0 * grid.1;
    let c = packed.head_inputs;
    let t = &m3[..(c * cells).min(m3.len())];
    head.clear();
    head.resize(packed.head_bias.len() * cells, 0.0);
    for (o, row) in head.chunks_exact_mut(cells.max(1)).enumerate() {
        row.fill(packed.head_bias[o]);
        let w = &packed.head_weight[o * c..(o + 1) * c];
        for (wc, tc) in w.iter().zip(t.chunks_exact(cells.max(1))) {
            for (y, v) in row.iter_mut().zip(tc) {
                *y += wc * v;
            }
        }
    }
}

/// `tanh` on 16 lanes, as [`ops::tanh`] (exposed for its accuracy test).
#[cfg(all(test, target_arch = "x86_64"))]
fn tanh_lanes(x: &[f32; 16]) -> [f32; 16] {
    let mut out = [0.0f32; 16];
    // SAFETY: only called where AVX-512F was detected (the test checks); reads and
    // writes 16 values of arrays of 16.
    unsafe { avx512::tanh_store(x.as_ptr(), out.as_mut_ptr()) };
    out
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

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // register blocks read best indexed
mod avx512 {
    //! The kernels. Every function here requires AVX-512F (callers check) and raw
    //! pointers valid for the ranges their callers checked.
    use std::arch::x86_64::*;

    use super::{CSpot, Geometry, Kind, MAX_NX, Packing, Shape, Spot};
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
    pub(super) unsafe fn tanh_store(x: *const f32, y: *mut f32) {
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
    pub(super) unsafe fn spatial_layer(l: &Packing, g: Geometry, x: *const f32, y: *mut f32) {
        debug_assert!(l.kind == Kind::Spatial && l.pool);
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
                        _mm512_mask_storeu_ps(
                            at.y.add(o * plane_out + col),
                            lanes(at.valid - col),
                            t,
                        );
                    }
                    v += 2;
                }
            }
        }
    }

    /// A channel layer: `[C][H][W]` in, `[O][H'][W']` out (pooled or not).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn channel_layer(l: &Packing, g: Geometry, x: *const f32, y: *mut f32) {
        debug_assert!(l.kind == Kind::Channel);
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
    pub(super) unsafe fn rows<const R: usize>(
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
}

/// `tanh` on 8 lanes with the AVX2 kernels, as [`ops::tanh`] (exposed for its accuracy
/// test).
#[cfg(all(test, target_arch = "x86_64"))]
fn tanh_lanes_avx2(x: &[f32; 8]) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    // SAFETY: only called where AVX2 and FMA were detected (the test checks); reads and
    // writes 8 values of arrays of 8.
    unsafe { avx2::tanh_store(x.as_ptr(), out.as_mut_ptr()) };
    out
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // register blocks read best indexed
mod avx2 {
    //! The AVX2 kernels: spatial and channel blocks of 8-lane vectors (16 registers: at
    //! most 12 accumulators, beside them the inputs or weights of one step). Every function
    //! here requires AVX2 and FMA (callers check) and raw pointers valid for the ranges
    //! their callers checked.
    use std::arch::x86_64::*;

    use super::{CSpot, Geometry, Kind, Packing, Shape, Spot};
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
    pub(super) unsafe fn tanh_store(x: *const f32, y: *mut f32) {
        // SAFETY: the caller passes 8 readable and 8 writable values.
        unsafe { _mm256_storeu_ps(y, tanh8(_mm256_loadu_ps(x))) }
    }

    /// A spatial layer: `[C][H][W]` in (padded), pooled `[O][H/2][W/2]` out; blocks of two
    /// conv rows × 8 pixels × up to 6 channels.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn spatial_layer(l: &Packing, g: Geometry, x: *const f32, y: *mut f32) {
        debug_assert!(l.kind == Kind::Spatial && l.pool);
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
    pub(super) unsafe fn channel_layer(l: &Packing, g: Geometry, x: *const f32, y: *mut f32) {
        debug_assert!(l.kind == Kind::Channel);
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
    pub(super) unsafe fn rows<const R: usize>(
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{Arch, NetConfig};

    fn image(side: usize, seed: usize) -> Vec<f32> {
        (0..side * side)
            .map(|i| (((i + 31 * seed) * 7919) % 997) as f32 / 997.0)
            .collect()
    }

    fn worst(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| {
                assert_eq!(x.is_nan(), y.is_nan());
                if x.is_nan() { 0.0 } else { (x - y).abs() }
            })
            .fold(0.0, f32::max)
    }

    fn check(net: &Network, kernels: Kernels) {
        let side = net.config().input;
        let mut fast = Inference::with_kernels(net, kernels).unwrap();
        for seed in 0..3 {
            let x = image(side, seed);
            let reference = net.forward_gemm(&x, 1, &mut Workspace::default()).unwrap();
            let out = fast.run(&x).unwrap().to_vec();
            let d = worst(&out, &reference.values);
            assert!(d < 1e-5, "{:?} {kernels:?}: {d}", net.config().arch);
            // Network::forward at batch 1 takes the fast path where it runs.
            let routed = net.forward(&x, 1, &mut Workspace::default()).unwrap();
            assert!(worst(&routed.values, &reference.values) < 1e-5);
        }
    }

    #[test]
    fn every_architecture_matches_the_training_path() {
        for arch in Arch::ALL {
            for seed in [3, 11] {
                let net = Network::new(NetConfig {
                    seed,
                    ..NetConfig::preset(arch)
                })
                .unwrap();
                for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
                    check(&net, k);
                }
            }
        }
    }

    #[test]
    fn other_sizes_match_the_training_path() {
        // Sun et al.'s F1 (39×39, 4×4 and 2×2 kernels) and a larger input with odd maps.
        let mut wide = NetConfig::preset(Arch::Mpdcnn);
        wide.input = 101;
        for config in [
            NetConfig::sun_f1(Arch::Mpdcnn),
            NetConfig::sun_f1(Arch::Smnet),
            wide,
        ] {
            let net = Network::new(config).unwrap();
            for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
                check(&net, k);
            }
        }
    }

    #[test]
    fn the_shipped_model_matches_the_training_path() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/mpdcnn");
        let net = crate::load_model(&dir).unwrap();
        for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
            check(&net, k);
        }
    }

    #[test]
    fn a_changed_weight_drops_the_packed_copy() {
        let mut net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
        let x = image(64, 1);
        let before = net.forward(&x, 1, &mut Workspace::default()).unwrap();
        net.visit_mut(|_, p| p.iter_mut().for_each(|v| *v *= 0.5));
        let after = net.forward(&x, 1, &mut Workspace::default()).unwrap();
        let reference = net.forward_gemm(&x, 1, &mut Workspace::default()).unwrap();
        assert!(worst(&after.values, &reference.values) < 1e-5);
        assert!(worst(&after.values, &before.values) > 1e-3);
    }

    #[test]
    fn simd_kernels_are_refused_where_absent_and_portable_always_runs() {
        let net = Network::new(NetConfig::preset(Arch::Sc2)).unwrap();
        for k in [Kernels::Avx512, Kernels::Avx2] {
            match Inference::with_kernels(&net, k) {
                Ok(fast) => {
                    assert!(k.is_available());
                    assert_eq!(fast.kernels(), k);
                }
                Err(e) => {
                    assert!(!k.is_available());
                    assert!(e.to_string().contains(k.requires()), "{e}");
                }
            }
        }
        assert!(Inference::with_kernels(&net, Kernels::Portable).is_ok());
        assert_eq!(Kernels::detect(), {
            let simd = Kernels::simd_available();
            simd.first().copied().unwrap_or(Kernels::Portable)
        });
    }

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
                let g = Geometry { rows, cols };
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
                        (Kind::Spatial, Kernels::Avx512, three),
                        (Kind::Channel, Kernels::Avx512, 0),
                        (Kind::Channel, Kernels::Avx512, 3),
                        (Kind::Spatial, Kernels::Avx2, AVX2_SPATIAL_CHANNELS),
                        (Kind::Spatial, Kernels::Avx2, 5),
                        (Kind::Channel, Kernels::Avx2, 0),
                    ] {
                        if !simd.contains(&kernels) {
                            continue;
                        }
                        let p = Packing::new((&w, &b), (c, o, 3), (kind, kernels), pool, per);
                        if !p.runs_on(g) {
                            assert!(kind == Kind::Spatial && !pool);
                            continue;
                        }
                        let mut y = vec![f32::NAN; p.output_len(g)];
                        conv_on(&p, g, &x, &mut y);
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
            let (abs, rel) = errors(tanh_lanes);
            assert!(abs < 6e-7 && rel < 2e-6, "AVX-512: abs {abs:e} rel {rel:e}");
        }
        if Kernels::Avx2.is_available() {
            let (abs, rel) = errors(tanh_lanes_avx2);
            assert!(abs < 6e-7 && rel < 2e-6, "AVX2: abs {abs:e} rel {rel:e}");
        }
    }
}
