//! Generation speed: training crops (one and 64 in parallel) and full 1280×960 frames.
//!
//! ```text
//! cargo bench -p drogue-synth --bench render
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use divan::{Bencher, black_box};
use drogue_synth::{Framing, SampleOptions, Scenario, make_sample};
use rayon::prelude::*;

fn main() {
    divan::main();
}

fn encode(sample: &drogue_synth::Sample) -> usize {
    let mut bytes = Vec::new();
    sample
        .image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    bytes.len()
}

/// One 96 × 96 training crop: draw the scene, render, label, encode as PNG (one thread).
#[divan::bench(args = ["flight", "platform", "hard"])]
fn crop(bencher: Bencher, preset: &str) {
    let scenario = Scenario::preset(preset).unwrap();
    let options = SampleOptions::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut index = 0u64;
    bencher.bench_local(|| {
        index += 1;
        pool.install(|| {
            encode(&make_sample(&scenario, 1, black_box(index % 256), &options).unwrap())
        })
    });
}

/// 64 crops on two threads: divide 64 by the time for the crops per second on 2 cores.
#[divan::bench(args = ["flight", "platform", "hard"], sample_count = 20)]
fn crops_64_on_2_threads(bencher: Bencher, preset: &str) {
    let scenario = Scenario::preset(preset).unwrap();
    let options = SampleOptions::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    bencher.bench_local(|| {
        pool.install(|| {
            (0..64u64)
                .into_par_iter()
                .map(|i| encode(&make_sample(&scenario, 2, i, &options).unwrap()))
                .sum::<usize>()
        })
    });
}

/// A full 1280 × 960 frame on two threads (render, label, no encoding).
#[divan::bench(args = ["flight", "platform", "hard"], sample_count = 10)]
fn full_frame(bencher: Bencher, preset: &str) {
    let scenario = Scenario::preset(preset).unwrap();
    let options = SampleOptions {
        framing: Framing::FullFrame,
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut index = 0u64;
    bencher.bench_local(|| {
        index += 1;
        pool.install(|| {
            make_sample(&scenario, 3, black_box(index % 16), &options)
                .unwrap()
                .image
                .width()
        })
    });
}
