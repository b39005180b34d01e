//! A landmark network's weights packed for the direct kernels of [`drogue_landmarks::kernels`]
//! (conv1 and conv2 on spatial blocks, conv3 and conv4 on channel blocks), the buffers they
//! run in, and the network on one image.

use drogue_nn::kernels::{
    MAX_NX, MapSize, PAD, Packing, avx2_spatial_per, dense, kind_for, spatial_channels,
};
use drogue_nn::{Kernels, ops};

use crate::config::{BranchShape, Layout};
use crate::layers::{Conv, Dense};

/// The parts of a network that its packing reads.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Parts<'a> {
    pub(crate) shape: &'a BranchShape,
    pub(crate) layout: &'a Layout,
    pub(crate) branches: &'a [[Conv; 4]],
    pub(crate) heads: &'a [[Dense; 2]],
    /// Units of each head's hidden layer.
    pub(crate) hidden: usize,
}

/// A landmark network's layer: its packing for its one input size.

#[derive(Debug)]
struct Layer {
    packing: Packing,
    geometry: MapSize,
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
            geometry: MapSize {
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
    pub(crate) kernels: Kernels,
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
    pub(crate) fn new(network: Parts<'_>, kernels: Kernels) -> Option<Self> {
        if kernels == Kernels::Portable || !kernels.is_available() {
            return None;
        }
        let s = *network.shape;
        let per_branch = s.flat3 + s.flat4;
        let branches: Vec<[Layer; 4]> = network
            .branches
            .iter()
            .map(|b| std::array::from_fn(|i| Layer::new(&b[i], s.sides[i], i < 3, kernels)))
            .collect();
        let mut heads = Vec::new();
        for (h, [fc1, _]) in network.layout.heads.iter().zip(network.heads) {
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
        let hidden = network.hidden;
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
    pub(crate) fn fit(&mut self, p: &Packed) {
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
/// they are). `packed` must be the packing of the network whose `heads` (of `units` hidden
/// units each) these are.
pub(crate) fn run_packed(
    (heads, units): (&[[Dense; 2]], usize),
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
    for (i, (plan, [fc1, fc2])) in packed.heads.iter().zip(heads).enumerate() {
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
    layer.packing.run(layer.geometry, input, output);
}
