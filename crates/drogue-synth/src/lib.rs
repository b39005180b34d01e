//! Synthetic drogue imagery with exact ground truth.
//!
//! A 3-D drogue model sized by the geometry (hub with its dark inner circle, canopy with
//! panels, ribs, stripes and wear, the rim, the hose), rendered by per-pixel ray casting
//! for the pinhole camera of DESIGN §2 with adaptive supersampling, in scenes of sky,
//! clouds, ground and the tanker or an indoor laboratory, with the receiver's probe as an
//! occluder and a simulated sensor. Labels come from the exactly projected circles, never
//! from pixels.

mod color;
mod dataset;
mod empty;
mod error;
mod hash;
pub mod model;
mod platform;
mod presets;
mod render;
mod sample;
mod scene;
mod sensor;
mod sequence;
mod truth;

pub use color::Rgb;
pub use dataset::{
    DatasetSpec, DatasetSummary, Existing, SPEC_FILE, image_file_name, write_dataset,
};
pub use empty::{drogue_free_scene, drogue_in_view};
pub use error::{Result, SynthError};
pub use platform::{Bench, HandEyeError, PlatformRecord, Rigid, platform_measurement};
pub use presets::{Conditions, Scenario, Setting};
pub use render::{Radiance, RenderOptions, View, render_radiance};
pub use sample::{Framing, Sample, SampleOptions, make_sample, render_sample};
pub use scene::{
    Background, Cylinder, DrogueAppearance, GeometryDims, Lighting, Room, Scene, Sensor, Tanker,
};
pub use sensor::{develop, sensor_margin};
pub use sequence::{
    BowWave, DrawnBowWave, DrawnProbe, FramePose, ProbeSpec, SequenceRun, SequenceSpec, Sinusoid,
    Trajectory, sequence_frame, write_sequence,
};
pub use truth::{GroundTruth, HIDDEN, VISIBLE, ground_truth};

/// Render and develop a view of a scene into an 8-bit RGB image.
///
/// ```
/// use drogue_synth::{render, RenderOptions, Scene, View};
/// let view = View::region(drogue_geometry::Camera::platform_default(), 560, 400, 160, 160).unwrap();
/// let img = render(&Scene::example(), &view, RenderOptions::default()).unwrap();
/// // The dark hub opening is the darkest thing in view.
/// let darkest = img.pixels().map(|p| p.0[0]).min().unwrap();
/// assert!(darkest < 60, "{darkest}");
/// ```
pub fn render(scene: &Scene, view: &View, options: RenderOptions) -> Result<image::RgbImage> {
    let radiance = render_radiance(scene, view, sensor_margin(scene), options)?;
    develop(scene, view, &radiance)
}
