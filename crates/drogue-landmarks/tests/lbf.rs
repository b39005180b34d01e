//! LBF end to end on a few generated samples: each stage lowers the training error, the
//! cascade beats the mean shape on held-out crops, the same seed gives the same model, an
//! interrupted run resumes to the same model, and the folder loads back as a landmark model.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;

use drogue_geometry::LandmarkScheme;
use drogue_landmarks::{LandmarkModel, Lbf, LbfConfig, is_lbf, load_lbf, train_lbf};

/// The scheme LBF's mean shape makes sense in: landmark 1 always at the same image angle
/// (major-axis labels flip with the ellipse's orientation).
fn dataset(dir: &Path) {
    common::dataset(dir, 60, 4, LandmarkScheme::ImageAxis);
}

fn config(stages: usize) -> LbfConfig {
    LbfConfig {
        input: 32,
        stages,
        trees: 2,
        depth: 3,
        candidates: vec![40, 20],
        radii: vec![0.3, 0.15],
        seed: 7,
        ..LbfConfig::default()
    }
}

#[test]
fn a_small_cascade_learns_is_reproducible_and_resumes() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (train_set, held_out) = common::split(&root.path().join("data"));
    assert!(train_set.len() > 30 && !held_out.is_empty());

    let a = root.path().join("a");
    let (model, state) = train_lbf(&config(3), &train_set, &held_out, &a, false, |_| {}).unwrap();
    assert_eq!((model.config().stages, state.stage), (3, 3));
    // Stage 0 is the mean shape; every stage lowers the training error.
    let train_errors: Vec<f64> = state.errors.iter().map(|e| e.1).collect();
    assert_eq!(train_errors.len(), 4);
    assert!(
        train_errors.windows(2).all(|w| w[1] < w[0]),
        "{train_errors:?}"
    );
    // On held-out crops the cascade beats predicting the mean shape.
    let mean_only = Lbf::mean_only(config(3), model.mean_shape().to_vec()).unwrap();
    let e = |m: &Lbf| {
        LandmarkModel::Lbf(m.clone())
            .evaluate(&held_out)
            .unwrap()
            .landmark_error
    };
    let (trained, floor) = (e(&model), e(&mean_only));
    assert!(trained < 0.9 * floor, "LBF {trained} vs mean shape {floor}");
    // The folder is an LBF model folder that loads back to the same cascade.
    assert!(is_lbf(&a));
    assert_eq!(load_lbf(&a).unwrap(), model);
    let loaded = LandmarkModel::load(&a).unwrap();
    assert_eq!(loaded.name(), "lbf");
    assert_eq!(loaded.evaluate(&held_out).unwrap().landmark_error, trained);

    // The same seed gives the same model; one stopped after 2 stages and resumed to 3 too.
    let b = root.path().join("b");
    train_lbf(&config(2), &train_set, &held_out, &b, false, |_| {}).unwrap();
    let (resumed, resumed_state) =
        train_lbf(&config(3), &train_set, &held_out, &b, true, |_| {}).unwrap();
    assert_eq!(resumed, model);
    assert_eq!(resumed_state.errors.len(), 4);
    // Nothing left to do, or other settings: refused, naming what to change.
    let e = train_lbf(&config(3), &train_set, &held_out, &b, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("finished") && e.contains("stages"), "{e}");
    let other = LbfConfig {
        seed: 8,
        ..config(4)
    };
    let e = train_lbf(&other, &train_set, &held_out, &b, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("settings differ"), "{e}");
    // Other data: refused.
    let e = train_lbf(&config(4), &train_set[1..], &held_out, &b, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("same --data"), "{e}");
    // Resuming where nothing was begun is refused.
    let e = train_lbf(
        &config(3),
        &train_set,
        &held_out,
        &root.path().join("c"),
        true,
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("nothing to resume"), "{e}");
}
