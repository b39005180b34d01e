//! File formats of the drogue measurement system (DESIGN §6).
//!
//! * camera files: the project's JSON and ROS `camera_info` YAML ([`load_camera`]);
//! * drogue geometry files ([`load_geometry`]);
//! * box JSON lines ([`read_box_lines`]);
//! * landmark JSON lines, read frame by frame so that one bad line is reported and the
//!   others are still measured ([`read_landmark_lines`]);
//! * datasets: COCO keypoint annotations and their images ([`Dataset`], [`CocoDataset`]),
//!   written atomically ([`write_json_atomic`]);
//! * measurement output records ([`MeasurementRecord`], [`ErrorRecord`]).
//!
//! Every error is a [`DataError`] (or, per frame, a [`FrameError`]) that names the file
//! and, where known, the line, column and field.

mod boxes_file;
mod camera_file;
mod coco;
mod error;
mod frames;
mod geometry_file;
mod landmarks_file;
mod lock;
mod parse;
mod plausible;
mod record;
mod screen;
mod tool_labels;

pub use boxes_file::{BoxLine, read_box_lines};
pub use camera_file::{CameraSpec, load_camera};
pub use coco::{
    ANNOTATIONS_FILE, CocoAnnotation, CocoCategory, CocoDataset, CocoImage, ContourPoints, Dataset,
    EllipsePair, EllipseSpec, LabelledLandmarks, keypoint_names, remove_temporaries,
    write_bytes_atomic, write_json_atomic,
};
pub use error::{DataError, Result};
pub use frames::{
    FRAME_EXTENSIONS, MAX_IMAGE_FILE_BYTES, OpenedData, check_image_file, natural_order,
};
pub use geometry_file::{GeometrySpec, load_geometry};
pub use landmarks_file::{
    DrogueTruth, FrameError, LandmarkFrame, LandmarkLines, landmark_lines, read_landmark_lines,
};
pub use lock::FolderLock;
pub use plausible::{camera_warnings, geometry_warnings, readable};
pub use record::{
    ContourRecord, ContourSource, ContoursRecord, EllipseRecord, ErrorRecord, ErrorsRecord,
    JointFitRecord, MeasurementRecord, PositionErrorRecord, matrix_rows,
};
pub use screen::{LeftOut, box_problem};
pub use tool_labels::{LabelFormat, ToolLabels, read_tool_labels};
