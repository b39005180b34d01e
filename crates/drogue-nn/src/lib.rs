//! The MPDCNN landmark network (section IV) and its baselines, with a purpose-built forward
//! and backward pass on the gemm crate: one model definition for training and inference.

mod adam;
mod checkpoint;
mod error;
mod matmul;
mod net;
mod ops;

pub use adam::{Adam, AdamConfig};
pub use checkpoint::{CONFIG_FILE, WEIGHTS_FILE, load_model, save_model};
pub use error::{NnError, Result};
pub use net::{
    Arch, Conv, ConvSpec, Dense, Landmarks, NetConfig, Network, Workspace, loss_and_gradients,
};
