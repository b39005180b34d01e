//! The drogue detector and its verifier on the drogue-nn core: a small fully convolutional
//! heat-map network that finds the drogue's rim box in a whole frame (configuration, input,
//! forward and backward passes, batch-1 kernels, peak decoding, losses), the verifier (the
//! same network on regions around candidate boxes), training on windows with threshold
//! calibration, and detection scores.

mod config;
mod detector;
mod input;
mod loss;
mod packed;
mod peaks;
mod regions;
mod training;

pub use config::{CELL, CELL_ORIGIN, DETECTOR_FILE, DetectorConfig};
pub use detector::{Detection, Detector, DetectorTarget, DetectorWorkspace};
pub use input::{DetectorInput, box_to_downscaled, downscale_frame, downscale_region, pad_edges};
pub use regions::{
    REGION_FILE, Region, RegionConfig, RegionSampling, Verifier, load_region_frames,
};
pub use training::{
    DEFAULT_FALSE_ALARMS, DetectionScores, DetectorFrame, DetectorProgress, DetectorTrainConfig,
    DetectorTrainState, best_detections, choose_threshold, detector_training_files, finished_run,
    load_detector_frames, score_detections, train_detector,
};
