//! Training checkpoints, resumption and the learning-rate schedule, shared by every model.
//!
//! A training folder holds the model's files (written by the model's own `save`), then
//! `optimizer.safetensors.m` and `.v` (Adam's moments), `train.json` (the run's settings)
//! and `state.json` (`[adam step, the run's state]`).
//!
//! A checkpoint is one transaction ([`write_checkpoint`]): every file is written into a
//! stage folder (`.checkpoint/`), a marker says the stage is whole, and only then are the
//! files moved over the last checkpoint's, the state last. A process killed while the stage
//! is written leaves the last checkpoint untouched (the partial stage is dropped); one
//! killed while the files are moved leaves a whole stage that the next reader moves first
//! ([`recover_checkpoint`]). So weights, moments and state always belong to one step, and a
//! resumed run ends with the same bytes as an uninterrupted one.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::adam::Adam;
use crate::error::{NnError, Result};
use crate::params::ParamSet;
use crate::store::{load_tensors, to_safetensors};

/// A training folder's settings file.
pub const TRAIN_FILE: &str = "train.json";
/// A training folder's state file (`[adam step, state]`), written last.
pub const STATE_FILE: &str = "state.json";
/// The prefix of Adam's moment files (`.m`, `.v`).
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
/// The folder a checkpoint is written into before it replaces the last one.
pub const STAGE_DIR: &str = ".checkpoint";
/// The marker written last into a whole stage.
const STAGE_COMPLETE: &str = "complete";

/// Write one checkpoint into `dir` as a transaction: `write` puts every file of the
/// checkpoint into the folder it is given (the stage), then they replace the last
/// checkpoint's, `state.json` last. An interruption at any moment leaves either the last
/// checkpoint or this one, never a mixture.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// drogue_nn::write_checkpoint(dir.path(), |stage| {
///     std::fs::write(stage.join("weights"), b"w1").unwrap();
///     std::fs::write(stage.join(drogue_nn::STATE_FILE), b"[1, null]").unwrap();
///     Ok(())
/// })
/// .unwrap();
/// assert_eq!(std::fs::read(dir.path().join("weights")).unwrap(), b"w1");
/// assert!(!dir.path().join(drogue_nn::STAGE_DIR).exists());
/// assert_eq!(drogue_nn::checkpoint_step(dir.path()), Some(1));
/// ```
pub fn write_checkpoint(dir: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    recover_checkpoint(dir)?;
    let stage = dir.join(STAGE_DIR);
    std::fs::create_dir_all(&stage).map_err(io(&stage))?;
    write(&stage)?;
    drogue_data::write_bytes_atomic(&stage.join(STAGE_COMPLETE), b"")?;
    recover_checkpoint(dir)
}

/// Finish what an interrupted [`write_checkpoint`] left in `dir`: a whole stage is moved
/// into place (the state last), a partial one is removed, and the temporary files of
/// interrupted atomic writes are removed. Nothing else is touched.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let stage = dir.path().join(drogue_nn::STAGE_DIR);
/// std::fs::create_dir_all(&stage).unwrap();
/// std::fs::write(stage.join("weights"), b"half").unwrap(); // killed before the marker
/// drogue_nn::recover_checkpoint(dir.path()).unwrap();
/// assert!(!stage.exists() && !dir.path().join("weights").exists());
/// ```
pub fn recover_checkpoint(dir: &Path) -> Result<()> {
    if dir.is_dir() {
        // Files an interrupted atomic write left (the record, a threshold's save).
        drogue_data::remove_temporaries(dir, 0)?;
    }
    let stage = dir.join(STAGE_DIR);
    if !stage.is_dir() {
        return Ok(());
    }
    if stage.join(STAGE_COMPLETE).is_file() {
        let mut names: Vec<String> = std::fs::read_dir(&stage)
            .map_err(io(&stage))?
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            // The marker stays until every file is moved; temporaries are not files.
            .filter(|n| n != STAGE_COMPLETE && !n.starts_with('.'))
            .collect();
        names.sort_by_key(|n| (n == STATE_FILE, n.clone()));
        for name in names {
            let from = stage.join(&name);
            std::fs::rename(&from, dir.join(&name)).map_err(io(&from))?;
        }
    }
    std::fs::remove_dir_all(&stage).map_err(io(&stage))
}

/// Whether `dir` holds a training checkpoint (a state file, or a whole stage that
/// [`recover_checkpoint`] will move into place).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// assert!(!drogue_nn::has_checkpoint(dir.path()));
/// ```
pub fn has_checkpoint(dir: &Path) -> bool {
    dir.join(STATE_FILE).is_file() || dir.join(STAGE_DIR).join(STAGE_COMPLETE).is_file()
}

/// The steps done by the checkpoint in `dir` (a whole stage counts), if it has one.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// std::fs::write(dir.path().join(drogue_nn::STATE_FILE), b"[12, {}]").unwrap();
/// assert_eq!(drogue_nn::checkpoint_step(dir.path()), Some(12));
/// ```
pub fn checkpoint_step(dir: &Path) -> Option<u64> {
    let stage = dir.join(STAGE_DIR);
    let from = if stage.join(STAGE_COMPLETE).is_file() {
        stage
    } else {
        dir.to_path_buf()
    };
    read_state::<serde_json::Value>(&from).ok().map(|s| s.0)
}

/// The checkpoint's state file in `dir`: Adam's step and the run's state.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// std::fs::write(dir.path().join(drogue_nn::STATE_FILE), b"[12, {\"step\": 12}]").unwrap();
/// let (step, state): (u64, serde_json::Value) = drogue_nn::read_state(dir.path()).unwrap();
/// assert_eq!((step, &state["step"]), (12, &serde_json::json!(12)));
/// ```
pub fn read_state<S: DeserializeOwned>(dir: &Path) -> Result<(u64, S)> {
    read_json(&dir.join(STATE_FILE))
}

/// Caffe's "step" learning-rate policy: `rate · gamma^min(⌊step / every⌋, max_drops)`.
///
/// ```
/// let s = drogue_nn::StepDecay { rate: 1e-3, gamma: 0.1, every: 100, max_drops: 1 };
/// assert_eq!(s.rate_at(99), 1e-3);
/// assert!((s.rate_at(100) - 1e-4).abs() < 1e-9);
/// assert!((s.rate_at(1000) - 1e-4).abs() < 1e-9); // one drop at most
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDecay {
    /// The initial rate.
    pub rate: f32,
    /// The factor of each drop.
    pub gamma: f32,
    /// Steps between drops (at least 1).
    pub every: u64,
    /// Drops at most (`u32::MAX`: no limit).
    pub max_drops: u32,
}

impl StepDecay {
    /// The rate at `step` (counted from 0).
    pub fn rate_at(&self, step: u64) -> f32 {
        let drops = (step / self.every.max(1))
            .min(u64::from(self.max_drops))
            .min(i32::MAX as u64) as i32;
        self.rate * self.gamma.powi(drops)
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> NnError + '_ {
    move |source| NnError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(&text)).map_err(|e| {
        NnError::Model {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    })
}

/// Write the training half of a checkpoint into `dir`, after the model's own files:
/// Adam's moments, the settings, then the state.
///
/// ```
/// # use drogue_nn::{Adam, AdamConfig, ParamSet, Tensor};
/// # #[derive(Clone, Debug, PartialEq)] struct W(Vec<f32>);
/// # impl ParamSet for W {
/// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
/// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
/// # }
/// let dir = tempfile::tempdir().unwrap();
/// let w = W(vec![1.0; 2]);
/// let mut adam = Adam::new(&w, AdamConfig::default());
/// adam.step = 7;
/// drogue_nn::save_training(dir.path(), &adam, &"settings", &"state").unwrap();
/// let mut back = Adam::new(&w, AdamConfig::default());
/// let state: String = drogue_nn::load_training(dir.path(), &mut back, "config.json").unwrap();
/// assert_eq!((back.step, state.as_str()), (7, "state"));
/// ```
pub fn save_training<P: ParamSet, C: Serialize, S: Serialize>(
    dir: &Path,
    adam: &Adam<P>,
    config: &C,
    state: &S,
) -> Result<()> {
    drogue_data::write_bytes_atomic(
        &dir.join(format!("{OPTIMIZER_FILE}.m")),
        &to_safetensors(&adam.m, None)?,
    )?;
    drogue_data::write_bytes_atomic(
        &dir.join(format!("{OPTIMIZER_FILE}.v")),
        &to_safetensors(&adam.v, None)?,
    )?;
    drogue_data::write_json_atomic(&dir.join(TRAIN_FILE), config)?;
    drogue_data::write_json_atomic(&dir.join(STATE_FILE), &(adam.step, state))?;
    Ok(())
}

/// Whether `dir` holds a run that `--resume` may continue with `config`, for
/// `iterations` steps in all: its state file present, its settings equal to `config`
/// once both are passed through `comparable` (which clears what may change, such as the
/// step count), and fewer than `iterations` steps done. Anything else is a refusal that
/// says what was found.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_nn::check_resume(dir.path(), &1u32, |c: &u32| *c, 10).unwrap_err();
/// assert!(e.to_string().contains("nothing to resume"), "{e}");
/// ```
pub fn check_resume<C: DeserializeOwned + PartialEq>(
    dir: &Path,
    config: &C,
    comparable: impl Fn(&C) -> C,
    iterations: u64,
) -> Result<()> {
    recover_checkpoint(dir)?;
    let state_path = dir.join(STATE_FILE);
    if !state_path.is_file() {
        return Err(NnError::Model {
            path: state_path,
            message: "--resume: nothing to resume (no training state here: this folder holds no \
                      interrupted run; train without --resume into a new --out folder)"
                .into(),
        });
    }
    let path = dir.join(TRAIN_FILE);
    let saved: C = read_json(&path)?;
    if comparable(&saved) != comparable(config) {
        return Err(NnError::Model {
            path,
            message: "--resume: the settings differ from the interrupted run's (only --iterations may change)".into(),
        });
    }
    let (step, _): (u64, serde_json::Value) = read_json(&state_path)?;
    if step >= iterations {
        return Err(NnError::Model {
            path: state_path,
            message: format!(
                "--resume: the run is finished ({step} steps done, {iterations} asked): \
                 give more --iterations to train on"
            ),
        });
    }
    Ok(())
}

/// Read the training half of a checkpoint into `adam` (made for the checkpoint's weights):
/// the moments and the step; returns the run's state. `config_file` names the model's
/// configuration for messages.
pub fn load_training<P: ParamSet, S: DeserializeOwned>(
    dir: &Path,
    adam: &mut Adam<P>,
    config_file: &str,
) -> Result<S> {
    for (moments, suffix) in [(&mut adam.m, "m"), (&mut adam.v, "v")] {
        load_tensors(
            moments,
            &dir.join(format!("{OPTIMIZER_FILE}.{suffix}")),
            config_file,
        )?;
    }
    let (step, state): (u64, S) = read_state(dir)?;
    adam.step = step;
    Ok(state)
}
