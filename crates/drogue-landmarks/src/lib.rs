//! The landmark networks: MPDCNN (section IV) and its baselines (SC1, SC2, FlowNet- and
//! SMNet-style), one model definition for training and inference on the drogue-nn core:
//! configurations, layers, the forward and backward passes, the batch-1 inference path,
//! model folders, the training data pipeline with augmentation, training, evaluation and
//! ONNX export.

mod backward;
mod config;
mod data;
mod eval;
mod infer;
mod layers;
mod model;
mod net;
mod onnx;
mod packed;
mod train;

pub use backward::loss_and_gradients;
pub use config::{Arch, ConvSpec, NetConfig};
pub use data::{
    Augmentation, LabelledDrogue, Prepared, Split, denormalise, load_labelled, prepare,
};
pub use eval::{Evaluation, GroupErrors, evaluate};
pub use infer::Inference;
pub use layers::{Conv, Dense};
pub use model::{CONFIG_FILE, load_config, load_model, save_model};
pub use net::{Landmarks, Network, Workspace};
pub use train::{
    Progress, Start, TrainConfig, TrainState, landmark_error, per_landmark_errors, predict_all,
    train,
};
