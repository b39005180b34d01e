//! Helpers shared by the CLI tests.
#![allow(dead_code, clippy::expect_used)]

use std::process::{Command, Output};

/// Run the `drogue` binary with `args`.
pub fn drogue(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drogue"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Bytes of a process's output as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Assert that a run failed and that its error output names every one of `needles`;
/// gives that output.
#[track_caller]
pub fn refused(out: &Output, needles: &[&str]) -> String {
    let err = text(&out.stderr);
    assert!(!out.status.success(), "the run succeeded: {err}");
    for n in needles {
        assert!(err.contains(n), "no `{n}` in: {err}");
    }
    err
}

/// Write a `--config` settings file `name` with `json` into `dir`; its path.
pub fn settings(dir: &std::path::Path, name: &str, json: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, json).expect("the settings file is written");
    path.to_string_lossy().into_owned()
}

/// Render a synthetic dataset into `out`: `drogue synth ARGS --out OUT`, `args` split at
/// spaces; the run must succeed. Gives its output.
#[track_caller]
pub fn synth(out: &std::path::Path, args: &str) -> Output {
    let out = out.to_string_lossy();
    let mut all = vec!["synth"];
    all.extend(args.split_whitespace());
    all.extend(["--out", &out]);
    let run = drogue(&all);
    assert!(run.status.success(), "{}", text(&run.stderr));
    run
}
