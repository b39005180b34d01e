//! `drogue detect`, `drogue train-detector`, `drogue track` and `drogue measure` without a
//! box, with the shipped detector and refiner, on frames rendered here.

mod common;

use std::path::Path;

use common::{drogue, refused, settings, text};
use serde_json::Value;

fn synth(args: &[&str]) {
    let out = drogue(&[&["synth", "--grey"], args].concat());
    assert!(out.status.success(), "synth: {}", text(&out.stderr));
}

/// A `platform` approach of `frames` frames (grey, seed `seed`) into `out`.
fn platform_sequence(frames: u32, seed: u32, out: &str) {
    let (frames, seed) = (frames.to_string(), seed.to_string());
    synth(&[
        "--sequence",
        "--preset",
        "platform",
        "--frames",
        &frames,
        "--seed",
        &seed,
        "--out",
        out,
    ]);
}

/// `count` full frames of `preset` (grey, seed `seed`) into `out`.
fn full_frames(preset: &str, count: u32, seed: u32, out: &str) {
    let (count, seed) = (count.to_string(), seed.to_string());
    synth(&[
        "--preset",
        preset,
        "--full-frame",
        "--count",
        &count,
        "--seed",
        &seed,
        "--out",
        out,
    ]);
}

/// `count` full frames of `preset` rendered with `seed` into `frames` in a new temporary
/// folder: the folder (removed when dropped) and the frames' folder.
fn rendered(preset: &str, count: u32, seed: u32) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = dir.path().join("frames");
    full_frames(preset, count, seed, data.to_str().unwrap_or_default());
    (dir, data)
}

/// A copy of the shipped model folder `models/NAME` (its `files`) in `into/NAME`.
fn shipped_copy(name: &str, files: &[&str], into: &Path) -> std::path::PathBuf {
    let to = into.join(name);
    std::fs::create_dir_all(&to).unwrap_or_else(|e| panic!("{e}"));
    for f in files {
        let from = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models")
            .join(name)
            .join(f);
        std::fs::copy(&from, to.join(f)).unwrap_or_else(|e| panic!("{}: {e}", from.display()));
    }
    to
}

/// Rewrite every annotation of the dataset in `data` with `edit`.
fn edit_annotations(data: &Path, mut edit: impl FnMut(&mut Value)) {
    edit_coco(data, |coco| {
        for a in coco["annotations"].as_array_mut().into_iter().flatten() {
            edit(a);
        }
    });
}

/// Rewrite the dataset's `annotations.json` in `data` with `edit`.
fn edit_coco(data: &Path, edit: impl FnOnce(&mut Value)) {
    let annotations = data.join("annotations.json");
    let mut coco: Value = serde_json::from_str(
        &std::fs::read_to_string(&annotations).unwrap_or_else(|e| panic!("{e}")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    edit(&mut coco);
    std::fs::write(&annotations, coco.to_string()).unwrap_or_else(|e| panic!("{e}"));
}

fn json_lines(stdout: &[u8]) -> Vec<Value> {
    text(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

fn iou(a: &Value, b: &Value) -> f64 {
    let v = |x: &Value, i: usize| x[i].as_f64().unwrap_or(f64::NAN);
    let ix = (v(a, 0) + v(a, 2)).min(v(b, 0) + v(b, 2)) - v(a, 0).max(v(b, 0));
    let iy = (v(a, 1) + v(a, 3)).min(v(b, 1) + v(b, 3)) - v(a, 1).max(v(b, 1));
    let inter = ix.max(0.0) * iy.max(0.0);
    inter / (v(a, 2) * v(a, 3) + v(b, 2) * v(b, 3) - inter)
}

#[test]
fn detect_finds_rendered_drogues_and_reports_what_it_cannot_read() {
    let (dir, data) = rendered("flight", 4, 77);
    let d = data.to_str().unwrap_or_default();
    let out = drogue(&["detect", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    assert_eq!(records.len(), 5, "four images and the summary");
    // The shipped detector and verifier find about 99 % of held-out flight drogues: here
    // all four, each in the right place, with a verified score above the verifier's
    // threshold (one of them, a faint hub, the no-drogue check alone rejects: below).
    let verifier_threshold = records[4]["summary"]["verifier_threshold"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!((0.0..1.0).contains(&verifier_threshold), "{}", records[4]);
    for r in &records[..4] {
        assert!(r["image_id"].is_u64());
        assert!(r["box"].is_array(), "{r}");
        assert!(iou(&r["box"], &r["truth_box"]) > 0.6, "{r}");
        assert!(r["score"].as_f64().unwrap_or(0.0) > 0.3, "{r}");
        assert!(
            r["verified_score"].as_f64().unwrap_or(0.0) >= verifier_threshold,
            "{r}"
        );
    }
    let summary = &records[4]["summary"]["refined"];
    assert_eq!(summary["drogue_frames"], 4);
    assert_eq!(summary["recall_50"].as_f64(), Some(1.0), "{summary}");
    assert_eq!(records[4]["summary"]["hidden_drogue_frames"], 0);
    // Without the verifier, the detector's threshold and the no-drogue check decide: three
    // of four; the fourth is reported as no drogue, with the reason, not as a box elsewhere,
    // and counted by why, as its record says.
    let out = drogue(&["detect", "--data", d, "--json", "--verifier", "none"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let unverified = json_lines(&out.stdout);
    assert_eq!(
        unverified[4]["summary"]["refined"]["recall_50"].as_f64(),
        Some(0.75),
        "{}",
        unverified[4]
    );
    assert!(unverified[4]["summary"]["verifier_threshold"].is_null());
    let missed_record = unverified[..4]
        .iter()
        .find(|r| r["box"].is_null())
        .unwrap_or_else(|| panic!("no missed drogue"));
    assert!(missed_record["score"].is_null(), "{missed_record}");
    assert!(
        missed_record["no_drogue"]
            .as_str()
            .is_some_and(|w| !w.is_empty()),
        "{missed_record}"
    );
    let kind = missed_record["no_drogue_reason"]
        .as_str()
        .unwrap_or_default();
    assert!(
        ["below_threshold", "not_a_drogue"].contains(&kind),
        "{missed_record}"
    );
    assert_eq!(
        unverified[4]["summary"]["misses"][kind], 1,
        "{}",
        unverified[4]
    );
    let snapped_boxes: Vec<Value> = records[..4].iter().map(|r| r["box"].clone()).collect();
    assert!(
        records[4]["summary"]["refinement"]
            .as_str()
            .is_some_and(|r| r.ends_with(
                "rim snap, washed-out canopies, a second try from the detector's box above score 0.6, \
                 verified (detections from score 0.2)"
            )),
        "{}",
        records[4]
    );
    // Without the snap the boxes are the last network pass's: the same drogues, other boxes.
    let no_snap = settings(
        dir.path(),
        "no-snap.json",
        r#"{"refinement": {"snap": null}}"#,
    );
    let out = drogue(&["detect", "--data", d, "--json", "--config", &no_snap]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let unsnapped = json_lines(&out.stdout);
    assert!(
        unsnapped[4]["summary"]["refinement"]
            .as_str()
            .is_some_and(|r| !r.contains("snap")),
        "{}",
        unsnapped[4]
    );
    let unsnapped_boxes: Vec<Value> = unsnapped[..4].iter().map(|r| r["box"].clone()).collect();
    assert_ne!(snapped_boxes, unsnapped_boxes);

    // A drogue labelled wholly hidden (every landmark's visibility 1) is left out of the
    // scores and counted apart (the one the check alone misses).
    let missed = unverified[..4]
        .iter()
        .find(|r| r["box"].is_null())
        .map(|r| r["image_id"].clone())
        .unwrap_or_else(|| panic!("no missed drogue"));
    edit_annotations(&data, |a| {
        if a["image_id"] == missed {
            for (i, v) in a["keypoints"]
                .as_array_mut()
                .into_iter()
                .flatten()
                .enumerate()
            {
                if i % 3 == 2 {
                    *v = 1.into();
                }
            }
        }
    });
    let out = drogue(&["detect", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let summary = &records[4]["summary"];
    assert_eq!(summary["hidden_drogue_frames"], 1, "{summary}");
    assert_eq!(summary["refined"]["drogue_frames"], 3, "{summary}");
    assert_eq!(
        summary["refined"]["recall_50"].as_f64(),
        Some(1.0),
        "{summary}"
    );
    assert_eq!(summary["misses"], serde_json::json!({}), "{summary}");
    assert!(
        records
            .iter()
            .any(|r| r["image_id"] == missed && r["hidden"] == true)
    );

    // An unreadable image is an error record; the readable one is still detected.
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"not a png").unwrap_or_else(|e| panic!("{e}"));
    let good = data.join("images/000000.png");
    let (good_path, bad_path) = (good.to_string_lossy(), bad.to_string_lossy());
    let out = drogue(&[
        "detect", "--image", &good_path, "--image", &bad_path, "--json",
    ]);
    assert!(!out.status.success());
    let listed = json_lines(&out.stdout);
    assert!(listed[0]["box"].is_array(), "{}", listed[0]);
    assert!(
        listed[1]["error"]
            .as_str()
            .unwrap_or_default()
            .contains("bad.png"),
        "{}",
        listed[1]
    );

    // A drogue blank in its image (its box painted clipped white, as against the sun) is
    // also left out and counted apart, whatever the detector makes of the frame.
    let blanked = records[..4]
        .iter()
        .find(|r| r["image_id"] != missed)
        .unwrap_or_else(|| panic!("no other frame"));
    let file = Path::new(blanked["file"].as_str().unwrap_or_default());
    let mut frame = image::open(file)
        .unwrap_or_else(|e| panic!("{}: {e}", file.display()))
        .to_luma8();
    let t = |i: usize| blanked["truth_box"][i].as_f64().unwrap_or(f64::NAN);
    for (x, y, p) in frame.enumerate_pixels_mut() {
        let (x, y) = (f64::from(x), f64::from(y));
        if x + 1.0 > t(0) && x < t(0) + t(2) && y + 1.0 > t(1) && y < t(1) + t(3) {
            p.0 = [255];
        }
    }
    frame.save(file).unwrap_or_else(|e| panic!("{e}"));
    let out = drogue(&["detect", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let summary = &records[4]["summary"];
    assert_eq!(summary["blank_drogue_frames"], 1, "{summary}");
    assert_eq!(summary["hidden_drogue_frames"], 1, "{summary}");
    assert_eq!(summary["refined"]["drogue_frames"], 2, "{summary}");
    assert!(
        records
            .iter()
            .any(|r| r["image_id"] == blanked["image_id"] && r["blank"] == true),
        "{records:?}"
    );
}

#[test]
fn the_verifiers_second_opinion_mends_a_roughly_agreed_box() {
    // Frame 10 of `hard` seed 804 (a calibration seed): a faint, glared drogue whose
    // refined box the verifier's overlaps by more than half but not closely; refined from
    // the verifier's box it is measured closely (IoU 0.92 against 0.64 without).
    let (dir, data) = rendered("hard", 10, 804);
    let d = data.to_str().unwrap_or_default();
    let ious = |extra: &[&str]| -> Vec<f64> {
        let out = drogue(&[&["detect", "--data", d, "--json"], extra].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        let records = json_lines(&out.stdout);
        assert_eq!(records.len(), 11, "ten frames and the summary");
        records[..10]
            .iter()
            .map(|r| r["iou"].as_f64().unwrap_or(0.0))
            .collect()
    };
    let with = ious(&[]);
    let never = settings(
        dir.path(),
        "never.json",
        r#"{"refinement": {"verification": {"second_opinion_below": 0.5}}}"#,
    );
    let without = ious(&["--config", &never]);
    assert!(
        with[9] > 0.85 && without[9] < 0.75,
        "{with:?} against {without:?}"
    );
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean(&with) > mean(&without), "{with:?} against {without:?}");
    // The setting is an overlap: a negative one is refused, naming the file and the field.
    let negative = settings(
        dir.path(),
        "negative.json",
        r#"{"refinement": {"verification": {"second_opinion_below": -1}}}"#,
    );
    let out = drogue(&["detect", "--data", d, "--config", &negative]);
    refused(
        &out,
        &[
            "negative.json",
            "refinement.verification.second_opinion_below",
            "≥ 0",
        ],
    );
}

#[test]
fn the_detectors_next_peak_is_looked_at_when_the_best_is_not_verified() {
    // Frame 175 of `hard` seed 804 (a calibration seed): the detector's best cell, refined,
    // is not verified (0.10); its next peak is the drogue, found closely.
    let (dir, data) = rendered("hard", 176, 804);
    let d = data.to_str().unwrap_or_default();
    let last = |extra: &[&str]| {
        let out = drogue(&[&["detect", "--data", d, "--json"], extra].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        let records = json_lines(&out.stdout);
        assert_eq!(records.len(), 177, "176 frames and the summary");
        records[175].clone()
    };
    let with = last(&[]);
    let one = settings(
        dir.path(),
        "one.json",
        r#"{"refinement": {"verification": {"peaks": 1}}}"#,
    );
    let without = last(&["--config", &one]);
    assert!(with["iou"].as_f64().unwrap_or(0.0) > 0.9, "{with}");
    assert_eq!(without["no_drogue_reason"], "not_verified", "{without}");
    // Never looking further gives the same as one peak.
    let never = settings(
        dir.path(),
        "never.json",
        r#"{"refinement": {"verification": {"other_peaks_below": 0}}}"#,
    );
    assert_eq!(last(&["--config", &never])["box"], without["box"]);
    let none = settings(
        dir.path(),
        "none.json",
        r#"{"refinement": {"verification": {"peaks": 0}}}"#,
    );
    let out = drogue(&["detect", "--data", d, "--config", &none]);
    refused(&out, &["refinement.verification.peaks", "1 to 16"]);
    // A misspelt setting is refused with its path, not ignored.
    let typo = settings(dir.path(), "typo.json", r#"{"refinement": {"peak": 1}}"#);
    let out = drogue(&["detect", "--data", d, "--config", &typo]);
    refused(&out, &["typo.json", "refinement", "unknown field `peak`"]);
}

#[test]
fn a_missing_detector_is_named_with_how_to_get_one() {
    let out = drogue(&[
        "detect",
        "--image",
        "whatever.png",
        "--detector",
        "/no/such/detector",
    ]);
    refused(&out, &["/no/such/detector", "train-detector"]);
    // So is a missing box refiner of any stage (given in order), with the command that
    // trains that stage.
    let good = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/refiner")
        .to_string_lossy()
        .into_owned();
    for (before, how) in [
        (0, "--jitter 0.3"),
        (1, "--jitter 0.15"),
        (2, "--jitter 0.08"),
    ] {
        let mut args = vec!["detect", "--image", "whatever.png"];
        for _ in 0..before {
            args.extend(["--refiner", good.as_str()]);
        }
        args.extend(["--refiner", "/no/such/refiner"]);
        refused(&drogue(&args), &["/no/such/refiner", how]);
    }
}

#[test]
fn calibrate_chooses_a_threshold_for_the_false_alarms_and_saves_it_only_when_asked() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let (drogues, empty) = (dir.path().join("drogues"), dir.path().join("empty"));
    let (d, e) = (
        drogues.to_str().unwrap_or_default(),
        empty.to_str().unwrap_or_default(),
    );
    full_frames("flight", 3, 78, d);
    synth(&[
        "--preset",
        "flight",
        "--full-frame",
        "--no-drogue",
        "--count",
        "4",
        "--seed",
        "79",
        "--out",
        e,
    ]);
    // A copy of the shipped detector, so that saving touches nothing of the repository's.
    let det = shipped_copy(
        "detector",
        &["detector.json", "model.safetensors"],
        dir.path(),
    );
    let det_s = det.to_str().unwrap_or_default();
    let threshold = |path: &Path| -> f64 {
        let text = std::fs::read_to_string(path.join("detector.json")).unwrap_or_default();
        let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        v["score_threshold"].as_f64().unwrap_or(f64::NAN)
    };
    let run = |extra: &[&str]| {
        drogue(
            &[
                &[
                    "detect",
                    "--detector",
                    det_s,
                    "--data",
                    d,
                    "--data",
                    e,
                    "--json",
                ],
                extra,
            ]
            .concat(),
        )
    };
    // Without a verifier the detector's threshold is calibrated; with one (a copy of the
    // shipped one) the verifier's, saved into its folder, and the detector's stays.
    let ver = shipped_copy(
        "verifier",
        &["detector.json", "model.safetensors", "region.json"],
        dir.path(),
    );
    let v = ver.to_str().unwrap_or_default();
    let cases = [
        (
            ["--verifier", "none"],
            "calibrated threshold",
            "threshold",
            &det,
        ),
        (
            ["--verifier", v],
            "calibrated verifier threshold",
            "verifier_threshold",
            &ver,
        ),
    ];
    let mut chosen_for_detector = f64::NAN;
    for (options, says, key, folder) in cases {
        let options: Vec<&str> = options.into_iter().filter(|o| !o.is_empty()).collect();
        let before = threshold(folder);
        let out = run(&[&options[..], &["--calibrate", "0"]].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(text(&out.stderr).contains(says), "{}", text(&out.stderr));
        let records = json_lines(&out.stdout);
        let summary = &records[records.len() - 1]["summary"];
        // No false alarm allowed: none at the chosen threshold.
        assert_eq!(
            summary["refined"]["false_alarms"].as_f64(),
            Some(0.0),
            "{summary}"
        );
        let chosen = summary[key].as_f64().unwrap_or(f64::NAN);
        assert!((0.0..1.0).contains(&chosen), "{summary}");
        assert_eq!(
            threshold(folder),
            before,
            "not saved without --save-threshold"
        );
        let out = run(&[&options[..], &["--calibrate", "0", "--save-threshold"]].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!((threshold(folder) - chosen).abs() < 1e-6);
        if key == "threshold" {
            chosen_for_detector = chosen;
        }
    }
    assert!(
        (threshold(&det) - chosen_for_detector).abs() < 1e-6,
        "the verifier's calibration leaves the detector's threshold"
    );
    // Without drogue-free frames there is nothing to calibrate on.
    let out = drogue(&[
        "detect",
        "--detector",
        det_s,
        "--data",
        d,
        "--calibrate",
        "0.01",
    ]);
    refused(&out, &["drogue-free"]);
}

#[test]
fn train_detector_trains_refuses_to_overwrite_and_resumes() {
    let (dir, data) = rendered("platform", 6, 5);
    let d = data.to_str().unwrap_or_default();
    let out_dir = dir.path().join("det");
    let o = out_dir.to_str().unwrap_or_default();
    let run = |extra: &[&str]| {
        drogue(
            &[
                &[
                    "train-detector",
                    "--data",
                    d,
                    "--out",
                    o,
                    "--batch",
                    "2",
                    "--validate-every",
                    "2",
                ][..],
                extra,
            ]
            .concat(),
        )
    };
    let out = run(&["--iterations", "2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    for f in [
        "detector.json",
        "model.safetensors",
        "train.json",
        "state.json",
        "training.json",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let out = run(&["--iterations", "2"]);
    refused(&out, &["--resume"]);
    let out = run(&["--iterations", "4", "--resume"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let state: Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("state.json")).unwrap_or_default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(state[0], 4);
    // Other settings than --iterations on resume are refused, naming the file.
    let out = run(&["--iterations", "6", "--resume", "--lr", "0.5"]);
    refused(&out, &["train.json"]);
    // A finished run is not resumed.
    let out = run(&["--iterations", "4", "--resume"]);
    refused(&out, &["finished", "state.json"]);

    // A verifier: trained on regions around the shipped detector's boxes, saved with its
    // region, and used by `detect --verifier`.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/detector");
    let verifier = dir.path().join("verifier");
    let v = verifier.to_str().unwrap_or_default();
    let regions = |extra: &[&str]| {
        drogue(
            &[
                &[
                    "train-detector",
                    "--regions",
                    shipped.to_str().unwrap_or_default(),
                    "--data",
                    d,
                    "--out",
                    v,
                    "--batch",
                    "2",
                    "--iterations",
                    "2",
                ][..],
                extra,
            ]
            .concat(),
        )
    };
    let out = regions(&["--pad", "8"]);
    assert!(!out.status.success(), "a verifier has no padding");
    assert!(
        text(&out.stderr).contains("--pad 0"),
        "{}",
        text(&out.stderr)
    );
    let out = regions(&[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("training regions"),
        "{}",
        text(&out.stderr)
    );
    let region: Value = serde_json::from_str(
        &std::fs::read_to_string(verifier.join("region.json")).unwrap_or_default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(region["input"], 128, "{region}");
    let out = drogue(&[
        "detect",
        "--data",
        d,
        "--verifier",
        v,
        "--config",
        &settings(dir.path(), "zero.json", r#"{"verifier_threshold": 0}"#),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let summary = &records[records.len() - 1]["summary"];
    assert_eq!(
        summary["verifier_threshold"].as_f64(),
        Some(0.0),
        "{summary}"
    );
    // At threshold 0 every detection the check passes is kept, with its verified score.
    let verified = records[..records.len() - 1]
        .iter()
        .filter(|r| r["box"].is_array())
        .map(|r| r["verified_score"].as_f64().unwrap_or(f64::NAN))
        .collect::<Vec<_>>();
    assert!(!verified.is_empty(), "{records:?}");
    assert!(
        verified.iter().all(|s| (0.0..=1.0).contains(s)),
        "{verified:?}"
    );
    // A folder without region.json is not a verifier.
    let out = drogue(&["detect", "--data", d, "--verifier", o]);
    refused(&out, &["region.json"]);
}

#[test]
fn track_follows_a_sequence_and_states_a_broken_frame() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let seq = dir.path().join("seq");
    let s = seq.to_str().unwrap_or_default();
    platform_sequence(6, 3, s);
    // Frame 3 cannot be read.
    std::fs::write(seq.join("images/000003.png"), b"broken").unwrap_or_else(|e| panic!("{e}"));
    let out = drogue(&["track", "--data", s, "--json"]);
    // Tracked through the broken frame; the exit status says one could not be read.
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("1 frame(s) could not be read"),
        "{}",
        text(&out.stderr)
    );
    let records = json_lines(&out.stdout);
    assert_eq!(records.len(), 7);
    let status: Vec<&str> = records[..6]
        .iter()
        .map(|r| r["status"].as_str().unwrap_or_default())
        .collect();
    assert_eq!(status[0], "detected", "{status:?}");
    assert_eq!(status[3], "lost");
    assert!(
        records[3]["notes"].to_string().contains("cannot read"),
        "{}",
        records[3]
    );
    // The filter predicts through the broken frame.
    assert!(records[3]["filtered_position"].is_array());
    for (i, r) in records[..6].iter().enumerate() {
        assert!(r["timestamp"].as_f64().is_some());
        if i != 3 {
            assert!(r["raw_position"].is_array(), "frame {i}: {r}");
            assert!(
                r["raw_relative_error"].as_f64().unwrap_or(1.0) < 0.1,
                "frame {i}: {r}"
            );
        }
    }
    assert_eq!(records[6]["summary"]["longest_lost_run"], 1);

    // Without the rim snap the boxes, and so the positions, are the networks' alone.
    let no_snap = settings(
        dir.path(),
        "no-snap.json",
        r#"{"refinement": {"snap": null}, "tracking": {"track_refinement": {"snap": null}}}"#,
    );
    let out = drogue(&["track", "--data", s, "--json", "--config", &no_snap]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let unsnapped = json_lines(&out.stdout);
    assert_eq!(unsnapped.len(), 7);
    assert_ne!(
        records[5]["raw_position"], unsnapped[5]["raw_position"],
        "{} vs {}",
        records[5], unsnapped[5]
    );
    // A filter noise that is not positive is refused, naming the field.
    let zero = settings(
        dir.path(),
        "zero.json",
        r#"{"tracking": {"filter": {"depth_noise": 0}}}"#,
    );
    let out = drogue(&["track", "--data", s, "--config", &zero]);
    refused(&out, &["tracking.filter.depth_noise", "positive"]);

    // An empty folder is an error naming it.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap_or_else(|e| panic!("{e}"));
    let out = drogue(&["track", "--data", empty.to_str().unwrap_or_default()]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("empty"), "{}", text(&out.stderr));
}

/// The mean over frames of the relative error (section VI-B) of `position` in `records`
/// against the tracker's truth by image id; with how many frames had both.
fn mean_error(
    records: &[Value],
    truth: &std::collections::HashMap<i64, Vec<f64>>,
    position: &str,
) -> (f64, usize) {
    let errors: Vec<f64> = records
        .iter()
        .filter_map(|r| {
            let t = truth.get(&r["image_id"].as_i64()?)?;
            let p: Vec<f64> = r[position]
                .as_array()?
                .iter()
                .filter_map(Value::as_f64)
                .collect();
            (p.len() == 3).then(|| (0..3).map(|k| (p[k] - t[k]).abs()).sum::<f64>() / 3.0 / t[2])
        })
        .collect();
    (
        errors.iter().sum::<f64>() / errors.len().max(1) as f64,
        errors.len(),
    )
}

/// Issue 35's headline, pinned: on a 1.5 s segment of a `flight` approach (14 → 9 m, grey,
/// seed 8) every frame is tracked, and the filtered position is better than detecting every
/// frame afresh. Documented (docs/DETECTION.md, AMD EPYC): filtered 0.104 %, per-frame
/// detection 0.238 %; the previous tracked frame (one fine pass, no recheck) 0.252 %.
#[test]
fn tracking_is_no_worse_than_detecting_every_frame() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let out = drogue(&["synth", "--print-sequence", "flight"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let mut spec: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    spec["frames"] = 45.into();
    spec["start_distance"] = 14.0.into();
    spec["end_distance"] = 9.0.into();
    let spec_file = dir.path().join("segment.json");
    std::fs::write(&spec_file, spec.to_string()).unwrap_or_else(|e| panic!("{e}"));
    let seq = dir.path().join("seq");
    let s = seq.to_str().unwrap_or_default();
    synth(&[
        "--sequence",
        "--preset",
        "flight",
        "--sequence-config",
        spec_file.to_str().unwrap_or_default(),
        "--seed",
        "8",
        "--out",
        s,
    ]);
    let out = drogue(&["track", "--data", s, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let tracked = json_lines(&out.stdout);
    let frames: Vec<&Value> = tracked.iter().filter(|r| r["summary"].is_null()).collect();
    assert_eq!(frames.len(), 45);
    assert!(frames.iter().all(|r| r["status"] != "lost"), "a frame lost");
    let truth: std::collections::HashMap<i64, Vec<f64>> = frames
        .iter()
        .filter_map(|r| {
            let t: Vec<f64> = r["truth_position"]
                .as_array()?
                .iter()
                .filter_map(Value::as_f64)
                .collect();
            Some((r["image_id"].as_i64()?, t))
        })
        .collect();
    assert_eq!(truth.len(), 45);
    let frames: Vec<Value> = frames.into_iter().cloned().collect();
    let (filtered, n) = mean_error(&frames, &truth, "filtered_position");
    assert_eq!(n, 45);
    let out = drogue(&["measure", "--data", s, "--detect", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (detected, m) = mean_error(&json_lines(&out.stdout), &truth, "position");
    assert_eq!(m, 45, "per-frame detection measured {m} of 45 frames");
    assert!(
        filtered <= detected,
        "tracked {:.3} % against per-frame detection {:.3} %",
        100.0 * filtered,
        100.0 * detected
    );
    // 1.25 × the documented 0.104 %.
    assert!(
        filtered <= 0.0013,
        "tracked {:.3} % (documented 0.104 %)",
        100.0 * filtered
    );
}

#[test]
fn measure_without_a_box_uses_the_detector() {
    let (_dir, data) = rendered("flight", 2, 78);
    let d = data.to_str().unwrap_or_default();
    let out = drogue(&[
        "measure",
        "--data",
        d,
        "--detect",
        "--camera",
        &camera(&data),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let image = data.join("images/000000.png");
    let out = drogue(&[
        "measure",
        "--image",
        image.to_str().unwrap_or_default(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = &json_lines(&out.stdout)[0];
    assert!(r["position"].is_array(), "{r}");
    assert!(r.to_string().contains("detector"), "{r}");
}

/// A box 10 % too large gives a depth about as far off (the network follows the box);
/// `"given_boxes": {"snap": true}` measures in the box snapped to the rim instead.
#[test]
fn measure_snap_takes_a_loose_box_to_the_rim() {
    let (_dir, data) = rendered("flight", 3, 79);
    let d = data.to_str().unwrap_or_default();
    edit_annotations(&data, |a| {
        let b: Vec<f64> = a["bbox"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_f64)
            .collect();
        let (cx, cy) = (b[0] + b[2] / 2.0, b[1] + b[3] / 2.0);
        let (w, h) = (1.1 * b[2], 1.1 * b[3]);
        a["bbox"] = serde_json::json!([cx - w / 2.0, cy - h / 2.0, w, h]);
    });
    let depth_errors = |extra: &[&str]| -> Vec<f64> {
        let mut args = vec!["measure", "--data", d, "--json"];
        args.extend_from_slice(extra);
        let out = drogue(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        json_lines(&out.stdout)
            .iter()
            .filter_map(|r| r["errors"]["fused"]["relative"][2].as_f64())
            .collect()
    };
    let loose = depth_errors(&[]);
    let snap = common::settings(&data, "snap.json", r#"{"given_boxes": {"snap": true}}"#);
    let snapped = depth_errors(&["--config", &snap]);
    assert_eq!(
        (loose.len(), snapped.len()),
        (3, 3),
        "{loose:?} {snapped:?}"
    );
    for (l, s) in loose.iter().zip(&snapped) {
        assert!(*l > 0.04, "the loose box's depth error {l}");
        assert!(*s < 0.5 * l, "snapped {s} against loose {l}");
    }
    // The setting is the given boxes': the detector's are snapped by its own refinement,
    // and are the same with it.
    let detected = |extra: &[&str]| {
        let mut args = vec!["measure", "--data", d, "--detect", "--json"];
        args.extend_from_slice(extra);
        let out = drogue(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        out.stdout
    };
    assert_eq!(detected(&[]), detected(&["--config", &snap]));
}

/// The flight camera as a camera file (the dataset's images carry it too).
fn camera(data: &Path) -> String {
    let file = data.join("camera.json");
    std::fs::write(
        &file,
        r#"{"fx": 1333.3333333333333, "fy": 1333.3333333333333, "cx": 639.5, "cy": 479.5}"#,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    file.display().to_string()
}

#[test]
fn washed_out_canopies_are_measured_from_the_hub() {
    // Seed 21's sun washes the canopy out to the sky's white: only the hub shows. A short,
    // slow stretch of that approach (14 → 12 m).
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let out = drogue(&["synth", "--print-sequence", "flight"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let mut spec: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    spec["frames"] = 8.into();
    spec["start_distance"] = 14.0.into();
    spec["end_distance"] = 12.0.into();
    let config = dir.path().join("washed.json");
    std::fs::write(&config, spec.to_string()).unwrap_or_else(|e| panic!("{e}"));
    let seq = dir.path().join("seq");
    let s = seq.to_str().unwrap_or_default();
    let c = config.to_str().unwrap_or_default();
    let no_washed = settings(
        dir.path(),
        "no-washed.json",
        r#"{"refinement": {"washed_canopy": null}, "tracking": {"track_refinement": {"washed_canopy": null}}}"#,
    );
    synth(&[
        "--sequence",
        "--preset",
        "flight",
        "--sequence-config",
        c,
        "--seed",
        "21",
        "--out",
        s,
    ]);

    let out = drogue(&["track", "--data", s, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    assert_eq!(records.len(), 9);
    for r in &records[..8] {
        assert!(r["notes"].to_string().contains("washed out"), "{r}");
        let error = r["raw_relative_error"].as_f64().unwrap_or(1.0);
        assert!(error < 0.02, "{r}");
    }
    // Without it (and without the verifier, which takes such a hub for a small whole
    // drogue), the hub's box fails the no-drogue check: nothing is measured.
    let out = drogue(&[
        "track",
        "--data",
        s,
        "--json",
        "--config",
        &no_washed,
        "--verifier",
        "none",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let lost = records[..8]
        .iter()
        .filter(|r| r["status"] == "lost")
        .count();
    assert!(lost >= 6, "{lost} lost");

    // Frame by frame, the box given is the rim drawn from the hub, and says so.
    let out = drogue(&["detect", "--data", s, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let washed: Vec<&Value> = records[..8]
        .iter()
        .filter(|r| r["washed_canopy"] == true)
        .collect();
    assert!(washed.len() >= 6, "{records:?}");
    for r in washed {
        assert!(r["iou"].as_f64().unwrap_or(0.0) > 0.75, "{r}");
    }
    let out = drogue(&[
        "detect",
        "--data",
        s,
        "--json",
        "--config",
        &no_washed,
        "--verifier",
        "none",
    ]);
    let records = json_lines(&out.stdout);
    assert!(
        records
            .iter()
            .all(|r| r.get("washed_canopy") != Some(&Value::Bool(true)))
    );
    let found = records[..8].iter().filter(|r| r["box"].is_array()).count();
    assert!(found <= 2, "{found} found with --no-washed");
}

/// A dataset whose annotations state the drogue's size (a 1/3-scale bench drogue) is
/// measured with that size when no --geometry is given, and says so; annotations that
/// contradict each other are refused with a message naming --geometry.
#[test]
fn measure_uses_the_geometry_a_dataset_states() {
    let (_dir, data) = rendered("platform", 2, 81);
    let d = data.to_str().unwrap_or_default();
    let out = drogue(&["measure", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("geometry from"),
        "{}",
        text(&out.stderr)
    );
    let records = json_lines(&out.stdout);
    for r in records.iter().filter(|r| r.get("position").is_some()) {
        // With the full-size drogue assumed, Z would be about three times too far.
        let z_error = r["errors"]["fused"]["relative"][2].as_f64().unwrap_or(1.0);
        assert!(z_error < 0.25, "{r}");
    }
    let mut k = 0.0;
    edit_annotations(&data, |a| {
        k += 1.0;
        a["drogue"]["depth"] = Value::from(0.05 * k);
    });
    let out = drogue(&["measure", "--data", d, "--json"]);
    refused(&out, &["state different drogues", "--geometry"]);
}

/// A dataset image without a `camera` is measured with the default camera, and the user
/// is told so (with how to give one), not left to find a wrong depth.
#[test]
fn dataset_images_without_a_camera_are_named() {
    let (_dir, data) = rendered("platform", 2, 82);
    let d = data.to_str().unwrap_or_default();
    let out = drogue(&["measure", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        !text(&out.stderr).contains("have no `camera`"),
        "{}",
        text(&out.stderr)
    );
    edit_coco(&data, |coco| {
        if let Some(first) = coco["images"].as_array_mut().and_then(|i| i.first_mut()) {
            first.as_object_mut().map(|o| o.remove("camera"));
        }
    });
    let out = drogue(&["measure", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    for needle in ["1 of 2 image(s)", "have no `camera`", "give --camera"] {
        assert!(stderr.contains(needle), "{stderr}");
    }
}

/// A measurement line says where each contour's points came from and which method gave
/// the position; the joint fit's comes with a covariance, and with the contour stage and
/// the joint fit off the line is the paper's (eq. 11 on the network's landmarks).
#[test]
fn measure_reports_the_contours_the_method_and_the_covariance() {
    let (dir, data) = rendered("platform", 4, 61);
    let d = data.to_str().unwrap_or_default();
    let lines = |extra: &[&str]| {
        let mut args = vec!["measure", "--data", d, "--json"];
        args.extend_from_slice(extra);
        let out = drogue(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        json_lines(&out.stdout)
    };
    let records = lines(&[]);
    assert_eq!(records.len(), 4);
    let mut refined = 0;
    for r in &records {
        for contour in ["inner", "outer"] {
            let c = &r["contours"][contour];
            let source = c["source"].as_str().unwrap_or_default();
            assert!(source == "refined" || source == "network", "{r}");
            refined += usize::from(source == "refined");
            assert!(c["inliers"].as_u64() <= c["points"].as_u64(), "{c}");
        }
        match r["method"].as_str() {
            Some("joint-fit") => {
                let cov = &r["covariance"];
                for i in 0..3 {
                    assert!(cov[i][i].as_f64().is_some_and(|v| v > 0.0), "{cov}");
                    for j in 0..3 {
                        let (a, b) = (cov[i][j].as_f64(), cov[j][i].as_f64());
                        assert!(
                            a.zip(b)
                                .is_some_and(|(a, b)| (a - b).abs() <= 1e-12 * a.abs().max(1e-30)),
                            "{cov}"
                        );
                    }
                }
                assert_eq!(r["position"], r["joint_fit"]["position"], "{r}");
                assert!(r["errors"]["joint_fit"]["euclidean_mm"].is_number(), "{r}");
            }
            Some("eq11") => assert_eq!(r["position"], r["fused_position"], "{r}"),
            other => panic!("method {other:?}: {r}"),
        }
    }
    assert!(
        refined > 0,
        "no contour refined on clear platform frames: {records:?}"
    );
    // The paper's pipeline: the network's landmarks, eq. 11's position.
    let paper = settings(
        dir.path(),
        "paper.json",
        r#"{"contours": null, "joint_fit": null}"#,
    );
    for r in lines(&["--config", &paper]) {
        assert_eq!(r["method"], "eq11", "{r}");
        assert_eq!(r["position"], r["fused_position"], "{r}");
        assert_eq!(r["contours"]["outer"]["source"], "network", "{r}");
        assert_eq!(r["contours"]["outer"]["points"], 32, "{r}");
        assert!(r.get("covariance").is_none(), "{r}");
    }
}

#[test]
fn a_plain_folder_of_frames_is_tracked_detected_and_measured_in_name_order() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let seq = dir.path().join("seq");
    let s = seq.to_str().unwrap_or_default();
    platform_sequence(12, 4, s);
    // The same frames as a recorder exports them: no annotations, names whose text order
    // is not their time order (f10 before f2), and a stray file.
    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap_or_else(|e| panic!("{e}"));
    for k in 0..12 {
        std::fs::copy(
            seq.join(format!("images/{k:06}.png")),
            frames.join(format!("f{k}.png")),
        )
        .unwrap_or_else(|e| panic!("{e}"));
    }
    std::fs::write(frames.join("notes.txt"), "flight 7").unwrap_or_else(|e| panic!("{e}"));
    let f = frames.to_str().unwrap_or_default();

    let annotated = drogue(&["track", "--data", s, "--json"]);
    assert!(annotated.status.success(), "{}", text(&annotated.stderr));
    // The 1/3-scale bench drogue, which the sequence's annotations carry.
    let geometry = dir.path().join("drogue.json");
    let depth = 0.25f64 / 3.0;
    std::fs::write(
        &geometry,
        format!(r#"{{"inner_radius": 0.04, "outer_radius": 0.1, "depth": {depth}}}"#),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let g = geometry.to_str().unwrap_or_default();
    let out = drogue(&[
        "track",
        "--data",
        f,
        "--json",
        "--fps",
        "30",
        "--geometry",
        g,
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("12 image file(s) are read as frames")
            && stderr.contains("1 other file(s) skipped (notes.txt)"),
        "{stderr}"
    );
    let (with_truth, plain) = (json_lines(&annotated.stdout), json_lines(&out.stdout));
    assert_eq!(plain.len(), 13);
    for (k, (a, b)) in with_truth[..12].iter().zip(&plain[..12]).enumerate() {
        assert_eq!(b["file_name"], format!("f{k}.png"));
        assert_eq!(b["frame"], k);
        // Timed by --fps as the sequence's own timestamps are: the same track.
        assert!((b["timestamp"].as_f64().unwrap_or(-1.0) - k as f64 / 30.0).abs() < 1e-9);
        // (The sequence's timestamps are written as computed by the renderer: the filter
        // may differ in the last digit.)
        let near = |key: &str| {
            let v = |r: &Value, i: usize| r[key][i].as_f64().unwrap_or(f64::NAN);
            (0..3).all(|i| (v(a, i) - v(b, i)).abs() <= 1e-9 * v(a, 2).abs())
        };
        assert!(near("raw_position"), "frame {k}: {a} vs {b}");
        assert!(near("filtered_position"), "frame {k}: {a} vs {b}");
        assert!(b["truth_position"].is_null());
    }

    // The track report: figures, the summary and a page; a second run needs --force.
    let report = dir.path().join("report");
    let r = report.to_str().unwrap_or_default();
    let out = drogue(&["track", "--data", s, "--report", r]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    for file in [
        "index.html",
        "position.png",
        "position.svg",
        "status.png",
        "error.png",
        "summary.md",
        "summary.csv",
    ] {
        assert!(report.join(file).is_file(), "{file} missing");
    }
    let summary = std::fs::read_to_string(report.join("summary.md")).unwrap_or_default();
    assert!(
        summary.contains("mean relative error, filtered"),
        "{summary}"
    );
    let out = drogue(&["track", "--data", s, "--report", r]);
    refused(&out, &["not empty", "--force"]);
    let out = drogue(&["track", "--data", s, "--report", r, "--force"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // Not into the data folder, even with --force: its figures would be frames next time.
    let out = drogue(&["track", "--data", f, "--report", f, "--force"]);
    refused(&out, &["is the --data folder", "--report"]);
    let out = drogue(&["track", "--data", f, "--annotate", f, "--force"]);
    refused(&out, &["is the --data folder", "--annotate"]);
    assert!(!frames.join("index.html").exists() && !frames.join("f0_tracked.png").exists());
    // Every frame drawn.
    let drawn = dir.path().join("drawn");
    let out = drogue(&[
        "track",
        "--data",
        f,
        "--annotate",
        drawn.to_str().unwrap_or_default(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    for k in 0..12 {
        let d = image::open(drawn.join(format!("f{k}_tracked.png")))
            .unwrap_or_else(|e| panic!("frame {k}: {e}"));
        assert_eq!((d.width(), d.height()), (1280, 960));
    }
    // Without truth there is no error figure.
    let plain_report = dir.path().join("plain");
    let out = drogue(&[
        "track",
        "--data",
        f,
        "--report",
        plain_report.to_str().unwrap_or_default(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(plain_report.join("position.png").is_file());
    assert!(!plain_report.join("error.png").exists());

    // detect: the frames scored against nothing (no truth is not "no drogue").
    let out = drogue(&["detect", "--data", f, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let records = json_lines(&out.stdout);
    let found = records.iter().filter(|r| r["box"].is_array()).count();
    assert!(found >= 10, "{found} of 12 found");
    assert!(
        records.iter().all(|r| r.get("iou").is_none()),
        "{records:?}"
    );

    // measure: the frames have no boxes; --detect finds them.
    let out = drogue(&["measure", "--data", f]);
    refused(&out, &["has no annotations.json", "--detect"]);
    let out = drogue(&["measure", "--data", f, "--detect", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(json_lines(&out.stdout).len(), 12);
}
