//! Geometry for one frame and its parts.
//!
//! ```text
//! cargo bench -p drogue-geometry --bench geometry
//! ```
//!
//! The frame: the full-size drogue 10 m ahead, tilted 25°, half-pixel landmark noise, the
//! paper's platform camera. `measure_frame` is the whole per-frame geometry: two direct
//! fits, two Chen–Huang poses, the coaxial choice and the fusion. `joint_fit` is the joint
//! pose fit from both branches' starts on the 48 landmarks (16 + 32) and on 500 points
//! (160 + 340, the density of full-resolution edge points), half-pixel noise.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/support/mod.rs"]
mod support;

use divan::{Bencher, black_box};
use drogue_geometry::{
    Camera, DrogueGeometry, DroguePose, FitMethod, JointFitConfig, LandmarkScheme, MeasureConfig,
    RansacConfig, chen_huang, closed_form, fit_ellipse, fit_joint, joint_starts, measure,
    viewing_cone,
};
use nalgebra::{Point2, Vector2, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn main() {
    divan::main();
}

fn frame() -> (
    Camera,
    DrogueGeometry,
    drogue_geometry::DrogueLandmarks,
    drogue_geometry::BoundingBox,
) {
    let camera = Camera::platform_default();
    let geometry = DrogueGeometry::default();
    let tilt = 25f64.to_radians();
    let pose = DroguePose::new(
        Vector3::new(0.4, -0.3, 10.0),
        Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
    )
    .expect("valid pose");
    let image = pose
        .project(&camera, &geometry, LandmarkScheme::MajorAxis)
        .expect("in view");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let landmarks = support::noisy(&mut rng, &image.landmarks, 0.5);
    (camera, geometry, landmarks, image.bbox)
}

#[divan::bench]
fn measure_frame(bencher: Bencher) {
    let (camera, geometry, landmarks, bbox) = frame();
    let config = MeasureConfig::default();
    bencher.bench(|| {
        measure(
            black_box(&camera),
            &geometry,
            &config,
            black_box(&landmarks),
            &bbox,
        )
    });
}

#[divan::bench]
fn measure_frame_ransac(bencher: Bencher) {
    let (camera, geometry, landmarks, bbox) = frame();
    let config = MeasureConfig {
        fit: FitMethod::Ransac {
            config: RansacConfig::default(),
            seed: 0,
        },
        ..Default::default()
    };
    bencher.bench(|| {
        measure(
            black_box(&camera),
            &geometry,
            &config,
            black_box(&landmarks),
            &bbox,
        )
    });
}

#[divan::bench(args = [16, 32])]
fn fit_ellipse_direct(bencher: Bencher, n: usize) {
    let (_, _, landmarks, _) = frame();
    let points = if n == 16 {
        landmarks.inner().to_vec()
    } else {
        landmarks.outer().to_vec()
    };
    bencher.bench(|| fit_ellipse(black_box(&points)));
}

#[divan::bench]
fn circle_pose_chen_huang(bencher: Bencher) {
    let (camera, geometry, landmarks, _) = frame();
    let cone = viewing_cone(&camera, &fit_ellipse(landmarks.outer()).expect("fit").conic);
    bencher.bench(|| chen_huang(black_box(&cone), geometry.outer_radius()));
}

#[divan::bench]
fn circle_pose_closed_form(bencher: Bencher) {
    let (camera, geometry, landmarks, _) = frame();
    let cone = viewing_cone(&camera, &fit_ellipse(landmarks.outer()).expect("fit").conic);
    bencher.bench(|| closed_form(black_box(&cone), geometry.outer_radius()));
}

/// Hub and rim points of the benchmark frame's pose: the 48 landmarks, or `n` points spread
/// over the two circles in proportion to their radii; half-pixel noise either way.
fn joint_points(n: usize) -> (Vec<Point2<f64>>, Vec<Point2<f64>>) {
    let (camera, geometry, landmarks, _) = frame();
    if n == 48 {
        return (landmarks.inner().to_vec(), landmarks.outer().to_vec());
    }
    let tilt = 25f64.to_radians();
    let pose = DroguePose::new(
        Vector3::new(0.4, -0.3, 10.0),
        Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
    )
    .expect("valid pose");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let noise = Normal::new(0.0, 0.5).expect("valid sigma");
    let mut sample = |circle: drogue_geometry::Circle3, count: usize| -> Vec<Point2<f64>> {
        circle
            .project_points(&camera, count, 0.05)
            .expect("in view")
            .into_iter()
            .map(|p| p + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect()
    };
    let hub_count = n * 8 / 25;
    (
        sample(pose.inner_circle(&geometry), hub_count),
        sample(pose.outer_circle(&geometry), n - hub_count),
    )
}

#[divan::bench(args = [48, 500])]
fn joint_fit(bencher: Bencher, n: usize) {
    let (camera, geometry, landmarks, bbox) = frame();
    let m = measure(
        &camera,
        &geometry,
        &MeasureConfig::default(),
        &landmarks,
        &bbox,
    )
    .expect("measured");
    let starts = joint_starts(&m, &geometry);
    let (hub, rim) = joint_points(n);
    let config = JointFitConfig::default();
    bencher.bench(|| {
        fit_joint(
            black_box(&camera),
            &geometry,
            black_box(&hub),
            black_box(&rim),
            &starts,
            &config,
        )
        .expect("fitted")
    });
}
