//! The small neural-network core the project's models are built on: element-wise and
//! layer operations and a matrix product for training ([`ops`], on the gemm crate), direct
//! batch-1 convolution kernels per instruction set ([`kernels`]), a parameter-set trait
//! ([`ParamSet`]) with one optimiser ([`Adam`]), one safetensors store, one training
//! checkpoint format with resumption and the learning-rate schedule, and a box of an image
//! as a network's input.
//!
//! The landmark networks live in `drogue-landmarks`, the drogue detector and its verifier
//! in `drogue-detect`; both build on this crate only.

mod adam;
mod checkpoint;
mod error;
mod input;
pub mod kernels;
pub mod matmul;
pub mod ops;
mod params;
mod store;

pub use adam::{Adam, AdamConfig};
pub use checkpoint::{
    OPTIMIZER_FILE, STAGE_DIR, STATE_FILE, StepDecay, TRAIN_FILE, check_resume, checkpoint_step,
    has_checkpoint, load_training, read_state, recover_checkpoint, save_training, write_checkpoint,
};
pub use error::{NnError, Result};
pub use input::box_input;
pub use kernels::{FastCache, Kernels};
pub use params::{ParamSet, Tensor};
pub use store::{
    WEIGHTS_FILE, fill_from_safetensors, load_tensors, load_weights, read_config, save_weights,
    to_safetensors,
};
