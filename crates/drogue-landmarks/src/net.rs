//! The landmark networks: MPDCNN (section IV-B) and its baselines, with an explicit forward
//! and backward pass.
//!
//! A *branch* is a chain of convolutions, each followed by tanh or by tanh, |·| and 2×2
//! max-pooling. In the paper's networks it is four: `conv1–conv3` pooled (`maxp1–maxp3`),
//! `conv4` tanh alone, and its features are `Flat3` (flattened `maxp3`) and `Flat4`
//! (flattened `conv4`); other trunks hand on their last output ([`crate::Features`]). A
//! *head* is `fc1` (tanh) and `fc2` (linear), regressing landmarks normalised to the box
//! (equation 4). The architectures differ in the trunk and in which features reach which
//! head:
//!
//! | arch | branches | heads |
//! |---|---|---|
//! | `mpdcnn` | inner, outer | inner_head and outer_head, each on the concatenation of all four Flats (the fusion) |
//! | `smnet` | inner, outer | inner_head on the inner branch's Flats, outer_head on the outer's (no cross fusion) |
//! | `flownet` | inner, outer | one head on all four Flats regressing all 48 landmarks |
//! | `sc1` | inner | inner_head (16 landmarks) |
//! | `sc2` | outer | outer_head (32 landmarks) |
//! | `svnet` | shared | inner_head and outer_head on the one (weight-tied) trunk's Flats |
//! | `smcnet` | inner, outer (one conv each) | one head on both branches' features |
//! | `tnet` | inner, outer (two convs each) | one head on both branches' features |
//! | `sdn` | trunk (nine convs) | one head regressing all 48 landmarks |
//! | `cascnn-level1`, `cascnn-patch` | trunk | one head: all 48 landmarks, or one in a patch |
//! | `casfcn-level1`, `casfcn-patch` | trunk (last stage unpooled) | one fully convolutional head: 1 × 1 convolutions into a score map per landmark, read by a soft-argmax ([`crate::heatmap`]) |
//!
//! Layer names are the checkpoint keys: `inner.conv1.weight`, `outer_head.fc2.bias`, …

use std::sync::Arc;

use drogue_nn::{FastCache, Kernels, NnError, ParamSet, Result, Tensor, ops};
use rand::{RngExt, SeedableRng};

use crate::config::{BranchShape, Layout, NetConfig, Readout};
use crate::heatmap::{self, HeatmapCache};
use crate::layers::{Conv, Dense, dense_forward, gather};
use crate::packed::{Buffers, Packed, Parts, run_packed};

/// A network: its configuration, branches and heads. Also used, with the same shapes, to
/// hold gradients and optimiser moments.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    pub(crate) config: NetConfig,
    pub(crate) shape: BranchShape,
    pub(crate) layout: Layout,
    pub(crate) branches: Vec<Vec<Conv>>,
    pub(crate) heads: Vec<[Dense; 2]>,
    /// The inference path's packed weights, built on first use and dropped by every
    /// method that can change a weight.
    pub(crate) fast: FastCache<Packed>,
}

/// Landmark targets or predictions of a batch, normalised to the box (equation 4): per
/// sample 16 × (x, y) hub values then 32 × (x, y) rim values.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmarks {
    /// Samples.
    pub count: usize,
    /// `count × 96` values.
    pub values: Vec<f32>,
}

/// Per-thread buffers of a forward and backward pass, kept between steps.
#[derive(Debug, Default)]
pub struct Workspace {
    pub(crate) branches: Vec<BranchCache>,
    pub(crate) heads: Vec<HeadCache>,
    pub(crate) features: Vec<f32>,
    pub(crate) d_features: Vec<f32>,
    pub(crate) d_input: Vec<f32>,
    pub(crate) scratch: Vec<f32>,
    pub(crate) scratch2: Vec<f32>,
    /// Buffers of the batch-1 inference path.
    pub(crate) fast: Buffers,
}

/// Per conv of a branch (entries of the stages that do not pool stay empty).
#[derive(Debug, Default)]
pub(crate) struct BranchCache {
    pub(crate) cols: Vec<Vec<f32>>,
    /// tanh outputs of each conv (in place of the pre-activations).
    pub(crate) t: Vec<Vec<f32>>,
    pub(crate) pooled: Vec<Vec<f32>>,
    pub(crate) argmax: Vec<Vec<u8>>,
    /// Gradient of the loss with respect to each stage's output.
    pub(crate) d_output: Vec<Vec<f32>>,
}

impl BranchCache {
    fn fit(&mut self, stages: usize) {
        for v in [
            &mut self.cols,
            &mut self.t,
            &mut self.pooled,
            &mut self.d_output,
        ] {
            v.resize_with(stages, Vec::new);
        }
        self.argmax.resize_with(stages, Vec::new);
    }

    /// The output of stage `i`: pooled, or the tanh values where it does not pool.
    pub(crate) fn output(&self, i: usize, pools: bool) -> &[f32] {
        if pools { &self.pooled[i] } else { &self.t[i] }
    }
}

#[derive(Debug, Default)]
pub(crate) struct HeadCache {
    pub(crate) input: Vec<f32>,
    pub(crate) hidden: Vec<f32>,
    pub(crate) output: Vec<f32>,
    /// A heatmap head's values (the two fields above stay empty).
    pub(crate) heatmap: HeatmapCache,
}

fn uniform_init(rng: &mut rand_chacha::ChaCha8Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let bound = 1.0 / (fan_in as f32).sqrt();
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

impl Network {
    /// A network with PyTorch-style initial weights: uniform in ±1/√fan_in (Kaiming-normal
    /// starts 2.4× wider and slows tanh networks down).
    ///
    /// ```
    /// # use drogue_nn::ParamSet;
    /// let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn)).unwrap();
    /// assert_eq!(net.parameter_count(), 2 * (520 + 7240 + 21660 + 43280) + 2 * (6880 * 120 + 120) + 121 * 32 + 121 * 64);
    /// ```
    pub fn new(config: NetConfig) -> Result<Self> {
        config.validate()?;
        let shape = config.shape()?;
        let layout = Layout::of(&config, &shape);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let branches = layout
            .branches
            .iter()
            .map(|_| {
                config
                    .convs
                    .iter()
                    .enumerate()
                    .map(|(i, spec)| {
                        let fan_in = shape.channels_in[i] * spec.kernel * spec.kernel;
                        Conv {
                            weight: uniform_init(&mut rng, spec.channels * fan_in, fan_in),
                            bias: uniform_init(&mut rng, spec.channels, fan_in),
                            inputs: shape.channels_in[i],
                            outputs: spec.channels,
                            kernel: spec.kernel,
                        }
                    })
                    .collect()
            })
            .collect();
        let heads = layout
            .heads
            .iter()
            .map(|h| {
                let (inputs, outputs) = (h.first_inputs(), h.second_outputs());
                let fc1 = Dense {
                    weight: uniform_init(&mut rng, config.hidden * inputs, inputs),
                    bias: uniform_init(&mut rng, config.hidden, inputs),
                    inputs,
                    outputs: config.hidden,
                };
                let fc2 = Dense {
                    weight: uniform_init(&mut rng, outputs * config.hidden, config.hidden),
                    bias: uniform_init(&mut rng, outputs, config.hidden),
                    inputs: config.hidden,
                    outputs,
                };
                [fc1, fc2]
            })
            .collect();
        Ok(Self {
            config,
            shape,
            layout,
            branches,
            heads,
            fast: Default::default(),
        })
    }

    /// The configuration.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1)).unwrap();
    /// assert_eq!(net.config().arch, drogue_landmarks::Arch::Sc1);
    /// ```
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// The inference path's weights packed for `kernels`: built on first use, `None` for
    /// the portable kernels or ones that do not run here.
    /// The parts of the network its packing reads.
    fn parts(&self) -> Parts<'_> {
        Parts {
            shape: &self.shape,
            layout: &self.layout,
            branches: &self.branches,
            heads: &self.heads,
            hidden: self.config.hidden,
        }
    }

    pub(crate) fn packed(&self, kernels: Kernels) -> Option<&Arc<Packed>> {
        self.fast
            .get_or(kernels, || Packed::new(self.parts(), kernels))
    }

    /// Copy the named branch's convolutions from `other` (the three-step strategy's step 2:
    /// MPDCNN's branches start from SC1's and SC2's).
    ///
    /// ```
    /// # use drogue_nn::ParamSet;
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// let sc1 = Network::new(NetConfig { seed: 5, ..NetConfig::preset(Arch::Sc1) }).unwrap();
    /// let mut mpdcnn = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// mpdcnn.copy_branch_from(&sc1, "inner").unwrap();
    /// assert_eq!(mpdcnn.parameters()[0].1, sc1.parameters()[0].1);
    /// ```
    pub fn copy_branch_from(&mut self, other: &Network, branch: &str) -> Result<()> {
        let find = |n: &Network| n.layout.branches.iter().position(|b| *b == branch);
        let (Some(to), Some(from)) = (find(self), find(other)) else {
            return Err(NnError::Config(format!(
                "both networks need a branch `{branch}`"
            )));
        };
        // The shape fixes the input, the conv count, the pooling and the channels, but the
        // kernels only up to a pooled side's rounding: they are compared as well.
        if self.shape != other.shape
            || self
                .config
                .convs
                .iter()
                .zip(&other.config.convs)
                .any(|(a, b)| (a.channels, a.kernel) != (b.channels, b.kernel))
        {
            return Err(NnError::Config(
                "the two networks' branches differ in size".into(),
            ));
        }
        self.fast.reset();
        self.branches[to] = other.branches[from].clone();
        Ok(())
    }

    /// Start head `head` from a single network's head (an extension of step 2 of the
    /// three-step strategy): `fc1` takes the single network's weights on the columns of the
    /// features of `branch` and zero elsewhere, `fc2` is copied. The fused network then starts
    /// exactly where the single network ended and can only gain from the other branch.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network, Workspace};
    /// let sc1 = Network::new(NetConfig { seed: 1, ..NetConfig::preset(Arch::Sc1) }).unwrap();
    /// let mut mp = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// mp.copy_branch_from(&sc1, "inner").unwrap();
    /// mp.copy_head_from(&sc1, "inner_head", "inner").unwrap();
    /// let images = vec![0.3f32; 64 * 64];
    /// let a = sc1.forward(&images, 1, &mut Workspace::default()).unwrap();
    /// let b = mp.forward(&images, 1, &mut Workspace::default()).unwrap();
    /// for i in 0..32 {
    ///     assert!((a.values[i] - b.values[i]).abs() < 1e-5);
    /// }
    /// ```
    pub fn copy_head_from(&mut self, other: &Network, head: &str, branch: &str) -> Result<()> {
        let find_head = |n: &Network| n.layout.heads.iter().position(|h| h.name == head);
        let (Some(to), Some(from)) = (find_head(self), find_head(other)) else {
            return Err(NnError::Config(format!(
                "both networks need a head `{head}`"
            )));
        };
        let Some(source) = self.layout.branches.iter().position(|b| *b == branch) else {
            return Err(NnError::Config(format!("no branch `{branch}`")));
        };
        let per_branch = self.shape.per_branch;
        let Some(slot) = self.layout.heads[to]
            .sources
            .iter()
            .position(|s| *s == source)
        else {
            return Err(NnError::Config(format!(
                "head `{head}` does not read branch `{branch}`"
            )));
        };
        self.fast.reset();
        let (target, single) = (&mut self.heads[to], &other.heads[from]);
        if single[0].inputs != per_branch
            || single[0].outputs != target[0].outputs
            || single[1].weight.len() != target[1].weight.len()
        {
            return Err(NnError::Config(format!(
                "head `{head}`: the single network's head has other sizes"
            )));
        }
        let width = target[0].inputs;
        for o in 0..target[0].outputs {
            let row = &mut target[0].weight[o * width..(o + 1) * width];
            row.fill(0.0);
            row[slot * per_branch..(slot + 1) * per_branch]
                .copy_from_slice(&single[0].weight[o * per_branch..(o + 1) * per_branch]);
        }
        target[0].bias.copy_from_slice(&single[0].bias);
        target[1] = single[1].clone();
        Ok(())
    }

    /// Forward pass over `count` grey `input × input` images (row-major, values in [0, 1]).
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig, Network, Workspace};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let images = vec![0.5f32; 2 * 64 * 64];
    /// let out = net.forward(&images, 2, &mut Workspace::default()).unwrap();
    /// assert_eq!(out.values.len(), 2 * 96);
    /// ```
    pub fn forward(&self, images: &[f32], count: usize, ws: &mut Workspace) -> Result<Landmarks> {
        let side = self.config.input;
        if images.len() != count * side * side {
            return Err(NnError::Shape(format!(
                "{} input values for {count} images of {side}×{side}",
                images.len()
            )));
        }
        // Batch 1 (the pipeline's case) runs on the inference path when this CPU has its
        // kernels: equal to the path below to 1e-5 (tested).
        if count == 1
            && let Some(packed) = self.packed(Kernels::detect())
        {
            let mut values = vec![f32::NAN; 96];
            run_packed(
                (&self.heads, self.config.hidden),
                packed,
                &mut ws.fast,
                images,
                &mut values,
            );
            return Ok(Landmarks { count, values });
        }
        self.forward_gemm(images, count, ws)
    }

    /// [`Network::forward`] on the training path (im2col and the gemm crate) whatever the
    /// batch: the reference the inference path is tested against.
    pub(crate) fn forward_gemm(
        &self,
        images: &[f32],
        count: usize,
        ws: &mut Workspace,
    ) -> Result<Landmarks> {
        let side = self.config.input;
        if images.len() != count * side * side {
            return Err(NnError::Shape(format!(
                "{} input values for {count} images of {side}×{side}",
                images.len()
            )));
        }
        self.forward_into(images, count, ws);
        let mut values = vec![f32::NAN; count * 96];
        for (h, cache) in self.layout.heads.iter().zip(&ws.heads) {
            let offset = h.offset();
            for n in 0..count {
                let src = &cache.output[n * h.outputs..(n + 1) * h.outputs];
                values[n * 96 + offset..n * 96 + offset + h.outputs].copy_from_slice(src);
            }
        }
        Ok(Landmarks { count, values })
    }

    pub(crate) fn forward_into(&self, images: &[f32], n: usize, ws: &mut Workspace) {
        let s = &self.shape;
        ws.branches
            .resize_with(self.branches.len(), BranchCache::default);
        ws.heads.resize_with(self.heads.len(), HeadCache::default);
        for (b, cache) in self.branches.iter().zip(ws.branches.iter_mut()) {
            cache.fit(b.len());
            for (i, conv) in b.iter().enumerate() {
                let side = s.sides[i];
                let (t_before, t_after) = cache.t.split_at_mut(i);
                let (pooled_before, pooled_after) = cache.pooled.split_at_mut(i);
                let input: &[f32] = match i.checked_sub(1) {
                    None => images,
                    Some(j) if s.pools[j] => &pooled_before[j],
                    Some(j) => &t_before[j],
                };
                ops::conv_layer_forward(
                    input,
                    conv.inputs,
                    n,
                    (side, side),
                    conv.kernel,
                    (&conv.weight, &conv.bias),
                    &mut cache.cols[i],
                    &mut t_after[0],
                    s.pools[i].then(|| (&mut pooled_after[0], &mut cache.argmax[i])),
                );
            }
        }
        // Features of every branch: [N][taps], branches side by side.
        let per_branch = s.per_branch;
        let width = per_branch * self.branches.len();
        ws.features.resize(n * width, 0.0);
        for (bi, cache) in ws.branches.iter().enumerate() {
            for tap in &s.taps {
                ops::to_rows(
                    cache.output(tap.conv, s.pools[tap.conv]),
                    tap.channels,
                    n,
                    tap.area,
                    &mut ws.features,
                    width,
                    bi * per_branch + tap.offset,
                );
            }
        }
        for ((h, layers), cache) in self
            .layout
            .heads
            .iter()
            .zip(&self.heads)
            .zip(ws.heads.iter_mut())
        {
            gather(
                &ws.features,
                width,
                per_branch,
                &h.sources,
                n,
                &mut cache.input,
            );
            let [fc1, fc2] = layers;
            match h.readout {
                Readout::Dense => {
                    dense_forward(fc1, &cache.input, n, &mut cache.hidden);
                    ops::tanh_in_place(&mut cache.hidden);
                    dense_forward(fc2, &cache.hidden, n, &mut cache.output);
                }
                Readout::Heatmap(map) => heatmap::forward(
                    (fc1, fc2),
                    map,
                    &cache.input,
                    n,
                    &mut cache.heatmap,
                    &mut cache.output,
                ),
            }
        }
    }
}

/// Layer names are the checkpoint keys: `{branch}.conv{i}.{weight|bias}` for the branches,
/// then `{head}.fc{i}.{weight|bias}` for the heads (`{head}.pointwise{i}.…`, shaped as
/// 1 × 1 convolutions, for a fully convolutional head).
///
/// ```
/// use drogue_landmarks::{Arch, NetConfig, Network};
/// use drogue_nn::ParamSet;
/// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
/// let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
/// assert_eq!(names[0], "inner.conv1.weight");
/// assert!(names.contains(&"outer_head.fc2.bias".to_string()));
/// assert!(net.zeros_like().parameters().iter().all(|(_, p)| p.iter().all(|v| *v == 0.0)));
/// ```
impl ParamSet for Network {
    fn tensors(&self) -> Vec<Tensor<'_>> {
        let mut out = Vec::new();
        for (name, b) in self.layout.branches.iter().zip(&self.branches) {
            for (i, c) in b.iter().enumerate() {
                out.push(Tensor {
                    name: format!("{name}.conv{}.weight", i + 1),
                    shape: vec![c.outputs, c.inputs, c.kernel, c.kernel],
                    values: &c.weight,
                });
                out.push(Tensor {
                    name: format!("{name}.conv{}.bias", i + 1),
                    shape: vec![c.outputs],
                    values: &c.bias,
                });
            }
        }
        for (h, layers) in self.layout.heads.iter().zip(&self.heads) {
            let (layer, pointwise) = match h.readout {
                Readout::Dense => ("fc", false),
                Readout::Heatmap(_) => ("pointwise", true),
            };
            for (i, d) in layers.iter().enumerate() {
                let mut shape = vec![d.outputs, d.inputs];
                if pointwise {
                    shape.extend([1, 1]);
                }
                out.push(Tensor {
                    name: format!("{}.{layer}{}.weight", h.name, i + 1),
                    shape,
                    values: &d.weight,
                });
                out.push(Tensor {
                    name: format!("{}.{layer}{}.bias", h.name, i + 1),
                    shape: vec![d.outputs],
                    values: &d.bias,
                });
            }
        }
        out
    }

    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.fast.reset();
        let mut out: Vec<&mut [f32]> = Vec::new();
        for b in self.branches.iter_mut() {
            for c in b.iter_mut() {
                out.push(&mut c.weight);
                out.push(&mut c.bias);
            }
        }
        for layers in self.heads.iter_mut() {
            for d in layers.iter_mut() {
                out.push(&mut d.weight);
                out.push(&mut d.bias);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::Arch;

    /// The sizes docs/NETWORK.md gives for each preset (parameters, multiply–adds a crop).
    #[test]
    fn the_presets_have_the_documented_sizes() {
        let sizes = [
            (Arch::Mpdcnn, 1_808_456, 24.2),
            (Arch::Svnet, 910_156, 12.1),
            (Arch::Smcnet, 4_332_776, 7.9),
            (Arch::Tnet, 1_908_856, 16.8),
            (Arch::Sdn, 223_488, 19.8),
            (Arch::Cascnn, 238_036, 11.4),
            (Arch::CascnnPatch, 17_362, 0.18),
            (Arch::Casfcn, 333_148, 24.2),
            (Arch::CasfcnPatch, 10_101, 0.21),
        ];
        for (arch, parameters, mega_macs) in sizes {
            let config = NetConfig::preset(arch);
            let net = Network::new(config.clone()).unwrap();
            let macs = config.forward_macs().unwrap() as f64 / 1e6;
            assert_eq!(net.parameter_count(), parameters, "{arch:?}");
            assert!(
                (macs - mega_macs).abs() < 0.05 * mega_macs.min(1.0),
                "{arch:?}: {macs}"
            );
        }
        // SDN pools after its third and sixth convolutions only.
        let sdn = NetConfig::preset(Arch::Sdn).shape().unwrap();
        assert_eq!(sdn.sides, [64, 62, 60, 29, 27, 25, 11, 9, 7, 5]);
        assert_eq!(sdn.per_branch, 48 * 25);
        // A refinement network: 16 → 13 → 6 → 4 → 2, one landmark out.
        let patch = NetConfig::preset(Arch::CascnnPatch);
        assert_eq!(patch.shape().unwrap().sides, [16, 6, 2]);
        let out = Network::new(patch)
            .unwrap()
            .forward(&[0.5; 2 * 16 * 16], 2, &mut Workspace::default())
            .unwrap();
        for sample in out.values.chunks_exact(96) {
            assert!(sample[..2].iter().all(|v| v.is_finite()));
            assert!(sample[2..].iter().all(|v| v.is_nan()));
        }
        // The cascaded FCN's trunks keep a map: 6 × 6 and 4 × 4 cells.
        let level1 = NetConfig::preset(Arch::Casfcn).shape().unwrap();
        assert_eq!(level1.sides, [64, 30, 14, 12, 10, 6]);
        let patch = NetConfig::preset(Arch::CasfcnPatch).shape().unwrap();
        assert_eq!(patch.sides, [16, 6, 4]);
    }

    /// A fully convolutional head's outputs are expected cell positions: inside the grid's
    /// span, the centre for a map of equal scores, and not the fully connected head's.
    #[test]
    fn a_fully_convolutional_head_reads_positions_inside_its_grid() {
        let mut net = Network::new(NetConfig::preset(Arch::Casfcn)).unwrap();
        let images: Vec<f32> = (0..3 * 64 * 64)
            .map(|i| ((i * 37) % 101) as f32 / 100.0)
            .collect();
        let out = net.forward(&images, 3, &mut Workspace::default()).unwrap();
        assert!(
            out.values.iter().all(|v| (0.05..=0.95).contains(v)),
            "{:?}",
            &out.values[..8]
        );
        // Zero scores everywhere: every landmark reads the grid's centre.
        net.heads[0][1].weight.fill(0.0);
        net.heads[0][1].bias.fill(0.0);
        net.fast.reset();
        let out = net
            .forward(&images[..64 * 64], 1, &mut Workspace::default())
            .unwrap();
        assert!(
            out.values.iter().all(|v| (v - 0.5).abs() < 1e-5),
            "{:?}",
            &out.values[..8]
        );
        let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
        assert!(
            names.contains(&"head.pointwise2.weight".to_string()),
            "{names:?}"
        );
        let shapes = net.tensors();
        let w = shapes
            .iter()
            .find(|t| t.name == "head.pointwise1.weight")
            .unwrap();
        assert_eq!(w.shape, [120, 120, 1, 1]);
    }
}
