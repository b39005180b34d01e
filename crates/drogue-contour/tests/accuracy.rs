//! The contour stage on images of known sub-pixel geometry (tests/common).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::Discs;
use drogue_contour::{ContourConfig, Polarity, refine_contour};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{Camera, Ellipse};

fn camera() -> Camera {
    Camera::platform_default()
}

/// The contour near `start` in `image`, default settings.
fn refine(
    image: &image::GrayImage,
    start: &Ellipse,
    polarity: Polarity,
) -> Result<drogue_contour::RefinedContour, drogue_contour::ContourError> {
    refine_contour(image, &camera(), start, polarity, &ContourConfig::default())
}

/// A dark hub (radius `hub`) in a bright canopy (radius `rim`) on a mid-grey sky.
fn drogue(size: u32, centre: (f64, f64), hub: f64, rim: f64, blur: f64) -> Discs {
    Discs {
        width: size,
        height: size,
        centre,
        background: 120.0,
        discs: vec![(rim, 200.0), (hub, 8.0)],
        blur,
        gamma: 2.2,
        bars: Vec::new(),
    }
}

fn circle(c: (f64, f64), r: f64) -> Ellipse {
    Ellipse::new(Point2::new(c.0, c.1), r, r, 0.0).unwrap()
}

/// The refined contour's centre and mean-radius errors, pixels.
fn errors(scene: &Discs, start: &Ellipse, radius: f64, polarity: Polarity) -> (f64, f64) {
    let image = scene.render();
    let c = refine(&image, start, polarity).unwrap_or_else(|e| panic!("{e}"));
    let centre = (c.ellipse.centre() - Point2::new(scene.centre.0, scene.centre.1)).norm();
    let r = 0.5 * (c.ellipse.semi_major() + c.ellipse.semi_minor());
    (centre, r - radius)
}

#[test]
fn a_disc_and_a_ring_are_recovered_to_two_hundredths_of_a_pixel() {
    for (k, blur) in [0.0, 0.7, 1.4].into_iter().enumerate() {
        let centre = (80.37 + k as f64 * 0.11, 79.71 - k as f64 * 0.07);
        let scene = drogue(160, centre, 24.63, 61.28, blur);
        // Starting 1.5–2 px off in centre and under a pixel in size, as the network's ellipses are.
        let hub_start =
            Ellipse::new(Point2::new(centre.0 + 1.5, centre.1 - 1.0), 25.3, 24.9, 0.4).unwrap();
        let rim_start =
            Ellipse::new(Point2::new(centre.0 - 2.0, centre.1 + 1.0), 60.6, 60.9, 1.1).unwrap();
        let (hub_c, hub_r) = errors(&scene, &hub_start, 24.63, Polarity::DarkInside);
        let (rim_c, rim_r) = errors(&scene, &rim_start, 61.28, Polarity::Either);
        assert!(
            hub_c < 0.02 && hub_r.abs() < 0.02,
            "blur {blur}: hub centre {hub_c}, radius {hub_r}"
        );
        assert!(
            rim_c < 0.02 && rim_r.abs() < 0.02,
            "blur {blur}: rim centre {rim_c}, radius {rim_r}"
        );
    }
}

#[test]
fn a_probe_across_the_rim_moves_the_fit_by_less_than_a_tenth_of_a_pixel() {
    let centre = (100.4, 99.6);
    let clear = drogue(200, centre, 30.0, 75.3, 0.8);
    let mut probed = drogue(200, centre, 30.0, 75.3, 0.8);
    // A dark probe from the frame's right edge across the rim to the hub.
    probed.bars.push((105.0, 93.0, 200.0, 106.0, 30.0));
    let start = circle((101.5, 98.0), 76.0);
    let (c0, r0) = errors(&clear, &start, 75.3, Polarity::Either);
    let (c1, r1) = errors(&probed, &start, 75.3, Polarity::Either);
    assert!(
        c1 < 0.1 && (r1 - r0).abs() < 0.1,
        "clear {c0} {r0}, probed {c1} {r1}"
    );
}

#[test]
fn a_rim_clipped_by_the_frame_is_fitted_from_its_arc() {
    // The rim's centre 30 px inside the left edge: about a third of it is outside.
    let centre = (30.3, 90.8);
    let scene = drogue(180, centre, 25.0, 60.4, 0.8);
    let image = scene.render();
    let start = circle((31.5, 92.0), 61.0);
    let c = refine(&image, &start, Polarity::Either).unwrap_or_else(|e| panic!("{e}"));
    assert!(c.arc_deg < 300.0 && c.arc_deg > 180.0, "arc {}", c.arc_deg);
    let err = (c.ellipse.centre() - Point2::new(centre.0, centre.1)).norm();
    assert!(err < 0.05, "centre off by {err}: {:?}", c.ellipse);
    assert!(
        (c.ellipse.semi_major() - 60.4).abs() < 0.05
            && (c.ellipse.semi_minor() - 60.4).abs() < 0.05
    );
}

#[test]
fn an_edge_of_another_size_than_the_networks_is_refused() {
    // A rim with a dark painted band 4 px wide inside it, on a sky as dark as the band:
    // only the band's inner edge shows, 4 px inside the rim.
    let scene = Discs {
        background: 40.0,
        discs: vec![(60.0, 40.0), (56.0, 200.0), (20.0, 8.0)],
        ..drogue(160, (80.0, 80.0), 20.0, 60.0, 0.7)
    };
    let e = refine(
        &scene.render(),
        &circle((80.5, 79.5), 59.8),
        Polarity::Either,
    )
    .unwrap_err();
    assert!(e.to_string().contains("size differs"), "{e}");
}

#[test]
fn small_or_noisy_contours_are_left_to_the_network() {
    let scene = drogue(120, (60.0, 60.0), 8.0, 30.0, 0.7);
    let e = refine(
        &scene.render(),
        &circle((60.0, 60.0), 8.2),
        Polarity::DarkInside,
    )
    .unwrap_err();
    assert!(e.to_string().contains("at least 12 px"), "{e}");
    // Heavy noise on the rim.
    let mut image = scene.render();
    let mut rng = 7u64;
    for p in image.pixels_mut() {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let n = ((rng >> 33) % 121) as i32 - 60;
        p.0[0] = (i32::from(p.0[0]) + n).clamp(0, 255) as u8;
    }
    let e = refine(&image, &circle((60.3, 59.8), 30.2), Polarity::Either).unwrap_err();
    assert!(
        e.to_string().contains("noisy") || e.to_string().contains("too few"),
        "{e}"
    );
}

#[test]
fn no_edge_is_an_error_not_a_wrong_contour() {
    let blank = Discs {
        discs: Vec::new(),
        ..drogue(120, (60.0, 60.0), 10.0, 40.0, 1.0)
    };
    let e = refine(
        &blank.render(),
        &circle((60.0, 60.0), 40.0),
        Polarity::Either,
    )
    .unwrap_err();
    assert!(e.to_string().contains("too few edge points"), "{e}");
    // The hub's polarity is required: a bright disc on dark is no hub.
    let inverted = Discs {
        background: 10.0,
        discs: vec![(30.0, 200.0)],
        ..drogue(120, (60.0, 60.0), 10.0, 40.0, 1.0)
    };
    assert!(
        refine(
            &inverted.render(),
            &circle((60.0, 60.0), 30.0),
            Polarity::DarkInside
        )
        .is_err()
    );
    // An ellipse outside the image finds nothing.
    assert!(
        refine(
            &blank.render(),
            &circle((500.0, 500.0), 30.0),
            Polarity::Either
        )
        .is_err()
    );
}
