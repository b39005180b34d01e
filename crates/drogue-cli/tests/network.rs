//! The network commands end to end: `train`, `eval`, `measure --image/--data`, the
//! experiments, and the shipped models.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{drogue, text};
use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `drogue ARGS --json`, which must succeed, and its output as one JSON value.
fn json_of(args: &[&str]) -> Value {
    let out = drogue(&[args, &["--json"]].concat());
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `drogue eval` of `model` on every image of `data`.
fn eval_all(data: &Path, model: &Path) -> Value {
    json_of(&[
        "eval",
        "--data",
        s(data),
        "--model",
        s(model),
        "--split",
        "all",
    ])
}

/// `drogue experiment landmarks` of `model` on every image of `data`, with a report.
fn experiment_landmarks(data: &Path, model: &Path, report: &Path) -> Value {
    json_of(&[
        "experiment",
        "landmarks",
        "--data",
        s(data),
        "--model",
        s(model),
        "--split",
        "all",
        "--report",
        s(report),
    ])
}

fn json_lines(bytes: &[u8]) -> Vec<Value> {
    text(bytes)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn shipped_platform_model_meets_the_targets_on_the_platform_sequence() {
    let root = tempfile::tempdir().unwrap();
    let sequence = root.path().join("sequence");
    let report = root.path().join("report");
    common::synth(
        &sequence,
        "--preset platform --platform-sequence --seed 1 --grey --scheme image-axis",
    );
    let v = json_of(&[
        "experiment",
        "platform",
        "--data",
        s(&sequence),
        "--report",
        s(&report),
    ]);
    assert_eq!(v["measurements"], 67);
    assert_eq!(v["failures"], 0);
    let error = |m: &str| v["average_relative_error"][m].as_f64().unwrap();
    // Issue targets: fused ≤ 0.75 %, fused < outer only < inner only.
    assert!(error("fused") <= 0.0075, "fused {}", error("fused"));
    assert!(error("fused") < error("outer_only"));
    assert!(error("outer_only") < error("inner_only"));
    assert!(error("martinez") > 2.0 * error("fused"));
    assert_eq!(v["orderings"][0]["holds"], true);
    // The breakdown by range splits the measurements: the close and the far errors
    // bracket the whole's (a mean of the two parts).
    assert_eq!(v["close_range_m"], 1.2);
    for m in ["fused", "joint_fit"] {
        let part = |key: &str| v[key][m].as_f64().unwrap();
        let (close, far) = (
            part("close_average_relative_error"),
            part("far_average_relative_error"),
        );
        assert!(
            close.min(far) <= error(m) && error(m) <= close.max(far),
            "{m}: {close} {far} {}",
            error(m)
        );
    }
    for f in [
        "index.html",
        "table4.md",
        "table4.csv",
        "fig8_relative.png",
        "fig8_relative.svg",
        "fig9_absolute.png",
        "fig10_threshold.png",
        "measurement_01_head-on.png",
    ] {
        assert!(report.join(f).is_file(), "{f} missing from the report");
    }
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("Table IV") && html.contains("measurement_01_head-on.png"));
}

#[test]
fn train_resume_eval_and_the_landmarks_experiment_on_a_tiny_set() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    let model = root.path().join("model");
    let report = root.path().join("report");
    common::synth(
        &data,
        "--preset flight --count 24 --seed 7 --grey --scheme image-axis",
    );
    let train = |iterations: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--data",
            s(&data),
            "--arch",
            "mpdcnn",
            "--iterations",
            iterations,
            "--batch",
            "8",
            "--validate-every",
            "2",
            "--seed",
            "3",
            "--out",
            s(&model),
        ];
        args.extend_from_slice(extra);
        drogue(&args)
    };
    let out = train("4", &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let record: Value =
        serde_json::from_slice(&std::fs::read(model.join("training.json")).unwrap()).unwrap();
    assert_eq!(record["steps_this_run"], 4);
    assert_eq!(record["seed"], 3);
    assert!(model.join("model.safetensors").is_file() && model.join("config.json").is_file());
    // The run's folder is not overwritten without --resume or --force.
    let out = train("6", &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("--resume"),
        "{}",
        text(&out.stderr)
    );
    let out = train("6", &["--resume"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let record: Value =
        serde_json::from_slice(&std::fs::read(model.join("training.json")).unwrap()).unwrap();
    assert_eq!(record["steps_this_run"], 2);
    assert_eq!(record["resumed_at_step"], 4);
    // A finished run is not resumed (nothing retrained, nothing rewritten)...
    let weights = std::fs::read(model.join("model.safetensors")).unwrap();
    let refused_and_untouched = |out: std::process::Output, why: &str| {
        assert_eq!(out.status.code(), Some(1));
        assert!(text(&out.stderr).contains(why), "{}", text(&out.stderr));
        assert_eq!(
            std::fs::read(model.join("model.safetensors")).unwrap(),
            weights
        );
    };
    refused_and_untouched(train("6", &["--resume"]), "finished");
    // ...and a model folder without a training state (a copy of a shipped model) has
    // nothing to resume: refused, not retrained from scratch.
    std::fs::remove_file(model.join("state.json")).unwrap();
    refused_and_untouched(train("8", &["--resume"]), "nothing to resume");

    let v = eval_all(&data, &model);
    let e = v["landmark_error"].as_f64().unwrap();
    assert!(e.is_finite() && e > 0.0);
    assert!(v["ellipse_error"].as_f64().unwrap().is_finite());
    assert_eq!(v["images"], 24);

    let v = experiment_landmarks(&data, &model, &report);
    let evaluation = &v["models"][0]["evaluation"];
    assert_eq!(evaluation["per_landmark"].as_array().unwrap().len(), 48);
    assert_eq!(evaluation["landmark_error"].as_f64().unwrap(), e);
    for f in [
        "index.html",
        "table2.md",
        "table3.csv",
        "conditions.md",
        "table2_per_landmark.png",
        "predicted.png",
    ] {
        assert!(report.join(f).is_file(), "{f} missing from the report");
    }

    // Fine-tuning the image-axis model on major-axis labels relabels them in the model's
    // scheme, and says so; the fine-tuned model keeps that scheme.
    let major = root.path().join("major");
    common::synth(&major, "--preset flight --count 8 --seed 8 --grey");
    let tuned = root.path().join("tuned");
    let out = drogue(&[
        "train",
        "--data",
        s(&major),
        "--fine-tune",
        s(&model),
        "--iterations",
        "2",
        "--batch",
        "4",
        "--out",
        s(&tuned),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("another scheme than image-axis"),
        "{}",
        text(&out.stderr)
    );
    let config: Value =
        serde_json::from_slice(&std::fs::read(tuned.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["scheme"], "image-axis", "{config}");
}

#[test]
fn lbf_trains_from_a_settings_file_resumes_and_is_evaluated() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    let model = root.path().join("lbf");
    common::synth(
        &data,
        "--preset flight --count 30 --seed 9 --grey --scheme image-axis",
    );
    let small = |stages: usize| {
        common::settings(
            root.path(),
            &format!("lbf{stages}.json"),
            &format!(
                r#"{{"stages": {stages}, "trees": 2, "depth": 2, "candidates": [20], "radii": [0.3, 0.2]}}"#
            ),
        )
    };
    let train = |config: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--data",
            s(&data),
            "--arch",
            "lbf",
            "--input",
            "32",
            "--config",
            config,
            "--seed",
            "2",
            "--out",
            s(&model),
        ];
        args.extend_from_slice(extra);
        drogue(&args)
    };
    let out = train(&small(1), &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = train(&small(2), &["--resume"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let record: Value =
        serde_json::from_slice(&std::fs::read(model.join("training.json")).unwrap()).unwrap();
    assert_eq!(record["stages"], 2);
    assert_eq!(record["errors_by_stage"].as_array().unwrap().len(), 3);
    let config: Value =
        serde_json::from_slice(&std::fs::read(model.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        (&config["arch"], &config["input"], &config["seed"]),
        (&"lbf".into(), &32.into(), &2.into())
    );

    // Evaluated beside a network like any model; a network's commands refuse it clearly.
    let v = eval_all(&data, &model);
    assert_eq!(v["models"][0]["evaluation"]["arch"], "lbf");
    let e = v["landmark_error"].as_f64().unwrap();
    assert!(e.is_finite() && e > 0.0 && e < 0.5, "{e}");
    let report = root.path().join("report");
    let v = experiment_landmarks(&data, &model, &report);
    assert_eq!(
        v["models"][0]["evaluation"]["landmark_error"]
            .as_f64()
            .unwrap(),
        e
    );
    assert!(report.join("predicted.png").is_file());
    common::refused(
        &drogue(&[
            "export",
            "--model",
            s(&model),
            "--onnx",
            s(&root.path().join("m.onnx")),
        ]),
        &["is an LBF model"],
    );

    // Network flags are refused for LBF, LBF's settings for a network, bad settings by field.
    common::refused(
        &train(&small(3), &["--resume", "--iterations", "5"]),
        &["--iterations", "--config"],
    );
    let bad = common::settings(root.path(), "bad.json", r#"{"depth": 0}"#);
    common::refused(&train(&bad, &["--force"]), &["bad.json", "depth"]);
    let typo = common::settings(root.path(), "typo.json", r#"{"treez": 3}"#);
    common::refused(&train(&typo, &["--force"]), &["typo.json", "treez"]);
    common::refused(
        &drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            "sc1",
            "--config",
            &small(1),
            "--out",
            s(&root.path().join("sc1")),
        ]),
        &["--config", "LBF"],
    );
}

#[test]
fn the_cascaded_cnn_trains_from_a_settings_file_and_is_evaluated() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    common::synth(
        &data,
        "--preset flight --count 20 --seed 10 --grey --scheme image-axis",
    );
    let config = common::settings(
        root.path(),
        "cascade.json",
        r#"{"level1_iterations": 3, "batch": 4, "levels": [{"patch": 0.34, "shift": 0.05, "iterations": 2}]}"#,
    );
    // Both cascades from the same settings, each under its own name.
    for arch in ["cascnn", "casfcn"] {
        let model = root.path().join(arch);
        let out = drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            arch,
            "--input",
            "48",
            "--config",
            &config,
            "--out",
            s(&model),
        ]);
        assert!(out.status.success(), "{arch}: {}", text(&out.stderr));
        let record: Value =
            serde_json::from_slice(&std::fs::read(model.join("training.json")).unwrap()).unwrap();
        assert_eq!(
            (record["arch"].as_str(), record["levels"].as_u64()),
            (Some(arch), Some(2))
        );
        assert!(model.join("level1/model.safetensors").is_file());
        let v = eval_all(&data, &model);
        assert_eq!(v["models"][0]["evaluation"]["arch"], arch);
        assert!(v["landmark_error"].as_f64().unwrap().is_finite());
    }
    // Its parts are not methods of their own; a bad level names its field.
    common::refused(
        &drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            "cascnn-patch",
            "--out",
            s(&root.path().join("p")),
        ]),
        &["--arch cascnn"],
    );
    let bad = common::settings(
        root.path(),
        "bad.json",
        r#"{"levels": [{"patch": 0.3, "shift": 0.2, "iterations": 2}]}"#,
    );
    common::refused(
        &drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            "cascnn",
            "--config",
            &bad,
            "--out",
            s(&root.path().join("q")),
        ]),
        &["bad.json", "levels[0].shift"],
    );
    common::refused(
        &drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            "casfcn-patch",
            "--out",
            s(&root.path().join("r")),
        ]),
        &["--arch casfcn"],
    );
    // Settings naming the other cascade: refused, not silently overridden.
    let other = common::settings(root.path(), "other.json", r#"{"arch": "casfcn"}"#);
    common::refused(
        &drogue(&[
            "train",
            "--data",
            s(&data),
            "--arch",
            "cascnn",
            "--config",
            &other,
            "--out",
            s(&root.path().join("t")),
        ]),
        &["other.json", "casfcn"],
    );
}

#[test]
fn measure_images_reports_bad_ones_and_measures_the_rest() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("frames");
    let annotated = root.path().join("annotated");
    common::synth(
        &data,
        "--preset platform --count 2 --seed 11 --full-frame --grey",
    );
    let coco: Value =
        serde_json::from_slice(&std::fs::read(data.join("annotations.json")).unwrap()).unwrap();
    let bbox = |i: usize| -> Vec<f64> {
        coco["annotations"][i]["bbox"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let truth: Vec<f64> = coco["annotations"][0]["drogue"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let b0 = bbox(0);
    let b1 = bbox(1);
    // The second frame's box moved to an empty part of the frame.
    let empty = if b1[0] > 640.0 {
        [b1[0] - 2.0 * b1[2], b1[1], b1[2], b1[3]]
    } else {
        [b1[0] + 2.0 * b1[2], b1[1], b1[2], b1[3]]
    };
    let boxes = data.join("boxes.jsonl");
    std::fs::write(
        &boxes,
        format!(
            "{}\n{}\n{}\n",
            serde_json::json!({"image": "images/000000.png", "bbox": b0}),
            serde_json::json!({"image": "images/missing.png", "bbox": b0}),
            serde_json::json!({"image": "images/000001.png", "bbox": empty}),
        ) + &format!(
            "{}\nnot json\n{}\n",
            serde_json::json!({"image": "other/000000.png", "bbox": b0}),
            serde_json::json!({"image": 5, "bbox": b0}),
        ),
    )
    .unwrap();
    // The same file name in another folder: drawn beside the first, not over it.
    std::fs::create_dir_all(data.join("other")).unwrap();
    std::fs::copy(
        data.join("images/000000.png"),
        data.join("other/000000.png"),
    )
    .unwrap();
    let geometry = repo().join("samples/platform_drogue.json");
    let model = repo().join("models/mpdcnn-platform");
    let measure = |extra: &[&str]| {
        let mut args = vec![
            "measure",
            "--boxes",
            s(&boxes),
            "--geometry",
            s(&geometry),
            "--model",
            s(&model),
            "--json",
        ];
        args.extend_from_slice(extra);
        drogue(&args)
    };
    let out = measure(&["--annotate", s(&annotated)]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(!text(&out.stderr).contains("panicked"));
    let lines = json_lines(&out.stdout);
    // Every line is reported: a line that is not JSON, or names no image, is an error
    // record of its own naming the file and line, and the others are measured.
    assert_eq!(lines.len(), 6);
    let error_of = |k: usize| lines[k]["error"].as_str().unwrap_or_default().to_string();
    assert!(
        error_of(4).contains("boxes.jsonl:5: not JSON"),
        "{}",
        lines[4]
    );
    assert!(
        error_of(5).contains("boxes.jsonl:6: field `image`"),
        "{}",
        lines[5]
    );
    let p: Vec<f64> = lines[0]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let relative = (0..3).map(|k| (p[k] - truth[k]).abs()).sum::<f64>() / 3.0 / truth[2];
    assert!(relative < 0.03, "relative error {relative}");
    assert!(lines[1]["error"].as_str().unwrap().contains("cannot read"));
    assert!(
        lines[2]["error"].as_str().unwrap().contains("no drogue"),
        "{}",
        lines[2]
    );
    assert!(annotated.join("000000_measured.png").is_file());
    assert!(annotated.join("000000_measured_2.png").is_file());
    assert!(
        text(&out.stderr).contains("name was taken"),
        "{}",
        text(&out.stderr)
    );
    // The annotation folder is not written into again without --force.
    let out = measure(&["--annotate", s(&annotated)]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("--force"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_corrupt_model_is_a_clear_error() {
    let root = tempfile::tempdir().unwrap();
    let model = root.path().join("broken");
    std::fs::create_dir_all(&model).unwrap();
    let shipped = repo().join("models/mpdcnn");
    std::fs::copy(shipped.join("config.json"), model.join("config.json")).unwrap();
    let weights = std::fs::read(shipped.join("model.safetensors")).unwrap();
    std::fs::write(
        model.join("model.safetensors"),
        &weights[..weights.len() / 2],
    )
    .unwrap();
    let out = drogue(&[
        "measure",
        "--image",
        s(&repo().join("docs/images/platform_sequence.jpg")),
        "--boxes",
        "10,10,80,80",
        "--model",
        s(&model),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("model.safetensors"), "{stderr}");
}

/// A box on no drogue is refused by the no-drogue check, and measured as a drogue with
/// `"drogue_check": false`; one box for several images, and a file of boxes read with the
/// same flag.
#[test]
fn the_no_drogue_check_is_a_setting_and_boxes_are_one_flag() {
    let dir = tempfile::tempdir().unwrap();
    let image = repo().join("docs/images/platform_sequence.jpg");
    let img = s(&image);
    // A corner of the contact sheet, far from any drogue's rim.
    let run = |extra: &[&str]| {
        let mut args = vec![
            "measure",
            "--image",
            img,
            img,
            "--boxes",
            "2,2,40,40",
            "--json",
        ];
        args.extend_from_slice(extra);
        drogue(&args)
    };
    let checked = run(&[]);
    assert_eq!(checked.status.code(), Some(1), "{}", text(&checked.stderr));
    let records = json_lines(&checked.stdout);
    assert_eq!(records.len(), 2, "one record per image");
    assert!(
        records
            .iter()
            .all(|r| r["error"].as_str().is_some_and(|e| e.contains("no drogue"))),
        "{records:?}"
    );
    let off = common::settings(dir.path(), "off.json", r#"{"drogue_check": false}"#);
    let unchecked = run(&["--config", &off]);
    assert!(unchecked.status.success(), "{}", text(&unchecked.stderr));
    let records = json_lines(&unchecked.stdout);
    assert_eq!(records.len(), 2);
    assert!(
        records.iter().all(|r| r["position"].is_array()),
        "{records:?}"
    );
    // The same box from a file of boxes.
    let file = dir.path().join("boxes.jsonl");
    std::fs::write(
        &file,
        format!("{{\"image\": {:?}, \"bbox\": [2, 2, 40, 40]}}\n", img),
    )
    .unwrap();
    let out = drogue(&["measure", "--boxes", s(&file), "--json", "--config", &off]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let from_file = json_lines(&out.stdout);
    assert_eq!(from_file.len(), 1);
    assert_eq!(from_file[0]["position"], records[0]["position"]);
    // A malformed box is refused by the parser, naming what it expected.
    let out = drogue(&["measure", "--image", img, "--boxes", "1,2,3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("4 numbers"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn bench_reports_every_stage_and_says_which_engines_it_skipped() {
    let out = drogue(&["bench", "--runs", "5", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["landmark_net_crops_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["pipeline_frames_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(v["stages"].as_array().unwrap().len(), 8);
    for key in [
        "contour_refinement_us",
        "joint_fit_us",
        "joint_fit_landmarks_us",
    ] {
        assert!(v[key].as_f64().is_some_and(|t| t > 0.0), "{key}: {v}");
    }
    assert_eq!(v["threads"].as_array().unwrap().len(), 2);
    // This build has no tract: the figure is null and the reason is given.
    if v["tract_crops_per_s"].is_null() {
        assert!(v["tract"].as_str().unwrap().contains("--features tract"));
    }
    // A model that does not predict all 48 landmarks is refused clearly.
    let dir = tempfile::tempdir().unwrap();
    let sc1 = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(
        drogue_landmarks::Arch::Sc1,
    ))
    .unwrap();
    drogue_landmarks::save_model(&sc1, dir.path()).unwrap();
    let out = drogue(&["bench", "--runs", "5", "--model", s(dir.path())]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("all 48"),
        "{}",
        text(&out.stderr)
    );
}
