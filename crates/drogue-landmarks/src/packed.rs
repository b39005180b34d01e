//! A landmark network's weights packed for the direct kernels of [`drogue_landmarks::kernels`]
//! (pooled layers on wide maps on spatial blocks, the rest on channel blocks), the buffers
//! they run in, and the network on one image.

use drogue_nn::kernels::{
    MAX_NX, MapSize, PAD, Packing, avx2_spatial_per, dense, kind_for, spatial_channels,
};
use drogue_nn::{Kernels, ops};

use crate::config::{BranchShape, Layout, Readout};
use crate::heatmap::{self, HeatmapCache};
use crate::layers::{Conv, Dense};

/// The parts of a network that its packing reads.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Parts<'a> {
    pub(crate) shape: &'a BranchShape,
    pub(crate) layout: &'a Layout,
    pub(crate) branches: &'a [Vec<Conv>],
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
    readout: Readout,
}

/// A network's weights packed for the kernels, and the sizes of the buffers they need.
#[derive(Debug)]
pub(crate) struct Packed {
    pub(crate) kernels: Kernels,
    branches: Vec<Vec<Layer>>,
    /// Per conv: where in a branch's features its output goes, if it is a feature.
    taps: Vec<Option<usize>>,
    heads: Vec<HeadPlan>,
    per_branch: usize,
    input_len: usize,
    map_len: usize,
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
        let s = network.shape;
        let per_branch = s.per_branch;
        let branches: Vec<Vec<Layer>> = network
            .branches
            .iter()
            .map(|b| {
                b.iter()
                    .enumerate()
                    .map(|(i, conv)| Layer::new(conv, s.sides[i], s.pools[i], kernels))
                    .collect()
            })
            .collect();
        let taps: Vec<Option<usize>> = (0..s.pools.len())
            .map(|i| s.taps.iter().find(|t| t.conv == i).map(|t| t.offset))
            .collect();
        let mut heads = Vec::new();
        for (h, [fc1, _]) in network.layout.heads.iter().zip(network.heads) {
            let first = *h.sources.first()?;
            if h.sources.iter().enumerate().any(|(i, b)| *b != first + i)
                || h.features != per_branch * h.sources.len()
                || fc1.inputs != h.first_inputs()
            {
                return None;
            }
            heads.push(HeadPlan {
                start: first * per_branch,
                width: h.features,
                offset: h.offset(),
                readout: h.readout,
            });
        }
        let b0 = branches.first()?;
        let input_len = b0.first()?.input_len().max(1) + PAD;
        // Both ping-pong maps fit every layer's input and output.
        let map_len = b0.iter().map(|l| l.input_len().max(l.output_len())).max()? + PAD;
        // A feature is read by the next layer from the features buffer, which must then
        // hold that layer's whole input: the kernels read a few lanes past the values.
        let reads_past = b0
            .iter()
            .zip(&taps)
            .zip(b0.iter().skip(1))
            .filter_map(|((_, tap), next)| tap.map(|o| o + next.input_len()))
            .max()
            .unwrap_or(0);
        let hidden = network.hidden;
        Some(Self {
            kernels,
            heads,
            taps,
            per_branch,
            input_len,
            map_len,
            features_len: (per_branch * (branches.len() - 1) + per_branch.max(reads_past)) + PAD,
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
    /// A heatmap head's values and output.
    heatmap: (HeatmapCache, Vec<f32>),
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
        fit(&mut self.maps[0], p.map_len);
        fit(&mut self.maps[1], p.map_len);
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
        heatmap: (heatmap_cache, heatmap_out),
    } = buffers;
    let input: &[f32] = input;
    for (bi, layers) in packed.branches.iter().enumerate() {
        let slot = bi * packed.per_branch;
        // Where the previous layer's output is: a map or the features buffer.
        let mut at: Option<Place> = None;
        for (i, layer) in layers.iter().enumerate() {
            let to = match packed.taps[i] {
                Some(offset) => Place::Features(slot + offset),
                None => Place::Map(i % 2),
            };
            let from = at.unwrap_or(Place::Input);
            run_layer(layer, (input, maps, features), from, to);
            at = Some(to);
        }
    }
    for (i, (plan, [fc1, fc2])) in packed.heads.iter().zip(heads).enumerate() {
        let x = &features[plan.start..plan.start + plan.width];
        if let Readout::Heatmap(map) = plan.readout {
            heatmap::forward((fc1, fc2), map, x, 1, heatmap_cache, heatmap_out);
            out[plan.offset..plan.offset + heatmap_out.len()].copy_from_slice(heatmap_out);
            continue;
        }
        let h = &mut hidden[i * units..(i + 1) * units];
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

/// A buffer of the inference path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    Input,
    Map(usize),
    /// The features buffer from this offset.
    Features(usize),
}

/// One convolution layer with its fused stage, from one buffer into another (never the
/// same: the maps alternate, and two features never overlap).
fn run_layer(
    layer: &Layer,
    (input, maps, features): (&[f32], &mut [Vec<f32>; 2], &mut [f32]),
    from: Place,
    to: Place,
) {
    let g = layer.geometry;
    let [m0, m1] = maps;
    match (from, to) {
        (Place::Input, Place::Map(0)) => layer.packing.run(g, input, m0),
        (Place::Input, Place::Map(_)) => layer.packing.run(g, input, m1),
        (Place::Input, Place::Features(o)) => layer.packing.run(g, input, &mut features[o..]),
        (Place::Map(0), Place::Map(_)) => layer.packing.run(g, m0, m1),
        (Place::Map(_), Place::Map(_)) => layer.packing.run(g, m1, m0),
        (Place::Map(0), Place::Features(o)) => layer.packing.run(g, m0, &mut features[o..]),
        (Place::Map(_), Place::Features(o)) => layer.packing.run(g, m1, &mut features[o..]),
        (Place::Features(a), Place::Map(0)) => layer.packing.run(g, &features[a..], m0),
        (Place::Features(a), Place::Map(_)) => layer.packing.run(g, &features[a..], m1),
        (Place::Features(a), Place::Features(o)) => {
            // Features are laid out in conv order: the later one is after the earlier.
            let (before, after) = features.split_at_mut(o);
            layer.packing.run(g, &before[a..], after);
        }
        (_, Place::Input) => {}
    }
}
