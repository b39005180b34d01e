//! `drogue label`: clicked contour points or ellipses become the 48 landmarks.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

use drogue_data::CocoDataset;
use drogue_geometry::Ellipse;
use drogue_geometry::nalgebra::Point2;

fn clicks(e: &Ellipse, ts: &[f64]) -> serde_json::Value {
    serde_json::json!(
        ts.iter()
            .map(|t| {
                let p = e.point_at_parameter(*t);
                [p.x, p.y]
            })
            .collect::<Vec<_>>()
    )
}

#[test]
fn clicked_contours_are_labelled_and_bad_ones_reported() {
    let hub = Ellipse::new(Point2::new(300.0, 200.0), 30.0, 24.0, 0.3).unwrap();
    let rim = Ellipse::new(Point2::new(302.0, 198.0), 80.0, 66.0, 0.25).unwrap();
    let ts = [0.1, 1.0, 2.1, 3.0, 4.2, 5.5];
    let coco = serde_json::json!({
        "images": [{"id": 1, "file_name": "a.png", "width": 640, "height": 480}],
        "categories": [{"id": 1, "name": "drogue", "keypoints": []}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 1, "contours": {"inner": clicks(&hub, &ts), "outer": clicks(&rim, &ts)}},
            {"id": 2, "image_id": 1, "category_id": 1, "contours": {"inner": clicks(&hub, &ts[..3]), "outer": clicks(&rim, &ts)}},
            {"id": 3, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4], "ellipses": {
                "inner": {"centre": [300, 200], "semi_major": 30, "semi_minor": 24, "angle_deg": 10},
                "outer": {"centre": [300, 200], "semi_major": 80, "semi_minor": 66, "angle_deg": 10}}},
            {"id": 4, "image_id": 1, "category_id": 1}
        ]
    });
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("clicks.json");
    let output = dir.path().join("labelled.json");
    std::fs::write(&input, coco.to_string()).unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_drogue"))
            .args([
                "label",
                "--input",
                input.to_str().unwrap(),
                "--out",
                output.to_str().unwrap(),
                "--scheme",
                "image-axis",
            ])
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("annotation 2 (image 1): contours.inner: 5 distinct points needed, got 3"),
        "{stderr}"
    );
    assert!(
        stderr.contains("annotation 4 (image 1): neither"),
        "{stderr}"
    );
    let labelled: CocoDataset = serde_json::from_slice(&std::fs::read(&output).unwrap()).unwrap();
    assert_eq!(
        labelled
            .annotations
            .iter()
            .map(|a| a.id)
            .collect::<Vec<_>>(),
        [1, 3]
    );
    let first = &labelled.annotations[0];
    let l = first.labelled_landmarks().unwrap();
    for p in l.landmarks.inner() {
        assert!(hub.distance_to(*p) < 1e-6);
    }
    for p in l.landmarks.outer() {
        assert!(rim.distance_to(*p) < 1e-6);
    }
    // image-axis: landmark 1 straight to the right (+u) of the ellipse centre.
    assert!((l.landmarks.outer()[0].y - rim.centre().y).abs() < 1e-6);
    let [x, _, w, _] = first.bbox;
    assert!(
        (x + w / 2.0 - rim.centre().x).abs() < 1e-6,
        "box from the rim ellipse"
    );
    assert_eq!(
        labelled.annotations[1].bbox,
        [1.0, 2.0, 3.0, 4.0],
        "a given box is kept"
    );
    // The output is not replaced without --force.
    let again = run(&[]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists"));
    assert_eq!(
        run(&["--force", "--robust"]).status.code(),
        Some(1),
        "annotations 2 and 4 still fail"
    );
}

/// The worked example of docs/SYNTH.md: the same drogue (platform seed 601, frame 0) drawn
/// in CVAT, in Label Studio and as COCO polygons gives the same landmarks as its exact
/// ellipses, and what does not fit is left out with a note.
#[test]
fn labels_from_cvat_label_studio_and_coco_polygons_match_the_exact_ellipses() {
    let samples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../samples/labels");
    let dir = tempfile::tempdir().unwrap();
    // The exact ellipses the samples were drawn from (centre-based pixels).
    let hub = ([713.4993388487816, 315.2819215778818], 32.739273791134984);
    let rim = ([712.2225335745943, 306.69545895502483], 86.23973063432273);
    for file in ["cvat.xml", "label_studio.json", "coco_polygons.json"] {
        let out = dir.path().join(format!("{file}.labelled.json"));
        let run = Command::new(env!("CARGO_BIN_EXE_drogue"))
            .args(["label", "--input"])
            .arg(samples.join(file))
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "{file}: {stderr}");
        assert!(
            stderr.contains("read as") && stderr.contains("1 drogue(s)"),
            "{stderr}"
        );
        let coco: CocoDataset =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert!(coco.images[0].file_name.ends_with("frame_0001.png"));
        let a = &coco.annotations[0];
        assert_eq!(a.keypoints.len(), 144, "{file}");
        let e = a.ellipses.unwrap();
        for (got, (centre, semi_major)) in [(e.inner, hub), (e.outer, rim)] {
            let off = (got.centre[0] - centre[0]).hypot(got.centre[1] - centre[1]);
            // The samples round to 0.001 px (CVAT) or 1e-5 % (Label Studio).
            assert!(off < 0.01, "{file}: centre {off} px off");
            assert!(
                (got.semi_major - semi_major).abs() < 0.01,
                "{file}: {got:?}"
            );
        }
    }
    // A CVAT file with one contour missing: nothing to label, a note, a non-zero exit.
    let half = dir.path().join("half.xml");
    std::fs::write(
        &half,
        r#"<annotations><image id="0" name="a.png" width="64" height="48">
             <ellipse label="hub" cx="30" cy="20" rx="5" ry="4"/></image></annotations>"#,
    )
    .unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_drogue"))
        .args(["label", "--input"])
        .arg(&half)
        .arg("--out")
        .arg(dir.path().join("half.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("a.png: 1 hub and 0 rim shape(s)"),
        "{stderr}"
    );
    assert!(stderr.contains("0 drogue(s)"), "{stderr}");
    assert_eq!(run.status.code(), Some(1), "{stderr}");
}
