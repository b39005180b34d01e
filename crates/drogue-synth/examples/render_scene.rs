//! Render the example scene's full frame to a PNG.
//!
//! ```text
//! cargo run --release -p drogue-synth --example render_scene -- OUT.png
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

fn main() {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "scene.png".into());
    let scene = drogue_synth::Scene::example();
    let view = drogue_synth::View::full(drogue_geometry::Camera::platform_default()).unwrap();
    let start = std::time::Instant::now();
    let image =
        drogue_synth::render(&scene, &view, drogue_synth::RenderOptions::default()).unwrap();
    eprintln!("rendered in {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    image.save(&out).unwrap();
}
