//! The cascaded CNN end to end on a few generated samples: it trains, loads back as a
//! landmark model, an interrupted run resumes (and may add a level) to the same cascade,
//! and other settings are refused; the cascaded FCN trains and loads the same way.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;

use drogue_geometry::LandmarkScheme;
use drogue_geometry::nalgebra::Point2;
use drogue_landmarks::{
    Arch, Cascade, CascadeArch, CascadeConfig, CascadeLevel, LabelledDrogue, LandmarkModel,
    is_cascade, load_cascade, train_cascade,
};

fn dataset(dir: &Path) {
    common::dataset(dir, 30, 5, LandmarkScheme::ImageAxis);
}

/// `cascade` on `drogue` alone (batch 1) places its landmarks where `batched` does.
fn assert_batch_1_matches(cascade: &Cascade, drogue: &LabelledDrogue, batched: &[Point2<f64>]) {
    let single = cascade.predict(&drogue.image, &drogue.bbox).unwrap();
    for (a, b) in single.iter().zip(batched) {
        assert!((a - b).norm() < 1e-3, "{a} vs {b}");
    }
}

fn config(levels: usize) -> CascadeConfig {
    let level = |patch, shift| CascadeLevel {
        patch,
        shift,
        iterations: 3,
    };
    CascadeConfig {
        input: 48,
        level1_iterations: 4,
        levels: [level(0.34, 0.05), level(0.23, 0.02)][..levels].to_vec(),
        batch: 4,
        seed: 3,
        ..CascadeConfig::default()
    }
}

#[test]
fn a_tiny_cascade_trains_loads_and_resumes() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (train_set, held_out) = common::split(&root.path().join("data"));

    let a = root.path().join("a");
    let (cascade, state) =
        train_cascade(&config(2), &train_set, &held_out, &a, false, |_| {}).unwrap();
    assert_eq!(state.levels, 2);
    // e after level 1, 2 and 3.
    assert_eq!(
        state.validation.iter().map(|v| v.0).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    assert!(is_cascade(&a) && a.join("level1/model.safetensors").is_file());
    assert_eq!(load_cascade(&a).unwrap(), cascade);
    let model = LandmarkModel::load(&a).unwrap();
    assert_eq!(model.name(), "cascnn");
    let e = model.evaluate(&held_out).unwrap();
    assert_eq!(e.per_landmark.iter().flatten().count(), 48);
    assert!(e.landmark_error.is_finite());
    // The last level's e is the evaluation's.
    let last = state.validation.last().unwrap().1;
    assert!(
        (last - e.landmark_error).abs() < 1e-9,
        "{last} vs {}",
        e.landmark_error
    );

    // One crop at a time (batch 1) gives what the batched evaluation gives.
    assert_batch_1_matches(
        &cascade,
        &held_out[0],
        &cascade.predict_all(&held_out[..1]).unwrap()[0].0,
    );

    // One level, then resumed with a second: the same cascade as both at once.
    let b = root.path().join("b");
    train_cascade(&config(1), &train_set, &held_out, &b, false, |_| {}).unwrap();
    assert_eq!(load_cascade(&b).unwrap().config().levels.len(), 1);
    let (resumed, _) = train_cascade(&config(2), &train_set, &held_out, &b, true, |_| {}).unwrap();
    assert_eq!(resumed, cascade);
    // Finished, other settings, nothing begun: refused.
    let e = train_cascade(&config(2), &train_set, &held_out, &b, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("finished"), "{e}");
    let other = CascadeConfig {
        seed: 4,
        ..config(2)
    };
    let e = train_cascade(&other, &train_set, &held_out, &b, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("settings differ"), "{e}");
    let e = train_cascade(
        &config(1),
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

#[test]
fn a_tiny_cascaded_fcn_trains_and_loads_with_its_own_networks() {
    let root = tempfile::tempdir().unwrap();
    dataset(&root.path().join("data"));
    let (train_set, held_out) = common::split(&root.path().join("data"));
    let fcn = CascadeConfig {
        arch: CascadeArch::Casfcn,
        ..config(1)
    };
    let dir = root.path().join("fcn");
    let (cascade, state) = train_cascade(&fcn, &train_set, &held_out, &dir, false, |_| {}).unwrap();
    assert_eq!(state.validation.len(), 2);
    assert!(is_cascade(&dir));
    let model = LandmarkModel::load(&dir).unwrap();
    assert_eq!(model.name(), "casfcn");
    let LandmarkModel::Cascade(loaded) = model else {
        panic!("not a cascade")
    };
    assert_eq!(loaded, cascade);
    assert_eq!(loaded.level1().config().arch, Arch::Casfcn);
    // Every prediction lies inside the box's grid span (a soft-argmax cannot leave it).
    let predicted = cascade.predict_all(&held_out).unwrap();
    for (points, bbox) in &predicted {
        for p in points {
            assert!(
                p.x > bbox.x - 0.35 * bbox.width && p.x < bbox.x + 1.35 * bbox.width,
                "{p} outside {bbox:?}"
            );
        }
    }
    assert_batch_1_matches(&cascade, &held_out[0], &predicted[0].0);
    // A cascaded CNN's first level in an FCN's folder is refused, naming both.
    let cnn = root.path().join("cnn");
    train_cascade(&config(0), &train_set, &held_out, &cnn, false, |_| {}).unwrap();
    std::fs::remove_dir_all(dir.join("level1")).unwrap();
    std::fs::rename(cnn.join("level1"), dir.join("level1")).unwrap();
    let e = load_cascade(&dir).unwrap_err().to_string();
    assert!(
        e.contains("cascnn-level1") && e.contains("casfcn-level1"),
        "{e}"
    );
}
