//! The backward pass against finite differences, for every architecture, every layer.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_landmarks::{Arch, ConvSpec, NetConfig, Network, Workspace, loss_and_gradients};
use drogue_nn::ParamSet;

fn tiny(arch: Arch) -> NetConfig {
    NetConfig {
        input: 20,
        convs: [
            ConvSpec {
                channels: 3,
                kernel: 3,
            },
            ConvSpec {
                channels: 4,
                kernel: 2,
            },
            ConvSpec {
                channels: 3,
                kernel: 1,
            },
            ConvSpec {
                channels: 2,
                kernel: 1,
            },
        ],
        hidden: 5,
        seed: 7,
        ..NetConfig::preset(arch)
    }
}

fn batch(n: usize, side: usize) -> (Vec<f32>, Vec<f32>) {
    let images = (0..n * side * side)
        .map(|i| ((i * 7919 % 1000) as f32) / 1000.0)
        .collect();
    let targets = (0..n * 96)
        .map(|i| ((i * 104_729 % 1000) as f32) / 1000.0)
        .collect();
    (images, targets)
}

fn loss(net: &Network, images: &[f32], targets: &[f32], n: usize) -> f64 {
    let mut ws = vec![Workspace::default()];
    let mut g = vec![net.zeros_like()];
    loss_and_gradients(net, images, targets, n, &mut ws, &mut g).unwrap()
}

#[test]
fn gradients_match_finite_differences() {
    for arch in Arch::ALL {
        let net = Network::new(tiny(arch)).unwrap();
        let n = 3;
        let (images, targets) = batch(n, 20);
        let mut ws = vec![Workspace::default(), Workspace::default()];
        let mut grads = vec![net.zeros_like(), net.zeros_like()];
        loss_and_gradients(&net, &images, &targets, n, &mut ws, &mut grads).unwrap();
        let analytic: Vec<(String, Vec<f32>)> = grads[0]
            .parameters()
            .into_iter()
            .map(|(name, p)| (name, p.to_vec()))
            .collect();
        let mut checked = 0;
        for (t, (name, values)) in analytic.iter().enumerate() {
            // A few entries of every tensor.
            for j in (0..values.len()).step_by((values.len() / 4).max(1)).take(4) {
                // f32 forward passes: steps large enough for the loss's rounding. A step may
                // straddle a max-pool or |·| kink, so the best of three steps is compared.
                let shifted = |delta: f32| {
                    let mut p = net.clone();
                    p.tensors_mut()[t][j] += delta;
                    loss(&p, &images, &targets, n)
                };
                let a = f64::from(values[j]);
                let (error, numeric) = [2e-3f32, 1e-3, 5e-4]
                    .iter()
                    .map(|h| {
                        let numeric = (shifted(*h) - shifted(-*h)) / (2.0 * f64::from(*h));
                        ((numeric - a).abs(), numeric)
                    })
                    .fold(
                        (f64::INFINITY, 0.0),
                        |best, x| if x.0 < best.0 { x } else { best },
                    );
                assert!(
                    error <= 2e-3 * numeric.abs().max(a.abs()) + 5e-5,
                    "{}: {name}[{j}]: analytic {a:e}, numeric {numeric:e}",
                    arch.name()
                );
                checked += 1;
            }
        }
        assert!(checked >= 4 * analytic.len() / 2, "{checked}");
    }
}

#[test]
fn two_threads_give_the_one_thread_gradient() {
    let net = Network::new(tiny(Arch::Mpdcnn)).unwrap();
    let n = 5;
    let (images, targets) = batch(n, 20);
    let run = |threads: usize| {
        let mut ws: Vec<Workspace> = (0..threads).map(|_| Workspace::default()).collect();
        let mut g: Vec<Network> = (0..threads).map(|_| net.zeros_like()).collect();
        let l = loss_and_gradients(&net, &images, &targets, n, &mut ws, &mut g).unwrap();
        (l, g.swap_remove(0))
    };
    let (l1, g1) = run(1);
    let (l2, g2) = run(2);
    // gemm blocks differently for other batch sizes: equal to f32 rounding.
    assert!((l1 - l2).abs() < 1e-5 * l1.abs());
    for ((_, a), (_, b)) in g1.parameters().iter().zip(g2.parameters().iter()) {
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x - y).abs() <= 1e-4 * x.abs().max(1e-2), "{x} {y}");
        }
    }
}

/// The backward pass against an independent framework's automatic differentiation (HIPS
/// autograd, through `tools/autograd_fixture.py`).
#[test]
fn gradients_match_autograd() {
    let doc: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/autograd_mpdcnn_tiny.json")).unwrap();
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    let c = &doc["config"];
    let convs: Vec<ConvSpec> = c["convs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| ConvSpec {
            channels: s["channels"].as_u64().unwrap() as usize,
            kernel: s["kernel"].as_u64().unwrap() as usize,
        })
        .collect();
    let config = NetConfig {
        input: c["input"].as_u64().unwrap() as usize,
        convs: [convs[0], convs[1], convs[2], convs[3]],
        hidden: c["hidden"].as_u64().unwrap() as usize,
        ..NetConfig::preset(Arch::Mpdcnn)
    };
    let mut net = Network::new(config).unwrap();
    let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
    for (name, p) in names.iter().zip(net.tensors_mut()) {
        let values = floats(&doc["parameters"][name.as_str()]);
        assert_eq!(values.len(), p.len(), "{name}");
        p.copy_from_slice(&values);
    }
    let (images, targets) = (floats(&doc["images"]), floats(&doc["targets"]));
    let n = targets.len() / 96;
    let mut ws = vec![Workspace::default(), Workspace::default()];
    let mut g = vec![net.zeros_like(), net.zeros_like()];
    let l = loss_and_gradients(&net, &images, &targets, n, &mut ws, &mut g).unwrap();
    let expected = doc["loss"].as_f64().unwrap();
    assert!(
        (l - expected).abs() < 1e-5 * expected,
        "loss {l} vs autograd {expected}"
    );
    let mut compared = 0;
    for (name, values) in g[0].parameters() {
        let reference = floats(&doc["gradients"][name.as_str()]);
        assert_eq!(reference.len(), values.len(), "{name}");
        for (i, (a, r)) in values.iter().zip(&reference).enumerate() {
            assert!(
                (a - r).abs() <= 1e-4 * r.abs().max(1e-2),
                "{name}[{i}]: ours {a}, autograd {r}"
            );
            compared += 1;
        }
    }
    assert!(compared > 600);
}
