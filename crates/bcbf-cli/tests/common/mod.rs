//! What the CLI test files share: running the binary, a fresh temporary directory, stderr as text.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `bcbf` binary with `args`.
pub fn bcbf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A fresh, empty directory `bcbf-SUITE-PID-NAME` under the system's temporary directory.
pub fn temp_dir(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bcbf-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A finished command's standard error.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
