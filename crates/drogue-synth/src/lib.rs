//! Synthetic drogue imagery with exact ground truth.
//!
//! A 3-D drogue model sized by the geometry (hub with its dark inner circle, canopy with
//! panels, ribs, stripes and wear, the rim, the hose), rendered by per-pixel ray casting
//! for the pinhole camera of DESIGN §2 with adaptive supersampling, in scenes of sky,
//! clouds, ground and the tanker or an indoor laboratory, with the receiver's probe as an
//! occluder and a simulated sensor. Labels come from the exactly projected circles, never
//! from pixels.

mod color;
mod error;
mod hash;
mod model;
mod render;
mod scene;
mod sensor;
mod truth;

pub use color::Rgb;
pub use error::{Result, SynthError};
pub use render::{Radiance, RenderOptions, View, render_radiance};
pub use scene::{
    Background, Cylinder, DrogueAppearance, GeometryDims, Lighting, Room, Scene, Sensor, Tanker,
};
pub use sensor::{develop, sensor_margin};
pub use truth::{GroundTruth, HIDDEN, VISIBLE, ground_truth};

/// Render and develop a view of a scene into an 8-bit RGB image.
///
/// ```
/// use drogue_synth::{render, RenderOptions, Scene, View};
/// let view = View::region(drogue_geometry::Camera::platform_default(), 560, 400, 160, 160).unwrap();
/// let img = render(&Scene::example(), &view, RenderOptions::default()).unwrap();
/// // The dark hub is in the middle of the drogue's image.
/// assert!(img.pixels().any(|p| p.0[0] < 30));
/// ```
pub fn render(scene: &Scene, view: &View, options: RenderOptions) -> Result<image::RgbImage> {
    let radiance = render_radiance(scene, view, sensor_margin(scene), options)?;
    develop(scene, view, &radiance)
}
