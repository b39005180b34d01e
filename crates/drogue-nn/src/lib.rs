//! The MPDCNN landmark network (section IV) and its baselines, with a purpose-built forward
//! and backward pass on the gemm crate: one model definition for training and inference.

mod adam;
mod checkpoint;
mod data;
mod detector;
mod error;
mod eval;
mod infer;
mod matmul;
mod net;
mod ops;
mod train;

pub use adam::{Adam, AdamConfig};
pub use checkpoint::{CONFIG_FILE, WEIGHTS_FILE, load_config, load_model, save_model};
pub use data::{
    Augmentation, LabelledDrogue, Prepared, Split, box_input, denormalise, load_labelled, prepare,
};
pub use detector::regions::{
    REGION_FILE, Region, RegionConfig, RegionSampling, Verifier, load_region_frames,
};
pub use detector::training::{
    DEFAULT_FALSE_ALARMS, DetectionScores, DetectorFrame, DetectorProgress, DetectorTrainConfig,
    DetectorTrainState, best_detections, choose_threshold, detector_training_files,
    load_detector_frames, score_detections, train_detector,
};
pub use detector::{
    CELL, CELL_ORIGIN, DETECTOR_FILE, Detection, Detector, DetectorConfig, DetectorInput,
    DetectorWorkspace, box_to_downscaled, downscale_frame, downscale_region, pad_edges,
};
pub use error::{NnError, Result};
pub use eval::{Evaluation, GroupErrors, evaluate};
pub use infer::{Inference, Kernels};
pub use net::{
    Arch, Conv, ConvSpec, Dense, Landmarks, NetConfig, Network, Workspace, loss_and_gradients,
};
pub use train::{
    Progress, Start, TrainConfig, TrainState, landmark_error, per_landmark_errors, predict_all,
    train,
};
