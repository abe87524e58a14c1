//! Text readers (configs, score CSVs, scene lists) that would hang or read forever: FIFOs and
//! devices are refused, and so is a text input over its 256 MiB limit.

use crate::bench;
use crate::common::fixtures::make_fifo;
use crate::common::{fails, s, says};
use std::fs;

#[cfg(unix)]
#[test]
fn text_readers_refuse_fifos_and_devices() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("exp.toml");
    if !make_fifo(&fifo) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    let out = dir.path().join("o");
    for cfg in [s(&fifo), "/dev/zero"] {
        let e = fails(&[
            "poc",
            "--config",
            cfg,
            "--quick",
            "--quiet",
            "--out",
            s(&out),
        ]);
        says(&e, &[cfg, "not a regular file"]);
    }
    let csv = dir.path().join("ok.csv");
    fs::write(&csv, "id,scene\n").unwrap();
    for bad in [s(&fifo), "/dev/zero"] {
        let e = fails(&[
            "fuse",
            "--scene-scores",
            bad,
            "--object-scores",
            s(&csv),
            "--labels",
            s(&csv),
            "--train-labels",
            s(&csv),
            "--out",
            s(&out),
        ]);
        says(&e, &[bad, "not a regular file"]);
    }
    // scenes.json itself a FIFO.
    let scenes = dir.path().join("scenes");
    fs::create_dir_all(&scenes).unwrap();
    assert!(make_fifo(&scenes.join("scenes.json")));
    let o = bench(dir.path(), &scenes, &[]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["scenes.json", "not a regular file"]);
}

#[test]
fn a_text_input_over_the_limit_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.toml");
    let f = fs::File::create(&big).unwrap();
    // Sparse: 300 MiB of nothing, more than the 256 MiB limit, costs no disk.
    f.set_len(300 << 20).unwrap();
    let e = fails(&[
        "poc",
        "--config",
        s(&big),
        "--quick",
        "--quiet",
        "--out",
        s(&dir.path().join("o")),
    ]);
    says(&e, &["big.toml", "limit of 256 MiB"]);
}
