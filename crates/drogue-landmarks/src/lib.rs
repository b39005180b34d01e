//! The landmark detectors: MPDCNN (section IV), its network baselines (SC1, SC2, FlowNet-,
//! SMNet-, SVNet-, SMCNet-, TNet- and SDN-style), the cascaded CNN and the non-deep LBF
//! cascade; for the
//! networks one model definition for training and inference on the drogue-nn core:
//! configurations, layers, the forward and backward passes, the batch-1 inference path,
//! model folders, the training data pipeline with augmentation, training, evaluation and
//! ONNX export.

mod backward;
mod cascade;
mod config;
mod data;
mod eval;
mod heatmap;
mod infer;
mod layers;
mod lbf;
mod method;
mod model;
mod net;
mod onnx;
mod packed;
mod train;

pub use backward::loss_and_gradients;
pub use cascade::{
    Cascade, CascadeArch, CascadeConfig, CascadeLevel, CascadeProgress, CascadeState, LEVEL1_DIR,
    is_cascade, load_cascade, train_cascade,
};
pub use config::{Arch, ConvSpec, NetConfig};
pub use data::{
    Augmentation, LabelledDrogue, Prepared, Split, denormalise, load_labelled, prepare,
};
pub use eval::{Evaluation, GroupErrors, evaluate, evaluate_predictions};
pub use infer::Inference;
pub use layers::{Conv, Dense};
pub use lbf::{
    Lbf, LbfArch, LbfConfig, LbfProgress, LbfState, MAX_COLUMNS, is_lbf, load_lbf, save_lbf,
    train_lbf,
};
pub use method::LandmarkModel;
pub use model::{CONFIG_FILE, load_config, load_model, save_model};
pub use net::{Landmarks, Network, Workspace};
pub use train::{
    Progress, Start, TrainConfig, TrainState, landmark_error, per_landmark_errors, predict_all,
    train,
};
