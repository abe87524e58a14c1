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
        features: None,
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

/// An image folder `dir/images` with classes a and b, three 8×8 PNGs each.
fn image_folder(dir: &Path) -> PathBuf {
    let root = dir.join("images");
    for (c, v) in [("a", 40u8), ("b", 200)] {
        fs::create_dir_all(root.join(c)).unwrap();
        for i in 0..3u8 {
            let img =
                GrayImage::from_fn(8, 8, |x, _| image::Luma([v.wrapping_add(i * 7 + x as u8)]));
            img.save(root.join(c).join(format!("{i}.png"))).unwrap();
        }
    }
    root
}

/// `train` on `data` into `out`: tiny and quick.
fn train_args<'a>(data: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--data",
        data,
        "--out",
        out,
        "--size",
        "8",
        "--hidden",
        "4",
        "--max-epochs",
        "2",
        "--finetune-epochs",
        "2",
        "--quiet",
    ]
}

/// An experiment file edited by `edit`, run by `command --config FILE --quick`.
fn config_fails(command: &str, text: &str, edit: impl Fn(&str) -> String) -> String {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("exp.toml");
    let edited = edit(text);
    assert_ne!(edited, text, "the edit changed nothing");
    fs::write(&cfg, edited).unwrap();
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

const POC: &str = include_str!("../experiments/poc_test1.toml");
const OFFICE: &str = include_str!("../experiments/office.toml");

// ---------- 4. late failures ----------

#[test]
fn train_checks_its_output_folder_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    let file = dir.path().join("a_file");
    fs::write(&file, "x").unwrap();
    let e = fails(&train_args(s(&data), s(&file)));
    says(&e, &["a_file", "the output folder is a file"]);
    let inside = data.join("model");
    let e = fails(&train_args(s(&data), s(&inside)));
    says(&e, &["inside the input data folder"]);
}

#[cfg(unix)]
#[test]
fn a_read_only_output_folder_is_refused_before_any_work() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    let ro = dir.path().join("ro");
    fs::create_dir(&ro).unwrap();
    fs::set_permissions(&ro, fs::Permissions::from_mode(0o555)).unwrap();
    if fs::write(ro.join("probe"), "").is_ok() {
        eprintln!("skipped: running as a user who writes anywhere");
        return;
    }
    let e = fails(&train_args(s(&data), s(&ro)));
    says(&e, &["ro", "cannot write into the output folder"]);
}

#[test]
fn an_annotated_folder_that_is_a_file_is_refused_before_searching() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = scenes_dir(dir.path(), "scene.png");
    scene_png(&scenes.join("scene.png"));
    let file = dir.path().join("annotated");
    fs::write(&file, "x").unwrap();
    let o = bench(dir.path(), &scenes, &["--annotated", s(&file)]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["annotated", "the output folder is a file"]);
    assert!(
        String::from_utf8_lossy(&o.stdout).is_empty(),
        "it searched first"
    );
}

#[test]
fn a_scene_wider_than_the_image_limits_is_refused_at_validation() {
    let e = config_fails("office", OFFICE, |t| {
        t.replace(
            "[detector.scenes]        # synth::SceneConfig\nwidth = 320",
            "[detector.scenes]\nwidth = 20000",
        )
    });
    says(
        &e,
        &["exp.toml", "detector.scenes", "20000", "image limits"],
    );
}

// ---------- 5. nonsense accepted ----------

#[test]
fn bench_with_zero_runs_is_refused() {
    let e = fails(&["bench", "--runs", "0", "--only", "gemm_roofline"]);
    says(&e, &["--runs"]);
}

#[test]
fn poc_test_with_config_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("exp.toml");
    fs::write(&cfg, POC).unwrap();
    let out = dir.path().join("o");
    let e = fails(&[
        "poc",
        "--test",
        "2",
        "--config",
        s(&cfg),
        "--quick",
        "--out",
        s(&out),
    ]);
    says(&e, &["--test 2", "--config"]);
}

#[test]
fn a_missing_optimizer_table_is_refused() {
    let e = config_fails("poc", POC, |t| {
        t.replace("[network.softmax]\nkind = \"lbfgs\"\n", "")
            .replace(
                "max_iterations = 200\n[network.finetune]",
                "[network.finetune]",
            )
    });
    says(&e, &["exp.toml", "[network.softmax]"]);
    let e = config_fails("poc", POC, |t| {
        t.replacen(
            "[network.pretrain]\nkind = \"lbfgs\"\n",
            "[network.pretrain]\n",
            1,
        )
    });
    says(&e, &["exp.toml", "[network.pretrain] must name its `kind`"]);
}

#[test]
fn zero_iterations_are_refused() {
    let e = config_fails("poc", POC, |t| {
        t.replacen(
            "[network.pretrain]\nkind = \"lbfgs\"\nmax_iterations = 100",
            "[network.pretrain]\nkind = \"lbfgs\"\nmax_iterations = 0",
            1,
        )
    });
    says(&e, &["exp.toml", "pretrain.max_iterations"]);
    let e = config_fails("office", OFFICE, |t| {
        t.replace("max_iterations = 20", "max_iterations = 0")
    });
    says(&e, &["exp.toml", "max_iterations"]);
}

#[test]
fn duplicate_class_names_in_a_model_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 16, &["sofa", "sofa"]);
    let img = dir.path().join("s.png");
    scene_png(&img);
    let e = fails(&["localize", "--model", s(&m), "--image", s(&img), "--quiet"]);
    says(&e, &["\"sofa\"", "given twice"]);
}

#[test]
fn a_scene_list_without_objects_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = dir.path().join("scenes");
    fs::create_dir_all(&scenes).unwrap();
    fs::write(
        scenes.join("scenes.json"),
        r#"{"width": 64, "height": 64, "scenes": []}"#,
    )
    .unwrap();
    let o = bench(dir.path(), &scenes, &[]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["scenes.json", "no object to search for"]);
}

#[test]
fn a_localizer_model_without_background_is_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 16, &["sofa", "chair"]);
    let img = dir.path().join("s.png");
    scene_png(&img);
    let o = run(&[
        "localize",
        "--model",
        s(&m),
        "--image",
        s(&img),
        "--max-blocks",
        "4",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    says(&err, &["no \"background\" class"]);
}

// ---------- 2. memory the input decides ----------

/// An IDX file: zero, zero, type u8, dims count, big-endian dims, data.
fn idx(dims: &[u32], data: &[u8]) -> Vec<u8> {
    let mut out = vec![0, 0, 0x08, dims.len() as u8];
    for d in dims {
        out.extend_from_slice(&d.to_be_bytes());
    }
    out.extend_from_slice(data);
    out
}

#[test]
fn sizes_above_the_memory_limit_are_refused_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    // An experiment asking for a network of 10⁶ × 10⁶ weights.
    let e = config_fails("poc", POC, |t| {
        t.replace(
            "hidden_sizes = [300, 300]",
            "hidden_sizes = [1000000, 1000000]",
        )
    });
    says(
        &e,
        &[
            "exp.toml",
            "the run needs about",
            "memory limit",
            "--max-memory",
        ],
    );
    // The CLI's hidden sizes, with the limit given on the command line.
    let data = image_folder(dir.path());
    let mut args = train_args(s(&data), s(&out));
    args.extend_from_slice(&["--max-memory", "64M"]);
    let h = args.iter().position(|a| *a == "--hidden").unwrap();
    args[h + 1] = "100000";
    let e = fails(&args);
    says(&e, &["training needs about", "64 MiB"]);
    // Images resized to a size the data set cannot hold.
    let mut args = train_args(s(&data), s(&out));
    let z = args.iter().position(|a| *a == "--size").unwrap();
    args[z + 1] = "100000";
    let e = fails(&args);
    says(&e, &["images", "100000 × 100000", "memory limit"]);
    // An IDX header announcing 400 kB of images (3.6 MB as values), in a gzip file that
    // could hold it, under a limit of 1 MiB.
    let header = idx(&[40, 100, 100], &[]);
    let gz = dir.path().join("images.idx.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    std::io::Write::write_all(&mut enc, &header).unwrap();
    std::io::Write::write_all(&mut enc, &vec![0u8; 4 << 20]).unwrap();
    fs::write(&gz, enc.finish().unwrap()).unwrap();
    let mut args = train_args(s(&gz), s(&out));
    args.extend_from_slice(&["--max-memory", "1M"]);
    let e = fails(&args);
    says(&e, &["images.idx.gz", "announces", "memory limit of 1 MiB"]);
    // A scene list of a huge scene size is checked by the image limits (see category 4);
    // a bad --max-memory is a usage error.
    let o = run(&["bench", "--max-memory", "12X"]);
    assert_eq!(o.status.code(), Some(2));
}
