//! Inference speed: the landmark network's forward pass on one thread, batch 1 and batch 8.
//!
//! ```text
//! cargo bench -p drogue-nn --bench infer
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use divan::Bencher;
use drogue_nn::{Arch, NetConfig, Network, Workspace};

fn main() {
    // One thread: the figure the issue asks for is per core.
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    divan::main();
}

fn bench_forward(bencher: Bencher, arch: &str, batch: usize) {
    let config = NetConfig::preset(arch.parse::<Arch>().unwrap());
    let net = Network::new(config.clone()).unwrap();
    let side = config.input;
    let images: Vec<f32> = (0..batch * side * side)
        .map(|i| ((i * 7919) % 997) as f32 / 997.0)
        .collect();
    let mut ws = Workspace::default();
    net.forward(&images, batch, &mut ws).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(batch))
        .bench_local(|| {
            net.forward(divan::black_box(&images), batch, &mut ws)
                .unwrap()
        });
}

#[divan::bench(args = ["mpdcnn", "sc2"], sample_count = 200)]
fn forward_batch_1(bencher: Bencher, arch: &str) {
    bench_forward(bencher, arch, 1);
}

#[divan::bench(args = ["mpdcnn"], sample_count = 100)]
fn forward_batch_8(bencher: Bencher, arch: &str) {
    bench_forward(bencher, arch, 8);
}
