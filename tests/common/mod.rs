//! What the CLI test files share: running the `bidirnet` binary and reading its JSON.
#![allow(dead_code)] // each test file uses its own part

use std::path::Path;
use std::process::{Command, Output};

/// `bidirnet ARGS…`, its output captured.
pub fn bidirnet(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bidirnet"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// The standard output of `bidirnet ARGS…`, which must succeed.
pub fn ok(args: &[&str]) -> String {
    let out = bidirnet(args);
    assert!(
        out.status.success(),
        "bidirnet {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The standard error of `bidirnet ARGS…`, which must fail.
pub fn err(args: &[&str]) -> String {
    let out = bidirnet(args);
    assert!(!out.status.success(), "bidirnet {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A JSON file, parsed.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
