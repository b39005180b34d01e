//! The shipped landmark network on two engines, side by side in one run, one thread, batch 1:
//! the project's inference path (`Inference`, what `Network::forward` runs at batch 1) and
//! forward pass, and tract on the ONNX export of the same weights.
//!
//! ```text
//! cargo bench -p drogue-cli --bench engines
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use divan::Bencher;
use drogue_landmarks::{Inference, Network, Workspace, load_model};
use tract_onnx::prelude::*;

fn main() {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    divan::main();
}

fn shipped() -> Network {
    load_model(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/mpdcnn")).unwrap()
}

fn crop(side: usize) -> Vec<f32> {
    (0..side * side)
        .map(|i| ((i * 7919) % 997) as f32 / 997.0)
        .collect()
}

#[divan::bench(sample_count = 300)]
fn drogue_nn_inference(bencher: Bencher) {
    let net = shipped();
    let x = crop(net.config().input);
    let mut fast = Inference::new(&net);
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| fast.run(divan::black_box(&x)).map(|o| o[0]).unwrap());
}

#[divan::bench(sample_count = 300)]
fn drogue_nn_forward(bencher: Bencher) {
    let net = shipped();
    let x = crop(net.config().input);
    let mut ws = Workspace::default();
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| net.forward(divan::black_box(&x), 1, &mut ws).unwrap());
}

#[divan::bench(sample_count = 300)]
fn tract_onnx(bencher: Bencher) {
    let net = shipped();
    let side = net.config().input;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mpdcnn.onnx");
    std::fs::write(&path, net.to_onnx()).unwrap();
    let model = tract_onnx::onnx()
        .model_for_path(&path)
        .unwrap()
        .with_input_fact(0, f32::fact([1, 1, side, side]).into())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let input: TValue = Tensor::from(
        tract_ndarray::Array4::from_shape_vec((1, 1, side, side), crop(side)).unwrap(),
    )
    .into();
    bencher
        .counter(divan::counter::ItemsCount::new(1usize))
        .bench_local(|| model.run(tvec!(divan::black_box(input.clone()))).unwrap());
}
