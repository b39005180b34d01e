//! The drogue detector on one thread: area-averaging a 1280 × 960 frame into its input,
//! the network on that input and on a 384 × 384 region's (the tracker's look), on the
//! kernels this CPU runs (AVX-512F, else AVX2 + FMA, where present) and on the portable
//! training path, with the default channels (12/24/32/32) and the shipped ones
//! (16/32/64/64), and both together (what `Detector::detect` does).
//!
//! ```text
//! cargo bench -p drogue-detect --bench detector
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_detect::{Detector, DetectorConfig, DetectorInput, DetectorWorkspace};
use drogue_nn::Kernels;

fn main() {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    divan::main();
}

/// A frame with some structure (the timing does not depend on the content).
fn frame(width: u32, height: u32) -> image::GrayImage {
    image::GrayImage::from_fn(width, height, |x, y| {
        image::Luma([((x * 7 + y * 13 + (x * y) % 29) % 251) as u8])
    })
}

fn detector(channels: [usize; 4]) -> Detector {
    Detector::new(DetectorConfig {
        channels,
        ..DetectorConfig::default()
    })
    .unwrap()
}

const DEFAULT: [usize; 4] = [12, 24, 32, 32];
const SHIPPED: [usize; 4] = [16, 32, 64, 64];

fn bench_network(
    bencher: divan::Bencher,
    channels: [usize; 4],
    side: (u32, u32),
    kernels: Kernels,
) {
    let det = detector(channels);
    let input = DetectorInput::of_frame(&frame(side.0, side.1), 4);
    let mut ws = DetectorWorkspace::default();
    det.detect_input_with(&input, kernels, &mut ws).unwrap();
    bencher.bench_local(|| {
        det.detect_input_with(divan::black_box(&input), kernels, &mut ws)
            .unwrap()
    });
}

#[divan::bench]
fn input_of_a_1280x960_frame(bencher: divan::Bencher) {
    let f = frame(1280, 960);
    bencher.bench_local(|| DetectorInput::of_frame(divan::black_box(&f), 4));
}

/// The default channels on a 1280 × 960 frame's input, on the kernels `detect` runs.
#[divan::bench]
fn network_on_the_input(bencher: divan::Bencher) {
    bench_network(bencher, DEFAULT, (1280, 960), Kernels::detect());
}

#[divan::bench]
fn network_on_the_input_portable(bencher: divan::Bencher) {
    bench_network(bencher, DEFAULT, (1280, 960), Kernels::Portable);
}

#[divan::bench]
fn network_on_a_384_region(bencher: divan::Bencher) {
    bench_network(bencher, DEFAULT, (384, 384), Kernels::detect());
}

#[divan::bench]
fn network_on_a_384_region_portable(bencher: divan::Bencher) {
    bench_network(bencher, DEFAULT, (384, 384), Kernels::Portable);
}

#[divan::bench]
fn shipped_network_on_the_input(bencher: divan::Bencher) {
    bench_network(bencher, SHIPPED, (1280, 960), Kernels::detect());
}

#[divan::bench]
fn shipped_network_on_the_input_portable(bencher: divan::Bencher) {
    bench_network(bencher, SHIPPED, (1280, 960), Kernels::Portable);
}

#[divan::bench]
fn shipped_network_on_a_384_region(bencher: divan::Bencher) {
    bench_network(bencher, SHIPPED, (384, 384), Kernels::detect());
}

#[divan::bench]
fn shipped_network_on_a_384_region_portable(bencher: divan::Bencher) {
    bench_network(bencher, SHIPPED, (384, 384), Kernels::Portable);
}

#[divan::bench]
fn detect_a_1280x960_frame(bencher: divan::Bencher) {
    let det = detector(DEFAULT);
    let f = frame(1280, 960);
    let mut ws = DetectorWorkspace::default();
    bencher.bench_local(|| det.detect(divan::black_box(&f), &mut ws).unwrap());
}

/// The tracker's input of its region around a far drogue (384 pixels at the detector's
/// factor 4) and around a near one (the frame's full height, 960 pixels, at factor 8).
#[divan::bench(args = [(384, 4), (960, 8)])]
fn tracker_region_input(bencher: divan::Bencher, (side, factor): (u32, u32)) {
    let det = detector(SHIPPED);
    let f = frame(1280, 960);
    bencher
        .bench_local(|| det.input_region(divan::black_box(&f), [0, 0, side, side], factor, false));
}

/// The refiners' and the landmark network's input: a box of a 1280 × 960 frame resampled to
/// 64 × 64 (a far drogue's 27-pixel box, a near one's 213-pixel box).
#[divan::bench(args = [27.0, 213.0])]
fn box_input_64(bencher: divan::Bencher, side: f64) {
    let f = frame(1280, 960);
    let b = drogue_geometry::BoundingBox::new(500.0, 400.0, side, side).unwrap();
    bencher.bench_local(|| drogue_nn::box_input(divan::black_box(&f), &b, 64));
}
