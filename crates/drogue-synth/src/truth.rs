//! Ground truth of a rendered view, from the exactly projected circles (DESIGN §3): the
//! rim box, the 48 landmarks in a scheme, both ellipses, and each landmark's visibility,
//! decided by casting its ray through the scene's 3-D model.

use drogue_geometry::nalgebra::{Point2, Vector3};
use drogue_geometry::{Camera, DrogueGeometry, LandmarkScheme, ProjectedDrogue};

use crate::error::Result;
use crate::model::{Occluder, Prepared};
use crate::scene::Scene;

/// Visibility of a landmark that can be seen.
pub const VISIBLE: u8 = 2;
/// Visibility of a landmark that is labelled but hidden (or outside the image).
pub const HIDDEN: u8 = 1;

/// Everything known exactly about the drogue in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Ellipses (ideal pixels), landmarks and the rim box (observed pixels).
    pub projected: ProjectedDrogue,
    /// Per landmark, inner first: [`VISIBLE`] or [`HIDDEN`].
    pub visibility: Vec<u8>,
    /// Landmarks hidden by the drogue's own canopy.
    pub self_occluded: usize,
    /// Landmarks hidden by the probe, the hose, the tanker or clutter.
    pub occluded: usize,
    /// Landmarks outside the image.
    pub outside: usize,
}

/// The ground truth of a `width × height` image of `scene` seen by `camera`.
///
/// ```
/// use drogue_geometry::{Camera, LandmarkScheme};
/// let scene = drogue_synth::Scene::example();
/// let t = drogue_synth::ground_truth(&scene, &Camera::platform_default(), [1280, 960], LandmarkScheme::MajorAxis).unwrap();
/// assert_eq!(t.visibility.len(), 48);
/// assert_eq!(t.occluded + t.outside, 0);
/// ```
pub fn ground_truth(
    scene: &Scene,
    camera: &Camera,
    size: [u32; 2],
    scheme: LandmarkScheme,
) -> Result<GroundTruth> {
    let geometry: DrogueGeometry = scene.geometry.to_geometry()?;
    let pose = scene.pose()?;
    let projected = pose.project(camera, &geometry, scheme)?;
    let prepared = Prepared::new(scene);
    let hub_plane = (pose.position, pose.axis);
    let rim_plane = (pose.position + pose.axis * geometry.depth(), pose.axis);
    let mut visibility = Vec::with_capacity(48);
    let (mut self_occluded, mut occluded, mut outside) = (0, 0, 0);
    let landmarks = projected
        .landmarks
        .inner()
        .iter()
        .map(|p| (p, hub_plane, true))
        .chain(
            projected
                .landmarks
                .outer()
                .iter()
                .map(|p| (p, rim_plane, false)),
        );
    for (pixel, (point, normal), inner) in landmarks {
        let inside_image = pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= size[0] as f64 - 0.5
            && pixel.y <= size[1] as f64 - 0.5;
        let n = camera.normalize(Point2::new(pixel.x, pixel.y))?;
        let dir = Vector3::new(n.x, n.y, 1.0).normalize();
        let t_point = point.dot(&normal) / dir.dot(&normal);
        // The rim point lies on the canopy's edge itself: only clearly nearer hits count.
        let margin = if inner { 1e-9 } else { 1e-6 };
        let by_canopy = prepared
            .occluder_distance(&dir, Occluder::Canopy)
            .is_some_and(|t| t < t_point * (1.0 - margin));
        let by_other = prepared
            .occluder_distance(&dir, Occluder::Other)
            .is_some_and(|t| t < t_point * (1.0 - 1e-9));
        if by_canopy {
            self_occluded += 1;
        }
        if by_other {
            occluded += 1;
        }
        if !inside_image {
            outside += 1;
        }
        visibility.push(if by_canopy || by_other || !inside_image {
            HIDDEN
        } else {
            VISIBLE
        });
    }
    Ok(GroundTruth {
        projected,
        visibility,
        self_occluded,
        occluded,
        outside,
    })
}
