//! Shared by the accuracy tests, the noise study example and the benchmarks: random drogue
//! poses in view, and landmark noise. Seeded, so every run sees the same poses.
#![allow(dead_code)]

use drogue_geometry::{
    Camera, DrogueGeometry, DrogueLandmarks, DroguePose, LandmarkScheme, ProjectedDrogue,
    closed_form, fit_ellipse, viewing_cone,
};
use nalgebra::{Point2, Vector2, Vector3};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, Normal};

/// A pose with the hub 2.5–25 m ahead (uniform in depth), tilted up to `max_tilt_deg` from
/// facing the camera along −Z, at any azimuth, with the whole rim inside the image.
pub fn random_pose<R: Rng>(
    rng: &mut R,
    camera: &Camera,
    geometry: &DrogueGeometry,
    max_tilt_deg: f64,
) -> (DroguePose, ProjectedDrogue) {
    let [width, height] = camera.image_size().unwrap_or([1280, 960]);
    loop {
        let z = rng.random_range(2.5..25.0);
        let pixel = Point2::new(
            rng.random_range(0.0..width as f64),
            rng.random_range(0.0..height as f64),
        );
        let n = camera.normalize_ideal(pixel);
        let position = Vector3::new(n.x * z, n.y * z, z);
        let tilt = rng.random_range(0.0..max_tilt_deg).to_radians();
        let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
        let axis = Vector3::new(
            tilt.sin() * azimuth.cos(),
            tilt.sin() * azimuth.sin(),
            -tilt.cos(),
        );
        let Ok(pose) = DroguePose::new(position, axis) else {
            continue;
        };
        let Ok(image) = pose.project(camera, geometry, LandmarkScheme::MajorAxis) else {
            continue;
        };
        let b = image.bbox;
        if b.x >= 0.0
            && b.y >= 0.0
            && b.x + b.width <= width as f64
            && b.y + b.height <= height as f64
        {
            return (pose, image);
        }
    }
}

/// The landmarks with independent Gaussian noise of `sigma` pixels on each coordinate.
pub fn noisy<R: Rng>(rng: &mut R, landmarks: &DrogueLandmarks, sigma: f64) -> DrogueLandmarks {
    let normal = Normal::new(0.0, sigma).unwrap_or_else(|_| Normal::new(0.0, 0.0).unwrap());
    let mut jitter = |points: &[Point2<f64>]| -> Vec<Point2<f64>> {
        points
            .iter()
            .map(|p| p + Vector2::new(normal.sample(rng), normal.sample(rng)))
            .collect()
    };
    let inner = jitter(landmarks.inner());
    let outer = jitter(landmarks.outer());
    DrogueLandmarks::new(inner, outer).expect("same counts")
}

/// The comparison method of the noise criterion: closed-form poses (DESIGN §5), the same
/// coaxial choice as `measure`, and always the mean of the hub's own position and the hub
/// through the rim (equation 9).
pub fn closed_form_mean(
    camera: &Camera,
    geometry: &DrogueGeometry,
    landmarks: &DrogueLandmarks,
) -> Option<Vector3<f64>> {
    let inner = fit_ellipse(landmarks.inner()).ok()?;
    let outer = fit_ellipse(landmarks.outer()).ok()?;
    let pi = closed_form(&viewing_cone(camera, &inner.conic), geometry.inner_radius()).ok()?;
    let po = closed_form(&viewing_cone(camera, &outer.conic), geometry.outer_radius()).ok()?;
    let mut best = (f64::INFINITY, Vector3::zeros());
    for a in &pi {
        for b in &po {
            let n = (a.normal + b.normal).normalize();
            let cost = a
                .normal
                .cross(&b.normal)
                .norm()
                .atan2(a.normal.dot(&b.normal))
                + (b.centre - a.centre - n * geometry.depth()).norm() / a.centre.norm();
            if cost < best.0 {
                best = (
                    cost,
                    0.5 * (a.centre + b.centre - b.normal * geometry.depth()),
                );
            }
        }
    }
    Some(best.1)
}
