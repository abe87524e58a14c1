//! Results and output folders (issue #35): a standard output that cannot be written is one
//! error line, not a panic; an output folder is replaced whole or not at all, never written
//! over a folder of another kind or over an input; what is saved loads.

use crate::common::fixtures::image_folder;
use crate::common::{bin, s, says};
use crate::train_args;
use std::process::{Command, Stdio};

/// `bidirnet args` with its standard output on `/dev/full` (every write fails with ENOSPC):
/// its status and its standard error.
#[cfg(target_os = "linux")]
fn onto_full_disk(args: &[&str]) -> (Option<i32>, String) {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let o = Command::new(bin())
        .args(args)
        .stdout(Stdio::from(full))
        .stderr(Stdio::piped())
        .output()
        .expect("the binary runs");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Fails on the old binary: `println!` panicked (status 101) and the message was lost.
#[cfg(target_os = "linux")]
#[test]
fn a_full_standard_output_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let synth = dir.path().join("synth");
    let data = image_folder(dir.path());
    let model = dir.path().join("model");
    let runs: [Vec<&str>; 2] = [
        vec![
            "synth",
            "--what",
            "poc",
            "--train-per-class",
            "1",
            "--test-per-class",
            "1",
            "--out",
            s(&synth),
        ],
        train_args(s(&data), s(&model)),
    ];
    for args in &runs {
        let (code, err) = onto_full_disk(args);
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        says(
            &err,
            &["error: ", "standard output", "No space left on device"],
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
