//! Hostile input, round two (issue #15), one test per case and by category: writes outside the
//! output folder (1), sizes the input decides (2), readers that would hang or read forever
//! (3), late failures (4), nonsense accepted (5) and honest reports (6). Each must be a
//! one-line `error: ...` and exit status 1 before any work — or, for (5), a warning — and
//! never a panic, a hang or a huge allocation.

use bidirnet::data::model_io::{Model, Preprocessing};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use image::GrayImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The binary under test: this build's, or `BIDIRNET_BIN` (to check that a test fails on an
/// older build).
fn bin() -> String {
    std::env::var("BIDIRNET_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_bidirnet").to_string())
}

/// Runs `bidirnet args`, killing it after 60 s (a hang is a failure, not a stuck test).
fn run(args: &[&str]) -> Output {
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

/// Expects failure and returns the one-line stderr.
fn fails(args: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "bidirnet {args:?}: {err}");
    assert!(!err.contains("panicked"), "bidirnet {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

/// Asserts that `err` says every one of `what`.
fn says(err: &str, what: &[&str]) {
    for w in what {
        assert!(err.contains(w), "`{}` should say `{w}`", err.trim());
    }
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temp path")
}

/// A random model for `side`×`side` images with the classes `classes`.
fn save_model(dir: &Path, name: &str, side: usize, classes: &[&str]) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let ae = SparseAutoencoder::<f32>::init(side * side, 3, Transfer::Logsig, &mut rng);
    let model = Model {
        network: StackedNetwork::new(vec![ae], Softmax::init(3, classes.len(), &mut rng)).unwrap(),
        class_names: classes.iter().map(|c| c.to_string()).collect(),
        preprocessing: Preprocessing::image(side, side, "catmull-rom"),
        training: serde_json::Value::Null,
    };
    let path = dir.join(name);
    model.save(&path).unwrap();
    path
}

/// A 64×64 scene PNG at `path`.
fn scene_png(path: &Path) {
    let img = GrayImage::from_fn(64, 64, |x, y| image::Luma([((x * 3 + y * 5) % 256) as u8]));
    img.save(path).unwrap();
}

/// A scene folder `dir/scenes` whose one entry is `file` with a sofa at (8, 8, 32 × 32).
fn scenes_dir(dir: &Path, file: &str) -> PathBuf {
    let scenes = dir.join("scenes");
    fs::create_dir_all(&scenes).unwrap();
    let index = serde_json::json!({
        "width": 64, "height": 64,
        "scenes": [{"file": file, "objects": [
            {"class": "sofa", "label": 4, "x": 8, "y": 8, "w": 32, "h": 32}]}]
    });
    fs::write(scenes.join("scenes.json"), index.to_string()).unwrap();
    scenes
}

/// `localize-bench` of a random 16×16 sofa/chair model over `scenes`, with `extra` options.
fn bench(dir: &Path, scenes: &Path, extra: &[&str]) -> Output {
    let model = save_model(dir, "model", 16, &["sofa", "chair", "background"]);
    let mut args = vec![
        "localize-bench",
        "--model",
        s(&model),
        "--scenes",
        s(scenes),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

fn make_fifo(path: &Path) -> bool {
    Command::new("mkfifo")
        .arg(path)
        .status()
        .is_ok_and(|s| s.success())
}

// ---------- 1. writes outside the output folder ----------

#[test]
fn a_scene_file_outside_its_folder_is_refused_naming_the_entry() {
    let dir = tempfile::tempdir().unwrap();
    scene_png(&dir.path().join("x.png"));
    let out = dir.path().join("annotated");
    for file in ["../x.png", s(&dir.path().join("x.png"))] {
        let scenes = scenes_dir(dir.path(), file);
        let o = bench(dir.path(), &scenes, &["--annotated", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{file}: {err}");
        says(&err, &["scenes.json", file, "inside"]);
    }
    assert!(!dir.path().join("x_sofa.png").exists());
    assert!(!out.exists() || fs::read_dir(&out).unwrap().next().is_none());
}

// ---------- 3. readers that hang or read forever ----------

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

// ---------- 6. honest reports ----------

#[test]
fn bench_statistics_over_no_correct_detection_are_null() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = scenes_dir(dir.path(), "scene.png");
    scene_png(&scenes.join("scene.png"));
    let json = dir.path().join("bench.json");
    // A threshold of 1 is never reached by a random model: no search finds anything.
    let o = bench(
        dir.path(),
        &scenes,
        &["--threshold", "1", "--json", s(&json)],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["searches"], 1);
    assert!(r["time_ms"].is_null(), "{}", r["time_ms"]);
    assert_eq!(r["detection_rate"], 0.0);
    assert!(r["time_ms_all"]["median"].is_number());
    assert_eq!(r["thesis_seconds_per_object"]["min"], 1.0);
    assert_eq!(r["thesis_seconds_per_object"]["max"], 13.0);
}
