//! How long refining a contour takes (`cargo bench -p drogue-contour`).

use drogue_contour::{ContourConfig, Polarity, refine_contour};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{Camera, Ellipse};

fn main() {
    divan::main();
}

/// A drogue-like frame: a dark hub (radius `rim` × 0.4) in a bright canopy (radius `rim`)
/// on mid grey, 1280 × 960, slightly blurred edges.
fn frame(rim: f64) -> image::GrayImage {
    image::GrayImage::from_fn(1280, 960, |x, y| {
        let r = (f64::from(x) - 640.3).hypot(f64::from(y) - 480.6);
        let step = |edge: f64| (r - edge + 0.5).clamp(0.0, 1.0);
        let v = 30.0 + 170.0 * step(0.4 * rim) - 80.0 * step(rim);
        image::Luma([v as u8])
    })
}

#[divan::bench(args = [75.0, 150.0, 300.0])]
fn both_contours(bencher: divan::Bencher, rim: f64) {
    let image = frame(rim);
    let camera = Camera::platform_default();
    let c = Point2::new(641.5, 479.5);
    let hub = Ellipse::new(c, 0.404 * rim, 0.401 * rim, 0.2).unwrap_or_else(|e| panic!("{e}"));
    let outer = Ellipse::new(c, 1.005 * rim, 1.002 * rim, 0.2).unwrap_or_else(|e| panic!("{e}"));
    let config = ContourConfig::default();
    bencher.bench_local(|| {
        let a = refine_contour(&image, &camera, &hub, Polarity::DarkInside, &config);
        let b = refine_contour(&image, &camera, &outer, Polarity::Either, &config);
        divan::black_box((a.is_ok(), b.is_ok()))
    });
}
