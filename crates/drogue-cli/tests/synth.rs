//! `drogue synth` and `drogue show` end to end, and their refusals.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{drogue, text};

#[test]
fn synth_then_show_makes_images_annotations_and_a_contact_sheet() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    let shown = root.path().join("shown");
    let out = common::synth(&data, "--preset hard --count 4 --seed 3");
    assert!(text(&out.stderr).contains("wrote 4 samples"));
    for i in 0..4 {
        assert!(data.join(format!("images/{i:06}.png")).is_file());
    }
    let coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("annotations.json")).unwrap()).unwrap();
    assert_eq!(coco["annotations"].as_array().unwrap().len(), 4);
    assert_eq!(
        coco["categories"][0]["keypoints"].as_array().unwrap().len(),
        48
    );
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        shown.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sheet = image::open(shown.join("contact_sheet.png")).unwrap();
    assert!(sheet.width() > 400);
    let drawn = image::open(shown.join("images/000000.png")).unwrap();
    assert_eq!(drawn.width(), 96 * 4, "small crops are drawn at 4×");
    // Running again into the same folders is refused without --force.
    let out = drogue(&[
        "synth",
        "--preset",
        "hard",
        "--count",
        "4",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("not empty"),
        "{}",
        text(&out.stderr)
    );
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        shown.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        shown.to_str().unwrap(),
        "--force",
    ]);
    assert!(out.status.success());
    // An image named by an absolute path (as COCO exports often are) is drawn inside
    // --out, never over the source image; a sheet name that leaves --out is refused.
    let annotations = data.join("annotations.json");
    let mut coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&annotations).unwrap()).unwrap();
    let source = std::fs::canonicalize(data.join("images/000000.png")).unwrap();
    coco["images"][0]["file_name"] = source.to_string_lossy().into_owned().into();
    std::fs::write(&annotations, serde_json::to_vec(&coco).unwrap()).unwrap();
    let before = std::fs::read(&source).unwrap();
    let shown2 = root.path().join("shown2");
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        shown2.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(shown2.join("000000.png").is_file());
    assert_eq!(std::fs::read(&source).unwrap(), before);
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        root.path().join("shown3").to_str().unwrap(),
        "--sheet",
        "../sheet.png",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("--sheet"),
        "{}",
        text(&out.stderr)
    );
    assert!(!root.path().join("sheet.png").exists());
}

#[test]
fn bad_requests_are_refused_clearly() {
    let root = tempfile::tempdir().unwrap();
    let out_dir = root.path().join("x");
    let o = out_dir.to_str().unwrap();
    let cases: [(&[&str], i32, &str); 6] = [
        (
            &["synth", "--preset", "night", "--count", "2", "--out", o],
            1,
            "unknown preset `night` (expected one of: flight, platform, hard, docking)",
        ),
        (
            &["synth", "--preset", "docking", "--count", "2", "--out", o],
            1,
            "render it with --full-frame",
        ),
        (
            &["synth", "--preset", "flight", "--count", "0", "--out", o],
            2,
            "--count",
        ),
        (
            &[
                "synth", "--preset", "flight", "--count", "2", "--out", o, "--crop", "3",
            ],
            1,
            "crop size 3",
        ),
        (
            &[
                "synth", "--preset", "flight", "--count", "2", "--out", o, "--scheme", "spiral",
            ],
            2,
            "unknown landmark scheme",
        ),
        (&["synth", "--preset", "flight", "--count", "2"], 2, "--out"),
    ];
    for (args, code, expected) in cases {
        let out = drogue(args);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"));
    }
    // A user scenario with min > max names the field.
    let preset = drogue(&["synth", "--print-preset", "flight"]);
    let mut scenario: serde_json::Value = serde_json::from_slice(&preset.stdout).unwrap();
    scenario["tilt"] = serde_json::json!([40.0, 10.0]);
    let config = root.path().join("scenario.json");
    std::fs::write(&config, scenario.to_string()).unwrap();
    let out = drogue(&[
        "synth",
        "--config",
        config.to_str().unwrap(),
        "--count",
        "2",
        "--out",
        o,
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("field `tilt`"),
        "{}",
        text(&out.stderr)
    );
    // A dataset whose annotations name a missing image.
    let data = root.path().join("data");
    assert!(
        drogue(&[
            "synth",
            "--preset",
            "flight",
            "--count",
            "2",
            "--out",
            data.to_str().unwrap()
        ])
        .status
        .success()
    );
    std::fs::remove_file(data.join("images/000001.png")).unwrap();
    let out = drogue(&[
        "show",
        data.to_str().unwrap(),
        "--out",
        root.path().join("s").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("image 2 (images/000001.png) left out: its file"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn the_platform_sequence_records_the_robot_chain() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("platform");
    common::synth(
        &data,
        "--preset platform --platform-sequence --count 4 --crop 64 --seed 2",
    );
    let coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("annotations.json")).unwrap()).unwrap();
    let annotations = coco["annotations"].as_array().unwrap();
    assert_eq!(annotations.len(), 4);
    for (k, a) in annotations.iter().enumerate() {
        let p = &a["platform"];
        assert_eq!(p["measurement"], k as u64 + 1);
        let reference: Vec<f64> = p["reference_position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let truth: Vec<f64> = a["drogue"]["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let d: f64 = reference
            .iter()
            .zip(&truth)
            .map(|(r, t)| (r - t).powi(2))
            .sum::<f64>()
            .sqrt();
        // The default hand-eye error (0.2°, 1 mm) moves the reference by millimetres.
        assert!(d > 1e-5 && d < 0.02, "measurement {k}: {d} m");
        assert_eq!(p["base1_from_drogue"].as_array().unwrap().len(), 4);
    }
    let out = drogue(&[
        "synth",
        "--preset",
        "platform",
        "--hand-eye-rotation",
        "0.5",
        "--count",
        "1",
        "--out",
        root.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "--hand-eye-rotation needs --platform-sequence"
    );
}

#[test]
fn a_sequence_is_rendered_in_time_order_with_timestamps() {
    let root = tempfile::tempdir().unwrap();
    // The flight scenario through a 320×240 camera of the same field of view (fast).
    let preset = drogue(&["synth", "--print-preset", "flight"]);
    let mut scenario: serde_json::Value = serde_json::from_slice(&preset.stdout).unwrap();
    scenario["camera"] = serde_json::json!({
        "fx": 333.33, "fy": 333.33, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240
    });
    let config = root.path().join("scenario.json");
    std::fs::write(&config, scenario.to_string()).unwrap();
    let printed = drogue(&["synth", "--print-sequence", "flight"]);
    assert!(printed.status.success());
    let mut sequence: serde_json::Value = serde_json::from_slice(&printed.stdout).unwrap();
    assert_eq!(sequence["fps"], 30.0);
    assert_eq!(sequence["frames"], 300);
    sequence["swing_lateral"] = serde_json::json!(0.2);
    let sequence_file = root.path().join("sequence.json");
    std::fs::write(&sequence_file, sequence.to_string()).unwrap();
    let data = root.path().join("approach");
    let args = |dir: &std::path::Path| {
        vec![
            "synth".to_string(),
            "--sequence".into(),
            "--config".into(),
            config.display().to_string(),
            "--sequence-config".into(),
            sequence_file.display().to_string(),
            "--frames".into(),
            "4".into(),
            "--fps".into(),
            "2".into(),
            "--seed".into(),
            "5".into(),
            "--supersampling".into(),
            "2".into(),
            "--out".into(),
            dir.display().to_string(),
        ]
    };
    let run = |a: Vec<String>| drogue(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let out = run(args(&data));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("wrote 4 frames"),
        "{}",
        text(&out.stderr)
    );
    let dataset = drogue_data::Dataset::open(&data).unwrap();
    let coco = &dataset.coco;
    assert_eq!(coco.images.len(), 4);
    assert_eq!(coco.annotations.len(), 4);
    assert_eq!(coco.info["sequence"]["swing_lateral"], 0.2);
    let mut last = f64::INFINITY;
    for (k, image) in coco.images.iter().enumerate() {
        assert_eq!(image.frame, Some(k as u64));
        assert!((image.timestamp.unwrap() - k as f64 / 2.0).abs() < 1e-12);
        assert_eq!(image.file_name, format!("images/{k:06}.png"));
        assert_eq!((image.width, image.height), (320, 240));
        let a = &coco.annotations[k];
        assert_eq!(a.image_id, image.id);
        assert_eq!(a.keypoints.len(), 144);
        let z = a.drogue.as_ref().unwrap().position[2];
        assert!(z < last, "frame {k}: {z}");
        last = z;
        assert!(a.extra["sequence"]["velocity"].is_array());
    }
    assert!(last < 3.5, "the last frame is at contact: {last}");
    // Deterministic: the same command into another folder gives the same bytes.
    let again = root.path().join("again");
    assert!(run(args(&again)).status.success());
    for name in [
        "annotations.json",
        "synth.json",
        "images/000000.png",
        "images/000003.png",
    ] {
        assert_eq!(
            std::fs::read(data.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }
    // Conflicting and bad requests.
    let o = root.path().join("x");
    let o = o.to_str().unwrap();
    let cases: [(&[&str], i32, &str); 4] = [
        (
            &[
                "synth",
                "--preset",
                "flight",
                "--sequence",
                "--platform-sequence",
                "--out",
                o,
            ],
            2,
            "--platform-sequence",
        ),
        (
            &[
                "synth",
                "--preset",
                "flight",
                "--sequence",
                "--count",
                "3",
                "--out",
                o,
            ],
            2,
            "--count",
        ),
        (
            &["synth", "--preset", "flight", "--frames", "3", "--out", o],
            2,
            "--sequence",
        ),
        (
            &[
                "synth",
                "--preset",
                "flight",
                "--sequence",
                "--fps",
                "0",
                "--out",
                o,
            ],
            1,
            "field `fps`",
        ),
    ];
    for (args, code, expected) in cases {
        let out = drogue(args);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
    let out = drogue(&["synth", "--print-sequence", "night"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains("unknown sequence preset `night`"));
}
