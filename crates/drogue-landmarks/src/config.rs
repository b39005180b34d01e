//! Network configurations: the architectures, their presets, and the layout of branches and
//! heads each architecture implies.

use serde::{Deserialize, Serialize};

use drogue_geometry::{INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS};
use drogue_nn::{NnError, Result};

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
    /// assert_eq!(drogue_landmarks::Arch::Flownet.name(), "flownet");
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
    /// assert!(!drogue_landmarks::Arch::Sc2.predicts_inner());
    /// ```
    pub fn predicts_inner(&self) -> bool {
        *self != Arch::Sc2
    }

    /// Whether it predicts the 32 rim landmarks.
    ///
    /// ```
    /// assert!(!drogue_landmarks::Arch::Sc1.predicts_outer());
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

/// Largest hidden layer of a head (sizes above it are refused before any allocation).
pub const MAX_HIDDEN: usize = 4096;
/// Largest input side, pixels.
pub const MAX_INPUT: usize = 512;
/// Most channels of a convolution.
pub const MAX_CHANNELS: usize = 512;
/// Most weights and biases of a network (400 MB of f32).
pub const MAX_PARAMETERS: usize = 100_000_000;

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

/// Sun et al.'s four convolutions (20, 40, 60, 80 channels) with these kernel sides.
fn sun_convs(kernels: [usize; 4]) -> [ConvSpec; 4] {
    let channels = [20, 40, 60, 80];
    std::array::from_fn(|i| ConvSpec {
        channels: channels[i],
        kernel: kernels[i],
    })
}

impl NetConfig {
    /// The default network for `arch`: Sun et al.'s F1 (20 4×4, 40 3×3, 60 3×3, 80 2×2
    /// filters on 39×39, 120 hidden units) scaled to a 64×64 input: 20 5×5, 40 3×3, 60 3×3,
    /// 80 3×3 (sides 64 → 60 → 30 → 28 → 14 → 12 → 6 → 4).
    ///
    /// ```
    /// let c = drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn);
    /// assert_eq!(c.input, 64);
    /// assert!(c.validate().is_ok());
    /// ```
    pub fn preset(arch: Arch) -> Self {
        Self {
            arch,
            input: 64,
            convs: sun_convs([5, 3, 3, 3]),
            hidden: 120,
            scheme: LandmarkScheme::MajorAxis,
            seed: 0,
        }
    }

    /// Sun et al.'s F1 itself: 39×39 input, 20 4×4, 40 3×3, 60 3×3, 80 2×2, 120 hidden.
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::NetConfig::sun_f1(drogue_landmarks::Arch::Sc1).input, 39);
    /// ```
    pub fn sun_f1(arch: Arch) -> Self {
        Self {
            input: 39,
            convs: sun_convs([4, 3, 3, 2]),
            ..Self::preset(arch)
        }
    }

    pub(crate) fn shape(&self) -> Result<BranchShape> {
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
        let shape = self.shape()?;
        let layout = Layout::of(self, &shape);
        let conv: u128 = (0..4)
            .map(|i| {
                let c = &self.convs[i];
                (c.channels * (shape.channels_in[i] * c.kernel * c.kernel + 1)) as u128
            })
            .sum();
        let heads: u128 = layout
            .heads
            .iter()
            .map(|h| {
                (self.hidden as u128) * (h.features as u128 + 1)
                    + (h.outputs as u128) * (self.hidden as u128 + 1)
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

/// Which landmarks a head regresses (normalised coordinates, 2 per landmark).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Inner,
    Outer,
    All,
}

impl Part {
    pub(crate) fn outputs(self) -> usize {
        2 * match self {
            Part::Inner => INNER_LANDMARKS,
            Part::Outer => OUTER_LANDMARKS,
            Part::All => INNER_LANDMARKS + OUTER_LANDMARKS,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeadLayout {
    pub(crate) name: &'static str,
    /// Indices of the branches whose Flat3 and Flat4 are concatenated into the input.
    pub(crate) sources: Vec<usize>,
    pub(crate) features: usize,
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
    pub(crate) branches: Vec<&'static str>,
    pub(crate) heads: Vec<HeadLayout>,
}

impl Layout {
    pub(crate) fn of(config: &NetConfig, s: &BranchShape) -> Self {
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
