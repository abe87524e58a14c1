//! What the CLI test binaries share: running the `bidirnet` binary (plainly, or killed after
//! 60 s, in a folder, under `ulimit -v`), checking its one-line errors and reading its JSON.
//! The files the tests feed it are built in [`fixtures`] (image folders, PNGs, IDX files,
//! scene lists and annotated data sets), the models in [`models`].
//!
//! Every test binary that runs the CLI has `mod common;` (`tests/hostile/main.rs`:
//! `#[path = "../common/mod.rs"] mod common;`) and uses its own part of it.
#![allow(dead_code)] // each test binary uses its own part

pub mod fixtures;
pub mod models;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The `bidirnet` binary of this build, as a command to give arguments to.
pub fn command() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bidirnet"))
}

/// `bidirnet ARGS…`, its output captured.
pub fn bidirnet(args: &[&str]) -> Output {
    command().args(args).output().expect("the binary runs")
}

/// The standard output of `bidirnet ARGS…`, which must succeed and print UTF-8.
pub fn ok(args: &[&str]) -> String {
    let out = bidirnet(args);
    assert!(
        out.status.success(),
        "bidirnet {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("the standard output is UTF-8")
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

/// A path as the `&str` argument of a command line.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temp path")
}

// ---------- under a time limit: a hang is a failure, not a stuck test ----------

/// The binary under test of [`run`] and [`fails`]: this build's, or `BIDIRNET_BIN` (to check
/// that a test fails on an older build).
pub fn bin() -> String {
    std::env::var("BIDIRNET_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_bidirnet").to_string())
}

/// Runs `bidirnet args`, killing it after 60 s (a hang is a failure, not a stuck test).
pub fn run(args: &[&str]) -> Output {
    let mut child = Command::new(bin())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let start = Instant::now();
    while child.try_wait().expect("waitable").is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().expect("killable");
            panic!("bidirnet {args:?} hung");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// Runs `cmd` as [`run`] does, killing it after 60 s.
pub fn run_command(mut cmd: Command, what: &str) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the command runs");
    let start = Instant::now();
    while child.try_wait().expect("waitable").is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().expect("killable");
            panic!("{what} hung");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// `bidirnet args` run in the folder `cwd`.
pub fn run_in(cwd: &Path, args: &[&str]) -> Output {
    let mut cmd = Command::new(bin());
    cmd.args(args).current_dir(cwd);
    run_command(cmd, &format!("bidirnet {args:?}"))
}

/// `bidirnet args` under `ulimit -v kib` (the address space the process may map).
pub fn run_under_ulimit(kib: u64, args: &[&str]) -> Output {
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(bin())
        .args(args);
    run_command(cmd, &format!("bidirnet {args:?} under ulimit -v {kib}"))
}

// ---------- one-line errors ----------

/// Runs `bidirnet args` (as [`run`] does), expects failure, and returns its one-line stderr:
/// exit status 1, no panic, one line starting `error: `.
pub fn fails(args: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "bidirnet {args:?}: {err}");
    assert!(!err.contains("panicked"), "bidirnet {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

/// Asserts that `err` says every one of `what` (the file it names, what is wrong, …).
pub fn says(err: &str, what: &[&str]) {
    for w in what {
        assert!(err.contains(w), "`{}` should say `{w}`", err.trim());
    }
}

/// Expects `out` to be a failure (exit status 1, no panic) saying every one of `what`.
pub fn refused(out: &Output, what: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    says(&err, what);
}

/// Expects `out` to be one `error:` line saying `what`, before any work (nothing on stdout).
pub fn refused_up_front(out: &Output, what: &[&str]) {
    refused(out, what);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(
        out.stdout.is_empty(),
        "worked first: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// Runs `command --config FILE --quick` on `text` edited by `edit` (which must change it),
/// written as `file` in a fresh folder; the command must fail, and its one-line error is
/// returned.
pub fn config_fails(
    command: &str,
    file: &str,
    text: &str,
    edit: impl Fn(&str) -> String,
) -> String {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join(file);
    let edited = edit(text);
    assert_ne!(edited, text, "the edit changed nothing");
    std::fs::write(&cfg, edited).unwrap();
    let out = dir.path().join("o");
    fails(&[
        command,
        "--config",
        s(&cfg),
        "--quick",
        "--quiet",
        "--out",
        s(&out),
    ])
}
