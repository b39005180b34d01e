//! The contour stage's bias on discs of known radius, by blur and radius, with and without
//! the curvature correction (docs/CONTOURS.md, "Bias"):
//! `cargo run --release -p drogue-contour --example bias`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::Discs;
use drogue_contour::{ContourConfig, Polarity, refine_contour};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{Camera, Ellipse};

fn main() {
    println!(
        "| edge | blur σ (px) | radius (px) | radius error, uncorrected (px) | corrected (px) | centre error (px) |"
    );
    println!("|---|---|---|---|---|---|");
    let edges = [
        ("dark inside (hub)", 200.0, 8.0, Polarity::DarkInside),
        (
            "bright inside, low contrast (rim)",
            120.0,
            200.0,
            Polarity::BrightInside,
        ),
    ];
    for (name, background, disc, polarity) in edges {
        for blur in [0.0, 0.5, 1.0, 1.4, 2.0] {
            for radius in [12.3, 24.63, 61.28] {
                let centre = (80.37, 79.71);
                let scene = Discs {
                    width: 160,
                    height: 160,
                    centre,
                    background,
                    discs: vec![(radius, disc)],
                    blur,
                    gamma: 2.2,
                    bars: vec![],
                };
                let image = scene.render();
                let start = Ellipse::new(
                    Point2::new(centre.0 + 1.0, centre.1 - 0.5),
                    radius + 1.0,
                    radius + 0.5,
                    0.4,
                )
                .unwrap();
                let error = |correct: bool| {
                    let config = ContourConfig {
                        curvature_correction: correct,
                        ..Default::default()
                    };
                    let c = refine_contour(
                        &image,
                        &Camera::platform_default(),
                        &start,
                        polarity,
                        &config,
                    )
                    .unwrap();
                    let mean = 0.5 * (c.ellipse.semi_major() + c.ellipse.semi_minor());
                    (
                        mean - radius,
                        (c.ellipse.centre() - Point2::new(centre.0, centre.1)).norm(),
                    )
                };
                let (raw, _) = error(false);
                let (corrected, centre_error) = error(true);
                println!(
                    "| {name} | {blur} | {radius} | {raw:+.3} | {corrected:+.3} | {centre_error:.3} |"
                );
            }
        }
    }
}
