//! The cascaded CNN of Table II (Sun, Wang and Tang, CVPR 2013, "Deep convolutional network
//! cascade for facial point detection"): a first network on the whole box predicts all 48
//! landmarks; each later level refines every landmark with its own small network on a
//! patch around the current estimate, the patches shrinking from level to level. The
//! cascaded FCN ([`CascadeArch::Casfcn`]) is the same cascade with fully convolutional
//! networks ([`Arch::Casfcn`], [`Arch::CasfcnPatch`]: score maps read by a soft-argmax).
//!
//! The first level is an ordinary network ([`Arch::Cascnn`], Sun's F1 scaled to 64 × 64)
//! trained by [`crate::train`]; a refinement network ([`Arch::CascnnPatch`]) sees a 16 × 16
//! patch and predicts its landmark's position in it. As in Sun's training, a refinement
//! network learns from patches centred on the true landmark shifted at random (not on the
//! first level's predictions), so the levels train independently. docs/NETWORK.md
//! ("Cascaded CNN") says what comes from the paper, what from its reimplementations and
//! what was assumed.
//!
//! A cascade's folder: `config.json` ([`CascadeConfig`], `levels` = those trained), the
//! first level's network folder `level1/` (with its own training checkpoint), and
//! `model.safetensors` with every refinement network (`level2.landmark01.trunk.conv1.weight`,
//! …). Training adds `train.json` and `state.json`; each refinement level is one checkpoint.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use drogue_geometry::nalgebra::{Matrix2, Point2, Vector2};
use drogue_geometry::{BoundingBox, LandmarkScheme};
use drogue_nn::{
    Adam, NnError, ParamSet, Result, STATE_FILE, StepDecay, TRAIN_FILE, Tensor, load_weights,
    read_config, read_state, recover_checkpoint, write_checkpoint,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backward::loss_and_gradients;
use crate::config::{Arch, NetConfig};
use crate::data::{LabelledDrogue, box_pixels};
use crate::eval::evaluate_predictions;
use crate::model::{CONFIG_FILE, config_arch, load_model, save_folder};
use crate::net::{Network, Workspace};
use crate::train::{Progress, Start, TrainConfig, TrainState, predict_all, train};

/// Landmarks the cascade refines (16 hub, then 32 rim).
const LANDMARKS: usize = 48;
/// The first level's folder inside a cascade's folder.
pub const LEVEL1_DIR: &str = "level1";

/// Which cascade: the `arch` of a cascade folder's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CascadeArch {
    /// The cascaded CNN: fully connected heads.
    #[default]
    Cascnn,
    /// The cascaded FCN: the same cascade with fully convolutional heads (1 × 1
    /// convolutions into score maps read by a soft-argmax).
    Casfcn,
}

impl CascadeArch {
    /// Both cascades.
    pub const ALL: [CascadeArch; 2] = [CascadeArch::Cascnn, CascadeArch::Casfcn];

    /// The name in files and on the command line.
    ///
    /// ```
    /// assert_eq!(drogue_landmarks::CascadeArch::Casfcn.name(), "casfcn");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            CascadeArch::Cascnn => "cascnn",
            CascadeArch::Casfcn => "casfcn",
        }
    }

    /// The first level's architecture.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, CascadeArch};
    /// assert_eq!(CascadeArch::Casfcn.level1(), Arch::Casfcn);
    /// ```
    pub fn level1(&self) -> Arch {
        match self {
            CascadeArch::Cascnn => Arch::Cascnn,
            CascadeArch::Casfcn => Arch::Casfcn,
        }
    }

    /// The refinement networks' architecture.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, CascadeArch};
    /// assert_eq!(CascadeArch::Cascnn.refiner(), Arch::CascnnPatch);
    /// ```
    pub fn refiner(&self) -> Arch {
        match self {
            CascadeArch::Cascnn => Arch::CascnnPatch,
            CascadeArch::Casfcn => Arch::CasfcnPatch,
        }
    }
}

/// One refinement level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CascadeLevel {
    /// Side of the square patch around each landmark, a fraction of the box width.
    pub patch: f64,
    /// Training patches are centred on the true landmark shifted by up to this fraction of
    /// the box width in x and in y.
    pub shift: f64,
    /// Steps each of the level's 48 networks trains.
    pub iterations: u64,
}

/// A cascade's configuration (its `config.json`) and training settings. In a cascade's
/// folder `levels` lists the refinement levels trained; in `train.json` those asked for.
/// A field left out of a JSON file takes its default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CascadeConfig {
    /// `cascnn` or `casfcn`: which cascade, and what tells a cascade's folder from a
    /// network's.
    pub arch: CascadeArch,
    /// Side of the first level's input crop, pixels.
    pub input: usize,
    /// The landmark scheme of the training labels.
    pub scheme: LandmarkScheme,
    /// Steps of the first level (the common budget of the other networks, 3000).
    pub level1_iterations: u64,
    /// The refinement levels (Sun's levels 2 and 3: patches of 2 × 0.16–0.18 and
    /// 2 × 0.11–0.12 of the box, training shifts of 0.05 and 0.02).
    pub levels: Vec<CascadeLevel>,
    /// Samples per step, every network.
    pub batch: usize,
    /// Adam's initial learning rate, every network (× 0.1 every third of a network's steps).
    pub learning_rate: f32,
    /// Box jitter of the first level's augmentation.
    pub jitter: f64,
    /// Seed of the initial weights, the batches and the shifts.
    pub seed: u64,
}

impl Default for CascadeConfig {
    /// Two refinement levels of 1000 steps a network after a 3000-step first level.
    fn default() -> Self {
        Self {
            arch: CascadeArch::Cascnn,
            input: 64,
            scheme: LandmarkScheme::default(),
            level1_iterations: 3000,
            levels: vec![
                CascadeLevel {
                    patch: 0.34,
                    shift: 0.05,
                    iterations: 1000,
                },
                CascadeLevel {
                    patch: 0.23,
                    shift: 0.02,
                    iterations: 1000,
                },
            ],
            batch: 128,
            learning_rate: 1e-3,
            jitter: 0.05,
            seed: 0,
        }
    }
}

impl CascadeConfig {
    /// Refuse settings that cannot train, naming the field.
    ///
    /// ```
    /// let mut c = drogue_landmarks::CascadeConfig::default();
    /// assert!(c.validate().is_ok());
    /// c.levels[1].patch = 0.0;
    /// assert!(c.validate().unwrap_err().to_string().contains("levels[1].patch"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, expected: &str, got: String| {
            Err(NnError::Config(format!(
                "cascade `{field}`: expected {expected}, got {got}"
            )))
        };
        if !(16..=crate::config::MAX_INPUT).contains(&self.input) {
            return bad("input".into(), "16 to 512 pixels", self.input.to_string());
        }
        if self.level1_iterations == 0 {
            return bad("level1_iterations".into(), "at least 1", "0".into());
        }
        if self.levels.len() > 8 {
            return bad(
                "levels".into(),
                "at most 8 levels",
                self.levels.len().to_string(),
            );
        }
        for (i, l) in self.levels.iter().enumerate() {
            if !(l.patch.is_finite() && l.patch > 0.0 && l.patch <= 2.0) {
                return bad(
                    format!("levels[{i}].patch"),
                    "a fraction of the box in (0, 2]",
                    l.patch.to_string(),
                );
            }
            if !(l.shift.is_finite() && (0.0..l.patch / 2.0).contains(&l.shift)) {
                return bad(
                    format!("levels[{i}].shift"),
                    "a fraction of the box in [0, patch / 2)",
                    l.shift.to_string(),
                );
            }
            if l.iterations == 0 {
                return bad(format!("levels[{i}].iterations"), "at least 1", "0".into());
            }
        }
        if !(1..=4096).contains(&self.batch) {
            return bad("batch".into(), "1 to 4096", self.batch.to_string());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad(
                "learning_rate".into(),
                "a positive number",
                self.learning_rate.to_string(),
            );
        }
        if !(0.0..0.5).contains(&self.jitter) {
            return bad(
                "jitter".into(),
                "a share in [0, 0.5)",
                self.jitter.to_string(),
            );
        }
        Ok(())
    }

    /// The first level's network configuration.
    fn level1(&self) -> NetConfig {
        let mut c = NetConfig::preset(self.arch.level1());
        if self.input != c.input {
            c.convs[0].kernel = ((self.input as f64 / 64.0) * 5.0).round().clamp(2.0, 7.0) as usize;
            c.input = self.input;
        }
        NetConfig {
            seed: self.seed,
            scheme: self.scheme,
            ..c
        }
    }

    /// The refinement network of `landmark` (from 0) at refinement level `level` (from 0).
    fn refiner(&self, level: usize, landmark: usize) -> NetConfig {
        NetConfig {
            seed: self
                .seed
                .wrapping_add(1000 * (level as u64 + 1))
                .wrapping_add(landmark as u64),
            scheme: self.scheme,
            ..NetConfig::preset(self.arch.refiner())
        }
    }
}

/// Every refinement network, keyed `level{L}.landmark{NN}.…` in the weights file.
#[derive(Debug, Clone, PartialEq)]
struct Refiners(Vec<Vec<Network>>);

impl ParamSet for Refiners {
    fn tensors(&self) -> Vec<Tensor<'_>> {
        let mut out = Vec::new();
        for (l, level) in self.0.iter().enumerate() {
            for (k, net) in level.iter().enumerate() {
                for t in net.tensors() {
                    out.push(Tensor {
                        name: format!("level{}.landmark{:02}.{}", l + 2, k + 1, t.name),
                        ..t
                    });
                }
            }
        }
        out
    }

    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.0
            .iter_mut()
            .flat_map(|level| level.iter_mut().flat_map(|n| n.tensors_mut()))
            .collect()
    }
}

/// A trained cascaded CNN.
#[derive(Debug, Clone, PartialEq)]
pub struct Cascade {
    config: CascadeConfig,
    level1: Network,
    refiners: Refiners,
}

/// The square patch of side `patch × box width` centred on `at`, and its `side`² pixels.
fn patch_at(
    image: &image::GrayImage,
    bbox: &BoundingBox,
    at: Point2<f64>,
    patch: f64,
    side: usize,
) -> Result<(BoundingBox, Vec<f32>)> {
    let width = patch * bbox.width;
    let square = BoundingBox::centred(at, width, width)?;
    let pixels = box_pixels(
        image,
        &square,
        side,
        &Matrix2::identity(),
        &Vector2::zeros(),
    );
    Ok((square, pixels))
}

/// The point a refinement network's two outputs (`values`, patch-normalised) place in
/// the image.
fn from_patch(square: &BoundingBox, values: &[f32]) -> Point2<f64> {
    Point2::new(
        square.x + f64::from(values[0]) * square.width,
        square.y + f64::from(values[1]) * square.height,
    )
}

impl Cascade {
    /// A cascade of freshly initialised (seeded) networks with every level of `config`:
    /// the start of training, and what the speed benchmark runs.
    ///
    /// ```
    /// let c = drogue_landmarks::Cascade::new(drogue_landmarks::CascadeConfig::default()).unwrap();
    /// assert_eq!(c.config().levels.len(), 2);
    /// ```
    pub fn new(config: CascadeConfig) -> Result<Self> {
        config.validate()?;
        let level1 = Network::new(config.level1())?;
        let refiners = (0..config.levels.len())
            .map(|l| {
                (0..LANDMARKS)
                    .map(|k| Network::new(config.refiner(l, k)))
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            config,
            level1,
            refiners: Refiners(refiners),
        })
    }

    /// The configuration (`levels` lists the refinement levels trained).
    ///
    /// ```
    /// let c = drogue_landmarks::Cascade::new(drogue_landmarks::CascadeConfig::default()).unwrap();
    /// assert_eq!(c.config().input, 64);
    /// ```
    pub fn config(&self) -> &CascadeConfig {
        &self.config
    }

    /// The first level's network.
    ///
    /// ```
    /// let c = drogue_landmarks::Cascade::new(drogue_landmarks::CascadeConfig::default()).unwrap();
    /// assert_eq!(c.level1().config().arch, drogue_landmarks::Arch::Cascnn);
    /// ```
    pub fn level1(&self) -> &Network {
        &self.level1
    }

    /// Refine `points` (pixels, one set of 48 per drogue) by refinement level `level`.
    fn refine(
        &self,
        level: usize,
        drogues: &[LabelledDrogue],
        boxes: &[BoundingBox],
        points: &mut [Vec<Point2<f64>>],
    ) -> Result<()> {
        let spec = self.config.levels[level];
        let nets = &self.refiners.0[level];
        let side = nets[0].config().input;
        let moved: Vec<Vec<Point2<f64>>> = (0..LANDMARKS)
            .into_par_iter()
            .map(|k| {
                let mut ws = Workspace::default();
                let mut out = Vec::with_capacity(drogues.len());
                for chunk in (0..drogues.len()).collect::<Vec<_>>().chunks(64) {
                    let mut squares = Vec::with_capacity(chunk.len());
                    let mut pixels = Vec::with_capacity(chunk.len() * side * side);
                    for &i in chunk {
                        let (square, p) =
                            patch_at(&drogues[i].image, &boxes[i], points[i][k], spec.patch, side)?;
                        squares.push(square);
                        pixels.extend(p);
                    }
                    let values = nets[k].forward(&pixels, chunk.len(), &mut ws)?.values;
                    for (square, sample) in squares.iter().zip(values.chunks_exact(96)) {
                        out.push(from_patch(square, sample));
                    }
                }
                Ok(out)
            })
            .collect::<Result<_>>()?;
        for (k, column) in moved.into_iter().enumerate() {
            for (i, p) in column.into_iter().enumerate() {
                points[i][k] = p;
            }
        }
        Ok(())
    }

    /// The 48 landmarks (pixels of `image`; 16 hub, then 32 rim) of the drogue in `bbox`:
    /// the first level on the box's crop, then every refinement level, one network call
    /// per landmark per level (batch 1).
    ///
    /// ```
    /// use drogue_geometry::BoundingBox;
    /// let cascade = drogue_landmarks::Cascade::new(drogue_landmarks::CascadeConfig::default()).unwrap();
    /// let image = image::GrayImage::new(100, 100);
    /// let points = cascade.predict(&image, &BoundingBox::new(10.0, 10.0, 80.0, 80.0).unwrap()).unwrap();
    /// assert_eq!(points.len(), 48);
    /// ```
    pub fn predict(
        &self,
        image: &image::GrayImage,
        bbox: &BoundingBox,
    ) -> Result<Vec<Point2<f64>>> {
        let size = self.level1.config().input;
        let crop = box_pixels(image, bbox, size, &Matrix2::identity(), &Vector2::zeros());
        let mut ws = Workspace::default();
        let values = self.level1.forward(&crop, 1, &mut ws)?.values;
        let mut points = crate::data::denormalise(&values, bbox);
        for (spec, nets) in self.config.levels.iter().zip(&self.refiners.0) {
            for (point, net) in points.iter_mut().zip(nets) {
                let (square, patch) =
                    patch_at(image, bbox, *point, spec.patch, net.config().input)?;
                *point = from_patch(&square, &net.forward(&patch, 1, &mut ws)?.values);
            }
        }
        Ok(points)
    }

    /// Predicted landmarks (pixels of each drogue's image) for the annotated boxes: the
    /// first level, then every refinement level.
    ///
    /// ```no_run
    /// # let drogues: Vec<drogue_landmarks::LabelledDrogue> = todo!();
    /// let cascade = drogue_landmarks::load_cascade("runs/cascnn".as_ref()).unwrap();
    /// assert_eq!(cascade.predict_all(&drogues).unwrap().len(), drogues.len());
    /// ```
    pub fn predict_all(
        &self,
        drogues: &[LabelledDrogue],
    ) -> Result<Vec<(Vec<Point2<f64>>, BoundingBox)>> {
        self.predict_levels(drogues, self.refiners.0.len())
    }

    fn predict_levels(
        &self,
        drogues: &[LabelledDrogue],
        levels: usize,
    ) -> Result<Vec<(Vec<Point2<f64>>, BoundingBox)>> {
        let first = predict_all(&self.level1, drogues)?;
        let boxes: Vec<BoundingBox> = first.iter().map(|p| p.1).collect();
        let mut points: Vec<Vec<Point2<f64>>> = first.into_iter().map(|p| p.0).collect();
        for level in 0..levels {
            self.refine(level, drogues, &boxes, &mut points)?;
        }
        Ok(points.into_iter().zip(boxes).collect())
    }
}

/// Whether the folder `dir` holds a cascade (its `config.json` says `"arch": "cascnn"` or
/// `"casfcn"`).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// assert!(!drogue_landmarks::is_cascade(dir.path()));
/// ```
pub fn is_cascade(dir: &Path) -> bool {
    config_arch(dir).is_some_and(|arch| is_cascade_arch(&arch))
}

/// Whether `arch` (a folder's `config.json` `arch`) names a cascade.
pub(crate) fn is_cascade_arch(arch: &str) -> bool {
    CascadeArch::ALL.iter().any(|a| a.name() == arch)
}

/// Write the refinement levels and the configuration of `cascade` into `dir` (the first
/// level's folder is written by its training).
fn save_levels(cascade: &Cascade, dir: &Path) -> Result<()> {
    save_folder(
        &cascade.refiners,
        &cascade.config,
        dir,
        cascade.config.arch.name(),
        "drogue-cascade 1",
    )
}

/// Read a cascade's folder: its configuration, the first level's network from `level1/`
/// and the refinement networks. A missing, corrupt or mismatched file is an error naming it.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_landmarks::load_cascade(dir.path()).unwrap_err().to_string();
/// assert!(e.contains("config.json"));
/// ```
pub fn load_cascade(dir: &Path) -> Result<Cascade> {
    let path = dir.join(CONFIG_FILE);
    let config: CascadeConfig = read_config(&path, "cascade")?;
    config.validate().map_err(|e| NnError::Model {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let mut cascade = Cascade::new(config)?;
    let level1 = load_model(&dir.join(LEVEL1_DIR))?;
    let expected = cascade.config.arch.level1();
    if level1.config().arch != expected {
        return Err(NnError::Model {
            path: dir.join(LEVEL1_DIR).join(CONFIG_FILE),
            message: format!(
                "is a {} network, a {} cascade's first level is {}",
                level1.config().arch.name(),
                cascade.config.arch.name(),
                expected.name()
            ),
        });
    }
    cascade.level1 = level1;
    load_weights(&mut cascade.refiners, dir, CONFIG_FILE)?;
    Ok(cascade)
}

/// Where training is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CascadeProgress {
    /// A step of the first level.
    Level1(Progress),
    /// Refinement networks done at refinement level `level` (2, 3, …).
    Refiners {
        /// The level (2 is the first refinement level).
        level: usize,
        /// Networks of the level trained so far (of 48).
        done: usize,
        /// After the level: e (equation 16) of the cascade so far on the validation drogues.
        validation_error: Option<f64>,
    },
}

/// The record of a run (`state.json`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CascadeState {
    /// Refinement levels trained.
    pub levels: usize,
    /// e on the validation drogues after each level: `(level, e)`, level 1 first.
    pub validation: Vec<(usize, f64)>,
    /// Seconds each refinement level took.
    pub level_seconds: Vec<f64>,
    /// The first level's training record.
    pub level1: Option<TrainState>,
}

/// The settings a resumed run must share with the interrupted one: all but the levels
/// beyond those trained.
fn same_run(saved: &CascadeConfig, asked: &CascadeConfig, trained: usize) -> bool {
    let strip = |c: &CascadeConfig| CascadeConfig {
        levels: Vec::new(),
        ..c.clone()
    };
    strip(saved) == strip(asked)
        && asked.levels.len() >= trained
        && saved.levels[..trained.min(saved.levels.len())]
            == asked.levels[..trained.min(asked.levels.len())]
}

/// Train a cascade into `out`: the first level (its own training folder `out/level1`, with
/// its checkpoints), then each refinement level's 48 networks (one checkpoint per level).
/// With `resume`, continue an interrupted run: the first level from its last checkpoint,
/// the refinement levels after the last whole one; more levels may be asked for.
///
/// ```no_run
/// # let (train, validation): (Vec<drogue_landmarks::LabelledDrogue>, Vec<drogue_landmarks::LabelledDrogue>) = todo!();
/// let config = drogue_landmarks::CascadeConfig::default();
/// let (cascade, state) = drogue_landmarks::train_cascade(&config, &train, &validation, "runs/cascnn".as_ref(), false, |_| {}).unwrap();
/// println!("validation e by level: {:?}", state.validation);
/// ```
pub fn train_cascade(
    config: &CascadeConfig,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
    out: &Path,
    resume: bool,
    progress: impl Fn(CascadeProgress) + Sync,
) -> Result<(Cascade, CascadeState)> {
    config.validate()?;
    if train_set.is_empty() {
        return Err(NnError::Config("cascade: no training drogues".into()));
    }
    std::fs::create_dir_all(out).map_err(|source| NnError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut cascade = Cascade::new(config.clone())?;
    let mut state = CascadeState::default();
    if resume {
        recover_checkpoint(out)?;
        if out.join(STATE_FILE).is_file() {
            let train_path = out.join(TRAIN_FILE);
            let saved: CascadeConfig = read_config(&train_path, "cascade training")?;
            let (_, found): (u64, CascadeState) = read_state(out)?;
            if !same_run(&saved, config, found.levels) {
                return Err(NnError::Model {
                    path: train_path,
                    message: "--resume: the settings differ from the interrupted run's (only levels after those trained may be added)".into(),
                });
            }
            let trained = load_cascade(out)?;
            if trained.refiners.0.len() != found.levels {
                return Err(NnError::Model {
                    path: out.join(STATE_FILE),
                    message: format!(
                        "says {} refinement levels were trained, the folder's model has {}",
                        found.levels,
                        trained.refiners.0.len()
                    ),
                });
            }
            if found.levels >= config.levels.len()
                && drogue_nn::checkpoint_step(&out.join(LEVEL1_DIR)).unwrap_or(0)
                    >= config.level1_iterations
            {
                return Err(NnError::Model {
                    path: out.join(STATE_FILE),
                    message: format!(
                        "--resume: the run is finished ({} refinement levels trained, {} asked): add levels in the --config to train on",
                        found.levels,
                        config.levels.len()
                    ),
                });
            }
            cascade.refiners.0[..found.levels].clone_from_slice(&trained.refiners.0);
            state = found;
        } else if !drogue_nn::has_checkpoint(&out.join(LEVEL1_DIR)) {
            return Err(NnError::Model {
                path: out.join(STATE_FILE),
                message: "--resume: nothing to resume (no cascade training state here; train without --resume)".into(),
            });
        }
    }
    // The first level: an ordinary network run, resumed or kept when finished.
    let level1_dir = out.join(LEVEL1_DIR);
    let level1_config = TrainConfig {
        batch: config.batch,
        learning_rate: config.learning_rate,
        step_every: (config.level1_iterations / 3).max(1),
        gamma: 0.1,
        iterations: config.level1_iterations,
        validate_every: 250,
        checkpoint_every: 250,
        seed: config.seed,
        augmentation: crate::data::Augmentation {
            jitter: config.jitter,
            ..Default::default()
        },
        ..TrainConfig::paper(config.level1())
    };
    let done = drogue_nn::checkpoint_step(&level1_dir).unwrap_or(0);
    if resume && done >= config.level1_iterations {
        cascade.level1 = load_model(&level1_dir)?;
    } else {
        let start = Start {
            resume: resume && drogue_nn::has_checkpoint(&level1_dir),
            ..Default::default()
        };
        let record = train(
            &level1_config,
            train_set,
            validation,
            &level1_dir,
            &start,
            |p| progress(CascadeProgress::Level1(p)),
        )?;
        cascade.level1 = load_model(&level1_dir)?;
        state.level1 = Some(record);
    }
    if state.validation.is_empty() && !validation.is_empty() {
        let e = cascade_error(&cascade, validation, 0)?;
        state.validation.push((1, e));
    }
    for level in state.levels..config.levels.len() {
        let started = std::time::Instant::now();
        let done = AtomicUsize::new(0);
        let nets: Vec<Network> = (0..LANDMARKS)
            .into_par_iter()
            .map(|k| {
                let net = train_refiner(config, level, k, train_set)?;
                progress(CascadeProgress::Refiners {
                    level: level + 2,
                    done: done.fetch_add(1, Ordering::Relaxed) + 1,
                    validation_error: None,
                });
                Ok(net)
            })
            .collect::<Result<_>>()?;
        cascade.refiners.0[level] = nets;
        state.levels = level + 1;
        state.level_seconds.push(started.elapsed().as_secs_f64());
        let e = if validation.is_empty() {
            None
        } else {
            Some(cascade_error(&cascade, validation, level + 1)?)
        };
        if let Some(e) = e {
            state.validation.push((level + 2, e));
        }
        let trained = Cascade {
            config: CascadeConfig {
                levels: config.levels[..=level].to_vec(),
                ..config.clone()
            },
            level1: cascade.level1.clone(),
            refiners: Refiners(cascade.refiners.0[..=level].to_vec()),
        };
        write_checkpoint(out, |dir| {
            save_levels(&trained, dir)?;
            drogue_data::write_json_atomic(&dir.join(TRAIN_FILE), config)?;
            drogue_data::write_json_atomic(&dir.join(STATE_FILE), &(state.levels as u64, &state))?;
            Ok(())
        })?;
        progress(CascadeProgress::Refiners {
            level: level + 2,
            done: LANDMARKS,
            validation_error: e,
        });
    }
    if config.levels.is_empty() {
        write_checkpoint(out, |dir| {
            save_levels(&cascade, dir)?;
            drogue_data::write_json_atomic(&dir.join(TRAIN_FILE), config)?;
            drogue_data::write_json_atomic(&dir.join(STATE_FILE), &(0u64, &state))?;
            Ok(())
        })?;
    }
    Ok((cascade, state))
}

/// e (equation 16) of the cascade's first `levels` refinement levels on `drogues`.
fn cascade_error(cascade: &Cascade, drogues: &[LabelledDrogue], levels: usize) -> Result<f64> {
    let predicted = cascade.predict_levels(drogues, levels)?;
    Ok(evaluate_predictions(
        cascade.config.arch.name(),
        [true, true],
        &predicted,
        drogues,
    )?
    .landmark_error)
}

/// Train the refinement network of `landmark` at refinement level `level` on patches
/// around the true landmark, shifted at random.
fn train_refiner(
    config: &CascadeConfig,
    level: usize,
    landmark: usize,
    train_set: &[LabelledDrogue],
) -> Result<Network> {
    let spec = config.levels[level];
    let mut net = Network::new(config.refiner(level, landmark))?;
    let side = net.config().input;
    let mut adam = Adam::new(&net, drogue_nn::AdamConfig::default());
    let mut ws = vec![Workspace::default()];
    let mut grads = vec![net.zeros_like()];
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(((level as u64 + 1) << 32) + landmark as u64);
    let schedule = StepDecay {
        rate: config.learning_rate,
        gamma: 0.1,
        every: (spec.iterations / 3).max(1),
        max_drops: u32::MAX,
    };
    let mut pixels = Vec::with_capacity(config.batch * side * side);
    let mut targets = Vec::with_capacity(config.batch * 96);
    for step in 0..spec.iterations {
        pixels.clear();
        targets.clear();
        for _ in 0..config.batch {
            let d = &train_set[rng.random_range(0..train_set.len())];
            let truth = d.landmarks[landmark];
            let reach = spec.shift * d.bbox.width;
            let centre = if reach > 0.0 {
                truth
                    + Vector2::new(
                        rng.random_range(-reach..=reach),
                        rng.random_range(-reach..=reach),
                    )
            } else {
                truth
            };
            let (square, p) = patch_at(&d.image, &d.bbox, centre, spec.patch, side)?;
            pixels.extend(p);
            let mut t = [0.0f32; 96];
            t[0] = ((truth.x - square.x) / square.width) as f32;
            t[1] = ((truth.y - square.y) / square.height) as f32;
            targets.extend_from_slice(&t);
        }
        loss_and_gradients(&net, &pixels, &targets, config.batch, &mut ws, &mut grads)?;
        adam.update(&mut net, &grads[0], schedule.rate_at(step));
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_name_their_field() {
        let mut c = CascadeConfig::default();
        c.levels[0].shift = 0.2;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("levels[0].shift")
        );
        let c = CascadeConfig {
            batch: 0,
            ..CascadeConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("batch"));
        let e = serde_json::from_str::<CascadeConfig>(r#"{"levelz": []}"#).unwrap_err();
        assert!(e.to_string().contains("levelz"));
    }

    #[test]
    fn the_weights_file_keys_name_level_and_landmark() {
        let c = Cascade::new(CascadeConfig::default()).unwrap();
        let names: Vec<String> = c.refiners.tensors().into_iter().map(|t| t.name).collect();
        assert!(
            names.contains(&"level2.landmark01.trunk.conv1.weight".to_string()),
            "{:?}",
            &names[..4]
        );
        assert!(
            names
                .iter()
                .any(|n| n.starts_with("level3.landmark48.head.fc2"))
        );
        assert_eq!(
            c.refiners.0.iter().map(Vec::len).collect::<Vec<_>>(),
            [48, 48]
        );
    }

    #[test]
    fn resumed_settings_may_only_add_levels() {
        let c = CascadeConfig::default();
        let one = CascadeConfig {
            levels: c.levels[..1].to_vec(),
            ..c.clone()
        };
        assert!(same_run(&one, &c, 1));
        assert!(same_run(&c, &c, 2));
        let mut changed = c.clone();
        changed.levels[0].patch = 0.3;
        assert!(!same_run(&one, &changed, 1));
        assert!(!same_run(
            &c,
            &CascadeConfig {
                seed: 9,
                ..c.clone()
            },
            0
        ));
    }
}

#[cfg(test)]
mod learning {
    use super::*;
    use drogue_synth::{DatasetSpec, Existing, Framing, SampleOptions, Scenario, write_dataset};

    /// A refinement network learns to find its contour in shifted patches: after training,
    /// its point lies much nearer the rim than the patch centre does. (Along the contour a
    /// patch shows little to place the point by, so the error to the landmark itself falls
    /// less: the drogue paper's point about cascades that "only focus on the separate
    /// landmarks".)
    #[test]
    fn a_refiner_finds_its_landmark_in_shifted_patches() {
        let dir = tempfile::tempdir().unwrap();
        let spec = DatasetSpec {
            scenario: Scenario::preset("flight").unwrap(),
            count: 40,
            seed: 6,
            options: SampleOptions {
                framing: Framing::Crop {
                    size: 64,
                    margin: 0.25,
                },
                grey: true,
                scheme: LandmarkScheme::ImageAxis,
                ..Default::default()
            },
            platform: None,
            drogue_free: false,
        };
        write_dataset(&spec, dir.path(), Existing::Refuse, |_| {}).unwrap();
        let (drogues, _) = crate::data::load_labelled(dir.path()).unwrap();
        let config = CascadeConfig {
            levels: vec![CascadeLevel {
                patch: 0.34,
                shift: 0.08,
                iterations: 3000,
            }],
            batch: 16,
            seed: 2,
            ..CascadeConfig::default()
        };
        // A rim landmark (high contrast).
        let landmark = 20;
        let net = train_refiner(&config, 0, landmark, &drogues).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let (mut refined, mut centre) = (0.0, 0.0);
        for d in &drogues {
            let truth = d.landmarks[landmark];
            let reach = 0.08 * d.bbox.width;
            let at = truth
                + Vector2::new(
                    rng.random_range(-reach..=reach),
                    rng.random_range(-reach..=reach),
                );
            let (square, pixels) = patch_at(&d.image, &d.bbox, at, 0.34, 16).unwrap();
            let out = net
                .forward(&pixels, 1, &mut Workspace::default())
                .unwrap()
                .values;
            let p = from_patch(&square, &out);
            refined += d.outer.distance_to(p) / d.bbox.width;
            centre += d.outer.distance_to(at) / d.bbox.width;
        }
        assert!(
            refined < 0.7 * centre,
            "refined {refined} vs centre {centre}"
        );
    }
}
