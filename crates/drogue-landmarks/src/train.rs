//! Training (sections IV-C and VI-A): Adam on equation 1 over augmented batches, with
//! validation, atomic checkpoints and resumption. The same seed gives the same model.
//!
//! A training folder holds the model (`config.json`, `model.safetensors`), `train.json`
//! (this configuration), `optimizer.safetensors` (Adam's moments), and `state.json` (step,
//! loss and validation history). Every checkpoint is written atomically, so an interrupted
//! run resumes from the last one.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use drogue_geometry::INNER_LANDMARKS;

use drogue_nn::{
    Adam, AdamConfig, NnError, ParamSet, Result, StepDecay, check_resume, load_training,
    save_training, write_checkpoint,
};

use crate::backward::loss_and_gradients;
use crate::config::NetConfig;
use crate::data::{Augmentation, LabelledDrogue, denormalise, prepare};
use crate::model::{CONFIG_FILE, load_model, save_model};
use crate::net::{Network, Workspace};

/// The training configuration (saved as `train.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The network to train.
    pub network: NetConfig,
    /// Samples per step (the paper's 128).
    pub batch: usize,
    /// Initial learning rate (the paper's 1e-4).
    pub learning_rate: f32,
    /// Step schedule: the rate is multiplied by `gamma` every `step_every` steps (Caffe's
    /// "step" policy; the paper's step is 10 000 of about 100 000 iterations).
    pub step_every: u64,
    /// Factor of the step schedule.
    pub gamma: f32,
    /// Steps to train.
    pub iterations: u64,
    /// Augmentation of training samples.
    pub augmentation: Augmentation,
    /// Adam's settings.
    pub adam: AdamConfig,
    /// Validate every this many steps (and at the end).
    pub validate_every: u64,
    /// Write a checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Seed of the batch order and the augmentation (the network's own seed is in `network`).
    pub seed: u64,
}

impl TrainConfig {
    /// The paper's settings for a network: batch 128, Adam (β1 0.9, weight decay 5e-4),
    /// learning rate 1e-4, ×0.1 every 10 000 of 30 000 steps.
    ///
    /// ```
    /// let t = drogue_landmarks::TrainConfig::paper(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Mpdcnn));
    /// assert_eq!(t.batch, 128);
    /// assert!(t.validate().is_ok());
    /// ```
    pub fn paper(network: NetConfig) -> Self {
        Self {
            network,
            batch: 128,
            learning_rate: 1e-4,
            step_every: 10_000,
            gamma: 0.1,
            iterations: 30_000,
            augmentation: Augmentation::default(),
            adam: AdamConfig::default(),
            validate_every: 500,
            checkpoint_every: 500,
            seed: 0,
        }
    }

    /// Check every value.
    ///
    /// ```
    /// let mut t = drogue_landmarks::TrainConfig::paper(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1));
    /// t.batch = 0;
    /// assert!(t.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        let bad = |what: &str| Err(NnError::Config(what.to_string()));
        if self.batch == 0 {
            return bad("batch must be at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning rate must be positive");
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0) || self.step_every == 0 {
            return bad("the schedule needs step_every ≥ 1 and gamma > 0");
        }
        if self.iterations == 0 || self.validate_every == 0 || self.checkpoint_every == 0 {
            return bad("iterations, validate_every and checkpoint_every must be at least 1");
        }
        let a = &self.augmentation;
        let augmentation_ok = (0..=45).contains(&a.max_rotation_deg)
            && a.jitter.is_finite()
            && (0.0..0.5).contains(&a.jitter);
        if !augmentation_ok {
            return bad("augmentation: rotation 0–45°, jitter in [0, 0.5)");
        }
        Ok(())
    }

    /// The learning rate at `step` (0-based).
    ///
    /// ```
    /// let t = drogue_landmarks::TrainConfig::paper(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1));
    /// assert_eq!(t.rate_at(9_999), 1e-4);
    /// assert!((t.rate_at(10_000) - 1e-5).abs() < 1e-12);
    /// ```
    pub fn rate_at(&self, step: u64) -> f32 {
        StepDecay {
            rate: self.learning_rate,
            gamma: self.gamma,
            every: self.step_every,
            max_drops: u32::MAX,
        }
        .rate_at(step)
    }
}

/// Where a run stands (saved as `state.json`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainState {
    /// Steps done.
    pub step: u64,
    /// `(step, mean training loss since the previous entry)`.
    pub losses: Vec<(u64, f64)>,
    /// `(step, validation landmark error e of equation 16)`.
    pub validation: Vec<(u64, f64)>,
    /// Training samples the run drew from.
    pub training_samples: usize,
    /// Validation samples.
    pub validation_samples: usize,
}

/// What the progress callback is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Steps done.
    pub step: u64,
    /// Steps in all.
    pub iterations: u64,
    /// Loss of the last step.
    pub loss: f64,
    /// The latest validation error, if any.
    pub validation: Option<f64>,
}

/// Landmark error e (equation 16) of `network` on `drogues` without augmentation: the mean
/// over landmarks the architecture predicts of the distance to the label over the box width.
///
/// ```no_run
/// # let (net, drogues): (drogue_landmarks::Network, Vec<drogue_landmarks::LabelledDrogue>) = todo!();
/// let e = drogue_landmarks::landmark_error(&net, &drogues).unwrap();
/// ```
pub fn landmark_error(network: &Network, drogues: &[LabelledDrogue]) -> Result<f64> {
    let per = per_landmark_errors(network, drogues)?;
    let used: Vec<f64> = per.into_iter().flatten().collect();
    Ok(used.iter().sum::<f64>() / used.len().max(1) as f64)
}

/// Per landmark (16 hub then 32 rim), the mean over `drogues` of the distance between
/// prediction and label over the box width (equation 17); `None` for landmarks the
/// architecture does not predict.
pub fn per_landmark_errors(
    network: &Network,
    drogues: &[LabelledDrogue],
) -> Result<Vec<Option<f64>>> {
    let predictions = predict_all(network, drogues)?;
    let arch = network.config().arch;
    let mut sums = [0.0f64; 48];
    for (d, (points, bbox)) in drogues.iter().zip(&predictions) {
        for (i, (p, l)) in points.iter().zip(&d.landmarks).enumerate() {
            sums[i] += (p - l).norm() / bbox.width;
        }
    }
    let n = drogues.len().max(1) as f64;
    Ok((0..48)
        .map(|i| {
            let predicted = if i < INNER_LANDMARKS {
                arch.predicts_inner()
            } else {
                arch.predicts_outer()
            };
            predicted.then(|| sums[i] / n)
        })
        .collect())
}

/// Predicted landmarks (pixels of each drogue's image) for the annotated boxes.
pub fn predict_all(
    network: &Network,
    drogues: &[LabelledDrogue],
) -> Result<
    Vec<(
        Vec<drogue_geometry::nalgebra::Point2<f64>>,
        drogue_geometry::BoundingBox,
    )>,
> {
    let size = network.config().input;
    drogues
        .par_chunks(32)
        .map(|chunk| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
            let prepared: Vec<_> = chunk
                .iter()
                .map(|d| prepare(d, size, &Augmentation::NONE, &mut rng))
                .collect::<Result<_>>()?;
            let pixels: Vec<f32> = prepared
                .iter()
                .flat_map(|p| p.pixels.iter().copied())
                .collect();
            let out = network.forward(&pixels, chunk.len(), &mut Workspace::default())?;
            Ok(prepared
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    (
                        denormalise(&out.values[k * 96..(k + 1) * 96], &p.bbox),
                        p.bbox,
                    )
                })
                .collect::<Vec<_>>())
        })
        .collect::<Result<Vec<_>>>()
        .map(|v| v.into_iter().flatten().collect())
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> NnError + '_ {
    move |source| NnError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The settings `--resume` compares: all but the step count.
fn comparable(c: &TrainConfig) -> TrainConfig {
    TrainConfig {
        iterations: 0,
        ..c.clone()
    }
}

fn save_checkpoint(
    dir: &Path,
    network: &Network,
    adam: &Adam<Network>,
    config: &TrainConfig,
    state: &TrainState,
) -> Result<()> {
    // One transaction: weights, moments and state of one step, whatever interrupts it.
    write_checkpoint(dir, |stage| {
        save_model(network, stage)?;
        save_training(stage, adam, config, state)
    })
}

fn load_checkpoint(
    dir: &Path,
    config: &TrainConfig,
) -> Result<(Network, Adam<Network>, TrainState)> {
    check_resume(dir, config, comparable, config.iterations)?;
    let network = load_model(dir)?;
    let mut adam = Adam::new(&network, config.adam);
    let state = load_training(dir, &mut adam, CONFIG_FILE)?;
    Ok((network, adam, state))
}

/// How to start a run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Start {
    /// Continue the run in the output folder from its last checkpoint.
    pub resume: bool,
    /// Initialise the whole network from a trained model of the same architecture
    /// (fine-tuning, e.g. on platform images).
    pub fine_tune: Option<PathBuf>,
    /// Initialise branches from trained models (`("inner", SC1 folder)`, `("outer", SC2
    /// folder)`: step 2 of the three-step strategy).
    pub branches: Vec<(String, PathBuf)>,
    /// Also start each head from the single network of its branch
    /// ([`Network::copy_head_from`]).
    pub transfer_heads: bool,
}

/// Train `config.network` on `train`, validating on `validation`, writing into `out`.
///
/// ```no_run
/// # let (train, val): (Vec<drogue_landmarks::LabelledDrogue>, Vec<drogue_landmarks::LabelledDrogue>) = todo!();
/// use drogue_landmarks::{Arch, NetConfig, Start, TrainConfig};
/// let config = TrainConfig::paper(NetConfig::preset(Arch::Sc1));
/// let state = drogue_landmarks::train(&config, &train, &val, "models/sc1".as_ref(), &Start::default(), |_| {}).unwrap();
/// println!("validation error {:?}", state.validation.last());
/// ```
pub fn train(
    config: &TrainConfig,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
    out: &Path,
    start: &Start,
    mut progress: impl FnMut(Progress),
) -> Result<TrainState> {
    config.validate()?;
    if train_set.is_empty() {
        return Err(NnError::Config("no training samples".into()));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    let (mut network, mut adam, mut state) = if start.resume {
        load_checkpoint(out, config)?
    } else {
        let mut network = Network::new(config.network.clone())?;
        if let Some(dir) = &start.fine_tune {
            let trained = load_model(dir)?;
            if trained.config() != &config.network {
                let mut a = trained.config().clone();
                a.seed = config.network.seed;
                a.scheme = config.network.scheme;
                if a != config.network {
                    return Err(NnError::Model {
                        path: dir.clone(),
                        message: "the model to fine-tune has another architecture or size".into(),
                    });
                }
            }
            network
                .copy_values_from(&trained)
                .map_err(|e| NnError::Model {
                    path: dir.clone(),
                    message: e.to_string(),
                })?;
        }
        for (branch, dir) in &start.branches {
            let trained = load_model(dir)?;
            let model_error = |e: NnError| NnError::Model {
                path: dir.clone(),
                message: e.to_string(),
            };
            network
                .copy_branch_from(&trained, branch)
                .map_err(model_error)?;
            if start.transfer_heads {
                let head = format!("{branch}_head");
                network
                    .copy_head_from(&trained, &head, branch)
                    .map_err(model_error)?;
            }
        }
        let adam = Adam::new(&network, config.adam);
        let state = TrainState {
            training_samples: train_set.len(),
            validation_samples: validation.len(),
            ..Default::default()
        };
        (network, adam, state)
    };
    let size = config.network.input;
    // Two workers always: the same partition of each batch (hence the same rounding and
    // the same model) whatever the machine.
    let mut workspaces = vec![Workspace::default(), Workspace::default()];
    let mut grads = vec![network.zeros_like(), network.zeros_like()];
    let mut order: Vec<usize> = Vec::new();
    let mut epoch = u64::MAX;
    let per_epoch = (train_set.len() / config.batch).max(1) as u64;
    let mut loss_sum = 0.0;
    let mut loss_count = 0u64;
    while state.step < config.iterations {
        let step = state.step;
        if step / per_epoch != epoch {
            epoch = step / per_epoch;
            order = (0..train_set.len()).collect();
            order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(
                config.seed ^ epoch.wrapping_mul(0x9E37_79B9),
            ));
        }
        let offset = ((step % per_epoch) as usize * config.batch) % train_set.len();
        let picks: Vec<usize> = (0..config.batch)
            .map(|k| order[(offset + k) % order.len()])
            .collect();
        let prepared: Vec<_> = picks
            .par_iter()
            .enumerate()
            .map(|(slot, &i)| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                    config
                        .seed
                        .wrapping_add(step.wrapping_mul(1_000_003))
                        .wrapping_add(slot as u64),
                );
                prepare(&train_set[i], size, &config.augmentation, &mut rng)
            })
            .collect::<Result<_>>()?;
        let images: Vec<f32> = prepared
            .iter()
            .flat_map(|p| p.pixels.iter().copied())
            .collect();
        let targets: Vec<f32> = prepared
            .iter()
            .flat_map(|p| p.targets.iter().copied())
            .collect();
        // A non-finite loss stops the run here, before the update: the last checkpoint
        // on disk stays the last good one.
        let loss = loss_and_gradients(
            &network,
            &images,
            &targets,
            config.batch,
            &mut workspaces,
            &mut grads,
        )?;
        adam.update(&mut network, &grads[0], config.rate_at(step));
        state.step += 1;
        loss_sum += loss;
        loss_count += 1;
        let last = state.step == config.iterations;
        let mut validation_error = state.validation.last().map(|v| v.1);
        if state.step % config.validate_every == 0 || last {
            state
                .losses
                .push((state.step, loss_sum / loss_count.max(1) as f64));
            loss_sum = 0.0;
            loss_count = 0;
            if !validation.is_empty() {
                let e = landmark_error(&network, validation)?;
                state.validation.push((state.step, e));
                validation_error = Some(e);
            }
        }
        if state.step % config.checkpoint_every == 0 || last {
            save_checkpoint(out, &network, &adam, config, &state)?;
        }
        progress(Progress {
            step: state.step,
            iterations: config.iterations,
            loss,
            validation: validation_error,
        });
    }
    Ok(state)
}
