//! Training an LBF cascade, a stage at a time, each stage one checkpoint of the training
//! folder (so `--resume` continues after the last whole stage and ends with the same model).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use drogue_nn::{
    NnError, Result, STATE_FILE, TRAIN_FILE, read_state, recover_checkpoint, write_checkpoint,
};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::tree::{Rows, grow};
use super::{COORDS, LANDMARKS, Lbf, LbfConfig, Similarity, Stage, load_lbf, save_lbf, similarity};
use crate::data::{Augmentation, LabelledDrogue, prepare};

/// Where training is: reported after every landmark's forest and after every stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfProgress {
    /// The stage being trained (from 1).
    pub stage: usize,
    /// Stages in all.
    pub stages: usize,
    /// Landmarks whose forest of this stage is grown (48 when the regression runs).
    pub forests_done: usize,
    /// After a stage: the mean landmark error e (equation 16) on the training rows.
    pub train_error: Option<f64>,
    /// After a stage: e on the validation drogues.
    pub validation_error: Option<f64>,
}

/// The record of a run, saved in each checkpoint (`state.json`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LbfState {
    /// Stages trained.
    pub stage: usize,
    /// Per stage: `(stage, e on the training rows, e on the validation drogues)`; e before
    /// any stage (the mean shape) is stage 0.
    pub errors: Vec<(usize, f64, f64)>,
    /// Training rows (crops × copies).
    pub training_rows: usize,
    /// Validation drogues.
    pub validation_samples: usize,
    /// Seconds each stage took to train, in order.
    pub stage_seconds: Vec<f64>,
}

/// The grey crops, targets and box aspect (height / width) of a set of rows.
struct Crops {
    size: usize,
    pixels: Vec<f32>,
    targets: Vec<f32>,
    aspect: Vec<f32>,
}

impl Crops {
    fn rows(&self) -> usize {
        self.aspect.len()
    }

    fn pixels_of(&self, r: usize) -> &[f32] {
        &self.pixels[r * self.size * self.size..(r + 1) * self.size * self.size]
    }

    /// Crop `copies` augmented rows of every drogue (row `c·n + i` is copy `c` of drogue
    /// `i`), each from its own random stream of `seed`: the same rows on every run.
    fn make(
        drogues: &[LabelledDrogue],
        size: usize,
        copies: usize,
        augmentation: &Augmentation,
        seed: u64,
    ) -> Result<Self> {
        let n = drogues.len();
        let made: Vec<(Vec<f32>, Vec<f32>, f32)> = (0..copies * n)
            .into_par_iter()
            .map(|r| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(r as u64 + 1);
                let p = prepare(&drogues[r % n], size, augmentation, &mut rng)?;
                Ok((p.pixels, p.targets, (p.bbox.height / p.bbox.width) as f32))
            })
            .collect::<Result<_>>()?;
        let mut crops = Crops {
            size,
            pixels: Vec::with_capacity(made.len() * size * size),
            targets: Vec::with_capacity(made.len() * COORDS),
            aspect: Vec::with_capacity(made.len()),
        };
        for (p, t, a) in made {
            crops.pixels.extend(p);
            crops.targets.extend(t);
            crops.aspect.push(a);
        }
        Ok(crops)
    }

    /// e of equation 16 of `shapes` against the targets: the mean landmark distance over
    /// the box width.
    fn error(&self, shapes: &[f32]) -> f64 {
        let total: f64 = (0..self.rows())
            .into_par_iter()
            .map(|r| {
                let (s, t) = (
                    &shapes[r * COORDS..(r + 1) * COORDS],
                    &self.targets[r * COORDS..(r + 1) * COORDS],
                );
                let aspect = f64::from(self.aspect[r]);
                s.chunks_exact(2)
                    .zip(t.chunks_exact(2))
                    .map(|(a, b)| {
                        let dx = f64::from(a[0] - b[0]);
                        let dy = f64::from(a[1] - b[1]) * aspect;
                        (dx * dx + dy * dy).sqrt()
                    })
                    .sum::<f64>()
            })
            .sum();
        total / (self.rows().max(1) * LANDMARKS) as f64
    }
}

/// The settings a resumed run must share with the interrupted one: all but the stages.
fn comparable(c: &LbfConfig) -> LbfConfig {
    LbfConfig {
        stages: 0,
        ..c.clone()
    }
}

/// Train an LBF cascade of `config.stages` stages on `train_set` into the folder `out`
/// (a model folder after every stage, see [`save_lbf`]), reporting e on `validation`.
/// With `resume`, continue the run in `out` after its last whole stage; the result is the
/// same as an uninterrupted run's.
///
/// ```no_run
/// # let (train, validation): (Vec<drogue_landmarks::LabelledDrogue>, Vec<drogue_landmarks::LabelledDrogue>) = todo!();
/// let config = drogue_landmarks::LbfConfig::default();
/// let (lbf, state) = drogue_landmarks::train_lbf(&config, &train, &validation, "runs/lbf".as_ref(), false, |_| {}).unwrap();
/// println!("{} stages, validation e {:?}", lbf.config().stages, state.errors.last());
/// ```
pub fn train_lbf(
    config: &LbfConfig,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
    out: &Path,
    resume: bool,
    progress: impl Fn(LbfProgress) + Sync,
) -> Result<(Lbf, LbfState)> {
    config.validate()?;
    if config.stages == 0 {
        return Err(NnError::Config(
            "LBF `stages`: expected at least 1, got 0".into(),
        ));
    }
    if train_set.is_empty() {
        return Err(NnError::Config("LBF: no training drogues".into()));
    }
    let resumed = if resume {
        Some(check_lbf_resume(out, config)?)
    } else {
        None
    };
    let crops = Crops::make(
        train_set,
        config.input,
        config.copies,
        &config.augmentation,
        config.seed,
    )?;
    let rows = crops.rows();
    let checked = Crops::make(
        validation,
        config.input,
        1,
        &Augmentation::NONE,
        config.seed,
    )?;
    let (mut model, mut state) = match resumed {
        Some((_, state)) if state.training_rows != rows => {
            return Err(NnError::Model {
                path: out.join(STATE_FILE),
                message: format!(
                    "--resume: the interrupted run trained on {} rows, these data make {rows}: \
                     resume with the same --data",
                    state.training_rows
                ),
            });
        }
        Some(found) => found,
        None => {
            let mut mean = vec![0.0f64; COORDS];
            for t in crops.targets.chunks_exact(COORDS) {
                for (m, v) in mean.iter_mut().zip(t) {
                    *m += f64::from(*v);
                }
            }
            let mean: Vec<f32> = mean.iter().map(|m| (m / rows as f64) as f32).collect();
            let state = LbfState {
                training_rows: rows,
                validation_samples: validation.len(),
                ..LbfState::default()
            };
            (Lbf::untrained(config.clone(), mean), state)
        }
    };
    // Copy 0 of each crop starts at the mean shape, the others at another crop's truth.
    let n = train_set.len();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut shapes = Vec::with_capacity(rows * COORDS);
    for r in 0..rows {
        if r < n || n < 2 {
            shapes.extend_from_slice(&model.mean_shape);
        } else {
            let mut other = rng.random_range(0..n - 1);
            if other >= r % n {
                other += 1;
            }
            shapes.extend_from_slice(&crops.targets[other * COORDS..(other + 1) * COORDS]);
        }
    }
    // A resumed run replays its stages to reach the shapes it stopped at.
    for stage in 0..model.stages.len() {
        advance(&model, stage, &crops, &mut shapes);
    }
    let mut checked_shapes: Vec<f32> = model.mean_shape.repeat(checked.rows());
    for stage in 0..model.stages.len() {
        advance(&model, stage, &checked, &mut checked_shapes);
    }
    if state.errors.is_empty() {
        state
            .errors
            .push((0, crops.error(&shapes), checked.error(&checked_shapes)));
    }
    for stage in model.stages.len()..config.stages {
        let started = std::time::Instant::now();
        let maps: Vec<Similarity> = shapes
            .par_chunks_exact(COORDS)
            .map(|s| similarity(&model.mean_shape, s))
            .collect();
        let residuals: Vec<f32> = crops
            .targets
            .par_iter()
            .zip(&shapes)
            .map(|(t, s)| t - s)
            .collect();
        let grown = Rows {
            pixels: &crops.pixels,
            size: crops.size,
            shapes: &shapes,
            maps: &maps,
            residuals: &residuals,
        };
        // One shuffle of the rows per stage; each tree takes a contiguous, overlapping bag.
        let mut order: Vec<u32> = (0..rows as u32).collect();
        let mut stage_rng = ChaCha8Rng::seed_from_u64(config.seed);
        stage_rng.set_stream((1 << 40) + stage as u64);
        order.shuffle(&mut stage_rng);
        let trees = config.trees;
        let overlap = config.bagging_overlap;
        let bag_len = ((rows as f64 / ((1.0 - overlap) * trees as f64 + overlap)).ceil() as usize)
            .clamp(1, rows);
        let stride = (1.0 - overlap) * bag_len as f64;
        let done = AtomicUsize::new(0);
        let candidates = config.candidates_at(stage);
        let radius = config.radius_at(stage) as f32;
        let forests: Vec<Vec<f32>> = (0..LANDMARKS)
            .into_par_iter()
            .map(|landmark| {
                let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
                rng.set_stream((2 << 40) + (stage * LANDMARKS + landmark) as u64);
                let mut splits = Vec::new();
                for tree in 0..trees {
                    let start = ((tree as f64 * stride) as usize).min(rows - 1);
                    let bag = &order[start..(start + bag_len).min(rows)];
                    splits.extend(grow(
                        &grown,
                        bag,
                        landmark,
                        config.depth,
                        candidates,
                        radius,
                        &mut rng,
                    ));
                }
                let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(LbfProgress {
                    stage: stage + 1,
                    stages: config.stages,
                    forests_done: finished,
                    train_error: None,
                    validation_error: None,
                });
                splits
            })
            .collect();
        model.push_stage(Stage {
            splits: forests.concat(),
            weights: vec![0.0; config.columns() * COORDS],
        });
        let per_row = LANDMARKS * trees;
        let active: Vec<u32> = (0..rows)
            .into_par_iter()
            .flat_map_iter(|r| {
                let mut cols = Vec::with_capacity(per_row);
                model.columns_of(
                    stage,
                    crops.pixels_of(r),
                    &shapes[r * COORDS..(r + 1) * COORDS],
                    &mut cols,
                );
                cols
            })
            .collect();
        let weights =
            super::ridge::solve(&active, per_row, &residuals, config.columns(), config.ridge)?;
        if let Some(last) = model.stages.last_mut() {
            last.weights = weights;
        }
        drop(active);
        advance(&model, stage, &crops, &mut shapes);
        advance(&model, stage, &checked, &mut checked_shapes);
        let (train_error, validation_error) =
            (crops.error(&shapes), checked.error(&checked_shapes));
        state.stage = stage + 1;
        state
            .errors
            .push((stage + 1, train_error, validation_error));
        state.stage_seconds.push(started.elapsed().as_secs_f64());
        write_checkpoint(out, |dir| {
            save_lbf(&model, dir)?;
            drogue_data::write_json_atomic(&dir.join(TRAIN_FILE), config)?;
            drogue_data::write_json_atomic(&dir.join(STATE_FILE), &(state.stage as u64, &state))?;
            Ok(())
        })?;
        progress(LbfProgress {
            stage: stage + 1,
            stages: config.stages,
            forests_done: LANDMARKS,
            train_error: Some(train_error),
            validation_error: (!validation.is_empty()).then_some(validation_error),
        });
    }
    Ok((model, state))
}

/// Move every row's shape through stage `stage` of `model`.
fn advance(model: &Lbf, stage: usize, crops: &Crops, shapes: &mut [f32]) {
    shapes
        .par_chunks_exact_mut(COORDS)
        .enumerate()
        .for_each_init(Vec::new, |cols, (r, shape)| {
            model.apply_stage(stage, crops.pixels_of(r), shape, cols);
        });
}

/// The interrupted run in `out` that `config` may continue: its model and record.
fn check_lbf_resume(out: &Path, config: &LbfConfig) -> Result<(Lbf, LbfState)> {
    recover_checkpoint(out)?;
    let state_path = out.join(STATE_FILE);
    if !state_path.is_file() {
        return Err(NnError::Model {
            path: state_path,
            message:
                "--resume: nothing to resume (no LBF training state here; train without --resume)"
                    .into(),
        });
    }
    let train_path = out.join(TRAIN_FILE);
    let saved: LbfConfig = drogue_nn::read_config(&train_path, "LBF training")?;
    if comparable(&saved) != comparable(config) {
        return Err(NnError::Model {
            path: train_path,
            message: "--resume: the settings differ from the interrupted run's (only `stages` may change)".into(),
        });
    }
    let (_, state): (u64, LbfState) = read_state(out)?;
    let model = load_lbf(out)?;
    if model.stages.len() != state.stage {
        return Err(NnError::Model {
            path: state_path,
            message: format!(
                "says {} stages were trained, the model has {}",
                state.stage,
                model.stages.len()
            ),
        });
    }
    if state.stage >= config.stages {
        return Err(NnError::Model {
            path: state_path,
            message: format!(
                "--resume: the run is finished ({} stages trained, {} asked): raise `stages` in the --config to train on",
                state.stage, config.stages
            ),
        });
    }
    Ok((model, state))
}
