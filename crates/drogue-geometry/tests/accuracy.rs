//! The geometry's acceptance criteria: exact landmarks give the exact position, and with
//! half-pixel noise the paper's method is no worse than the plain closed form averaged.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use drogue_geometry::{
    Camera, Distortion, DrogueGeometry, Intrinsics, MeasureConfig, PositionError, measure,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn exact_landmarks_give_the_true_position_to_1e_9_relative() {
    let geometry = DrogueGeometry::default();
    let distorted = Camera::new(
        Intrinsics {
            fx: 1300.0,
            fy: 1310.0,
            cx: 645.0,
            cy: 470.0,
        },
        Some(Distortion {
            k1: -0.21,
            k2: 0.06,
            p1: 4e-4,
            p2: -2e-4,
            k3: -0.004,
        }),
    )
    .unwrap()
    .with_image_size(1280, 960)
    .unwrap();
    for (camera, name) in [
        (Camera::platform_default(), "pinhole"),
        (distorted, "distorted"),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut worst = 0.0f64;
        for _ in 0..400 {
            let (pose, image) = support::random_pose(&mut rng, &camera, &geometry, 40.0);
            let m = measure(
                &camera,
                &geometry,
                &MeasureConfig::default(),
                &image.landmarks,
                &image.bbox,
            )
            .unwrap();
            let relative = (m.position - pose.position).norm() / pose.position.norm();
            worst = worst.max(relative);
            assert!(
                relative <= 1e-9,
                "{name}: {relative:e} at {pose:?} ({:?})",
                m.case
            );
            assert!(
                (m.axis - pose.axis).norm() <= 1e-7,
                "{name}: axis {:?} vs {:?}",
                m.axis,
                pose.axis
            );
        }
        eprintln!("{name}: worst relative position error {worst:.2e}");
    }
}

#[test]
fn with_half_pixel_noise_the_paper_method_is_no_worse_than_the_averaged_closed_form() {
    let camera = Camera::platform_default();
    let geometry = DrogueGeometry::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut ours, mut plain, mut n) = (0.0, 0.0, 0);
    for _ in 0..400 {
        let (pose, image) = support::random_pose(&mut rng, &camera, &geometry, 40.0);
        let noisy = support::noisy(&mut rng, &image.landmarks, 0.5);
        let (Ok(m), Some(p)) = (
            measure(
                &camera,
                &geometry,
                &MeasureConfig::default(),
                &noisy,
                &image.bbox,
            ),
            support::closed_form_mean(&camera, &geometry, &noisy),
        ) else {
            continue;
        };
        ours += PositionError::new(&m.position, &pose.position)
            .unwrap()
            .average_relative;
        plain += PositionError::new(&p, &pose.position)
            .unwrap()
            .average_relative;
        n += 1;
    }
    assert!(n >= 390, "only {n} of 400 frames measured");
    let (ours, plain) = (ours / n as f64, plain / n as f64);
    eprintln!(
        "mean relative error: paper's method {:.4} %, closed form averaged {:.4} %",
        ours * 100.0,
        plain * 100.0
    );
    assert!(ours <= plain, "{ours} > {plain}");
}
