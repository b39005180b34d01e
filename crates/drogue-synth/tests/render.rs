//! The renderer's contracts: regions are crops of the frame, edges are where the geometry
//! says, and the ground truth is exact.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_geometry::nalgebra::{Point2, Vector3};
use drogue_geometry::{Camera, Ellipse, Intrinsics, LandmarkScheme, fit_ellipse};
use drogue_synth::{Cylinder, RenderOptions, Rgb, Scene, Sensor, View, ground_truth, render};

/// A small camera (fast in tests) with the platform camera's field of view.
fn small_camera() -> Camera {
    Camera::new(
        Intrinsics {
            fx: 333.33,
            fy: 333.33,
            cx: 159.5,
            cy: 119.5,
        },
        None,
    )
    .unwrap()
    .with_image_size(320, 240)
    .unwrap()
}

#[test]
fn a_region_is_exactly_the_full_frame_cropped() {
    let mut scene = Scene::example();
    scene.position = Vector3::new(0.1, 0.0, 4.0);
    scene.sensor = Sensor {
        read_noise: 0.02,
        shot_noise: 0.05,
        defocus_px: 0.8,
        motion_px: 2.0,
        motion_angle: 0.4,
        ..Sensor::ideal()
    };
    scene.lighting.glare = 0.5;
    let camera = small_camera();
    let full = render(
        &scene,
        &View::full(camera).unwrap(),
        RenderOptions::default(),
    )
    .unwrap();
    for (x, y, w, h) in [
        (150, 100, 40, 30),
        (0, 0, 17, 9),
        (300, 230, 20, 10),
        (101, 57, 64, 64),
    ] {
        let region = render(
            &scene,
            &View::region(camera, x, y, w, h).unwrap(),
            RenderOptions::default(),
        )
        .unwrap();
        for j in 0..h {
            for i in 0..w {
                assert_eq!(
                    region.get_pixel(i, j),
                    full.get_pixel(x as u32 + i, y as u32 + j),
                    "pixel ({i}, {j}) of the region at ({x}, {y})"
                );
            }
        }
    }
}

/// A flat, unlit scene where pixel values are the coverage of the dark hub disk.
fn disk_scene(tilt_deg: f64) -> Scene {
    let mut scene = Scene::example();
    let t = tilt_deg.to_radians();
    scene.position = Vector3::new(0.05, -0.03, 2.8);
    scene.axis = Vector3::new(t.sin() * 0.6, t.sin() * 0.8, -t.cos());
    scene.appearance.hole = Rgb::grey(0.0);
    scene.appearance.hub = Rgb::grey(1.0);
    scene.appearance.hub_face_ratio = 2.0;
    scene.appearance.metal_specular = 0.0;
    scene.lighting.sun = 0.0;
    scene.lighting.ambient = 1.0;
    scene.lighting.exposure = 1.0;
    scene.sensor.gamma = 1.0;
    scene.hose = None;
    // A nearly flat canopy: nothing of the drogue can hide the disk.
    scene.geometry.depth = 0.01;
    scene
}

/// Sub-pixel edge points: where rows and columns cross half intensity, using only scan
/// directions within 45° of the edge normal.
fn edge_points(image: &image::RgbImage, origin: [i64; 2], near: &Ellipse) -> Vec<Point2<f64>> {
    let value = |x: u32, y: u32| image.get_pixel(x, y).0[0] as f64 / 255.0;
    let mut points = Vec::new();
    let (w, h) = image.dimensions();
    for y in 0..h {
        for x in 0..w - 1 {
            let (a, b) = (value(x, y), value(x + 1, y));
            if (a - 0.5) * (b - 0.5) < 0.0 {
                let u = x as f64 + (0.5 - a) / (b - a);
                points.push((
                    Point2::new(u + origin[0] as f64, y as f64 + origin[1] as f64),
                    true,
                ));
            }
        }
    }
    for x in 0..w {
        for y in 0..h - 1 {
            let (a, b) = (value(x, y), value(x, y + 1));
            if (a - 0.5) * (b - 0.5) < 0.0 {
                let v = y as f64 + (0.5 - a) / (b - a);
                points.push((
                    Point2::new(x as f64 + origin[0] as f64, v + origin[1] as f64),
                    false,
                ));
            }
        }
    }
    points
        .into_iter()
        .filter(|(p, horizontal)| {
            // Keep a crossing only where the scan is within 45° of the edge normal.
            let d = p - near.centre();
            let (s, c) = near.angle().sin_cos();
            let (lx, ly) = (c * d.x + s * d.y, -s * d.x + c * d.y);
            let (a2, b2) = (near.semi_major().powi(2), near.semi_minor().powi(2));
            let (gx, gy) = (lx / a2, ly / b2);
            let normal = (c * gx - s * gy, s * gx + c * gy);
            if *horizontal {
                normal.0.abs() >= normal.1.abs()
            } else {
                normal.1.abs() >= normal.0.abs()
            }
        })
        .map(|(p, _)| p)
        .collect()
}

#[test]
fn a_rendered_disk_fits_the_exact_ellipse_within_a_tenth_of_a_pixel() {
    let camera = Camera::platform_default();
    for tilt in [0.0, 25.0, 40.0] {
        let scene = disk_scene(tilt);
        let truth = ground_truth(&scene, &camera, [1280, 960], LandmarkScheme::MajorAxis).unwrap();
        let exact = truth.projected.inner_ellipse;
        let [hw, hh] = exact.half_extents();
        let c = exact.centre();
        let (x0, y0) = (
            (c.x - hw - 4.0).floor() as i64,
            (c.y - hh - 4.0).floor() as i64,
        );
        let view = View::region(
            camera,
            x0,
            y0,
            (2.0 * hw + 9.0) as u32,
            (2.0 * hh + 9.0) as u32,
        )
        .unwrap();
        let image = render(&scene, &view, RenderOptions::default()).unwrap();
        let points = edge_points(&image, view.origin, &exact);
        assert!(
            points.len() > 100,
            "tilt {tilt}: {} edge points",
            points.len()
        );
        let fitted = fit_ellipse(&points).unwrap().ellipse;
        let worst = (0..720)
            .map(|i| {
                exact.distance_to(
                    fitted.point_at_parameter(i as f64 * std::f64::consts::TAU / 720.0),
                )
            })
            .fold(0.0f64, f64::max);
        eprintln!(
            "tilt {tilt}°: hub ellipse a = {:.1} px, worst fitted-to-exact distance {worst:.4} px",
            exact.semi_major()
        );
        assert!(worst < 0.1, "tilt {tilt}: {worst} px");
    }
}

#[test]
fn ground_truth_is_exact_and_self_occlusion_appears_at_large_tilt() {
    let camera = Camera::platform_default();
    for tilt in [0.0, 20.0, 45.0] {
        let mut scene = Scene::example();
        let t = f64::to_radians(tilt);
        scene.position = Vector3::new(0.4, 0.2, 6.0);
        scene.axis = Vector3::new(t.sin(), 0.0, -t.cos());
        let truth = ground_truth(&scene, &camera, [1280, 960], LandmarkScheme::ImageAxis).unwrap();
        let p = &truth.projected;
        for l in p.landmarks.inner() {
            assert!(p.inner_ellipse.distance_to(*l) < 1e-6);
        }
        for l in p.landmarks.outer() {
            assert!(p.outer_ellipse.distance_to(*l) < 1e-6);
        }
        // The box is the tight box of the rim: sampled rim points touch all four sides.
        let b = p.bbox;
        let rim: Vec<_> = (0..20000)
            .map(|i| p.outer_ellipse.point_at_parameter(i as f64 * 3.1416e-4))
            .collect();
        let min_u = rim.iter().map(|q| q.x).fold(f64::MAX, f64::min);
        let max_v = rim.iter().map(|q| q.y).fold(f64::MIN, f64::max);
        assert!((min_u - b.x).abs() < 1e-6 && (max_v - (b.y + b.height)).abs() < 1e-6);
        // The pose reprojects to the landmarks' ellipses.
        let hub_point =
            scene.position + scene.drogue_rotation().column(0) * scene.geometry.inner_radius;
        let pixel = camera.project(&hub_point).unwrap();
        assert!(p.inner_ellipse.distance_to(pixel) < 1e-6);
        if tilt == 0.0 {
            assert_eq!(truth.self_occluded, 0);
        }
        if tilt == 45.0 {
            assert!(
                truth.self_occluded >= 2,
                "{} hub landmarks hidden at 45°",
                truth.self_occluded
            );
            assert!(truth.visibility[..16].contains(&drogue_synth::HIDDEN));
        }
        assert!(
            truth.visibility[16..]
                .iter()
                .all(|v| *v == drogue_synth::VISIBLE),
            "rim visible at {tilt}°"
        );
    }
}

#[test]
fn the_probe_hides_the_landmarks_it_covers() {
    let camera = Camera::platform_default();
    let mut scene = Scene::example();
    scene.position = Vector3::new(0.0, 0.0, 6.0);
    scene.axis = -Vector3::z();
    // A probe from the lower right whose tip reaches in front of the hub.
    scene.probe = Some(Cylinder {
        start: Vector3::new(0.9, 0.7, 1.0),
        end: Vector3::new(0.0, 0.0, 5.5),
        radius: 0.06,
        albedo: Rgb::grey(0.4),
        specular: 0.3,
    });
    let truth = ground_truth(&scene, &camera, [1280, 960], LandmarkScheme::ImageAxis).unwrap();
    assert!(truth.occluded >= 2, "{} hidden", truth.occluded);
    // The probe comes in 38° below +u (clockwise on screen): under it lies landmark 3 of
    // the image-axis scheme (45°); the opposite side (landmark 11, 225°) is free.
    assert_eq!(truth.visibility[2], drogue_synth::HIDDEN);
    assert_eq!(truth.visibility[10], drogue_synth::VISIBLE);
}
