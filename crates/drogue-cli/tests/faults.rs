//! Faults: `synth`, `train`, `train-detector` and `measure --annotate` killed (SIGKILL) at
//! moments drawn from a seeded generator across an uninterrupted run's duration, then
//! resumed (or, for `measure`, rerun with `--force`) until one run finishes. The folder
//! then holds the same bytes as the uninterrupted run's, and no temporary file is left
//! behind: nothing half-written is taken for whole.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{drogue, synth, text};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every file under `dir` (relative name → bytes), but the ones named in `skip`.
fn files(dir: &Path, skip: &[&str]) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, skip: &[&str], out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            let path = entry.path();
            let name = path.strip_prefix(root).unwrap().to_path_buf();
            if skip.iter().any(|k| name == Path::new(k)) {
                continue;
            }
            if path.is_dir() {
                walk(root, &path, skip, out);
            } else {
                out.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, skip, &mut out);
    out
}

/// The two folders hold the same files with the same bytes (named where they differ).
fn assert_same_files(reference: &Path, other: &Path, skip: &[&str]) {
    let (a, b) = (files(reference, skip), files(other, skip));
    let names = |m: &BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "the folders hold other files");
    let differ: Vec<_> = a
        .iter()
        .filter(|(k, v)| b[*k] != **v)
        .map(|(k, _)| k)
        .collect();
    assert!(differ.is_empty(), "these files differ: {differ:?}");
}

/// A small seeded generator of kill moments (SplitMix64).
struct Moments(u64);

impl Moments {
    fn next_fraction(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Run `args` and kill it after `after`; whether it was killed (not finished before).
fn run_and_kill(args: &[String], after: Duration) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_drogue"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while started.elapsed() < after {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let killed = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let _ = child.wait();
    killed
}

/// No temporary file of an atomic write (`.NAME.PID.tmp`) and no checkpoint stage under `dir`.
fn assert_nothing_half_written(dir: &Path) {
    for name in files(dir, &[]).keys() {
        let last = name.file_name().unwrap().to_string_lossy();
        assert!(
            !(last.starts_with('.') && last.ends_with(".tmp")),
            "a temporary file is left: {}",
            name.display()
        );
        assert!(
            !name.starts_with(drogue_nn::STAGE_DIR),
            "a checkpoint stage is left: {}",
            name.display()
        );
    }
}

/// Run `fresh(out)` uninterrupted into `reference`; then into `out`, kill it `kills`
/// times at seeded moments within the reference run's duration, each time continuing with
/// `again(out)` (or `fresh(out)` with `--force` where `left` says nothing was begun;
/// otherwise `left` gives the share of the work still to do, which scales the next moment);
/// finish with one run left alone. Returns the number of kills that landed mid-run (the
/// kills are tried until `kills` land, at most four times as often).
fn kill_and_continue(
    root: &Path,
    seed: u64,
    kills: usize,
    fresh: impl Fn(&Path) -> Vec<String>,
    again: impl Fn(&Path) -> Vec<String>,
    left: impl Fn(&Path) -> Option<f64>,
) -> (PathBuf, PathBuf, usize) {
    let reference = root.join("reference");
    let started = Instant::now();
    let args = fresh(&reference);
    let out = drogue(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", text(&out.stderr));
    let duration = started.elapsed();
    let interrupted = root.join("interrupted");
    let mut moments = Moments(seed);
    let mut landed = 0;
    let next = |dir: &Path| {
        if left(dir).is_some() {
            again(dir)
        } else {
            let mut a = fresh(dir);
            a.push("--force".into());
            a
        }
    };
    // A run that finishes before its moment (the machine is faster now than for the
    // reference) ends its chain; the next chain starts from nothing.
    let mut chain = 0;
    let mut attempts = 0;
    while landed < kills && attempts < 4 * kills {
        let args = if chain == 0 {
            fresh(&interrupted)
        } else {
            next(&interrupted)
        };
        // A resumed run has less left to do: its kill comes within what is left.
        let share = if chain == 0 {
            1.0
        } else {
            left(&interrupted).unwrap_or(1.0)
        };
        let after = duration.mul_f64(moments.next_fraction() * share.clamp(0.05, 1.0));
        let killed = run_and_kill(&args, after);
        eprintln!("run {attempts}: killed after {after:?} of {duration:?}: {killed}");
        attempts += 1;
        if killed {
            landed += 1;
            chain += 1;
        } else {
            std::fs::remove_dir_all(&interrupted).unwrap();
            chain = 0;
        }
    }
    let args = next(&interrupted);
    let out = drogue(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        out.status.success() || text(&out.stderr).contains("the run is finished"),
        "{args:?}: {}",
        text(&out.stderr)
    );
    (reference, interrupted, landed)
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn synth_args(count: &str, out: &Path) -> Vec<String> {
    strings(&[
        "synth",
        "--preset",
        "flight",
        "--count",
        count,
        "--seed",
        "3",
        "--grey",
        "--out",
        s(out),
    ])
}

#[test]
fn synth_killed_and_resumed_writes_the_same_dataset() {
    let root = tempfile::tempdir().unwrap();
    let (reference, interrupted, landed) = kill_and_continue(
        root.path(),
        11,
        8,
        |out| synth_args("60", out),
        |out| {
            let mut a = synth_args("60", out);
            a.push("--resume".into());
            a
        },
        |out| {
            out.join("spec.json").is_file().then(|| {
                let done = std::fs::read_dir(out.join("images")).map_or(0, |d| d.count());
                1.0 - done as f64 / 60.0
            })
        },
    );
    assert_eq!(landed, 8, "kills that landed mid-run");
    assert_nothing_half_written(&interrupted);
    assert_same_files(&reference, &interrupted, &[]);
}

#[test]
fn training_killed_and_resumed_ends_with_the_same_weights() {
    let args = "train --arch sc1 --iterations 16 --batch 4 --validate-every 2 --seed 5";
    training_resumes_to_the_same_bytes(12, "--preset flight --count 16 --seed 3 --grey", args, 16);
}

/// Training on a dataset made by `synth ARGS` (the command `args`, split at spaces, of
/// `iterations` steps) killed six times at moments of `seed` and resumed ends with the
/// same files as an uninterrupted run; the record (`training.json`), which says how long
/// this process ran and where it resumed, excepted.
fn training_resumes_to_the_same_bytes(seed: u64, synth_args: &str, args: &str, iterations: u64) {
    let root = tempfile::tempdir().unwrap();
    let root = root.path();
    let data = &root.join("data");
    synth(data, synth_args);
    let train = |out: &Path| {
        let mut a = strings(&args.split_whitespace().collect::<Vec<_>>());
        a.extend(strings(&["--data", s(data), "--out", s(out)]));
        a
    };
    let (reference, interrupted, landed) = kill_and_continue(
        root,
        seed,
        6,
        train,
        |out| {
            let mut a = train(out);
            a.push("--resume".into());
            a
        },
        |out| steps_left(out, iterations),
    );
    assert!(landed >= 4, "only {landed} kills landed mid-run");
    assert_nothing_half_written(&interrupted);
    assert_same_files(&reference, &interrupted, &["training.json"]);
}

/// The share of `iterations` a training folder's checkpoint has still to do (`None`: no
/// checkpoint yet).
fn steps_left(dir: &Path, iterations: u64) -> Option<f64> {
    drogue_nn::checkpoint_step(dir).map(|step| 1.0 - step as f64 / iterations as f64)
}

#[test]
fn detector_training_killed_and_resumed_ends_with_the_same_detector() {
    let args = "train-detector --batch 2 --iterations 8 --validate-every 2";
    training_resumes_to_the_same_bytes(
        13,
        "--preset platform --full-frame --count 6 --seed 5",
        args,
        8,
    );
}

#[test]
fn measure_annotate_killed_and_rerun_draws_the_same_images() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    synth(&data, "--preset flight --count 24 --seed 3 --grey");
    let measure = |out: &Path| {
        strings(&[
            "measure",
            "--data",
            s(&data),
            "--json",
            "--annotate",
            s(out),
        ])
    };
    let (reference, interrupted, landed) = kill_and_continue(
        root.path(),
        14,
        5,
        measure,
        |out| {
            let mut a = measure(out);
            a.push("--force".into());
            a
        },
        |_| Some(1.0),
    );
    assert!(landed >= 4, "only {landed} kills landed mid-run");
    assert_nothing_half_written(&interrupted);
    assert_same_files(&reference, &interrupted, &[]);
}
