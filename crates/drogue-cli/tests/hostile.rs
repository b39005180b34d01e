//! The third round of hostile input (issue 38), each case as a user would meet it with the
//! release binary: a closed pipe, `--force` over what is not a file, bad records in a
//! dataset, frame folders holding pipes and names that are not UTF-8, runs that read
//! nothing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use common::{drogue, refused, text};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn mkfifo(path: &Path) {
    let made = Command::new("mkfifo").arg(path).status().unwrap();
    assert!(made.success(), "mkfifo {}", path.display());
}

#[cfg(unix)]
fn is_fifo(path: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_fifo())
}

#[test]
fn a_closed_standard_output_ends_the_run_quietly() {
    for args in [
        &["measure", "--print-config"][..],
        &["track", "--print-config"],
        &["detect", "--print-config"],
        &["synth", "--print-preset", "flight"],
        &["synth", "--print-sequence", "flight"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_drogue"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the first line is written.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = text(&out.stderr);
        assert!(out.status.success(), "{args:?}: {:?} {stderr}", out.status);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(!stderr.contains("Broken pipe"), "{args:?}: {stderr}");
    }
}

#[cfg(unix)]
#[test]
fn force_never_turns_a_pipe_or_a_folder_into_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("out.json");
    mkfifo(&fifo);
    let labels = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../samples/labels/cvat.xml");
    let out = drogue(&["label", "--input", s(&labels), "--out", s(&fifo), "--force"]);
    refused(&out, &["out.json", "not a regular file"]);
    assert!(is_fifo(&fifo), "the pipe was replaced");
    let onnx = dir.path().join("model.onnx");
    mkfifo(&onnx);
    let out = drogue(&["export", "--onnx", s(&onnx), "--force"]);
    refused(&out, &["model.onnx", "not a regular file"]);
    assert!(is_fifo(&onnx), "the pipe was replaced");
    let folder = dir.path().join("folder.json");
    std::fs::create_dir(&folder).unwrap();
    let out = drogue(&[
        "label",
        "--input",
        s(&labels),
        "--out",
        s(&folder),
        "--force",
    ]);
    refused(&out, &["folder.json", "is a folder"]);
    assert!(folder.is_dir());
}

/// Six crops, then annotations.json spoiled record by record as users' files are:
/// a box far outside its image, an annotation naming no image, a duplicate annotation id,
/// a camera with `fx: 0`, a `NaN` token (Python's `json.dump`), an unknown category.
fn spoiled_dataset(root: &Path) -> std::path::PathBuf {
    let data = root.join("data");
    common::synth(
        &data,
        "--preset flight --count 6 --seed 5 --grey --scheme image-axis",
    );
    let path = data.join("annotations.json");
    let mut coco: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let annotations = coco["annotations"].as_array_mut().unwrap();
    assert_eq!(annotations.len(), 6, "every frame has its drogue");
    annotations[0]["bbox"] = serde_json::json!([5000, 5000, 40, 40]);
    let mut stray = annotations[1].clone();
    stray["id"] = 100.into();
    stray["image_id"] = 999.into();
    let mut twin = annotations[2].clone();
    twin["bbox"] = serde_json::json!([1, 1, 10, 10]);
    let mut unknown = annotations[5].clone();
    unknown["id"] = 101.into();
    unknown["category_id"] = 77.into();
    annotations[4]["area"] = "NOT-A-NUMBER".into();
    annotations.extend([stray, twin, unknown]);
    coco["images"][3]["camera"]["fx"] = 0.into();
    let text = serde_json::to_string_pretty(&coco)
        .unwrap()
        .replace("\"NOT-A-NUMBER\"", "NaN");
    std::fs::write(&path, text).unwrap();
    data
}

#[test]
fn one_bad_record_is_named_and_left_out_and_the_rest_are_scored() {
    let root = tempfile::tempdir().unwrap();
    let data = spoiled_dataset(root.path());
    // Each record is named on standard error, the rest are scored, the exit status is 1.
    let named = |stderr: &str| {
        for needle in [
            "annotation 1 left out: its bbox [5000.0, 5000.0, 40.0, 40.0] lies wholly outside",
            "annotation 100 left out: its image_id 999 names no image",
            "annotation 3 left out: its id is used by an earlier annotation",
            "image 4 (images/000003.png) left out: its camera is impossible",
            "annotation 5 left out: field `area`",
            "annotation 101 left out: its category_id 77 names no category",
        ] {
            assert!(stderr.contains(needle), "no `{needle}` in\n{stderr}");
        }
    };
    let eval = drogue(&["eval", "--data", s(&data), "--split", "all", "--json"]);
    let stderr = text(&eval.stderr);
    assert_eq!(eval.status.code(), Some(1), "{stderr}");
    named(&stderr);
    let v: Value = serde_json::from_slice(&eval.stdout).unwrap();
    // Image 2 alone is whole (an annotation left out takes its image with it); the box at
    // (5000, 5000) made the error 29 before.
    assert_eq!(v["images"], 1, "{v}");
    assert!(v["landmark_error"].as_f64().unwrap() < 0.05, "{v}");
    // One record per image each command gets to: a measured position, a detection.
    for (command, key) in [("measure", "\"position\""), ("detect", "\"image_id\"")] {
        let out = drogue(&[command, "--data", s(&data), "--json"]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{command}: {stderr}");
        named(&stderr);
        let stdout = text(&out.stdout);
        let records = stdout.lines().filter(|l| l.contains(key)).count();
        assert_eq!(records, 1, "{command}: {stdout}");
    }
}

#[cfg(unix)]
#[test]
fn frame_folders_read_any_name_and_only_regular_files() {
    use std::os::unix::ffi::OsStrExt;
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    common::synth(
        &data,
        "--preset flight --full-frame --count 1 --seed 2 --grey",
    );
    let frame = std::fs::read(data.join("images/000000.png")).unwrap();
    let frames = root.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    std::fs::write(frames.join("f1.png"), &frame).unwrap();
    // A name that is not UTF-8, and a pipe named like a frame (it blocked the run).
    let odd = std::ffi::OsStr::from_bytes(b"f2\xff.png");
    std::fs::write(frames.join(odd), &frame).unwrap();
    mkfifo(&frames.join("f3.png"));
    let out = drogue(&["track", "--data", s(&frames), "--json"]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("f3.png (not a regular file)"), "{stderr}");
    let rows: Vec<Value> = text(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("frame").is_some())
        .collect();
    assert_eq!(rows.len(), 2, "{}", text(&out.stdout));
    for row in &rows {
        assert!(
            row["raw_position"].is_array(),
            "the frame was not read or not measured: {row}"
        );
    }
}

#[test]
fn a_run_that_reads_nothing_says_so_in_its_exit_status() {
    let root = tempfile::tempdir().unwrap();
    let frames = root.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for name in ["a.png", "b.png"] {
        std::fs::write(frames.join(name), b"not a png").unwrap();
    }
    let out = drogue(&["track", "--data", s(&frames)]);
    refused(&out, &["none of its 2 frame(s) could be read"]);
}

#[cfg(feature = "video")]
#[test]
fn a_video_with_no_frame_is_not_measured_as_if_it_were_fine() {
    let root = tempfile::tempdir().unwrap();
    // An MP4 cut off just after its media data began: no frame at all.
    let video = root.path().join("cut.mp4");
    let mut writer = drogue_video::VideoWriter::create(&video, 30.0).unwrap();
    for k in 0..4u8 {
        writer
            .push(&image::RgbImage::from_pixel(
                64,
                48,
                image::Rgb([k * 40; 3]),
            ))
            .unwrap();
    }
    writer.finish().unwrap();
    let bytes = std::fs::read(&video).unwrap();
    let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap();
    std::fs::write(&video, &bytes[..mdat + 4]).unwrap();
    let out = drogue(&["measure", "--data", s(&video), "--detect"]);
    refused(&out, &["nothing to measure", "cut.mp4"]);
}

#[test]
fn other_videos_are_named_with_the_command_that_converts_them() {
    let dir = tempfile::tempdir().unwrap();
    let mkv = dir.path().join("flight.mkv");
    std::fs::write(&mkv, b"\x1a\x45\xdf\xa3 a Matroska file").unwrap();
    let out = drogue(&["track", "--data", s(&mkv)]);
    refused(&out, &["flight.mkv", "is a file", ".mp4", "ffmpeg -i IN"]);
    // A value with commas that names no file is a bad box, not a missing file.
    let out = drogue(&["measure", "--boxes", "600,400,NaN,40", "--image", "x.png"]);
    let stderr = refused(&out, &["finite"]);
    assert!(!stderr.contains("No such file"), "{stderr}");
}
