//! Training end to end on a few generated samples: the loss falls, the same seed gives the
//! same model, an interrupted run resumes to the same model, and models load back.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use drogue_nn::ParamSet;
use std::path::Path;

use drogue_landmarks::{
    Arch, Augmentation, ConvSpec, NetConfig, Split, Start, TrainConfig, landmark_error,
    load_labelled, load_model, train,
};

fn dataset(dir: &Path) {
    common::dataset(dir, 40, 1, drogue_geometry::LandmarkScheme::MajorAxis);
}

fn config(arch: Arch, iterations: u64) -> TrainConfig {
    TrainConfig {
        batch: 8,
        learning_rate: 2e-3,
        iterations,
        validate_every: 10,
        checkpoint_every: 5,
        seed: 3,
        augmentation: Augmentation::default(),
        ..TrainConfig::paper(NetConfig {
            input: 32,
            convs: vec![
                ConvSpec::new(6, 3),
                ConvSpec::new(8, 3),
                ConvSpec::new(8, 3),
                ConvSpec::new(8, 2),
            ],
            hidden: 24,
            ..NetConfig::preset(arch)
        })
    }
}

#[test]
fn a_tiny_model_learns_and_runs_are_reproducible_and_resumable() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (drogues, skipped) = load_labelled(&root.path().join("data")).unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    let (train_set, val): (Vec<_>, Vec<_>) = drogues
        .into_iter()
        .partition(|d| Split::of(d.image_id) != Split::Validation);
    let c = config(Arch::Mpdcnn, 30);
    let before = landmark_error(
        &drogue_landmarks::Network::new(c.network.clone()).unwrap(),
        &val,
    )
    .unwrap();
    let a = root.path().join("a");
    let state = train(&c, &train_set, &val, &a, &Start::default(), |_| {}).unwrap();
    assert_eq!(state.step, 30);
    let (first, last) = (
        state.losses.first().unwrap().1,
        state.losses.last().unwrap().1,
    );
    assert!(last < 0.7 * first, "training loss {first} → {last}");
    let after = state.validation.last().unwrap().1;
    assert!(after < before, "validation error {before} → {after}");
    // The same seed: the same model, bit for bit.
    let b = root.path().join("b");
    train(&c, &train_set, &val, &b, &Start::default(), |_| {}).unwrap();
    let (ma, mb) = (load_model(&a).unwrap(), load_model(&b).unwrap());
    assert_eq!(ma, mb);
    // Interrupted after 15 steps (a checkpoint at 15), resumed to 30: the same model.
    let r = root.path().join("r");
    train(
        &config(Arch::Mpdcnn, 15),
        &train_set,
        &val,
        &r,
        &Start::default(),
        |_| {},
    )
    .unwrap();
    let resume = Start {
        resume: true,
        ..Default::default()
    };
    let resumed = train(&c, &train_set, &val, &r, &resume, |_| {}).unwrap();
    assert_eq!(resumed.step, 30);
    assert_eq!(load_model(&r).unwrap(), ma);
    // Resuming with other settings is refused.
    let mut other = c.clone();
    other.learning_rate = 1e-3;
    assert!(
        train(&other, &train_set, &val, &r, &resume, |_| {})
            .unwrap_err()
            .to_string()
            .contains("settings differ")
    );
}

#[test]
fn the_three_step_strategy_starts_mpdcnn_from_the_single_networks() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (drogues, _) = load_labelled(&root.path().join("data")).unwrap();
    let (sc1_dir, sc2_dir, mp_dir) = (
        root.path().join("sc1"),
        root.path().join("sc2"),
        root.path().join("mpdcnn"),
    );
    train(
        &config(Arch::Sc1, 5),
        &drogues,
        &[],
        &sc1_dir,
        &Start::default(),
        |_| {},
    )
    .unwrap();
    train(
        &config(Arch::Sc2, 5),
        &drogues,
        &[],
        &sc2_dir,
        &Start::default(),
        |_| {},
    )
    .unwrap();
    let start = Start {
        branches: vec![
            ("inner".into(), sc1_dir.clone()),
            ("outer".into(), sc2_dir.clone()),
        ],
        ..Default::default()
    };
    // Zero steps are refused; one step with a tiny rate barely moves the branches.
    let mut c = config(Arch::Mpdcnn, 1);
    c.learning_rate = 1e-12;
    train(&c, &drogues, &[], &mp_dir, &start, |_| {}).unwrap();
    let (sc1, mp) = (load_model(&sc1_dir).unwrap(), load_model(&mp_dir).unwrap());
    let first = |n: &drogue_landmarks::Network| n.parameters()[0].1.to_vec();
    for (a, b) in first(&sc1).iter().zip(first(&mp)) {
        assert!((a - b).abs() < 1e-6);
    }
    let tensor = |n: &drogue_landmarks::Network, name: &str| -> Vec<f32> {
        n.parameters()
            .into_iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.to_vec())
            .unwrap()
    };
    // Branches only: the heads are freshly initialised.
    assert_ne!(
        tensor(&mp, "inner_head.fc2.weight"),
        tensor(&sc1, "inner_head.fc2.weight")
    );
    // With head transfer the heads start from the single networks' heads.
    let th_dir = root.path().join("mpdcnn_th");
    let th = Start {
        transfer_heads: true,
        ..start
    };
    train(&c, &drogues, &[], &th_dir, &th, |_| {}).unwrap();
    let th_model = load_model(&th_dir).unwrap();
    for (a, b) in tensor(&th_model, "inner_head.fc2.weight")
        .iter()
        .zip(tensor(&sc1, "inner_head.fc2.weight"))
    {
        assert!((a - b).abs() < 1e-6);
    }
}

#[test]
fn fine_tuning_starts_from_the_trained_model_and_a_nan_loss_keeps_the_last_checkpoint() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (drogues, _) = load_labelled(&root.path().join("data")).unwrap();
    let base = root.path().join("base");
    train(
        &config(Arch::Sc2, 10),
        &drogues,
        &[],
        &base,
        &Start::default(),
        |_| {},
    )
    .unwrap();
    // Fine-tuning with a vanishing rate: the weights are the base model's.
    let tuned = root.path().join("tuned");
    let mut c = config(Arch::Sc2, 1);
    c.learning_rate = 1e-12;
    c.network.seed = 99; // another initialisation, overwritten by the base model
    let start = Start {
        fine_tune: Some(base.clone()),
        ..Default::default()
    };
    train(&c, &drogues, &[], &tuned, &start, |_| {}).unwrap();
    let (a, b) = (load_model(&base).unwrap(), load_model(&tuned).unwrap());
    for ((_, x), (_, y)) in a.parameters().iter().zip(b.parameters().iter()) {
        for (p, q) in x.iter().zip(y.iter()) {
            assert!((p - q).abs() < 1e-6);
        }
    }
    // A fine-tune of another architecture is refused, naming the folder.
    let e = train(
        &config(Arch::Sc1, 1),
        &drogues,
        &[],
        &root.path().join("x"),
        &start,
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("base") && e.contains("another architecture"),
        "{e}"
    );
    // A label that is NaN makes the loss non-finite: training stops and says so, and the
    // checkpoint written before stays the last good one.
    let mut poisoned = drogues.clone();
    for d in &mut poisoned {
        d.landmarks[20].x = f64::NAN;
    }
    let run = root.path().join("nan");
    let good = config(Arch::Sc2, 5);
    let good = TrainConfig {
        augmentation: Augmentation::NONE,
        ..good
    };
    train(&good, &drogues, &[], &run, &Start::default(), |_| {}).unwrap();
    let before = std::fs::read(run.join("model.safetensors")).unwrap();
    let more = TrainConfig {
        iterations: 10,
        ..good.clone()
    };
    let e = train(
        &more,
        &poisoned,
        &[],
        &run,
        &Start {
            resume: true,
            ..Default::default()
        },
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not finite"), "{e}");
    assert_eq!(
        std::fs::read(run.join("model.safetensors")).unwrap(),
        before
    );
}
