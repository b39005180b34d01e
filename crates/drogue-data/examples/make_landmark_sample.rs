//! Regenerate `samples/landmarks.jsonl`, the landmark file the README's first command
//! measures.
//!
//! ```text
//! cargo run -p drogue-data --example make_landmark_sample > samples/landmarks.jsonl
//! ```
//!
//! Twelve frames of the full-size drogue (DESIGN §2) seen by the default platform camera,
//! 3–25 m ahead, tilted 0–40°, with exact `major-axis` landmarks plus N(0, 0.5²) px noise
//! (seed 20261212), the exact rim box, and the ground truth.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_geometry::nalgebra::{Point2, Vector2, Vector3};
use drogue_geometry::{Camera, DrogueGeometry, DroguePose, LandmarkScheme};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde_json::json;

const SEED: u64 = 20261212;

fn main() {
    let camera = Camera::platform_default();
    let geometry = DrogueGeometry::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let noise = Normal::new(0.0, 0.5).unwrap();
    // (id, hub position, tilt degrees, azimuth degrees)
    let frames = [
        ("far-head-on", [0.0, 0.0, 25.0], 0.0, 0.0),
        ("far-left", [-3.0, 0.5, 22.0], 12.0, 30.0),
        ("mid-tilt-10", [1.0, -0.6, 15.0], 10.0, 200.0),
        ("mid-tilt-25", [-0.8, 0.9, 12.0], 25.0, 100.0),
        ("mid-tilt-40", [0.5, 0.2, 10.0], 40.0, 315.0),
        ("near-head-on", [0.1, 0.05, 6.0], 0.5, 45.0),
        ("near-tilt-20", [-0.6, -0.3, 5.0], 20.0, 160.0),
        ("near-tilt-35", [0.7, 0.4, 4.5], 35.0, 250.0),
        ("close-tilt-15", [0.2, -0.2, 3.5], 15.0, 80.0),
        ("close-tilt-30", [-0.3, 0.3, 3.0], 30.0, 10.0),
        ("corner", [1.6, 1.1, 5.5], 18.0, 225.0),
        ("contact", [0.0, 0.1, 3.0], 8.0, 270.0),
    ];
    for (id, position, tilt, azimuth) in frames {
        let (t, a) = (f64::to_radians(tilt), f64::to_radians(azimuth));
        let axis = Vector3::new(t.sin() * a.cos(), t.sin() * a.sin(), -t.cos());
        let pose = DroguePose::new(Vector3::from(position), axis).unwrap();
        let image = pose
            .project(&camera, &geometry, LandmarkScheme::MajorAxis)
            .unwrap();
        let mut jitter = |points: &[Point2<f64>]| -> Vec<[f64; 2]> {
            points
                .iter()
                .map(|p| p + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
                .map(|p| [round(p.x, 3), round(p.y, 3)])
                .collect()
        };
        let b = image.bbox;
        let line = json!({
            "id": id,
            "bbox": [round(b.x, 3), round(b.y, 3), round(b.width, 3), round(b.height, 3)],
            "inner": jitter(image.landmarks.inner()),
            "outer": jitter(image.landmarks.outer()),
            "drogue": {
                "position": position,
                "axis": [round(pose.axis.x, 9), round(pose.axis.y, 9), round(pose.axis.z, 9)],
                "inner_radius": geometry.inner_radius(),
                "outer_radius": geometry.outer_radius(),
                "depth": geometry.depth(),
                "scheme": "major-axis",
            },
        });
        println!("{line}");
    }
}

fn round(v: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (v * s).round() / s
}
