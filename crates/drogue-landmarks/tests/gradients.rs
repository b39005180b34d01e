//! The backward pass against finite differences, for every architecture, every layer.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_landmarks::{Arch, ConvSpec, NetConfig, Network, Workspace, loss_and_gradients};
use drogue_nn::ParamSet;

/// Input side of the tiny networks: small, so that few activations sit near a kink of
/// |·| or max-pooling within a finite-difference step.
const SIDE: usize = 12;

/// A tiny network with `arch`'s trunk (its conv count and pooling): small channels and
/// kernels on a `SIDE` × `SIDE` input.
fn tiny(arch: Arch) -> NetConfig {
    let preset = NetConfig::preset(arch);
    let sun = [(3, 3), (4, 2), (3, 1), (2, 1)];
    let convs = preset
        .convs
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (channels, kernel) = match preset.convs.len() {
                ..=4 => sun[i],
                // The cascaded FCN's first level: a 2 × 2 score map (12 → 5 → 2 → 2 → 2 → 2),
                // so that the soft-argmax has cells to weigh.
                5 => (2 + i % 3, if i < 2 { 2 } else { 1 }),
                _ => (2 + i % 3, if i < 3 { 2 } else { 1 }),
            };
            ConvSpec {
                channels,
                kernel,
                ..*c
            }
        })
        .collect();
    NetConfig {
        input: SIDE,
        convs,
        hidden: 5,
        seed: 7,
        ..preset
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
        if arch.is_fully_convolutional() {
            // Every tiny score map has more than one cell (a single cell reads a constant).
            let probe = net
                .forward(&batch(1, SIDE).0, 1, &mut Workspace::default())
                .unwrap();
            assert!(
                probe.values[..2].iter().all(|v| (v - 0.5).abs() > 1e-6),
                "{arch:?}: {:?}",
                &probe.values[..2]
            );
        }
        let n = 2;
        let (images, targets) = batch(n, SIDE);
        let mut ws = vec![Workspace::default(), Workspace::default()];
        let mut grads = vec![net.zeros_like(), net.zeros_like()];
        loss_and_gradients(&net, &images, &targets, n, &mut ws, &mut grads).unwrap();
        let analytic: Vec<(String, Vec<f32>)> = grads[0]
            .parameters()
            .into_iter()
            .map(|(name, p)| (name, p.to_vec()))
            .collect();
        let mut checked = 0;
        let mut kinks = Vec::new();
        for (t, (name, values)) in analytic.iter().enumerate() {
            // Four entries of every tensor. A step may straddle a max-pool or |·| kink,
            // which no step size avoids for every seed (other seeds miss up to 3 of a
            // tensor's 4 even for the paper's networks): a wrong gradient misses on all
            // of them, and `gradients_match_autograd` checks every gradient exactly.
            let mut missed = 0;
            for j in (0..values.len()).step_by((values.len() / 4).max(1)).take(4) {
                // f32 forward passes: steps large enough for the loss's rounding; the best
                // of three steps and three stencils is compared.
                let shifted = |delta: f32| {
                    let mut p = net.clone();
                    p.tensors_mut()[t][j] += delta;
                    loss(&p, &images, &targets, n)
                };
                let a = f64::from(values[j]);
                // Central differences and second-order one-sided ones on either side: a
                // kink only spoils the stencils that straddle it.
                let f0 = shifted(0.0);
                let (error, numeric) = [2e-3f32, 1e-3, 5e-4]
                    .iter()
                    .flat_map(|h| {
                        let [m2, m1, p1, p2] = [-2.0, -1.0, 1.0, 2.0].map(|k| shifted(k * *h));
                        let h = f64::from(*h);
                        [
                            (p1 - m1) / (2.0 * h),
                            (-3.0 * f0 + 4.0 * p1 - p2) / (2.0 * h),
                            (3.0 * f0 - 4.0 * m1 + m2) / (2.0 * h),
                        ]
                    })
                    .map(|numeric| ((numeric - a).abs(), numeric))
                    .fold(
                        (f64::INFINITY, 0.0),
                        |best, x| if x.0 < best.0 { x } else { best },
                    );
                if error > 2e-3 * numeric.abs().max(a.abs()) + 5e-5 {
                    missed += 1;
                    kinks.push(format!("{name}[{j}]: analytic {a:e}, numeric {numeric:e}"));
                }
                checked += 1;
            }
            let entries = values.len().min(4);
            assert!(
                2 * missed <= entries,
                "{}: {name}: {missed} of {entries} entries off: {kinks:?}",
                arch.name()
            );
        }
        assert!(checked >= 4 * analytic.len() / 2, "{checked}");
        assert!(
            kinks.len() * 8 <= checked,
            "{}: {} of {checked} entries off: {kinks:?}",
            arch.name(),
            kinks.len()
        );
    }
}

#[test]
fn two_threads_give_the_one_thread_gradient() {
    let net = Network::new(tiny(Arch::Mpdcnn)).unwrap();
    let n = 5;
    let (images, targets) = batch(n, SIDE);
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
/// autograd, through `tools/autograd_fixture.py`): every gradient of a tiny network of each
/// kind of trunk and head layout, exactly (finite differences above cannot be tight: a step
/// often straddles a kink of |·| or max-pooling).
#[test]
fn gradients_match_autograd() {
    let fixtures = [
        include_str!("fixtures/autograd_mpdcnn_tiny.json"),
        include_str!("fixtures/autograd_svnet_tiny.json"),
        include_str!("fixtures/autograd_smcnet_tiny.json"),
        include_str!("fixtures/autograd_tnet_tiny.json"),
        include_str!("fixtures/autograd_sdn_tiny.json"),
    ];
    let mut archs = Vec::new();
    for fixture in fixtures {
        let doc: serde_json::Value = serde_json::from_str(fixture).unwrap();
        let floats = |v: &serde_json::Value| -> Vec<f32> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect()
        };
        let c = &doc["config"];
        let arch: Arch = c["arch"].as_str().unwrap().parse().unwrap();
        let convs: Vec<ConvSpec> = serde_json::from_value(c["convs"].clone()).unwrap();
        let config = NetConfig {
            input: c["input"].as_u64().unwrap() as usize,
            convs,
            features: serde_json::from_value(c["features"].clone()).unwrap(),
            hidden: c["hidden"].as_u64().unwrap() as usize,
            ..NetConfig::preset(arch)
        };
        let mut net = Network::new(config).unwrap();
        let names: Vec<String> = net.parameters().into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names.len(),
            doc["parameters"].as_object().unwrap().len(),
            "{arch:?}"
        );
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
            "{arch:?}: loss {l} vs autograd {expected}"
        );
        let mut compared = 0;
        for (name, values) in g[0].parameters() {
            let reference = floats(&doc["gradients"][name.as_str()]);
            assert_eq!(reference.len(), values.len(), "{name}");
            for (i, (a, r)) in values.iter().zip(&reference).enumerate() {
                assert!(
                    (a - r).abs() <= 1e-4 * r.abs().max(1e-2),
                    "{arch:?} {name}[{i}]: ours {a}, autograd {r}"
                );
                compared += 1;
            }
        }
        assert!(compared > 300, "{arch:?}: {compared}");
        archs.push(arch);
    }
    assert_eq!(
        archs,
        [
            Arch::Mpdcnn,
            Arch::Svnet,
            Arch::Smcnet,
            Arch::Tnet,
            Arch::Sdn
        ]
    );
}
