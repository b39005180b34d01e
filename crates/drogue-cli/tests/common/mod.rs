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
