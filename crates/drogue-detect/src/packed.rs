//! The detector's weights packed for the direct kernels of [`drogue_nn::kernels`], and
//! the detector on one input at batch 1.

use drogue_nn::Kernels;
use drogue_nn::kernels::{BlockKind, MapSize, PAD, Packing, avx2_spatial_per};

pub(crate) struct ConvWeights<'a> {
    pub(crate) weight: &'a [f32],
    pub(crate) bias: &'a [f32],
    pub(crate) shape: (usize, usize, usize),
}

/// The detector's weights packed for the kernels: conv1 … conv3 (tanh → |·| → 2 × 2
/// max-pool, fused as |·| → pool → tanh), conv4 (tanh) and the 1 × 1 head (plain loops).
///
/// On AVX-512 the convolutions run on wide channel blocks (a [`Packing`] of 3 vectors a
/// block) at every size; on AVX2, conv1 (four input channels) runs on spatial blocks and
/// the rest on channel blocks: the fastest plans measured (docs/CHOICES.md).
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
                    Kernels::Avx2 if i == 0 => (BlockKind::Spatial, avx2_spatial_per(c.shape.1)),
                    _ => (BlockKind::Channel, 3),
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
    let g = conv_in.map(|(rows, cols)| MapSize { rows, cols });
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
    p[0].run(g[0], x, m0);
    p[1].run(g[1], m0, m1);
    p[2].run(g[2], m1, m2);
    p[3].run(g[3], m2, m3);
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
