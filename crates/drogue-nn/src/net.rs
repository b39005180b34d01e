//! The landmark networks: MPDCNN (section IV-B) and its baselines, with an explicit forward
//! and backward pass.
//!
//! A *branch* is four convolutions: `conv1–conv3` each followed by tanh, |·| and 2×2
//! max-pooling (`maxp1–maxp3`), `conv4` by tanh. A branch's features are `Flat3` (flattened
//! `maxp3`) and `Flat4` (flattened `conv4`). A *head* is `fc1` (tanh) and `fc2` (linear),
//! regressing landmarks normalised to the box (equation 4). The architectures differ in
//! which features reach which head:
//!
//! | arch | branches | heads |
//! |---|---|---|
//! | `mpdcnn` | inner, outer | inner_head and outer_head, each on the concatenation of all four Flats (the fusion) |
//! | `smnet` | inner, outer | inner_head on the inner branch's Flats, outer_head on the outer's (no cross fusion) |
//! | `flownet` | inner, outer | one head on all four Flats regressing all 48 landmarks |
//! | `sc1` | inner | inner_head (16 landmarks) |
//! | `sc2` | outer | outer_head (32 landmarks) |
//!
//! Layer names are the checkpoint keys: `inner.conv1.weight`, `outer_head.fc2.bias`, …

use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use drogue_geometry::{INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS};

use crate::error::{NnError, Result};
use crate::matmul::{View, matmul};
use crate::ops;

mod onnx;

/// Which network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// The paper's multitask parallel network with cross-feature fusion.
    Mpdcnn,
    /// Single network for the 16 hub landmarks.
    Sc1,
    /// Single network for the 32 rim landmarks.
    Sc2,
    /// FlowNet-style: fused features, one head for all 48 landmarks.
    Flownet,
    /// SMNet-style: two branches, each head on its own branch only.
    Smnet,
}

impl Arch {
    /// All architectures, MPDCNN first.
    pub const ALL: [Arch; 5] = [
        Arch::Mpdcnn,
        Arch::Sc1,
        Arch::Sc2,
        Arch::Flownet,
        Arch::Smnet,
    ];

    /// The name used in files and on the command line.
    ///
    /// ```
    /// assert_eq!(drogue_nn::Arch::Flownet.name(), "flownet");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Arch::Mpdcnn => "mpdcnn",
            Arch::Sc1 => "sc1",
            Arch::Sc2 => "sc2",
            Arch::Flownet => "flownet",
            Arch::Smnet => "smnet",
        }
    }

    /// Whether it predicts the 16 hub landmarks.
    ///
    /// ```
    /// assert!(!drogue_nn::Arch::Sc2.predicts_inner());
    /// ```
    pub fn predicts_inner(&self) -> bool {
        *self != Arch::Sc2
    }

    /// Whether it predicts the 32 rim landmarks.
    ///
    /// ```
    /// assert!(!drogue_nn::Arch::Sc1.predicts_outer());
    /// ```
    pub fn predicts_outer(&self) -> bool {
        *self != Arch::Sc1
    }
}

impl std::str::FromStr for Arch {
    type Err = NnError;
    fn from_str(s: &str) -> Result<Self> {
        Arch::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                NnError::Config(format!(
                    "unknown architecture `{s}` (expected mpdcnn, sc1, sc2, flownet or smnet)"
                ))
            })
    }
}

/// One convolution layer's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvSpec {
    /// Output channels (filters).
    pub channels: usize,
    /// Square kernel side.
    pub kernel: usize,
}

/// Everything needed to rebuild a network (saved beside its weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// The architecture.
    pub arch: Arch,
    /// Side of the square grey input, pixels.
    pub input: usize,
    /// conv1–conv4.
    pub convs: [ConvSpec; 4],
    /// Units of each head's hidden layer fc1.
    pub hidden: usize,
    /// The landmark scheme the network was trained on.
    pub scheme: LandmarkScheme,
    /// Seed of the initial weights.
    pub seed: u64,
}

/// Spatial sizes of one branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BranchShape {
    /// Input side of each conv, and conv4's output side at index 4.
    pub(crate) sides: [usize; 5],
    /// Channels in: 1, C1, C2, C3.
    pub(crate) channels_in: [usize; 4],
    pub(crate) flat3: usize,
    pub(crate) flat4: usize,
}

impl NetConfig {
    /// The default network for `arch`: Sun et al.'s F1 (20 4×4, 40 3×3, 60 3×3, 80 2×2
    /// filters on 39×39, 120 hidden units) scaled to a 64×64 input: 20 5×5, 40 3×3, 60 3×3,
    /// 80 3×3 (sides 64 → 60 → 30 → 28 → 14 → 12 → 6 → 4).
    ///
    /// ```
    /// let c = drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn);
    /// assert_eq!(c.input, 64);
    /// assert!(c.validate().is_ok());
    /// ```
    pub fn preset(arch: Arch) -> Self {
        Self {
            arch,
            input: 64,
            convs: [
                ConvSpec {
                    channels: 20,
                    kernel: 5,
                },
                ConvSpec {
                    channels: 40,
                    kernel: 3,
                },
                ConvSpec {
                    channels: 60,
                    kernel: 3,
                },
                ConvSpec {
                    channels: 80,
                    kernel: 3,
                },
            ],
            hidden: 120,
            scheme: LandmarkScheme::MajorAxis,
            seed: 0,
        }
    }

    /// Sun et al.'s F1 itself: 39×39 input, 20 4×4, 40 3×3, 60 3×3, 80 2×2, 120 hidden.
    ///
    /// ```
    /// assert_eq!(drogue_nn::NetConfig::sun_f1(drogue_nn::Arch::Sc1).input, 39);
    /// ```
    pub fn sun_f1(arch: Arch) -> Self {
        Self {
            input: 39,
            convs: [
                ConvSpec {
                    channels: 20,
                    kernel: 4,
                },
                ConvSpec {
                    channels: 40,
                    kernel: 3,
                },
                ConvSpec {
                    channels: 60,
                    kernel: 3,
                },
                ConvSpec {
                    channels: 80,
                    kernel: 2,
                },
            ],
            ..Self::preset(arch)
        }
    }

    fn shape(&self) -> Result<BranchShape> {
        let mut sides = [0usize; 5];
        let mut side = self.input;
        let mut channels_in = [1usize; 4];
        for (i, c) in self.convs.iter().enumerate() {
            if c.channels == 0 || c.kernel == 0 || c.kernel > side {
                return Err(NnError::Config(format!(
                    "conv{}: {} {}×{} filters do not fit a {side}×{side} input",
                    i + 1,
                    c.channels,
                    c.kernel,
                    c.kernel
                )));
            }
            sides[i] = side;
            if i > 0 {
                channels_in[i] = self.convs[i - 1].channels;
            }
            let out = side - c.kernel + 1;
            side = if i < 3 { out / 2 } else { out };
            if side == 0 {
                return Err(NnError::Config(format!(
                    "conv{} leaves no pixels (input {} too small)",
                    i + 1,
                    self.input
                )));
            }
        }
        sides[4] = side;
        Ok(BranchShape {
            sides,
            channels_in,
            flat3: self.convs[2].channels * sides[3] * sides[3],
            flat4: self.convs[3].channels * sides[4] * sides[4],
        })
    }

    /// Check that the layers fit the input.
    ///
    /// ```
    /// let mut c = drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc1);
    /// c.input = 16;
    /// assert!(c.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        if self.hidden == 0 {
            return Err(NnError::Config("hidden must be at least 1".into()));
        }
        self.shape().map(|_| ())
    }

    /// Multiply–adds of one forward pass of one crop.
    ///
    /// ```
    /// let c = drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn);
    /// let mflop = 2.0 * c.forward_macs().unwrap() as f64 / 1e6;
    /// assert!(mflop > 40.0 && mflop < 60.0, "{mflop}"); // about 48 MFLOP
    /// ```
    pub fn forward_macs(&self) -> Result<u64> {
        let s = self.shape()?;
        let mut branch = 0u64;
        for i in 0..4 {
            let out = s.sides[i] - self.convs[i].kernel + 1;
            branch += (out
                * out
                * self.convs[i].channels
                * s.channels_in[i]
                * self.convs[i].kernel
                * self.convs[i].kernel) as u64;
        }
        let layout = Layout::of(self, &s);
        let heads: u64 = layout
            .heads
            .iter()
            .map(|h| (h.features * self.hidden + self.hidden * h.outputs) as u64)
            .sum();
        Ok(branch * layout.branches.len() as u64 + heads)
    }
}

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

/// Which landmarks a head regresses (normalised coordinates, 2 per landmark).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Inner,
    Outer,
    All,
}

impl Part {
    fn outputs(self) -> usize {
        2 * match self {
            Part::Inner => INNER_LANDMARKS,
            Part::Outer => OUTER_LANDMARKS,
            Part::All => INNER_LANDMARKS + OUTER_LANDMARKS,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeadLayout {
    name: &'static str,
    /// Indices of the branches whose Flat3 and Flat4 are concatenated into the input.
    pub(crate) sources: Vec<usize>,
    features: usize,
    pub(crate) part: Part,
    pub(crate) outputs: usize,
}

impl HeadLayout {
    /// Where this head's values start in a sample's 96 landmark values.
    pub(crate) fn offset(&self) -> usize {
        match self.part {
            Part::Outer => 2 * INNER_LANDMARKS,
            _ => 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layout {
    branches: Vec<&'static str>,
    pub(crate) heads: Vec<HeadLayout>,
}

impl Layout {
    fn of(config: &NetConfig, s: &BranchShape) -> Self {
        let per_branch = s.flat3 + s.flat4;
        let head = |name, sources: Vec<usize>, part: Part| HeadLayout {
            name,
            features: per_branch * sources.len(),
            sources,
            part,
            outputs: part.outputs(),
        };
        match config.arch {
            Arch::Mpdcnn => Layout {
                branches: vec!["inner", "outer"],
                heads: vec![
                    head("inner_head", vec![0, 1], Part::Inner),
                    head("outer_head", vec![0, 1], Part::Outer),
                ],
            },
            Arch::Smnet => Layout {
                branches: vec!["inner", "outer"],
                heads: vec![
                    head("inner_head", vec![0], Part::Inner),
                    head("outer_head", vec![1], Part::Outer),
                ],
            },
            Arch::Flownet => Layout {
                branches: vec!["inner", "outer"],
                heads: vec![head("head", vec![0, 1], Part::All)],
            },
            Arch::Sc1 => Layout {
                branches: vec!["inner"],
                heads: vec![head("inner_head", vec![0], Part::Inner)],
            },
            Arch::Sc2 => Layout {
                branches: vec!["outer"],
                heads: vec![head("outer_head", vec![0], Part::Outer)],
            },
        }
    }
}

/// A network: its configuration, branches and heads. Also used, with the same shapes, to
/// hold gradients and optimiser moments.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    config: NetConfig,
    pub(crate) shape: BranchShape,
    pub(crate) layout: Layout,
    pub(crate) branches: Vec<[Conv; 4]>,
    pub(crate) heads: Vec<[Dense; 2]>,
    /// The inference path's packed weights, built on first use and dropped by every
    /// method that can change a weight.
    fast: crate::infer::FastCache,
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
    branches: Vec<BranchCache>,
    heads: Vec<HeadCache>,
    features: Vec<f32>,
    d_features: Vec<f32>,
    d_input: Vec<f32>,
    scratch: Vec<f32>,
    scratch2: Vec<f32>,
    /// Buffers of the batch-1 inference path.
    fast: crate::infer::Buffers,
}

#[derive(Debug, Default)]
struct BranchCache {
    cols: [Vec<f32>; 4],
    /// tanh outputs of conv1–conv4 (in place of the pre-activations).
    t: [Vec<f32>; 4],
    pooled: [Vec<f32>; 3],
    argmax: [Vec<u8>; 3],
    d_pooled: [Vec<f32>; 3],
}

#[derive(Debug, Default)]
struct HeadCache {
    input: Vec<f32>,
    hidden: Vec<f32>,
    output: Vec<f32>,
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
    /// let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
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
                std::array::from_fn(|i| {
                    let spec = config.convs[i];
                    let fan_in = shape.channels_in[i] * spec.kernel * spec.kernel;
                    Conv {
                        weight: uniform_init(&mut rng, spec.channels * fan_in, fan_in),
                        bias: uniform_init(&mut rng, spec.channels, fan_in),
                        inputs: shape.channels_in[i],
                        outputs: spec.channels,
                        kernel: spec.kernel,
                    }
                })
            })
            .collect();
        let heads = layout
            .heads
            .iter()
            .map(|h| {
                let fc1 = Dense {
                    weight: uniform_init(&mut rng, config.hidden * h.features, h.features),
                    bias: uniform_init(&mut rng, config.hidden, h.features),
                    inputs: h.features,
                    outputs: config.hidden,
                };
                let fc2 = Dense {
                    weight: uniform_init(&mut rng, h.outputs * config.hidden, config.hidden),
                    bias: uniform_init(&mut rng, h.outputs, config.hidden),
                    inputs: config.hidden,
                    outputs: h.outputs,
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
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc1)).unwrap();
    /// assert_eq!(net.config().arch, drogue_nn::Arch::Sc1);
    /// ```
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// The inference path's weights packed for `kernels`: built on first use, `None` for
    /// the portable kernels or ones that do not run here.
    pub(crate) fn packed(
        &self,
        kernels: crate::Kernels,
    ) -> Option<&std::sync::Arc<crate::infer::Packed>> {
        self.fast.get(self, kernels)
    }

    /// The same shapes, all zero (for gradients and optimiser moments).
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc1)).unwrap();
    /// let z = net.zeros_like();
    /// assert!(z.parameters().iter().all(|(_, p)| p.iter().all(|v| *v == 0.0)));
    /// ```
    pub fn zeros_like(&self) -> Self {
        let mut z = self.clone();
        z.visit_mut(|_, p| p.fill(0.0));
        z
    }

    /// Every parameter tensor with its checkpoint name, in a fixed order.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Mpdcnn)).unwrap();
    /// let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
    /// assert_eq!(names[0], "inner.conv1.weight");
    /// assert!(names.contains(&"outer_head.fc2.bias".to_string()));
    /// ```
    pub fn parameters(&self) -> Vec<(String, &[f32])> {
        let mut out = Vec::new();
        for (name, b) in self.layout.branches.iter().zip(&self.branches) {
            for (i, c) in b.iter().enumerate() {
                out.push((format!("{name}.conv{}.weight", i + 1), c.weight.as_slice()));
                out.push((format!("{name}.conv{}.bias", i + 1), c.bias.as_slice()));
            }
        }
        for (h, layers) in self.layout.heads.iter().zip(&self.heads) {
            for (i, d) in layers.iter().enumerate() {
                out.push((
                    format!("{}.fc{}.weight", h.name, i + 1),
                    d.weight.as_slice(),
                ));
                out.push((format!("{}.fc{}.bias", h.name, i + 1), d.bias.as_slice()));
            }
        }
        out
    }

    /// Shapes of the parameters, in the order of [`Network::parameters`].
    pub(crate) fn parameter_shapes(&self) -> Vec<Vec<usize>> {
        let mut out = Vec::new();
        for b in &self.branches {
            for c in b {
                out.push(vec![c.outputs, c.inputs, c.kernel, c.kernel]);
                out.push(vec![c.outputs]);
            }
        }
        for layers in &self.heads {
            for d in layers {
                out.push(vec![d.outputs, d.inputs]);
                out.push(vec![d.outputs]);
            }
        }
        out
    }

    /// Every parameter tensor, mutably, in the order of [`Network::parameters`].
    pub fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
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

    /// Visit every parameter tensor mutably, with its name.
    pub fn visit_mut(&mut self, mut f: impl FnMut(&str, &mut [f32])) {
        self.fast.reset();
        for (name, b) in self.layout.branches.iter().zip(self.branches.iter_mut()) {
            for (i, c) in b.iter_mut().enumerate() {
                f(&format!("{name}.conv{}.weight", i + 1), &mut c.weight);
                f(&format!("{name}.conv{}.bias", i + 1), &mut c.bias);
            }
        }
        for (h, layers) in self.layout.heads.iter().zip(self.heads.iter_mut()) {
            for (i, d) in layers.iter_mut().enumerate() {
                f(&format!("{}.fc{}.weight", h.name, i + 1), &mut d.weight);
                f(&format!("{}.fc{}.bias", h.name, i + 1), &mut d.bias);
            }
        }
    }

    /// Number of scalar parameters.
    ///
    /// ```
    /// # let net = drogue_nn::Network::new(drogue_nn::NetConfig::preset(drogue_nn::Arch::Sc2)).unwrap();
    /// assert!(net.parameter_count() > 100_000);
    /// ```
    pub fn parameter_count(&self) -> usize {
        self.parameters().iter().map(|(_, p)| p.len()).sum()
    }

    /// Copy the named branch's convolutions from `other` (the three-step strategy's step 2:
    /// MPDCNN's branches start from SC1's and SC2's).
    ///
    /// ```
    /// use drogue_nn::{Arch, NetConfig, Network};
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
        if self.config.convs != other.config.convs || self.config.input != other.config.input {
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
    /// use drogue_nn::{Arch, NetConfig, Network, Workspace};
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
        let per_branch = self.shape.flat3 + self.shape.flat4;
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
    /// use drogue_nn::{Arch, NetConfig, Network, Workspace};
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
            && let Some(packed) = self.packed(crate::Kernels::detect())
        {
            let mut values = vec![f32::NAN; 96];
            crate::infer::run_packed(self, packed, &mut ws.fast, images, &mut values);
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

    fn forward_into(&self, images: &[f32], n: usize, ws: &mut Workspace) {
        let s = self.shape;
        ws.branches
            .resize_with(self.branches.len(), BranchCache::default);
        ws.heads.resize_with(self.heads.len(), HeadCache::default);
        for (b, cache) in self.branches.iter().zip(ws.branches.iter_mut()) {
            for (i, conv) in b.iter().enumerate() {
                let side = s.sides[i];
                let (before, after) = cache.pooled.split_at_mut(i);
                let input: &[f32] = if i == 0 { images } else { &before[i - 1] };
                ops::conv_layer_forward(
                    input,
                    conv.inputs,
                    n,
                    (side, side),
                    conv.kernel,
                    (&conv.weight, &conv.bias),
                    &mut cache.cols[i],
                    &mut cache.t[i],
                    (i < 3).then(|| (&mut after[0], &mut cache.argmax[i])),
                );
            }
        }
        // Features of every branch: [N][Flat3 | Flat4], branches side by side.
        let per_branch = s.flat3 + s.flat4;
        let width = per_branch * self.branches.len();
        ws.features.resize(n * width, 0.0);
        for (bi, cache) in ws.branches.iter().enumerate() {
            let (c3, c4) = (self.config.convs[2].channels, self.config.convs[3].channels);
            ops::to_rows(
                &cache.pooled[2],
                c3,
                n,
                s.sides[3] * s.sides[3],
                &mut ws.features,
                width,
                bi * per_branch,
            );
            ops::to_rows(
                &cache.t[3],
                c4,
                n,
                s.sides[4] * s.sides[4],
                &mut ws.features,
                width,
                bi * per_branch + s.flat3,
            );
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
            dense_forward(fc1, &cache.input, n, &mut cache.hidden);
            ops::tanh_in_place(&mut cache.hidden);
            dense_forward(fc2, &cache.hidden, n, &mut cache.output);
        }
    }

    /// Loss of equation 1 (the sum of the parts' Euclidean losses, `1/(2N)·Σ‖p − p̂‖²` each)
    /// over a batch, and its gradient added into `grads` (scaled for a batch of `total`
    /// samples, of which these `count` are a share).
    fn loss_and_backward(
        &self,
        images: &[f32],
        targets: &[f32],
        count: usize,
        total: usize,
        ws: &mut Workspace,
        grads: &mut Network,
    ) -> f64 {
        grads.fast.reset();
        self.forward_into(images, count, ws);
        let s = self.shape;
        let per_branch = s.flat3 + s.flat4;
        let width = per_branch * self.branches.len();
        ws.d_features.clear();
        ws.d_features.resize(count * width, 0.0);
        let mut loss = 0.0f64;
        let scale = 1.0 / total as f32;
        for (hi, h) in self.layout.heads.iter().enumerate() {
            let cache = &mut ws.heads[hi];
            let offset = match h.part {
                Part::Outer => 2 * INNER_LANDMARKS,
                _ => 0,
            };
            // d output = (p̂ − p) / N.
            let d_out = &mut ws.scratch;
            d_out.resize(count * h.outputs, 0.0);
            for n in 0..count {
                for j in 0..h.outputs {
                    let diff = cache.output[n * h.outputs + j] - targets[n * 96 + offset + j];
                    loss += 0.5 * f64::from(diff) * f64::from(diff) / total as f64;
                    d_out[n * h.outputs + j] = diff * scale;
                }
            }
            let [fc1, fc2] = &self.heads[hi];
            let [g1, g2] = &mut grads.heads[hi];
            // fc2.
            let d_hidden = &mut ws.scratch2;
            dense_backward(fc2, g2, &cache.hidden, d_out, count, Some(d_hidden));
            ops::through_tanh(d_hidden, &cache.hidden);
            // fc1, into this head's input features.
            dense_backward(
                fc1,
                g1,
                &cache.input,
                d_hidden,
                count,
                Some(&mut ws.d_input),
            );
            scatter_add(
                &ws.d_input,
                &h.sources,
                per_branch,
                width,
                count,
                &mut ws.d_features,
            );
        }
        for (bi, (b, cache)) in self.branches.iter().zip(ws.branches.iter_mut()).enumerate() {
            let g = &mut grads.branches[bi];
            let (c3, c4) = (self.config.convs[2].channels, self.config.convs[3].channels);
            let (a3, a4) = (s.sides[3] * s.sides[3], s.sides[4] * s.sides[4]);
            // d conv4 output (after tanh) from Flat4, then through tanh.
            let mut dz = vec![0.0f32; c4 * count * a4];
            ops::from_rows_add(
                &ws.d_features,
                width,
                bi * per_branch + s.flat3,
                c4,
                count,
                a4,
                &mut dz,
            );
            ops::through_tanh(&mut dz, &cache.t[3]);
            // d maxp3 from Flat3.
            cache.d_pooled[2].clear();
            cache.d_pooled[2].resize(c3 * count * a3, 0.0);
            ops::from_rows_add(
                &ws.d_features,
                width,
                bi * per_branch,
                c3,
                count,
                a3,
                &mut cache.d_pooled[2],
            );
            for i in (0..4).rev() {
                let conv = &b[i];
                let side = s.sides[i];
                let out = side - conv.kernel + 1;
                if i < 3 {
                    ops::tanh_abs_pool_backward(
                        &cache.d_pooled[i],
                        &cache.t[i],
                        &cache.argmax[i],
                        conv.outputs * count,
                        out,
                        out,
                        &mut dz,
                    );
                }
                // d input, added to the previous pooled gradient below.
                let extra = &mut ws.scratch2;
                ops::conv_layer_backward(
                    &dz,
                    conv.inputs,
                    count,
                    (side, side),
                    conv.kernel,
                    &conv.weight,
                    &cache.cols[i],
                    (&mut g[i].weight, &mut g[i].bias),
                    &mut ws.scratch,
                    (i > 0).then_some(&mut *extra),
                );
                if i == 0 {
                    break; // no gradient for the input image
                }
                let prev = &mut cache.d_pooled[i - 1];
                if i == 3 {
                    for (a, b) in prev.iter_mut().zip(extra.iter()) {
                        *a += b;
                    }
                } else {
                    prev.clear();
                    prev.extend_from_slice(extra);
                }
            }
        }
        loss
    }
}

fn gather(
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

fn scatter_add(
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

fn dense_forward(layer: &Dense, x: &[f32], n: usize, y: &mut Vec<f32>) {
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
fn dense_backward(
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

/// Samples per forward–backward pass within a thread: small enough for the pass's buffers
/// to stay in cache, large enough for efficient matrix products.
const MICRO_BATCH: usize = 8;

/// One batch's loss and gradients, computed data-parallel over `workspaces.len()` threads.
///
/// `images` holds `count` grey images of the network's input size; `targets` `count × 96`
/// normalised landmark values (the parts an architecture does not predict are ignored).
pub fn loss_and_gradients(
    network: &Network,
    images: &[f32],
    targets: &[f32],
    count: usize,
    workspaces: &mut [Workspace],
    grads: &mut [Network],
) -> Result<f64> {
    let side = network.config.input;
    if images.len() != count * side * side || targets.len() != count * 96 {
        return Err(NnError::Shape(format!(
            "{} image values and {} targets for {count} samples",
            images.len(),
            targets.len()
        )));
    }
    if workspaces.is_empty() || workspaces.len() != grads.len() {
        return Err(NnError::Shape(
            "one workspace and one gradient buffer per thread".into(),
        ));
    }
    let threads = workspaces.len().min(count.max(1));
    let chunk = count.div_ceil(threads);
    for g in grads.iter_mut() {
        g.visit_mut(|_, p| p.fill(0.0));
    }
    let losses: Vec<f64> = workspaces
        .par_iter_mut()
        .zip(grads.par_iter_mut())
        .enumerate()
        .map(|(t, (ws, g))| {
            let start = (t * chunk).min(count);
            let end = ((t + 1) * chunk).min(count);
            if start == end {
                return 0.0;
            }
            // Micro-batches keep every buffer of a pass in cache; gradients accumulate.
            let mut loss = 0.0;
            let mut s = start;
            while s < end {
                let e = (s + MICRO_BATCH).min(end);
                loss += network.loss_and_backward(
                    &images[s * side * side..e * side * side],
                    &targets[s * 96..e * 96],
                    e - s,
                    count,
                    ws,
                    g,
                );
                s = e;
            }
            loss
        })
        .collect();
    // Sum the threads' gradients into the first.
    let (first, rest) = grads.split_at_mut(1);
    for other in rest.iter() {
        let sources: Vec<&[f32]> = other.parameters().into_iter().map(|(_, p)| p).collect();
        let mut k = 0;
        first[0].visit_mut(|_, p| {
            for (a, b) in p.iter_mut().zip(sources[k]) {
                *a += b;
            }
            k += 1;
        });
    }
    let loss: f64 = losses.iter().sum();
    if !loss.is_finite() {
        return Err(NnError::NonFiniteLoss(loss));
    }
    Ok(loss)
}
