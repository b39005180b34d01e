//! Inference speed on one thread: the batch-1 inference path ([`Inference`], on the kernels
//! this CPU runs and on the portable training path), `Network::forward` at batch 1 (routed
//! to the inference path) and at batch 8 (the training path).
//!
//! ```text
//! cargo bench -p drogue-landmarks --bench infer
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use divan::Bencher;
use drogue_landmarks::{Arch, Inference, NetConfig, Network, Workspace};
use drogue_nn::Kernels;

fn main() {
    // One thread: the figure the issue asks for is per core.
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    divan::main();
}

fn network(arch: &str) -> Network {
    Network::new(NetConfig::preset(arch.parse::<Arch>().unwrap())).unwrap()
}

fn images(side: usize, batch: usize) -> Vec<f32> {
    (0..batch * side * side)
        .map(|i| ((i * 7919) % 997) as f32 / 997.0)
        .collect()
}

fn bench_forward(bencher: Bencher, arch: &str, batch: usize) {
    let net = network(arch);
    let images = images(net.config().input, batch);
    let mut ws = Workspace::default();
    net.forward(&images, batch, &mut ws).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(batch))
        .bench_local(|| {
            net.forward(divan::black_box(&images), batch, &mut ws)
                .unwrap()
        });
}

fn bench_inference(bencher: Bencher, arch: &str, kernels: Kernels) {
    let net = network(arch);
    let image = images(net.config().input, 1);
    let mut fast = Inference::with_kernels(&net, kernels).unwrap();
    fast.run(&image).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| fast.run(divan::black_box(&image)).map(|o| o[0]).unwrap());
}

/// Every architecture (Tables II and III's speed column: crops/s at batch 1, one core).
#[divan::bench(
    args = ["mpdcnn", "sc1", "sc2", "flownet", "smnet", "svnet", "smcnet", "tnet", "sdn", "cascnn-level1", "cascnn-patch", "casfcn-level1", "casfcn-patch"],
    sample_count = 300
)]
fn inference(bencher: Bencher, arch: &str) {
    bench_inference(bencher, arch, Kernels::detect());
}

/// LBF at its default size (5 stages, 6 trees of 16 leaves per landmark) with random
/// splits and weights: the cost of walking the trees and summing the weights does not
/// depend on the values.
#[divan::bench(sample_count = 300)]
fn inference_lbf(bencher: Bencher) {
    use drogue_landmarks::{Lbf, LbfConfig};
    let config = LbfConfig::default();
    let mut state = 12345u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    };
    let nodes = (1 << config.depth) - 1;
    let stages = (0..config.stages)
        .map(|_| {
            let splits: Vec<f32> = (0..48 * config.trees * nodes * 5)
                .map(|i| {
                    if i % 5 == 4 {
                        0.2 * next()
                    } else {
                        0.3 * next()
                    }
                })
                .collect();
            let weights: Vec<f32> = (0..config.columns() * 96).map(|_| 1e-3 * next()).collect();
            (splits, weights)
        })
        .collect();
    let lbf = Lbf::from_parts(config, vec![0.5; 96], stages).unwrap();
    let image = images(64, 1);
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| lbf.predict(divan::black_box(&image)).map(|o| o[0]).unwrap());
}

/// The cascaded CNN and FCN at their default size (the first level, then 2 × 48 refinement
/// networks, each at batch 1) on a 200 × 200 image, freshly initialised weights; the crop
/// and the 96 patches are sampled from the image inside the timed call.
#[divan::bench(args = ["cascnn", "casfcn"], sample_count = 100)]
fn inference_cascade(bencher: Bencher, arch: &str) {
    use drogue_landmarks::{Cascade, CascadeArch, CascadeConfig};
    let arch = CascadeArch::ALL
        .into_iter()
        .find(|a| a.name() == arch)
        .unwrap();
    let cascade = Cascade::new(CascadeConfig {
        arch,
        ..CascadeConfig::default()
    })
    .unwrap();
    let image = image::GrayImage::from_fn(200, 200, |x, y| {
        image::Luma([((x * 7 + y * 13) % 251) as u8])
    });
    let bbox = drogue_geometry::BoundingBox::new(20.0, 20.0, 160.0, 160.0).unwrap();
    cascade.predict(&image, &bbox).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| {
            cascade
                .predict(divan::black_box(&image), &bbox)
                .map(|p| p[0].x)
                .unwrap()
        });
}

#[divan::bench(args = ["mpdcnn"], sample_count = 100)]
fn inference_portable(bencher: Bencher, arch: &str) {
    bench_inference(bencher, arch, Kernels::Portable);
}

#[divan::bench(args = ["mpdcnn", "sc2", "cascnn-patch"], sample_count = 200)]
fn forward_batch_1(bencher: Bencher, arch: &str) {
    bench_forward(bencher, arch, 1);
}

#[divan::bench(args = ["mpdcnn"], sample_count = 100)]
fn forward_batch_8(bencher: Bencher, arch: &str) {
    bench_forward(bencher, arch, 8);
}
