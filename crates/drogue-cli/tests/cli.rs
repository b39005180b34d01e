//! The `drogue` command end to end: the shipped sample, JSON output, and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{drogue, text};

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use drogue_data::{ErrorRecord, MeasurementRecord};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sample(name: &str) -> String {
    repo()
        .join("samples")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn assert_no_panic(out: &Output) {
    let stderr = text(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn the_readme_sample_is_measured_with_a_summary() {
    let out = drogue(&["measure", "--landmarks", &sample("landmarks.jsonl")]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("measured 12 of 12 frames"), "{stdout}");
    for method in [
        "fused (eq. 11)",
        "inner only",
        "outer only (eq. 9)",
        "Martinez [3]",
        "Yin [37]",
        "joint fit",
        "reported (position)",
    ] {
        assert!(stdout.contains(method), "{method} missing from\n{stdout}");
    }
    assert!(stdout.contains("close-tilt-30"));
}

#[test]
fn json_output_has_one_record_per_frame_with_errors_against_the_truth() {
    let out = drogue(&[
        "measure",
        "--landmarks",
        &sample("landmarks.jsonl"),
        "--camera",
        &sample("camera_info.yaml"),
        "--geometry",
        &sample("drogue.json"),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records: Vec<MeasurementRecord> = text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a measurement record"))
        .collect();
    assert_eq!(records.len(), 12);
    assert_eq!(records[0].id, serde_json::Value::from("far-head-on"));
    for r in &records {
        let errors = r.errors.as_ref().expect("the sample has ground truth");
        // Half-pixel noise: within a few percent at 25 m, and always far better than 10 %.
        assert!(
            errors.fused.average_relative < 0.02,
            "{}: {:?}",
            r.id,
            errors.fused
        );
        assert!(r.position.iter().all(|v| v.is_finite()));
        assert!(["average", "inner", "outer"].contains(&r.fusion.name()));
        assert!(r.inner_position.is_some() && r.inner_from_outer.is_some());
    }
    // The close, tilted frames are decided by the rim (e1 is large there).
    let close = records
        .iter()
        .find(|r| r.id == "close-tilt-30")
        .expect("frame");
    assert_eq!(close.fusion.name(), "outer");
    assert!(close.errors.as_ref().expect("truth").fused.euclidean_mm < 20.0);
}

/// A settings file (`--config`) naming only what it changes, in a temporary folder.
fn settings(dir: &Path, json: &str) -> String {
    let path = dir.join("settings.json");
    std::fs::write(&path, json).expect("write the settings");
    path.to_string_lossy().into_owned()
}

#[test]
fn threshold_zero_never_averages() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let config = settings(dir.path(), r#"{"measurement": {"threshold_px": 0}}"#);
    let out = drogue(&[
        "measure",
        "--landmarks",
        &sample("landmarks.jsonl"),
        "--config",
        &config,
        "--json",
    ]);
    assert!(out.status.success());
    for line in text(&out.stdout).lines() {
        let r: MeasurementRecord = serde_json::from_str(line).expect("record");
        assert_ne!(r.fusion.name(), "average");
    }
}

/// A landmark file whose lines are the sample's first line, broken in different ways.
fn broken_file(dir: &Path) -> PathBuf {
    let good = std::fs::read_to_string(sample("landmarks.jsonl"))
        .expect("sample")
        .lines()
        .next()
        .expect("a line")
        .to_string();
    let value: serde_json::Value = serde_json::from_str(&good).expect("json");
    let with = |key: &str, v: serde_json::Value| {
        let mut x = value.clone();
        x[key] = v;
        x.to_string()
    };
    let collinear: Vec<[f64; 2]> = (0..16).map(|i| [i as f64, 2.0 * i as f64]).collect();
    let repeated: Vec<[f64; 2]> = (0..32).map(|i| [(i % 3) as f64, 5.0]).collect();
    let lines = [
        good.clone(),
        "{\"id\": \"truncated\", \"bbox\": [1, 2,".to_string(),
        with(
            "inner",
            serde_json::json!(value["inner"].as_array().expect("inner")[..15]),
        ),
        with("bbox", serde_json::json!([10, 10, -5, 20])),
        with("inner", serde_json::json!(collinear)),
        {
            let mut x = value.clone();
            x["inner"] = serde_json::json!(collinear);
            x["outer"] = serde_json::json!(repeated);
            x.to_string()
        },
        with("outer", serde_json::json!("not points")),
        good.replacen("639", "1e999", 1),
        good,
    ];
    let path = dir.join("frames.jsonl");
    std::fs::write(&path, lines.join("\n")).expect("write");
    path
}

#[test]
fn bad_lines_give_error_records_and_the_rest_are_measured() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = broken_file(dir.path());
    let out = drogue(&["measure", "--landmarks", &path.to_string_lossy(), "--json"]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(1), "some frames failed");
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 9);
    let measured: Vec<MeasurementRecord> = lines
        .iter()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let errors: Vec<ErrorRecord> = lines
        .iter()
        .filter(|l| l.contains("\"error\""))
        .map(|l| serde_json::from_str(l).expect("error record"))
        .collect();
    // Lines 1 and 9 are good; line 5 (collinear hub) is measured from the rim alone.
    assert_eq!(measured.len(), 3, "{stdout}");
    let fallback = measured
        .iter()
        .find(|r| r.fusion.name() == "outer-fallback")
        .expect("fallback frame");
    assert!(
        fallback
            .inner_failure
            .as_deref()
            .unwrap_or("")
            .contains("collinear")
    );
    assert!(
        fallback
            .notes
            .iter()
            .any(|n| n.contains("inner hub unusable"))
    );
    let line_error = |line: usize| -> String {
        errors
            .iter()
            .find(|e| e.line == Some(line))
            .map(|e| e.error.clone())
            .unwrap_or_default()
    };
    assert!(line_error(2).contains("EOF"), "{}", line_error(2));
    assert!(line_error(3).contains("field `inner`: expected 16 landmarks, got 15"));
    assert!(line_error(4).contains("field `bbox`"));
    assert!(
        line_error(6).contains("neither circle is usable"),
        "{}",
        line_error(6)
    );
    assert!(line_error(7).contains("field `outer`"), "{}", line_error(7));
    assert!(
        line_error(8).contains("number out of range"),
        "{}",
        line_error(8)
    );
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains(&format!("{}:3:", path.display())),
        "{stderr}"
    );
}

#[test]
fn unreadable_or_invalid_files_fail_with_the_file_and_field_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let camera = dir.path().join("camera.json");
    std::fs::write(&camera, r#"{"fx": 0, "fy": 1000, "cx": 640, "cy": 480}"#).expect("write");
    let geometry = dir.path().join("drogue.json");
    std::fs::write(
        &geometry,
        r#"{"inner_radius": 0.3, "outer_radius": 0.12, "depth": 0.25}"#,
    )
    .expect("write");
    let missing = dir
        .path()
        .join("missing.jsonl")
        .to_string_lossy()
        .into_owned();
    let camera = camera.to_string_lossy().into_owned();
    let geometry = geometry.to_string_lossy().into_owned();
    let landmarks = sample("landmarks.jsonl");
    let cases: [(Vec<&str>, &str); 4] = [
        (
            vec!["measure", "--landmarks", &missing],
            "missing.jsonl: cannot read",
        ),
        (
            vec!["measure", "--landmarks", &landmarks, "--camera", &camera],
            "field `fx`",
        ),
        (
            vec![
                "measure",
                "--landmarks",
                &landmarks,
                "--geometry",
                &geometry,
            ],
            "must be smaller",
        ),
        (
            vec![
                "measure",
                "--landmarks",
                &landmarks,
                "--camera",
                "camera.txt",
            ],
            "unsupported file type",
        ),
    ];
    for (args, expected) in cases {
        let out = drogue(&args);
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let stderr = text(&out.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}

#[test]
fn invalid_measurement_settings_are_refused_with_the_field_named() {
    let landmarks = sample("landmarks.jsonl");
    let dir = tempfile::tempdir().expect("a temporary folder");
    for (json, expected) in [
        (r#"{"measurement": {"threshold_px": -1}}"#, "threshold_px"),
        (
            r#"{"measurement": {"min_semi_minor_px": -2}}"#,
            "min_semi_minor_px",
        ),
        (
            r#"{"measurement": {"threshold_px": "NaN"}}"#,
            "measurement.threshold_px",
        ),
        (r#"{"measurement": {"treshold_px": 3}}"#, "treshold_px"),
        (r#"{"measurement": {"fit": "hough"}}"#, "measurement.fit"),
        (
            r#"{"measurement": {"fit": {"ransac": {"config": {"inlier_threshold": 0}}}}}"#,
            "inlier_threshold",
        ),
        (
            r#"{"measurement": {"fit": {"ransac": {"config": {"max_iterations": 1000000000000}}}}}"#,
            "at most 1000000",
        ),
        (
            r#"{"measurement": {"coaxial_offset_weight": -1}}"#,
            "coaxial_offset_weight",
        ),
    ] {
        let config = settings(dir.path(), json);
        let out = drogue(&["measure", "--landmarks", &landmarks, "--config", &config]);
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(1), "{json}");
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains("settings.json") && stderr.contains(expected),
            "{json}: {stderr}"
        );
        assert!(out.stdout.is_empty(), "{json}: nothing measured");
    }
}

/// A file the run reads is never written over, even with --force: `export --onnx` onto
/// the model's own weights, `label --out` onto its input annotations.
#[test]
fn inputs_are_never_written_over_even_with_force() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let model = dir.path().join("model");
    std::fs::create_dir_all(&model).expect("create");
    for file in ["config.json", "model.safetensors"] {
        std::fs::copy(repo().join("models/mpdcnn").join(file), model.join(file)).expect("copy");
    }
    let weights = model.join("model.safetensors");
    let before = std::fs::read(&weights).expect("read");
    let m = model.to_string_lossy().into_owned();
    let w = weights.to_string_lossy().into_owned();
    let out = drogue(&["export", "--model", &m, "--onnx", &w, "--force"]);
    refused_and_kept(&out, &weights, &before);
    // The same model exported beside its files is fine.
    let onnx = model.join("model.onnx").to_string_lossy().into_owned();
    let out = drogue(&["export", "--model", &m, "--onnx", &onnx]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    let data = dir.path().join("data");
    common::synth(&data, "--preset flight --count 2 --seed 1");
    let annotations = data.join("annotations.json");
    let before = std::fs::read(&annotations).expect("read");
    let (d, a) = (
        data.to_string_lossy().into_owned(),
        annotations.to_string_lossy().into_owned(),
    );
    let out = drogue(&["label", "--input", &d, "--out", &a, "--force"]);
    refused_and_kept(&out, &annotations, &before);
}

/// `out` refused writing over an input, and `file` still holds `before`.
fn refused_and_kept(out: &Output, file: &Path, before: &[u8]) {
    assert_no_panic(out);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("is an input of this run"), "{stderr}");
    assert_eq!(std::fs::read(file).expect("read"), before);
}

/// A report folder that holds a user's files is not written into without --force.
#[test]
fn report_folders_are_not_written_over_without_force() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let mine = dir.path().join("index.html");
    std::fs::write(&mine, "my page").expect("write");
    let d = dir.path().to_string_lossy().into_owned();
    for args in [
        vec!["experiment", "platform", "--report", &d],
        vec!["experiment", "threshold", "--report", &d],
        vec!["experiment", "landmarks", "--report", &d],
    ] {
        let out = drogue(&args);
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains("not empty") && stderr.contains("--force"),
            "{args:?}: {stderr}"
        );
        assert_eq!(std::fs::read_to_string(&mine).expect("read"), "my page");
    }
}

/// Values that size an allocation are bounded before anything is allocated: a clear usage
/// error saying the bound, never a panic or an abort.
#[test]
fn values_that_size_allocations_are_bounded_up_front() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let d = dir.path().to_string_lossy().into_owned();
    let out_dir = dir.path().join("out");
    let o = out_dir.to_string_lossy().into_owned();
    let cases: [(&[&str], &str, &str); 7] = [
        (
            &[
                "synth",
                "--preset",
                "flight",
                "--count",
                "18446744073709551615",
                "--out",
                &o,
            ],
            "--count",
            "1..=10000000",
        ),
        (
            &[
                "synth",
                "--preset",
                "flight",
                "--count",
                "1000000000000",
                "--out",
                &o,
            ],
            "--count",
            "1..=10000000",
        ),
        (
            &["train", "--data", &d, "--batch", "100000000", "--out", &o],
            "--batch",
            "1..=4096",
        ),
        (
            &["train", "--data", &d, "--input", "100000", "--out", &o],
            "--input",
            "16..=256",
        ),
        (
            &["show", &d, "--out", &o, "--zoom", "1000"],
            "--zoom",
            "0..=16",
        ),
        (
            &["show", &d, "--out", &o, "--tile", "100000"],
            "--tile",
            "16..=1024",
        ),
        (
            &[
                "train-detector",
                "--data",
                &d,
                "--batch",
                "100000",
                "--out",
                &o,
            ],
            "--batch",
            "1..=1024",
        ),
    ];
    for (args, flag, bound) in cases {
        let out = drogue(args);
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains(flag) && stderr.contains(bound),
            "{args:?}: {stderr}"
        );
    }
    assert!(!out_dir.exists(), "nothing written");
}

#[test]
fn standard_input_and_ransac_fit() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let config = settings(
        dir.path(),
        r#"{"measurement": {"fit": {"ransac": {"seed": 4}}}}"#,
    );
    let mut child = Command::new(env!("CARGO_BIN_EXE_drogue"))
        .args(["measure", "--landmarks", "-", "--config", &config, "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let input = std::fs::read(sample("landmarks.jsonl")).expect("sample");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(&input)
        .expect("write");
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success());
    assert_eq!(text(&out.stdout).lines().count(), 12);
}

#[test]
fn help_explains_every_flag() {
    let out = drogue(&["measure", "--help"]);
    let help = text(&out.stdout)
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    for flag in [
        "--landmarks",
        "--camera",
        "--geometry",
        "--config",
        "--print-config",
        "--json",
    ] {
        assert!(help.contains(flag), "{flag}");
    }
    assert!(
        help.contains("1333.33") && help.contains("r1 = 0.12"),
        "defaults are documented"
    );
}

/// A binary copied away from its build (as `cargo install` or a copy to an aircraft's
/// computer leaves it), run from an empty folder, finds the shipped model beside it in
/// `../share/drogue/models`, before the source tree; and where no model is found the error
/// lists every place looked.
#[test]
fn an_installed_binary_finds_its_models_beside_it() {
    let root = tempfile::tempdir().expect("a temporary folder");
    let bin = root.path().join("bin");
    let models = root.path().join("share/drogue/models/mpdcnn");
    let work = root.path().join("work");
    for d in [&bin, &models, &work] {
        std::fs::create_dir_all(d).expect("a folder");
    }
    let exe = bin.join("drogue");
    std::fs::copy(env!("CARGO_BIN_EXE_drogue"), &exe).expect("the binary copied");
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/mpdcnn");
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(shipped.join(f), models.join(f)).expect("the model copied");
    }
    let run = |vars: &[(&str, &std::path::Path)]| {
        let mut c = std::process::Command::new(&exe);
        c.args(["export", "--onnx", "net.onnx", "--force"])
            .current_dir(&work)
            .env_remove("DROGUE_MODEL")
            .env_remove("DROGUE_MODELS");
        for (k, v) in vars {
            c.env(k, v);
        }
        c.output().expect("the binary runs")
    };
    let out = run(&[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(work.join("net.onnx").is_file());
    // It is the copy beside the binary that was read: broken, it is named in the error.
    std::fs::write(models.join("config.json"), "{").expect("written");
    let out = run(&[]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("share/drogue/models/mpdcnn"), "{err}");
    // No model anywhere: every place looked is listed.
    let empty = root.path().join("empty");
    let out = run(&[("DROGUE_MODELS", &empty)]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("looked for in")
            && err.contains("$DROGUE_MODEL")
            && err.contains("empty/mpdcnn"),
        "{err}"
    );
}

/// Legal but odd values (a focal length in metres, radii in millimetres) are measured as
/// given, with a warning naming the file and the likely unit mistake.
#[test]
fn swapped_contours_are_an_error_not_a_position() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = std::fs::read_to_string(sample("landmarks.jsonl")).expect("sample");
    let mut line: serde_json::Value =
        serde_json::from_str(first.lines().next().expect("a line")).expect("JSON");
    // The rim's points as the hub's 16 and the hub's (each twice) as the rim's 32.
    let (hub, rim) = (line["inner"].take(), line["outer"].take());
    let as_list = |v: &serde_json::Value| v.as_array().expect("points").clone();
    line["inner"] = as_list(&rim).into_iter().step_by(2).collect();
    line["outer"] = as_list(&hub)
        .into_iter()
        .flat_map(|p| [p.clone(), p])
        .collect();
    let path = dir.path().join("swapped.jsonl");
    std::fs::write(&path, format!("{line}\n")).expect("written");
    let out = drogue(&["measure", "--landmarks", &path.to_string_lossy(), "--json"]);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(1));
    let record: ErrorRecord = serde_json::from_slice(&out.stdout).expect("an error record");
    assert!(record.error.contains("swapped"), "{}", record.error);
}

#[test]
fn implausible_units_are_warned_about() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let camera = dir.path().join("camera.json");
    std::fs::write(
        &camera,
        r#"{"fx": 0.005, "fy": 0.005, "cx": 639.5, "cy": 479.5}"#,
    )
    .expect("written");
    let geometry = dir.path().join("drogue.json");
    std::fs::write(
        &geometry,
        r#"{"inner_radius": 40, "outer_radius": 305, "depth": 250}"#,
    )
    .expect("written");
    let out = drogue(&[
        "measure",
        "--landmarks",
        &sample("landmarks.jsonl"),
        "--camera",
        &camera.to_string_lossy(),
        "--geometry",
        &geometry.to_string_lossy(),
    ]);
    assert_no_panic(&out);
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("camera.json: focal length") && stderr.contains("expected pixels"),
        "{stderr}"
    );
    assert!(
        stderr.contains("drogue.json: a rim radius of 305 m") && stderr.contains("millimetres"),
        "{stderr}"
    );
}
