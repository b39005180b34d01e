//! Sequence datasets on disk: time order, timestamps, exact truth, determinism, resume.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_data::{CameraSpec, Dataset};
use drogue_synth::{
    Existing, Framing, SampleOptions, Scenario, SequenceRun, SequenceSpec, write_sequence,
};

/// The flight scenario seen by a 320×240 camera with the same field of view, and the
/// flight sequence's last `frames` frames' worth of approach in `frames` frames.
fn small_run(frames: u64, seed: u64) -> SequenceRun {
    let mut scenario = Scenario::preset("flight").unwrap();
    scenario.camera = CameraSpec {
        fx: 1333.333 / 4.0,
        fy: 1333.333 / 4.0,
        cx: 159.5,
        cy: 119.5,
        distortion: None,
        width: Some(320),
        height: Some(240),
    };
    SequenceRun {
        scenario,
        sequence: SequenceSpec {
            frames,
            fps: 10.0,
            ..SequenceSpec::default()
        },
        seed,
        options: SampleOptions {
            framing: Framing::FullFrame,
            supersampling: 2,
            ..SampleOptions::default()
        },
    }
}

fn files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["", "images"] {
        let mut entries: Vec<_> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect();
        entries.sort();
        for p in entries {
            out.push((
                p.strip_prefix(dir).unwrap().display().to_string(),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn a_sequence_is_written_in_time_order_with_timestamps_and_truth() {
    let root = tempfile::tempdir().unwrap();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let run = small_run(5, 9);
    let summary = write_sequence(&run, &a, Existing::Refuse, |_| {}).unwrap();
    assert_eq!((summary.written, summary.resumed), (5, 0));
    assert!(summary.failures.is_empty(), "{:?}", summary.failures);
    let data = Dataset::open(&a).unwrap();
    let coco = &data.coco;
    assert_eq!(coco.images.len(), 5);
    assert_eq!(coco.annotations.len(), 5);
    assert_eq!(coco.info["fps"], 10.0);
    assert_eq!(coco.info["sequence"]["frames"], 5);
    let trajectory = run.sequence.trajectory(9).unwrap();
    let mut last_distance = f64::INFINITY;
    for (k, image) in coco.images.iter().enumerate() {
        assert_eq!(image.frame, Some(k as u64));
        // (JSON's decimal text reads back within an ulp.)
        assert!((image.timestamp.unwrap() - k as f64 / 10.0).abs() < 1e-12);
        assert_eq!(image.file_name, format!("images/{k:06}.png"));
        assert_eq!((image.width, image.height), (320, 240));
        let a = &coco.annotations[k];
        assert_eq!(a.image_id, image.id);
        let truth = a.drogue.as_ref().unwrap();
        let pose = trajectory.at(k as u64);
        let position = drogue_geometry::nalgebra::Vector3::from(truth.position);
        assert!((position - pose.position).norm() < 1e-12);
        let time = a.extra["sequence"]["time"].as_f64().unwrap();
        assert!((time - k as f64 / 10.0).abs() < 1e-12);
        let distance = a.conditions.as_ref().unwrap()["distance_m"]
            .as_f64()
            .unwrap();
        assert!(distance < last_distance);
        last_distance = distance;
        // The labels are the exact projection through the image's camera.
        let camera = image.camera.as_ref().unwrap().to_camera().unwrap();
        let projected = drogue_geometry::DroguePose::new(pose.position, pose.axis)
            .unwrap()
            .project(
                &camera,
                &run.scenario.drogue().unwrap(),
                drogue_geometry::LandmarkScheme::MajorAxis,
            )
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
            assert!((p - q).norm() < 1e-9);
        }
    }
    // The same run gives the same bytes; an interrupted one resumes to the same files.
    write_sequence(&run, &b, Existing::Refuse, |_| {}).unwrap();
    assert_eq!(files(&a), files(&b));
    std::fs::remove_file(b.join("images/000003.png")).unwrap();
    std::fs::remove_file(b.join("annotations.json")).unwrap();
    let resumed = write_sequence(&run, &b, Existing::Resume, |_| {}).unwrap();
    assert_eq!(resumed.resumed, 4);
    assert_eq!(files(&a), files(&b));
    // Resuming with other settings is refused.
    let e = write_sequence(&small_run(6, 9), &b, Existing::Resume, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("settings differ"), "{e}");
}
