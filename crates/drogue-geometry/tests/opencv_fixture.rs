//! The direct fit agrees with OpenCV's `fitEllipseDirect` on the same points.
//!
//! The fixture is made by `tools/opencv_ellipse_fixture.py` (OpenCV 5, Python wheel).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_geometry::{Ellipse, fit_ellipse};
use nalgebra::Point2;
use serde_json::Value;

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn direct_fit_matches_opencv_fit_ellipse_direct() {
    let text = include_str!("fixtures/opencv_fit_ellipse_direct.json");
    let doc: Value = serde_json::from_str(text).expect("fixture is valid JSON");
    let cases = doc["cases"].as_array().expect("cases");
    assert!(cases.len() >= 10);
    let mut worst = (0.0f64, String::new());
    for case in cases {
        let name = case["name"].as_str().unwrap_or("?");
        let points: Vec<Point2<f64>> = case["points"]
            .as_array()
            .expect("points")
            .iter()
            .map(|p| Point2::new(number(&p[0]), number(&p[1])))
            .collect();
        let cv = &case["opencv"];
        // OpenCV: full axis lengths, the angle of the first ("width") axis in degrees.
        let opencv = Ellipse::new(
            Point2::new(number(&cv["center"][0]), number(&cv["center"][1])),
            number(&cv["size"][0]) / 2.0,
            number(&cv["size"][1]) / 2.0,
            number(&cv["angle_deg"]).to_radians(),
        )
        .expect("OpenCV's ellipse is valid");
        let ours = fit_ellipse(&points).expect("fit").ellipse;
        // OpenCV returns single-precision values: compare to a few 1e-4 px.
        let scale = opencv.semi_major();
        let tolerance = 2e-4 * (1.0 + scale / 100.0);
        let centre = (ours.centre() - opencv.centre()).norm();
        let major = (ours.semi_major() - opencv.semi_major()).abs();
        let minor = (ours.semi_minor() - opencv.semi_minor()).abs();
        for (what, err) in [
            ("centre", centre),
            ("semi-major", major),
            ("semi-minor", minor),
        ] {
            assert!(err < tolerance, "{name}: {what} differs by {err} px");
            if err > worst.0 {
                worst = (err, format!("{name} {what}"));
            }
        }
        // The angle is only defined away from circles.
        if opencv.semi_minor() < 0.99 * opencv.semi_major() {
            let d = (ours.angle() - opencv.angle()).sin().abs();
            assert!(d < 1e-5, "{name}: angle differs by {d} rad");
        }
    }
    eprintln!(
        "largest difference from OpenCV: {:.2e} px ({})",
        worst.0, worst.1
    );
}
