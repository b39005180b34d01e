//! LBF (Ren, Cao, Wei and Sun, CVPR 2014, "Face alignment at 3000 fps via regressing local
//! binary features"): the non-deep baseline of Table II. A cascade of stages; each stage
//! grows a small random forest per landmark on pixel-difference features around that
//! landmark's current estimate (the locality principle), reads every tree's leaf as one
//! binary feature, and moves all 48 landmarks at once by a global linear regression of
//! those features: `ΔSᵗ = Wᵗ Φᵗ(I, Sᵗ⁻¹)`.
//!
//! Shapes are the 96 box-normalised coordinates of equation 4 on the same crops the networks
//! see. Feature offsets are drawn in the mean shape's frame and mapped to the current shape
//! by the similarity between them, as the original does. docs/NETWORK.md ("LBF") says what
//! comes from the paper, what from its reimplementations (OpenCV's `FacemarkLBF`, Yang's
//! Matlab code) and what was assumed.

mod ridge;
mod train;
mod tree;

use std::path::Path;

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{BoundingBox, LandmarkScheme};
use drogue_nn::{NnError, ParamSet, Result, Tensor, load_weights, read_config};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{Augmentation, LabelledDrogue, denormalise, prepare};
use crate::model::{CONFIG_FILE, config_arch, save_folder};

pub use train::{LbfProgress, LbfState, train_lbf};

/// Landmarks of a shape (16 hub, then 32 rim).
pub(crate) const LANDMARKS: usize = 48;
/// Coordinates of a shape.
pub(crate) const COORDS: usize = 2 * LANDMARKS;
/// Values stored per split node: two offsets (x, y) and the threshold.
const SPLIT_VALUES: usize = 5;
/// Most binary features (columns of the regression) a stage may have: the normal
/// equations are a dense square of this side (512 MB of f64 at the limit).
pub const MAX_COLUMNS: usize = 8192;

/// The `arch` of an LBF model folder's configuration: always `lbf`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LbfArch {
    /// Local binary features.
    #[default]
    Lbf,
}

/// An LBF model's configuration (its `config.json`) and training settings. In a model
/// folder `stages` counts the stages trained; in a training folder's `train.json` it counts
/// those asked for. A field left out of a JSON file takes its default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbfConfig {
    /// Always `lbf`: tells an LBF model folder from a network's.
    pub arch: LbfArch,
    /// Side of the square grey crop, pixels (the networks' input, 64).
    pub input: usize,
    /// The landmark scheme of the training labels.
    pub scheme: LandmarkScheme,
    /// Stages of the cascade (OpenCV's default, 5).
    pub stages: usize,
    /// Trees per landmark per stage (OpenCV's default, 6).
    pub trees: usize,
    /// Splits from a tree's root to a leaf: `2^depth` leaves (OpenCV's `tree_depth` 5 walks
    /// 4 splits, 16 leaves).
    pub depth: usize,
    /// Candidate pixel-difference features tried at each node, per stage (the last value
    /// repeats for later stages). OpenCV: 500, 500, 500, 300, 300.
    pub candidates: Vec<usize>,
    /// Radius of the disc the two pixels of a feature are drawn in around the landmark, as
    /// a fraction of the box width, per stage (the last value repeats).
    pub radii: Vec<f64>,
    /// Overlap of consecutive trees' bags of samples (0.4 in OpenCV and Yang's code).
    pub bagging_overlap: f64,
    /// Weight λ of the ridge penalty on the mean squared error: `min ½‖w‖² + (1/(2λN))·Σ
    /// (wᵀx − y)²`, i.e. liblinear's `-s 12 -c 1/N` at λ = ½, as both reimplementations use.
    pub ridge: f64,
    /// Training rows per crop: each an independent augmentation of it, the first starting
    /// from the mean shape and the others from a random other crop's true shape.
    pub copies: usize,
    /// The augmentation drawn once per row (LBF has no batches to redraw it for).
    pub augmentation: Augmentation,
    /// Seed of the augmentation, the initial shapes and the forests.
    pub seed: u64,
}

impl Default for LbfConfig {
    /// OpenCV's `FacemarkLBF` defaults (5 stages, 6 trees of 16 leaves per landmark, 500 /
    /// 300 candidates), radii between OpenCV's and Yang's, two rows per crop, the networks'
    /// augmentation.
    fn default() -> Self {
        Self {
            arch: LbfArch::Lbf,
            input: 64,
            scheme: LandmarkScheme::default(),
            stages: 5,
            trees: 6,
            depth: 4,
            candidates: vec![500, 500, 500, 300, 300],
            radii: vec![0.30, 0.20, 0.15, 0.10, 0.08],
            bagging_overlap: 0.4,
            ridge: 0.5,
            copies: 2,
            augmentation: Augmentation::default(),
            seed: 0,
        }
    }
}

impl LbfConfig {
    /// Refuse settings that cannot train or would not fit in memory, naming the field.
    ///
    /// ```
    /// let mut c = drogue_landmarks::LbfConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.depth = 0;
    /// assert!(c.validate().unwrap_err().to_string().contains("depth"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, expected: &str, got: String| {
            Err(NnError::Config(format!(
                "LBF `{field}`: expected {expected}, got {got}"
            )))
        };
        if !(16..=crate::config::MAX_INPUT).contains(&self.input) {
            return bad("input", "16 to 512 pixels", self.input.to_string());
        }
        if self.stages > 50 {
            return bad("stages", "at most 50", self.stages.to_string());
        }
        if !(1..=64).contains(&self.trees) {
            return bad("trees", "1 to 64", self.trees.to_string());
        }
        if !(1..=10).contains(&self.depth) {
            return bad("depth", "1 to 10", self.depth.to_string());
        }
        if self.columns() > MAX_COLUMNS {
            return bad(
                "trees",
                &format!("48 × trees × 2^depth ≤ {MAX_COLUMNS} binary features"),
                self.columns().to_string(),
            );
        }
        if self.candidates.is_empty()
            || self.candidates.iter().any(|&c| !(1..=100_000).contains(&c))
        {
            return bad(
                "candidates",
                "one or more counts from 1 to 100 000",
                format!("{:?}", self.candidates),
            );
        }
        if self.radii.is_empty()
            || self
                .radii
                .iter()
                .any(|r| !(r.is_finite() && *r > 0.0 && *r <= 2.0))
        {
            return bad(
                "radii",
                "one or more fractions of the box in (0, 2]",
                format!("{:?}", self.radii),
            );
        }
        if !(0.0..1.0).contains(&self.bagging_overlap) {
            return bad(
                "bagging_overlap",
                "a share in [0, 1)",
                self.bagging_overlap.to_string(),
            );
        }
        if !(self.ridge.is_finite() && self.ridge > 0.0) {
            return bad("ridge", "a positive number", self.ridge.to_string());
        }
        if !(1..=16).contains(&self.copies) {
            return bad("copies", "1 to 16", self.copies.to_string());
        }
        if !(0.0..0.5).contains(&self.augmentation.jitter)
            || !(0..=180).contains(&self.augmentation.max_rotation_deg)
        {
            return bad(
                "augmentation",
                "a jitter in [0, 0.5) and a rotation of 0 to 180°",
                format!("{:?}", self.augmentation),
            );
        }
        Ok(())
    }

    /// Split nodes of a tree.
    pub(crate) fn nodes(&self) -> usize {
        (1 << self.depth) - 1
    }

    /// Leaves of a tree.
    pub(crate) fn leaves(&self) -> usize {
        1 << self.depth
    }

    /// Binary features of a stage: one per leaf of every tree of every landmark.
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::LbfConfig::default().columns(), 48 * 6 * 16);
    /// ```
    pub fn columns(&self) -> usize {
        LANDMARKS * self.trees * self.leaves()
    }

    /// Candidate features per node at stage `stage` (from 0).
    pub(crate) fn candidates_at(&self, stage: usize) -> usize {
        self.candidates[stage.min(self.candidates.len() - 1)]
    }

    /// Feature radius at stage `stage` (from 0), box widths.
    pub(crate) fn radius_at(&self, stage: usize) -> f64 {
        self.radii[stage.min(self.radii.len() - 1)]
    }
}

/// One stage of the cascade: every landmark's forest and the global regression.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Stage {
    /// `[landmark][tree][node][offset₁ x, offset₁ y, offset₂ x, offset₂ y, threshold]`,
    /// nodes in breadth-first order; offsets in the mean shape's box units.
    pub(crate) splits: Vec<f32>,
    /// `[column][96]`: the shape increment each binary feature adds.
    pub(crate) weights: Vec<f32>,
}

/// A trained LBF cascade.
#[derive(Debug, Clone, PartialEq)]
pub struct Lbf {
    config: LbfConfig,
    mean_shape: Vec<f32>,
    stages: Vec<Stage>,
}

/// The map from the mean shape's frame to a shape's: `[a, −b; b, a]`, stored as `(a, b)`.
pub(crate) type Similarity = [f32; 2];

/// The scale-rotation that best maps the centred mean shape onto the centred `shape`
/// (least squares), so that feature offsets drawn around the mean shape follow the
/// drogue's rotation and size.
pub(crate) fn similarity(mean: &[f32], shape: &[f32]) -> Similarity {
    let centre = |s: &[f32]| {
        let (mut x, mut y) = (0.0f32, 0.0f32);
        for p in s.chunks_exact(2) {
            x += p[0];
            y += p[1];
        }
        (x / LANDMARKS as f32, y / LANDMARKS as f32)
    };
    let (mx, my) = centre(mean);
    let (sx, sy) = centre(shape);
    let (mut dot, mut cross, mut norm) = (0.0f32, 0.0f32, 0.0f32);
    for (m, s) in mean.chunks_exact(2).zip(shape.chunks_exact(2)) {
        let (ax, ay) = (m[0] - mx, m[1] - my);
        let (bx, by) = (s[0] - sx, s[1] - sy);
        dot += ax * bx + ay * by;
        cross += ax * by - ay * bx;
        norm += ax * ax + ay * ay;
    }
    if norm <= f32::EPSILON {
        return [1.0, 0.0];
    }
    [dot / norm, cross / norm]
}

/// The pixel-difference feature of a split at `landmark` (box units) of a `size`² crop:
/// the grey value at offset₁ minus that at offset₂, offsets mapped by `map`, nearest pixel,
/// clamped to the crop.
#[inline]
pub(crate) fn feature(
    pixels: &[f32],
    size: usize,
    landmark: (f32, f32),
    map: Similarity,
    offsets: &[f32],
) -> f32 {
    let [a, b] = map;
    let value = |ox: f32, oy: f32| {
        let u = landmark.0 + a * ox - b * oy;
        let v = landmark.1 + b * ox + a * oy;
        let last = (size - 1) as f32;
        let i = (u * size as f32).floor().clamp(0.0, last) as usize;
        let j = (v * size as f32).floor().clamp(0.0, last) as usize;
        pixels[j * size + i]
    };
    value(offsets[0], offsets[1]) - value(offsets[2], offsets[3])
}

/// The leaf of one tree (`nodes` split nodes, breadth-first) a sample falls in.
#[inline]
pub(crate) fn leaf_of(
    tree: &[f32],
    depth: usize,
    pixels: &[f32],
    size: usize,
    landmark: (f32, f32),
    map: Similarity,
) -> usize {
    let mut node = 0usize;
    for _ in 0..depth {
        let split = &tree[node * SPLIT_VALUES..(node + 1) * SPLIT_VALUES];
        let right = feature(pixels, size, landmark, map, &split[..4]) > split[4];
        node = 2 * node + 1 + usize::from(right);
    }
    node - ((1 << depth) - 1)
}

impl Lbf {
    /// A cascade of no stages yet: it predicts the mean shape.
    pub(crate) fn untrained(config: LbfConfig, mean_shape: Vec<f32>) -> Self {
        Self {
            config: LbfConfig {
                stages: 0,
                ..config
            },
            mean_shape,
            stages: Vec::new(),
        }
    }

    /// The configuration (`stages` counts the stages trained).
    ///
    /// ```
    /// use drogue_landmarks::{Lbf, LbfConfig};
    /// let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap();
    /// assert_eq!((lbf.config().stages, lbf.config().trees), (0, 6));
    /// ```
    pub fn config(&self) -> &LbfConfig {
        &self.config
    }

    /// The mean training shape every prediction starts from (96 box-normalised values).
    ///
    /// ```
    /// use drogue_landmarks::{Lbf, LbfConfig};
    /// let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap();
    /// assert_eq!(lbf.mean_shape(), &[0.5; 96][..]);
    /// ```
    pub fn mean_shape(&self) -> &[f32] {
        &self.mean_shape
    }

    pub(crate) fn push_stage(&mut self, stage: Stage) {
        self.stages.push(stage);
        self.config.stages = self.stages.len();
    }

    /// The binary features of stage `stage` for a crop at `shape`: one column per tree.
    pub(crate) fn columns_of(
        &self,
        stage: usize,
        pixels: &[f32],
        shape: &[f32],
        out: &mut Vec<u32>,
    ) {
        let c = &self.config;
        let map = similarity(&self.mean_shape, shape);
        let tree_len = c.nodes() * SPLIT_VALUES;
        out.clear();
        for (index, tree) in self.stages[stage].splits.chunks_exact(tree_len).enumerate() {
            let landmark = index / c.trees;
            let at = (shape[2 * landmark], shape[2 * landmark + 1]);
            let leaf = leaf_of(tree, c.depth, pixels, c.input, at, map);
            out.push((index * c.leaves() + leaf) as u32);
        }
    }

    /// Apply stage `stage` to `shape` in place.
    pub(crate) fn apply_stage(
        &self,
        stage: usize,
        pixels: &[f32],
        shape: &mut [f32],
        columns: &mut Vec<u32>,
    ) {
        self.columns_of(stage, pixels, shape, columns);
        let weights = &self.stages[stage].weights;
        for &col in columns.iter() {
            let row = &weights[col as usize * COORDS..(col as usize + 1) * COORDS];
            for (s, w) in shape.iter_mut().zip(row) {
                *s += w;
            }
        }
    }

    /// The 96 box-normalised coordinates (equation 4) the cascade predicts for one
    /// `input`² crop with grey values in [0, 1].
    ///
    /// ```
    /// use drogue_landmarks::{Lbf, LbfConfig};
    /// let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap();
    /// assert_eq!(lbf.predict(&vec![0.0; 64 * 64]).unwrap(), vec![0.5; 96]);
    /// assert!(lbf.predict(&[0.0; 10]).is_err());
    /// ```
    pub fn predict(&self, pixels: &[f32]) -> Result<Vec<f32>> {
        let size = self.config.input;
        if pixels.len() != size * size {
            return Err(NnError::Shape(format!(
                "LBF takes a {size}×{size} crop ({} values), got {}",
                size * size,
                pixels.len()
            )));
        }
        let mut shape = self.mean_shape.clone();
        let mut columns = Vec::with_capacity(LANDMARKS * self.config.trees);
        for stage in 0..self.stages.len() {
            self.apply_stage(stage, pixels, &mut shape, &mut columns);
        }
        Ok(shape)
    }

    /// A cascade of no stages, which predicts `mean_shape` for every crop (the start of
    /// training, and a floor to compare against).
    pub fn mean_only(config: LbfConfig, mean_shape: Vec<f32>) -> Result<Self> {
        config.validate()?;
        if mean_shape.len() != COORDS || mean_shape.iter().any(|v| !v.is_finite()) {
            return Err(NnError::Shape(format!(
                "a mean shape has {COORDS} finite values, got {}",
                mean_shape.len()
            )));
        }
        Ok(Self::untrained(config, mean_shape))
    }

    /// A cascade from its parts: per stage the split nodes
    /// (`[landmark][tree][node][offset₁ x, offset₁ y, offset₂ x, offset₂ y, threshold]`,
    /// nodes breadth-first, offsets in the mean shape's box units) and the regression
    /// weights (`[column][96]`). `config.stages` is set to the number of stages given.
    ///
    /// ```
    /// use drogue_landmarks::{Lbf, LbfConfig};
    /// let config = LbfConfig { trees: 1, depth: 1, ..LbfConfig::default() };
    /// // One stage: every landmark's single split sends every crop left (threshold max),
    /// // and the left leaf moves the shape by +0.01 in every coordinate.
    /// let splits = [0.0, 0.0, 0.0, 0.0, f32::MAX].repeat(48);
    /// let mut weights = vec![0.0f32; config.columns() * 96];
    /// for landmark in 0..48 {
    ///     weights[2 * landmark * 96..(2 * landmark + 1) * 96].fill(0.01 / 48.0);
    /// }
    /// let lbf = Lbf::from_parts(config, vec![0.5; 96], vec![(splits, weights)]).unwrap();
    /// let shape = lbf.predict(&vec![0.0; 64 * 64]).unwrap();
    /// assert!(shape.iter().all(|v| (v - 0.51).abs() < 1e-6));
    /// ```
    pub fn from_parts(
        config: LbfConfig,
        mean_shape: Vec<f32>,
        stages: Vec<(Vec<f32>, Vec<f32>)>,
    ) -> Result<Self> {
        let mut lbf = Self::mean_only(config, mean_shape)?;
        let (split_len, weight_len) = (
            LANDMARKS * lbf.config.trees * lbf.config.nodes() * SPLIT_VALUES,
            lbf.config.columns() * COORDS,
        );
        for (k, (splits, weights)) in stages.into_iter().enumerate() {
            if splits.len() != split_len || weights.len() != weight_len {
                return Err(NnError::Shape(format!(
                    "LBF stage {}: {split_len} split values and {weight_len} weights expected, got {} and {}",
                    k + 1,
                    splits.len(),
                    weights.len()
                )));
            }
            if weights.iter().chain(&splits[..]).any(|v| v.is_nan()) {
                return Err(NnError::Shape(format!("LBF stage {}: NaN values", k + 1)));
            }
            lbf.push_stage(Stage { splits, weights });
        }
        Ok(lbf)
    }

    /// Predicted landmarks (pixels of each drogue's image) for the annotated boxes, as
    /// [`crate::predict_all`] gives a network's.
    ///
    /// ```no_run
    /// # let drogues: Vec<drogue_landmarks::LabelledDrogue> = todo!();
    /// let lbf = drogue_landmarks::load_lbf("runs/lbf".as_ref()).unwrap();
    /// for (points, bbox) in lbf.predict_all(&drogues).unwrap() {
    ///     assert_eq!(points.len(), 48);
    /// }
    /// ```
    pub fn predict_all(
        &self,
        drogues: &[LabelledDrogue],
    ) -> Result<Vec<(Vec<Point2<f64>>, BoundingBox)>> {
        drogues
            .par_iter()
            .map(|d| {
                // The plain box draws nothing from the generator.
                let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
                let p = prepare(d, self.config.input, &Augmentation::NONE, &mut rng)?;
                let shape = self.predict(&p.pixels)?;
                Ok((denormalise(&shape, &p.bbox), p.bbox))
            })
            .collect()
    }
}

impl ParamSet for Lbf {
    fn tensors(&self) -> Vec<Tensor<'_>> {
        let c = &self.config;
        let mut out = vec![Tensor {
            name: "mean_shape".into(),
            shape: vec![COORDS],
            values: &self.mean_shape,
        }];
        for (k, stage) in self.stages.iter().enumerate() {
            out.push(Tensor {
                name: format!("stage{}.splits", k + 1),
                shape: vec![LANDMARKS, c.trees, c.nodes(), SPLIT_VALUES],
                values: &stage.splits,
            });
            out.push(Tensor {
                name: format!("stage{}.weights", k + 1),
                shape: vec![c.columns(), COORDS],
                values: &stage.weights,
            });
        }
        out
    }

    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        let mut out: Vec<&mut [f32]> = vec![&mut self.mean_shape];
        for stage in &mut self.stages {
            out.push(&mut stage.splits);
            out.push(&mut stage.weights);
        }
        out
    }
}

/// Whether the model folder `dir` holds an LBF cascade (its `config.json` says
/// `"arch": "lbf"`), not a network.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// assert!(!drogue_landmarks::is_lbf(dir.path()));
/// ```
pub fn is_lbf(dir: &Path) -> bool {
    config_arch(dir).as_deref() == Some("lbf")
}

/// Write an LBF model folder: `config.json` and `model.safetensors`, each atomically.
///
/// ```
/// use drogue_landmarks::{Lbf, LbfConfig};
/// let dir = tempfile::tempdir().unwrap();
/// let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.25; 96]).unwrap();
/// drogue_landmarks::save_lbf(&lbf, dir.path()).unwrap();
/// assert!(drogue_landmarks::is_lbf(dir.path()));
/// assert_eq!(drogue_landmarks::load_lbf(dir.path()).unwrap(), lbf);
/// ```
pub fn save_lbf(lbf: &Lbf, dir: &Path) -> Result<()> {
    save_folder(lbf, &lbf.config, dir, "lbf", "drogue-lbf 1")
}

/// Read an LBF model folder written by [`save_lbf`] or by training: the configuration
/// gives the tensors' shapes, the weights fill them. A missing, corrupt or mismatched file
/// is an error naming it.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_landmarks::load_lbf(dir.path()).unwrap_err().to_string();
/// assert!(e.contains("config.json"));
/// ```
pub fn load_lbf(dir: &Path) -> Result<Lbf> {
    let path = dir.join(CONFIG_FILE);
    let config: LbfConfig = read_config(&path, "LBF")?;
    config.validate().map_err(|e| NnError::Model {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let stages = config.stages;
    let mut lbf = Lbf {
        mean_shape: vec![0.0; COORDS],
        stages: (0..stages)
            .map(|_| Stage {
                splits: vec![0.0; LANDMARKS * config.trees * config.nodes() * SPLIT_VALUES],
                weights: vec![0.0; config.columns() * COORDS],
            })
            .collect(),
        config,
    };
    load_weights(&mut lbf, dir, CONFIG_FILE)?;
    let weights = dir.join(drogue_nn::WEIGHTS_FILE);
    if lbf
        .stages
        .iter()
        .flat_map(|s| s.weights.iter())
        .chain(&lbf.mean_shape)
        .any(|v| !v.is_finite())
    {
        return Err(NnError::Model {
            path: weights,
            message: "holds values that are not finite".into(),
        });
    }
    Ok(lbf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_similarity_recovers_a_rotation_and_scale() {
        let mean: Vec<f32> = (0..LANDMARKS)
            .flat_map(|i| {
                let t = i as f32 * 0.3;
                [0.5 + 0.3 * t.cos(), 0.5 + 0.2 * t.sin()]
            })
            .collect();
        let (s, r) = (1.3f32, 0.4f32);
        let (a, b) = (s * r.cos(), s * r.sin());
        let shape: Vec<f32> = mean
            .chunks_exact(2)
            .flat_map(|p| {
                let (x, y) = (p[0] - 0.5, p[1] - 0.5);
                [0.4 + a * x - b * y, 0.6 + b * x + a * y]
            })
            .collect();
        let [ea, eb] = similarity(&mean, &shape);
        assert!((ea - a).abs() < 1e-5 && (eb - b).abs() < 1e-5, "{ea} {eb}");
    }

    #[test]
    fn a_feature_reads_the_two_offset_pixels() {
        let size = 8;
        let mut pixels = vec![0.0f32; size * size];
        pixels[2 * size + 5] = 1.0; // x 5, y 2
        pixels[6 * size + 1] = 0.25; // x 1, y 6
        let at = (0.5, 0.5);
        // Offsets to pixel (5, 2) and (1, 6) centres from (0.5, 0.5), box units.
        let offsets = [
            5.5 / 8.0 - 0.5,
            2.5 / 8.0 - 0.5,
            1.5 / 8.0 - 0.5,
            6.5 / 8.0 - 0.5,
        ];
        assert_eq!(feature(&pixels, size, at, [1.0, 0.0], &offsets), 0.75);
        // The map turns offsets by 90° ((dx, dy) → (−dy, dx)): offsets turned by −90° first
        // reach the same pixels.
        let turned = [offsets[1], -offsets[0], offsets[3], -offsets[2]];
        let rotated = feature(&pixels, size, at, [0.0, 1.0], &turned);
        assert_eq!(rotated, 0.75);
        // Far outside the crop: clamped, no panic.
        let far = feature(&pixels, size, at, [1.0, 0.0], &[9.0, -9.0, -9.0, 9.0]);
        assert!(far.is_finite());
    }

    #[test]
    fn leaves_are_numbered_by_the_path() {
        // Depth 2: root, then its left and right children. Feature = pixel(0) − pixel(0) = 0.
        let pixels = vec![0.0f32; 4];
        let at = (0.25, 0.25);
        let split = |threshold: f32| [0.0, 0.0, 0.0, 0.0, threshold];
        let tree: Vec<f32> = [split(-1.0), split(1.0), split(-1.0)].concat();
        // Root: 0 > −1 → right (node 2); node 2: 0 > −1 → right: leaf 3.
        assert_eq!(leaf_of(&tree, 2, &pixels, 2, at, [1.0, 0.0]), 3);
        let tree: Vec<f32> = [split(1.0), split(1.0), split(-1.0)].concat();
        // Root: left (node 1); node 1: 0 ≤ 1 → left: leaf 0.
        assert_eq!(leaf_of(&tree, 2, &pixels, 2, at, [1.0, 0.0]), 0);
    }

    #[test]
    fn bad_model_files_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.5; COORDS]).unwrap();
        save_lbf(&lbf, dir.path()).unwrap();
        // The config claims a stage the weights do not have.
        let mut config = lbf.config().clone();
        config.stages = 1;
        drogue_data::write_json_atomic(&dir.path().join(CONFIG_FILE), &config).unwrap();
        let e = load_lbf(dir.path()).unwrap_err().to_string();
        assert!(e.contains("stage1"), "{e}");
        // An unknown field.
        std::fs::write(
            dir.path().join(CONFIG_FILE),
            br#"{"arch": "lbf", "treez": 3}"#,
        )
        .unwrap();
        let e = load_lbf(dir.path()).unwrap_err().to_string();
        assert!(e.contains("config.json"), "{e}");
        // Invalid values name the field.
        config.stages = 0;
        config.ridge = -1.0;
        drogue_data::write_json_atomic(&dir.path().join(CONFIG_FILE), &config).unwrap();
        let e = load_lbf(dir.path()).unwrap_err().to_string();
        assert!(e.contains("config.json") && e.contains("ridge"), "{e}");
    }
}
