//! Datasets: reproducible bytes, exact labels in each stored image's camera, resumable runs,
//! and the output-folder policy.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;

use drogue_data::Dataset;
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{DroguePose, LandmarkScheme};
use drogue_synth::{DatasetSpec, Existing, Framing, SampleOptions, Scenario, write_dataset};

fn spec(preset: &str, count: u64, seed: u64) -> DatasetSpec {
    DatasetSpec {
        scenario: Scenario::preset(preset).unwrap(),
        count,
        seed,
        options: SampleOptions::default(),
        platform: None,
        drogue_free: false,
    }
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for entry in walk(dir) {
        let name = entry
            .strip_prefix(dir)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        out.insert(name, std::fs::read(&entry).unwrap());
    }
    out
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut all = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            all.extend(walk(&p));
        } else {
            all.push(p);
        }
    }
    all
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_differs() {
    let root = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        root.path().join("a"),
        root.path().join("b"),
        root.path().join("c"),
    );
    write_dataset(&spec("hard", 6, 11), &a, Existing::Refuse, |_| {}).unwrap();
    // On one thread instead of all: the same bytes.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| write_dataset(&spec("hard", 6, 11), &b, Existing::Refuse, |_| {}))
        .unwrap();
    write_dataset(&spec("hard", 6, 12), &c, Existing::Refuse, |_| {}).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert_eq!(fa.len(), 6 + 2, "six images, annotations.json, synth.json");
    assert_eq!(fa, fb);
    for (name, bytes) in &fa {
        if name.starts_with("images/") {
            assert_ne!(
                Some(bytes),
                fc.get(name),
                "{name} is the same for two seeds"
            );
        }
    }
}

#[test]
fn labels_are_exact_in_each_crops_own_camera() {
    let root = tempfile::tempdir().unwrap();
    for preset in ["flight", "platform", "hard"] {
        let dir = root.path().join(preset);
        write_dataset(&spec(preset, 8, 3), &dir, Existing::Refuse, |_| {}).unwrap();
        let dataset = Dataset::open(&dir).unwrap();
        assert_eq!(dataset.coco.images.len(), 8);
        let images: BTreeMap<u64, _> = dataset.coco.images.iter().map(|i| (i.id, i)).collect();
        for a in &dataset.coco.annotations {
            let image = images[&a.image_id];
            assert_eq!((image.width, image.height), (96, 96));
            let camera = image.camera.as_ref().unwrap().to_camera().unwrap();
            let truth = a.drogue.as_ref().unwrap();
            let geometry = drogue_geometry::DrogueGeometry::new(
                truth.inner_radius.unwrap(),
                truth.outer_radius.unwrap(),
                truth.depth.unwrap(),
            )
            .unwrap();
            let pose = DroguePose::new(
                Vector3::from(truth.position),
                Vector3::from(truth.axis.unwrap()),
            )
            .unwrap();
            // The pose, projected with the stored camera, gives the stored labels.
            let projected = pose
                .project(&camera, &geometry, LandmarkScheme::MajorAxis)
                .unwrap();
            let labelled = a.labelled_landmarks().unwrap();
            for (p, q) in labelled
                .landmarks
                .inner()
                .iter()
                .chain(labelled.landmarks.outer())
                .zip(
                    projected
                        .landmarks
                        .inner()
                        .iter()
                        .chain(projected.landmarks.outer()),
                )
            {
                assert!((p - q).norm() < 1e-6, "{preset}: {p:?} vs {q:?}");
            }
            let ellipses = a.ellipses.unwrap();
            let outer = ellipses.outer.to_ellipse().unwrap();
            for p in labelled.landmarks.outer() {
                assert!(outer.distance_to(*p) < 1e-6);
            }
            // The box is the tight rim box: 64 px on its larger side (96 / 1.5).
            let [x, y, w, h] = a.bbox;
            let b = projected.bbox;
            assert!(
                (x - b.x).abs() < 1e-9
                    && (y - b.y).abs() < 1e-9
                    && (w - b.width).abs() < 1e-9
                    && (h - b.height).abs() < 1e-9
            );
            assert!((w.max(h) - 64.0).abs() < 1e-6, "{preset}: box {w}×{h}");
            assert_eq!(a.num_keypoints, 48);
            let conditions = a.conditions.as_ref().unwrap();
            assert_eq!(conditions["scenario"], preset);
        }
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_same_files() {
    let root = tempfile::tempdir().unwrap();
    let (full, resumed) = (root.path().join("full"), root.path().join("resumed"));
    let s = spec("flight", 7, 5);
    write_dataset(&s, &full, Existing::Refuse, |_| {}).unwrap();
    write_dataset(&s, &resumed, Existing::Refuse, |_| {}).unwrap();
    // Interrupt: the annotations were never written and two images are missing.
    std::fs::remove_file(resumed.join("annotations.json")).unwrap();
    std::fs::remove_file(resumed.join("images/000002.png")).unwrap();
    std::fs::remove_file(resumed.join("images/000006.png")).unwrap();
    let summary = write_dataset(&s, &resumed, Existing::Resume, |_| {}).unwrap();
    assert_eq!((summary.written, summary.resumed), (7, 5));
    assert_eq!(files(&full), files(&resumed));
    // Resuming with other settings is refused.
    let other = spec("flight", 7, 6);
    let e = write_dataset(&other, &resumed, Existing::Resume, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("settings differ"), "{e}");
}

#[test]
fn a_non_empty_folder_is_refused_and_force_keeps_other_files() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("mine");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), b"user data").unwrap();
    let e = write_dataset(&spec("flight", 2, 1), &out, Existing::Refuse, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
    write_dataset(&spec("flight", 2, 1), &out, Existing::Force, |_| {}).unwrap();
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"user data");
    assert!(out.join("images/000001.png").is_file());
    let e = write_dataset(
        &spec("flight", 0, 1),
        &root.path().join("x"),
        Existing::Refuse,
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("count"), "{e}");
    let mut bad = spec("flight", 2, 1);
    bad.scenario.distance = [30.0, 3.0];
    let e = write_dataset(&bad, &root.path().join("y"), Existing::Refuse, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("field `distance`"), "{e}");
    let mut bad = spec("flight", 2, 1);
    bad.options.framing = Framing::Crop {
        size: 2,
        margin: 0.25,
    };
    assert!(write_dataset(&bad, &root.path().join("z"), Existing::Refuse, |_| {}).is_err());
}

#[test]
fn full_frames_carry_the_frame_camera() {
    let root = tempfile::tempdir().unwrap();
    let mut s = spec("platform", 1, 9);
    s.options.framing = Framing::FullFrame;
    s.options.grey = true;
    write_dataset(&s, root.path(), Existing::Refuse, |_| {}).unwrap();
    let d = Dataset::open(root.path()).unwrap();
    let image = &d.coco.images[0];
    assert_eq!((image.width, image.height), (1280, 960));
    assert_eq!(image.camera.as_ref().unwrap().cx, 639.5);
    let decoded = image::open(d.image_path(image)).unwrap();
    assert_eq!(decoded.color(), image::ColorType::L8);
}

#[test]
fn drogue_free_frames_have_images_and_no_annotations() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut s = spec("flight", 2, 4);
    s.options.framing = drogue_synth::Framing::FullFrame;
    s.drogue_free = true;
    let summary =
        drogue_synth::write_dataset(&s, dir.path(), drogue_synth::Existing::Refuse, |_| {})
            .expect("written");
    assert_eq!(summary.written, 2);
    let dataset = drogue_data::Dataset::open(dir.path()).expect("dataset");
    assert_eq!(dataset.coco.images.len(), 2);
    assert!(dataset.coco.annotations.is_empty());
    // Crops of a drogue-free scene make no sense and are refused.
    let mut crops = spec("flight", 2, 4);
    crops.drogue_free = true;
    assert!(crops.validate().is_err());
}

#[test]
fn docking_frames_clip_the_rim_at_the_stated_rate_and_keep_the_hub_inside() {
    let s = Scenario::preset("docking").unwrap();
    let camera = s.camera().unwrap();
    let geometry = s.drogue().unwrap();
    let [w, h] = camera.image_size().unwrap().map(f64::from);
    let margin = s.border * w.min(h);
    let inside = |x0: f64, y0: f64, x1: f64, y1: f64, m: f64| {
        x0 >= m && y0 >= m && x1 <= w - m && y1 <= h - m
    };
    let mut clipped = 0;
    let n = 80;
    for index in 0..n {
        let (scene, c) = s.sample(5, index).unwrap();
        assert!((1.0..=4.0).contains(&c.distance_m), "{}", c.distance_m);
        assert!(c.probe, "the probe is always in view");
        let p = DroguePose::new(scene.position, scene.axis)
            .unwrap()
            .project(&camera, &geometry, LandmarkScheme::MajorAxis)
            .unwrap();
        let b = p.bbox;
        let c = p.inner_ellipse.centre();
        let [hx, hy] = p.inner_ellipse.half_extents();
        assert!(
            inside(c.x - hx, c.y - hy, c.x + hx, c.y + hy, margin),
            "sample {index}: the hub leaves the frame"
        );
        if !inside(b.x, b.y, b.x + b.width, b.y + b.height, 0.0) {
            clipped += 1;
        } else {
            assert!(inside(b.x, b.y, b.x + b.width, b.y + b.height, margin));
        }
    }
    // 30 % of the frames, within the binomial spread of 80 draws.
    assert!((12..=36).contains(&clipped), "{clipped} of {n} clipped");
    // Crops of a rim past the frame's edge would show what the camera cannot see.
    let mut crops = spec("docking", 2, 4);
    crops.options.framing = Framing::Crop {
        size: 96,
        margin: 0.25,
    };
    let e = crops.validate().unwrap_err().to_string();
    assert!(e.contains("--full-frame"), "{e}");
    // A scenario file written before the field existed reads as no clipping.
    let mut old = serde_json::to_value(Scenario::preset("flight").unwrap()).unwrap();
    old.as_object_mut().unwrap().remove("clipped_probability");
    let read: Scenario = serde_json::from_value(old).unwrap();
    assert_eq!(read.clipped_probability, 0.0);
    let mut bad = Scenario::preset("docking").unwrap();
    bad.clipped_probability = 1.5;
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("clipped_probability")
    );
}
