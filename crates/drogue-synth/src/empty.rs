//! Drogue-free frames (the detector's negatives): a scenario's scene with the drogue and
//! its hose moved out of the camera's view, the rest (sky, clouds, ground, tanker, probe,
//! room, sensor) as drawn.

use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{Camera, LandmarkScheme};
use rand::{RngExt, SeedableRng};

use crate::error::{Result, SynthError};
use crate::presets::{Conditions, Scenario};
use crate::scene::Scene;

/// Scene `index` of a run with `seed`, with the drogue (and the hose it trails) placed
/// beside the view so that none of it projects into the image; the probe, if drawn, stays
/// where it was (a "probe only" frame), as does the tanker ("tanker only"). Which side the
/// drogue goes to depends only on `(seed, index)`.
///
/// ```
/// let s = drogue_synth::Scenario::preset("flight").unwrap();
/// let (scene, _) = drogue_synth::drogue_free_scene(&s, 1, 0).unwrap();
/// let camera = s.camera().unwrap();
/// assert!(!drogue_synth::drogue_in_view(&scene, &camera).unwrap());
/// ```
pub fn drogue_free_scene(
    scenario: &Scenario,
    seed: u64,
    index: u64,
) -> Result<(Scene, Conditions)> {
    let (mut scene, conditions) = scenario.sample(seed, index)?;
    let camera = scenario.camera()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
        seed ^ 0x5EED_D06E ^ index.wrapping_mul(0x9E37_79B9),
    );
    let (p, axis0) = (scene.position, scene.axis);
    // Rotate the drogue's position about the camera centre until it is well outside the
    // field of view (1.5–2.5 × the half angle of the image's wider side).
    let [w, h] = camera.image_size().unwrap_or([1280, 960]);
    let k = camera.intrinsics();
    let half = (0.5 * f64::from(w.max(h)) / k.fx.min(k.fy)).atan();
    for attempt in 0..8 {
        let direction = rng.random_range(0.0..std::f64::consts::TAU);
        let angle = half * rng.random_range(1.5..2.5) + 0.1 * f64::from(attempt);
        let axis = Vector3::new(-direction.sin(), direction.cos(), 0.0);
        let rotation = drogue_geometry::nalgebra::Rotation3::from_axis_angle(
            &drogue_geometry::nalgebra::Unit::new_normalize(axis),
            angle,
        );
        scene.position = rotation * p;
        scene.axis = rotation * axis0;
        if scene.position.z > 0.5 && !drogue_in_view(&scene, &camera)? {
            // The hose would follow the drogue; leave it out so none of it crosses the view.
            scene.hose = None;
            return Ok((scene, conditions));
        }
    }
    Err(SynthError::Invalid(format!(
        "scenario `{}`: could not move the drogue of sample {index} out of view",
        scenario.name
    )))
}

/// Whether any part of the drogue's rim box lies inside the image of `camera`.
///
/// ```
/// let s = drogue_synth::Scenario::preset("platform").unwrap();
/// let (scene, _) = s.sample(1, 0).unwrap();
/// assert!(drogue_synth::drogue_in_view(&scene, &s.camera().unwrap()).unwrap());
/// ```
pub fn drogue_in_view(scene: &Scene, camera: &Camera) -> Result<bool> {
    if scene.position.z <= 0.0 {
        return Ok(false);
    }
    let geometry = scene.geometry.to_geometry()?;
    let pose = scene.pose()?;
    let [w, h] = camera.image_size().unwrap_or([1280, 960]);
    Ok(
        match pose.project(camera, &geometry, LandmarkScheme::MajorAxis) {
            Ok(p) => {
                let b = p.bbox;
                b.x < f64::from(w)
                    && b.y < f64::from(h)
                    && b.x + b.width > 0.0
                    && b.y + b.height > 0.0
            }
            // A rim that does not project to an ellipse is beside or behind the camera.
            Err(_) => false,
        },
    )
}
