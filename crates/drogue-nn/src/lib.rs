//! The MPDCNN landmark network (section IV) and its baselines, with a purpose-built forward
//! and backward pass on the gemm crate: one model definition for training and inference.

mod error;
mod matmul;
mod net;
mod ops;

pub use error::{NnError, Result};
pub use net::{Arch, Conv, ConvSpec, Dense, Landmarks, NetConfig, Network, Workspace, loss_and_gradients};
