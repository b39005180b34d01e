//! Network configurations: the architectures, their presets, and the layout of branches and
//! heads each architecture implies.

use serde::{Deserialize, Serialize};

use drogue_geometry::{INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS};
use drogue_nn::{NnError, Result};

pub(crate) use crate::heatmap::MapShape;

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
    /// SVNet-style (Table III): a weight-tied (Siamese) pair of extractors, which on one
    /// crop is one shared trunk, with a hub head and a rim head and no fusion.
    Svnet,
    /// SMCNet-style (Table III): one convolution per branch, the two branches' features
    /// fused into one head for all 48 landmarks.
    Smcnet,
    /// TNet-style (Table III): two convolutions per branch, fused into one head.
    Tnet,
    /// SDN-style (Table II): one deep network of three groups of three convolutions,
    /// pooled after the first two groups, one head for all 48 landmarks.
    Sdn,
    /// The cascaded CNN's first level (Table II; Sun et al.'s F1): one trunk of four
    /// convolutions, its last convolution's features into one head for all 48 landmarks.
    #[serde(rename = "cascnn-level1")]
    Cascnn,
    /// A refinement network of the cascaded CNN's later levels: one small trunk on a patch
    /// around one landmark, one head for that landmark's position in the patch.
    #[serde(rename = "cascnn-patch")]
    CascnnPatch,
    /// The cascaded FCN's first level (Table II): the cascaded CNN's trunk without its last
    /// pooling, its fully connected layers as 1 × 1 convolutions giving one score map per
    /// landmark, read by a spatial soft-argmax.
    #[serde(rename = "casfcn-level1")]
    Casfcn,
    /// A refinement network of the cascaded FCN: the cascaded CNN's patch trunk without its
    /// last pooling, one score map read by a soft-argmax.
    #[serde(rename = "casfcn-patch")]
    CasfcnPatch,
}

impl Arch {
    /// All architectures, MPDCNN first.
    pub const ALL: [Arch; 13] = [
        Arch::Mpdcnn,
        Arch::Sc1,
        Arch::Sc2,
        Arch::Flownet,
        Arch::Smnet,
        Arch::Svnet,
        Arch::Smcnet,
        Arch::Tnet,
        Arch::Sdn,
        Arch::Cascnn,
        Arch::CascnnPatch,
        Arch::Casfcn,
        Arch::CasfcnPatch,
    ];

    /// The name used in files and on the command line.
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::Arch::Flownet.name(), "flownet");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Arch::Mpdcnn => "mpdcnn",
            Arch::Sc1 => "sc1",
            Arch::Sc2 => "sc2",
            Arch::Flownet => "flownet",
            Arch::Smnet => "smnet",
            Arch::Svnet => "svnet",
            Arch::Smcnet => "smcnet",
            Arch::Tnet => "tnet",
            Arch::Sdn => "sdn",
            Arch::Cascnn => "cascnn-level1",
            Arch::CascnnPatch => "cascnn-patch",
            Arch::Casfcn => "casfcn-level1",
            Arch::CasfcnPatch => "casfcn-patch",
        }
    }

    /// Whether it predicts the 16 hub landmarks (a cascade's refinement network predicts
    /// one landmark in its patch, neither contour).
    ///
    /// ```
    /// assert!(!drogue_landmarks::Arch::Sc2.predicts_inner());
    /// ```
    pub fn predicts_inner(&self) -> bool {
        !matches!(self, Arch::Sc2 | Arch::CascnnPatch | Arch::CasfcnPatch)
    }

    /// Whether it predicts the 32 rim landmarks.
    ///
    /// ```
    /// assert!(!drogue_landmarks::Arch::Sc1.predicts_outer());
    /// ```
    pub fn predicts_outer(&self) -> bool {
        !matches!(self, Arch::Sc1 | Arch::CascnnPatch | Arch::CasfcnPatch)
    }

    /// Whether its heads are fully convolutional: 1 × 1 convolutions into one score map
    /// per landmark, read by a soft-argmax (the cascaded FCN's networks).
    ///
    /// ```
    /// assert!(drogue_landmarks::Arch::Casfcn.is_fully_convolutional());
    /// assert!(!drogue_landmarks::Arch::Cascnn.is_fully_convolutional());
    /// ```
    pub fn is_fully_convolutional(&self) -> bool {
        matches!(self, Arch::Casfcn | Arch::CasfcnPatch)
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
                    "unknown architecture `{s}` (expected one of {})",
                    Arch::ALL.map(|a| a.name()).join(", ")
                ))
            })
    }
}

/// One convolution layer: its size and the stage after it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvSpec {
    /// Output channels (filters).
    pub channels: usize,
    /// Square kernel side (valid convolution, stride 1).
    pub kernel: usize,
    /// Whether tanh is followed by |·| and 2×2 max-pooling (otherwise tanh alone). `None`,
    /// as in the configs written before the field existed: every convolution but the last
    /// pools (Sun et al.'s F1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pool: Option<bool>,
}

impl ConvSpec {
    /// A convolution whose stage follows the default rule (see [`ConvSpec::pool`]).
    ///
    /// ```
    /// let c = drogue_landmarks::ConvSpec::new(20, 5);
    /// assert_eq!((c.channels, c.kernel, c.pool), (20, 5, None));
    /// ```
    pub fn new(channels: usize, kernel: usize) -> Self {
        Self {
            channels,
            kernel,
            pool: None,
        }
    }

    /// The same convolution, pooled or not.
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::ConvSpec::new(20, 5).pooled(true).pool, Some(true));
    /// ```
    pub fn pooled(self, pool: bool) -> Self {
        Self {
            pool: Some(pool),
            ..self
        }
    }
}

/// Which convolutions' outputs a branch hands to the heads (flattened, concatenated).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Features {
    /// The last two convolutions' outputs, after their stages: Sun et al.'s and the
    /// paper's Flat3 + Flat4 (section IV-B).
    #[default]
    LastTwo,
    /// The last convolution's output alone.
    Last,
}

impl Features {
    fn is_default(&self) -> bool {
        *self == Features::default()
    }
}

/// Everything needed to rebuild a network (saved beside its weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// The architecture.
    pub arch: Arch,
    /// Side of the square grey input, pixels.
    pub input: usize,
    /// A branch's convolutions, in order (conv1, conv2, …).
    pub convs: Vec<ConvSpec>,
    /// Which convolutions' outputs reach the heads.
    #[serde(default, skip_serializing_if = "Features::is_default")]
    pub features: Features,
    /// Units of each head's hidden layer fc1.
    pub hidden: usize,
    /// The landmark scheme the network was trained on.
    pub scheme: LandmarkScheme,
    /// Seed of the initial weights.
    pub seed: u64,
}

/// Largest hidden layer of a head (sizes above it are refused before any allocation).
pub const MAX_HIDDEN: usize = 4096;
/// Most convolutions in a branch.
pub const MAX_CONVS: usize = 16;
/// Largest input side, pixels.
pub const MAX_INPUT: usize = 512;
/// Most channels of a convolution.
pub const MAX_CHANNELS: usize = 512;
/// Most weights and biases of a network (400 MB of f32).
pub const MAX_PARAMETERS: usize = 100_000_000;

/// Sizes of one branch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct BranchShape {
    /// Input side of each conv, and the last stage's output side at the end.
    pub(crate) sides: Vec<usize>,
    /// Channels into each conv: 1, C1, C2, ….
    pub(crate) channels_in: Vec<usize>,
    /// Whether each conv's stage pools (tanh, |·|, max-pool) or is tanh alone.
    pub(crate) pools: Vec<bool>,
    /// The convs whose outputs are the branch's features, in order.
    pub(crate) taps: Vec<Tap>,
    /// Feature values of one branch.
    pub(crate) per_branch: usize,
}

/// One conv's output handed to the heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Tap {
    pub(crate) conv: usize,
    pub(crate) offset: usize,
    pub(crate) channels: usize,
    /// Pixels of one channel (the stage's output side squared).
    pub(crate) area: usize,
}

impl BranchShape {
    /// Spatial area of conv `i`'s stage output.
    pub(crate) fn area(&self, i: usize) -> usize {
        self.sides[i + 1] * self.sides[i + 1]
    }
}

/// Sun et al.'s four convolutions (20, 40, 60, 80 channels) with these kernel sides.
fn sun_convs(kernels: [usize; 4]) -> Vec<ConvSpec> {
    let channels = [20, 40, 60, 80];
    (0..4)
        .map(|i| ConvSpec::new(channels[i], kernels[i]))
        .collect()
}

impl NetConfig {
    /// The default network for `arch`. Sun et al.'s F1 (20 4×4, 40 3×3, 60 3×3, 80 2×2
    /// filters on 39×39, 120 hidden units) scaled to a 64×64 input: 20 5×5, 40 3×3, 60 3×3,
    /// 80 3×3 (sides 64 → 60 → 30 → 28 → 14 → 12 → 6 → 4) for the paper's networks and
    /// SVNet; SMCNet keeps its first convolution, TNet its first two (both pooled); SDN is
    /// three groups of three 3×3 convolutions of 12, 24 and 48 channels, pooled after the
    /// first two groups (64 → 58 → 29 → 23 → 11 → 5); the cascaded CNN's first level is the
    /// four-convolution trunk with its last convolution's features only (Sun et al.'s fc1
    /// reads conv4), its refinement networks conv 20 4×4 and 40 3×3, both pooled, on a
    /// 16 × 16 patch (16 → 13 → 6 → 4 → 2) with 60 hidden units; the cascaded FCN's
    /// networks are those trunks without their last pooling, the first level's with `fc1`
    /// as a 120-channel 5 × 5 convolution (64 → … → 12 → 10 → 6, each cell seeing 60 of
    /// the 64 pixels), then 1 × 1 convolutions of 120 and 60 channels.
    /// The choices where the papers are silent are in docs/NETWORK.md.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, NetConfig};
    /// let c = NetConfig::preset(Arch::Mpdcnn);
    /// assert_eq!(c.input, 64);
    /// assert!(c.validate().is_ok());
    /// assert_eq!(NetConfig::preset(Arch::Sdn).convs.len(), 9);
    /// ```
    pub fn preset(arch: Arch) -> Self {
        let (convs, features) = match arch {
            Arch::Smcnet => (vec![ConvSpec::new(20, 5).pooled(true)], Features::Last),
            Arch::Tnet => (
                vec![ConvSpec::new(20, 5), ConvSpec::new(40, 3).pooled(true)],
                Features::Last,
            ),
            Arch::Cascnn => (sun_convs([5, 3, 3, 3]), Features::Last),
            Arch::CascnnPatch => (
                vec![ConvSpec::new(20, 4), ConvSpec::new(40, 3).pooled(true)],
                Features::Last,
            ),
            Arch::Casfcn => (
                vec![
                    ConvSpec::new(20, 5).pooled(true),
                    ConvSpec::new(40, 3).pooled(true),
                    ConvSpec::new(60, 3).pooled(false),
                    ConvSpec::new(80, 3).pooled(false),
                    ConvSpec::new(120, 5).pooled(false),
                ],
                Features::Last,
            ),
            Arch::CasfcnPatch => (
                vec![ConvSpec::new(20, 4).pooled(true), ConvSpec::new(40, 3)],
                Features::Last,
            ),
            Arch::Sdn => (
                [12, 24, 48]
                    .into_iter()
                    .enumerate()
                    .flat_map(|(group, channels)| {
                        (0..3).map(move |i| ConvSpec::new(channels, 3).pooled(i == 2 && group < 2))
                    })
                    .collect(),
                Features::Last,
            ),
            _ => (sun_convs([5, 3, 3, 3]), Features::LastTwo),
        };
        let (input, hidden) = match arch {
            Arch::CascnnPatch | Arch::CasfcnPatch => (16, 60),
            _ => (64, 120),
        };
        Self {
            arch,
            input,
            convs,
            features,
            hidden,
            scheme: LandmarkScheme::MajorAxis,
            seed: 0,
        }
    }

    /// Sun et al.'s F1 itself: 39×39 input, 20 4×4, 40 3×3, 60 3×3, 80 2×2, 120 hidden,
    /// Flat3 + Flat4 (whatever trunk `arch`'s preset has).
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::NetConfig::sun_f1(drogue_landmarks::Arch::Sc1).input, 39);
    /// ```
    pub fn sun_f1(arch: Arch) -> Self {
        Self {
            input: 39,
            convs: sun_convs([4, 3, 3, 2]),
            features: Features::LastTwo,
            ..Self::preset(arch)
        }
    }

    /// Whether conv `i`'s stage pools.
    fn pools(&self, i: usize) -> bool {
        self.convs[i].pool.unwrap_or(i + 1 < self.convs.len())
    }

    pub(crate) fn shape(&self) -> Result<BranchShape> {
        let n = self.convs.len();
        if !(1..=MAX_CONVS).contains(&n) {
            return Err(NnError::Config(format!(
                "{n} convolutions: a branch has 1–{MAX_CONVS}"
            )));
        }
        let mut sides = Vec::with_capacity(n + 1);
        let mut channels_in = Vec::with_capacity(n);
        let pools: Vec<bool> = (0..n).map(|i| self.pools(i)).collect();
        let mut side = self.input;
        let mut channels = 1;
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
            sides.push(side);
            channels_in.push(channels);
            channels = c.channels;
            let out = side - c.kernel + 1;
            side = if pools[i] { out / 2 } else { out };
            if side == 0 {
                return Err(NnError::Config(format!(
                    "conv{} leaves no pixels (input {} too small)",
                    i + 1,
                    self.input
                )));
            }
        }
        sides.push(side);
        let tapped: Vec<usize> = match self.features {
            Features::Last => vec![n - 1],
            Features::LastTwo if n >= 2 => vec![n - 2, n - 1],
            Features::LastTwo => {
                return Err(NnError::Config(
                    "features `last-two` need at least two convolutions".into(),
                ));
            }
        };
        let mut taps = Vec::with_capacity(tapped.len());
        let mut offset = 0;
        for conv in tapped {
            let area = sides[conv + 1] * sides[conv + 1];
            let channels = self.convs[conv].channels;
            taps.push(Tap {
                conv,
                offset,
                channels,
                area,
            });
            offset += channels * area;
        }
        Ok(BranchShape {
            sides,
            channels_in,
            pools,
            taps,
            per_branch: offset,
        })
    }

    /// Check that the layers fit the input.
    ///
    /// ```
    /// let mut c = drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1);
    /// c.input = 16;
    /// assert!(c.validate().is_err());
    /// c.input = 64;
    /// c.hidden = 1 << 40; // a corrupt config.json: refused, not allocated
    /// assert!(c.validate().unwrap_err().to_string().contains("4096"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_HIDDEN).contains(&self.hidden) {
            return Err(NnError::Config(format!(
                "hidden {} must be within 1–{MAX_HIDDEN}",
                self.hidden
            )));
        }
        if !(8..=MAX_INPUT).contains(&self.input) {
            return Err(NnError::Config(format!(
                "input {} must be within 8–{MAX_INPUT} pixels",
                self.input
            )));
        }
        if let Some((i, c)) = self
            .convs
            .iter()
            .enumerate()
            .find(|(_, c)| c.channels > MAX_CHANNELS || c.kernel > 15)
        {
            return Err(NnError::Config(format!(
                "conv{}: {} channels of {}×{} (at most {MAX_CHANNELS} channels, kernels up to 15)",
                i + 1,
                c.channels,
                c.kernel,
                c.kernel
            )));
        }
        if self.arch.is_fully_convolutional() && self.features != Features::Last {
            return Err(NnError::Config(format!(
                "features `last-two`: a {} network's head reads its last map only (features `last`)",
                self.arch.name()
            )));
        }
        let shape = self.shape()?;
        let layout = Layout::of(self, &shape);
        let conv: u128 = (0..self.convs.len())
            .map(|i| {
                let c = &self.convs[i];
                (c.channels * (shape.channels_in[i] * c.kernel * c.kernel + 1)) as u128
            })
            .sum();
        let heads: u128 = layout
            .heads
            .iter()
            .map(|h| {
                (self.hidden as u128) * (h.first_inputs() as u128 + 1)
                    + (h.second_outputs() as u128) * (self.hidden as u128 + 1)
            })
            .sum();
        let total = conv * layout.branches.len() as u128 + heads;
        if total > MAX_PARAMETERS as u128 {
            return Err(NnError::Config(format!(
                "{total} parameters: at most {MAX_PARAMETERS} (a smaller input, fewer channels or hidden units)"
            )));
        }
        Ok(())
    }

    /// Multiply–adds of one forward pass of one crop.
    ///
    /// ```
    /// let c = drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn);
    /// let mflop = 2.0 * c.forward_macs().unwrap() as f64 / 1e6;
    /// assert!(mflop > 40.0 && mflop < 60.0, "{mflop}"); // about 48 MFLOP
    /// ```
    pub fn forward_macs(&self) -> Result<u64> {
        let s = self.shape()?;
        let mut branch = 0u64;
        for i in 0..self.convs.len() {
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
            .map(|h| {
                (h.positions()
                    * (h.first_inputs() * self.hidden + self.hidden * h.second_outputs()))
                    as u64
            })
            .sum();
        Ok(branch * layout.branches.len() as u64 + heads)
    }
}

/// Which landmarks a head regresses (normalised coordinates, 2 per landmark).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Inner,
    Outer,
    All,
    /// One landmark (a cascade's refinement network), in the first two values.
    Point,
}

impl Part {
    pub(crate) fn outputs(self) -> usize {
        2 * match self {
            Part::Inner => INNER_LANDMARKS,
            Part::Outer => OUTER_LANDMARKS,
            Part::All => INNER_LANDMARKS + OUTER_LANDMARKS,
            Part::Point => 1,
        }
    }
}

/// How a head reads its features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Readout {
    /// `fc1` (tanh) and `fc2` on the flattened features.
    Dense,
    /// Two 1 × 1 convolutions over the map (tanh between) into one score map per landmark,
    /// each read by a soft-argmax ([`crate::heatmap`]).
    Heatmap(MapShape),
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeadLayout {
    pub(crate) name: &'static str,
    /// Indices of the branches whose features are concatenated into the input.
    pub(crate) sources: Vec<usize>,
    pub(crate) features: usize,
    pub(crate) part: Part,
    pub(crate) outputs: usize,
    pub(crate) readout: Readout,
}

impl HeadLayout {
    /// Inputs of the head's first layer (a cell's channels for a heatmap head).
    pub(crate) fn first_inputs(&self) -> usize {
        match self.readout {
            Readout::Dense => self.features,
            Readout::Heatmap(map) => map.channels,
        }
    }

    /// Outputs of the head's second layer (one score per landmark for a heatmap head).
    pub(crate) fn second_outputs(&self) -> usize {
        match self.readout {
            Readout::Dense => self.outputs,
            Readout::Heatmap(_) => self.outputs / 2,
        }
    }

    /// Positions the head's layers run at (a heatmap head's every cell).
    pub(crate) fn positions(&self) -> usize {
        match self.readout {
            Readout::Dense => 1,
            Readout::Heatmap(map) => map.area(),
        }
    }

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
    pub(crate) branches: Vec<&'static str>,
    pub(crate) heads: Vec<HeadLayout>,
}

impl Layout {
    pub(crate) fn of(config: &NetConfig, s: &BranchShape) -> Self {
        let per_branch = s.per_branch;
        let head = |name, sources: Vec<usize>, part: Part| HeadLayout {
            name,
            features: per_branch * sources.len(),
            sources,
            part,
            outputs: part.outputs(),
            readout: Readout::Dense,
        };
        // A fully convolutional head reads the last tap's map (`validate` allows it only
        // with `Features::Last` and one branch).
        let map = MapShape {
            channels: s.taps.last().map_or(0, |t| t.channels),
            side: s.sides.last().copied().unwrap_or(0),
        };
        let heatmap = |name, part: Part| HeadLayout {
            readout: Readout::Heatmap(map),
            ..head(name, vec![0], part)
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
            Arch::Svnet => Layout {
                branches: vec!["shared"],
                heads: vec![
                    head("inner_head", vec![0], Part::Inner),
                    head("outer_head", vec![0], Part::Outer),
                ],
            },
            Arch::Smcnet | Arch::Tnet => Layout {
                branches: vec!["inner", "outer"],
                heads: vec![head("head", vec![0, 1], Part::All)],
            },
            Arch::Sdn | Arch::Cascnn => Layout {
                branches: vec!["trunk"],
                heads: vec![head("head", vec![0], Part::All)],
            },
            Arch::CascnnPatch => Layout {
                branches: vec!["trunk"],
                heads: vec![head("head", vec![0], Part::Point)],
            },
            Arch::Casfcn => Layout {
                branches: vec!["trunk"],
                heads: vec![heatmap("head", Part::All)],
            },
            Arch::CasfcnPatch => Layout {
                branches: vec!["trunk"],
                heads: vec![heatmap("head", Part::Point)],
            },
        }
    }
}
