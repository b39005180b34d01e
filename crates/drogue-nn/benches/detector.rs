//! The drogue detector on one thread: area-averaging a 1280 × 960 frame into its input,
//! the network on that input, and both together (what `Detector::detect` does).
//!
//! ```text
//! cargo bench -p drogue-nn --bench detector
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_nn::{Detector, DetectorConfig, DetectorInput, DetectorWorkspace};

fn main() {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    divan::main();
}

/// A frame with some structure (the timing does not depend on the content).
fn frame() -> image::GrayImage {
    image::GrayImage::from_fn(1280, 960, |x, y| {
        image::Luma([((x * 7 + y * 13 + (x * y) % 29) % 251) as u8])
    })
}

#[divan::bench]
fn input_of_a_1280x960_frame(bencher: divan::Bencher) {
    let f = frame();
    bencher.bench_local(|| DetectorInput::of_frame(divan::black_box(&f), 4));
}

#[divan::bench]
fn network_on_the_input(bencher: divan::Bencher) {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let input = DetectorInput::of_frame(&frame(), 4);
    let mut ws = DetectorWorkspace::default();
    det.detect_input(&input, &mut ws).unwrap();
    bencher.bench_local(|| det.detect_input(divan::black_box(&input), &mut ws).unwrap());
}

#[divan::bench]
fn detect_a_1280x960_frame(bencher: divan::Bencher) {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let f = frame();
    let mut ws = DetectorWorkspace::default();
    bencher.bench_local(|| det.detect(divan::black_box(&f), &mut ws).unwrap());
}
