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
    save_for_bin(&model, &path);
    path
}

/// Saves `model` into `path` as the binary under test reads it: for an older build
/// (`BIDIRNET_BIN`), without the description checksum it does not know, as it wrote models
/// (the form this build still loads).
fn save_for_bin(model: &Model<f32>, path: &Path) {
    use bidirnet::data::model_io::{META_KEY, WEIGHTS_FILE};
    model.save(path).unwrap();
    if std::env::var_os("BIDIRNET_BIN").is_none() {
        return;
    }
    let weights = path.join(WEIGHTS_FILE);
    let bytes = fs::read(&weights).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let text = &header.metadata().as_ref().unwrap()[META_KEY];
    let mut meta: serde_json::Value = serde_json::from_str(text).unwrap();
    meta.as_object_mut().unwrap().remove("description_checksum");
    let text = serde_json::to_string_pretty(&meta).unwrap() + "\n";
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let info = std::collections::HashMap::from([(META_KEY.to_string(), text)]);
    fs::write(
        &weights,
        safetensors::serialize(st.tensors(), &Some(info)).unwrap(),
    )
    .unwrap();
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

// ---------- round two: what the first round left ----------

const ROOMS: &str = include_str!("../experiments/rooms.toml");

/// A results folder whose `config.resolved.toml` says it holds a `mode` run.
fn results_of(dir: &Path, mode: &str) -> PathBuf {
    fs::create_dir_all(dir).unwrap();
    fs::write(
        dir.join("config.resolved.toml"),
        format!("# bidirnet run: {mode}\nname = \"x\"\n"),
    )
    .unwrap();
    dir.to_path_buf()
}

#[test]
fn a_quick_run_into_the_results_of_a_full_run_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let full = results_of(&dir.path().join("full"), "full");
    let e = fails(&["poc", "--quick", "--quiet", "--out", s(&full)]);
    says(
        &e,
        &[
            "full",
            "holds the results of a full run",
            "a quick run would mix",
        ],
    );
    let quick = results_of(&dir.path().join("quick"), "quick");
    let e = fails(&["office", "--quiet", "--out", s(&quick)]);
    says(
        &e,
        &["holds the results of a quick run", "a full run would mix"],
    );
    // A folder of an earlier version: the report's `quick` field says which.
    let old = dir.path().join("old");
    fs::create_dir_all(&old).unwrap();
    fs::write(old.join("summary.json"), r#"{"quick": false}"#).unwrap();
    let e = fails(&["poc", "--quick", "--quiet", "--out", s(&old)]);
    says(&e, &["summary.json", "full run"]);
    // reproduce checks every experiment's folder before the first starts.
    let all = dir.path().join("all");
    results_of(&all.join("office"), "full");
    let start = Instant::now();
    let e = fails(&["reproduce", "--quick", "--quiet", "--out", s(&all)]);
    says(&e, &["office", "full run"]);
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "refused only after work"
    );
    assert!(!all.join("poc1").exists(), "poc ran before the refusal");
}

#[test]
fn a_run_records_its_mode_in_the_resolved_config() {
    use bidirnet::experiments::{check_run_mode, write_resolved_config, RunOptions};
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        quick: true,
        ..RunOptions::new(1, dir.path().join("o"))
    };
    write_resolved_config(&opts, &serde_json::json!({"name": "x"})).unwrap();
    let text = fs::read_to_string(opts.out.join("config.resolved.toml")).unwrap();
    assert!(text.starts_with("# bidirnet run: quick\n"), "{text}");
    assert!(check_run_mode(&opts.out, true).is_ok());
    assert!(check_run_mode(&opts.out, false).is_err());
    // The resolved config stays a valid TOML file.
    assert!(text.parse::<toml::Table>().is_ok());
}

#[test]
fn a_training_set_of_one_class_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // (Image folders of one class folder were refused already.) IDX labels all 0, and a
    // folder whose second class folder holds no image.
    let px: Vec<u8> = (0..4 * 16).map(|i| (i * 37 % 256) as u8).collect();
    let images = dir.path().join("images.idx");
    let labels = dir.path().join("labels.idx");
    fs::write(&images, idx(&[4, 4, 4], &px)).unwrap();
    fs::write(&labels, idx(&[4], &[0, 0, 0, 0])).unwrap();
    let out = dir.path().join("m");
    let mut args = train_args(s(&images), s(&out));
    args.extend_from_slice(&["--labels", s(&labels)]);
    let e = fails(&args);
    says(
        &e,
        &[
            "images.idx",
            "all of one class (\"0\")",
            "at least two classes",
        ],
    );
    let data = image_folder(dir.path());
    for f in fs::read_dir(data.join("b")).unwrap() {
        fs::remove_file(f.unwrap().path()).unwrap();
    }
    let e = fails(&train_args(s(&data), s(&out)));
    says(&e, &["images", "b"]);
}

#[test]
fn a_class_without_training_examples_is_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    // Six 4×4 images labelled 0, 0, 0, 2, 2, 2: class "1" is listed (labels run 0..=2) and
    // has no example.
    let px: Vec<u8> = (0..6 * 16).map(|i| (i * 37 % 256) as u8).collect();
    let images = dir.path().join("images.idx");
    let labels = dir.path().join("labels.idx");
    fs::write(&images, idx(&[6, 4, 4], &px)).unwrap();
    fs::write(&labels, idx(&[6], &[0, 0, 0, 2, 2, 2])).unwrap();
    let out = dir.path().join("m");
    let mut args = train_args(s(&images), s(&out));
    args.extend_from_slice(&["--labels", s(&labels)]);
    let o = run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    says(
        warnings[0],
        &[
            "images.idx",
            "fewer than two training examples",
            "\"1\" (0)",
        ],
    );
}

#[test]
fn output_files_and_folders_are_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    let model = save_model(dir.path(), "model", 8, &["a", "b"]);
    let folder = dir.path().join("a_folder");
    fs::create_dir(&folder).unwrap();
    let file = dir.path().join("a_file");
    fs::write(&file, "x").unwrap();
    let eval = |flag: &str, p: &Path| {
        fails(&["eval", "--model", s(&model), "--data", s(&data), flag, s(p)])
    };
    says(
        &eval("--json", &folder),
        &["a_folder", "the output file is a folder"],
    );
    says(
        &eval("--png", &data.join("a/x.png")),
        &["inside the input data folder"],
    );
    let weights = model.join("model.safetensors");
    let e = fails(&["viz", "weights", "--model", s(&model), "--out", s(&weights)]);
    says(&e, &["inside the input data folder"]);
    let e = fails(&["synth", "--what", "office", "--out", s(&file)]);
    says(&e, &["a_file", "the output folder is a file"]);
    let e = fails(&["reproduce", "--quick", "--quiet", "--out", s(&file)]);
    says(&e, &["the output folder is a file"]);
    let e = fails(&["bench", "--only", "softmax", "--json", s(&folder)]);
    says(&e, &["the output file is a folder"]);
    let ikea = dir.path().join("ikea");
    fs::create_dir(&ikea).unwrap();
    let inside = ikea.join("results");
    let e = fails(&["rooms", "--quick", "--data", s(&ikea), "--out", s(&inside)]);
    says(&e, &["inside the input data folder"]);
    let scene = dir.path().join("scene.png");
    scene_png(&scene);
    let e = fails(&[
        "localize",
        "--model",
        s(&model),
        "--image",
        s(&scene),
        "--json",
        s(&scene),
    ]);
    says(&e, &["scene.png", "the output file is the input"]);
    let scenes = scenes_dir(dir.path(), "scene.png");
    let o = bench(dir.path(), &scenes, &["--histogram", s(&folder)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["the output file is a folder"]);
}

#[test]
fn the_remaining_input_sizes_are_refused_above_the_memory_limit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    // synth: a million scenes of 10⁴ × 10⁴ pixels.
    let e = fails(&[
        "synth",
        "--what",
        "scenes",
        "--scenes",
        "1000000",
        "--scene-size",
        "10000x10000",
        "--out",
        s(&out),
    ]);
    says(
        &e,
        &["1000000 images of 10000 × 10000 pixels", "memory limit"],
    );
    let e = fails(&[
        "synth",
        "--what",
        "office",
        "--train-per-class",
        "1000000000000",
        "--out",
        s(&out),
    ]);
    says(&e, &["images of", "memory limit"]);
    // localize: a batch of 10¹² blocks.
    let model = save_model(dir.path(), "model", 16, &["sofa", "chair"]);
    let scene = dir.path().join("scene.png");
    scene_png(&scene);
    let e = fails(&[
        "localize",
        "--model",
        s(&model),
        "--image",
        s(&scene),
        "--batch",
        "1000000000000",
        "--max-blocks",
        "1000000000000",
    ]);
    says(&e, &["--batch 1000000000000", "memory limit"]);
    // Convolutional features: the default 20 000 patches do not fit in 16 MiB, the tiny
    // network does; `train` refuses the features and the network together before either
    // starts (the features' own check, inside the library, says "the convolutional
    // features").
    let data = image_folder(dir.path());
    let mut args = train_args(s(&data), s(&out));
    let z = args.iter().position(|a| *a == "--size").unwrap();
    args[z + 1] = "16";
    args.extend_from_slice(&["--features", "conv", "--max-memory", "16M"]);
    let e = fails(&args);
    says(&e, &["training needs about", "16 MiB"]);
}

#[test]
fn a_model_description_that_disagrees_with_its_network_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let ae = SparseAutoencoder::<f32>::init(16, 3, Transfer::Logsig, &mut rng);
    let model = Model {
        network: StackedNetwork::new(vec![ae], Softmax::init(3, 2, &mut rng)).unwrap(),
        class_names: vec!["a".into(), "b".into()],
        // 100 000 × 100 000 pixels for a network of 16 inputs: every image resized to 40 GB.
        preprocessing: Preprocessing::image(100_000, 100_000, "catmull-rom"),
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.path().join("m");
    model.save(&path).unwrap();
    let data = image_folder(dir.path());
    let e = fails(&["eval", "--model", s(&path), "--data", s(&data)]);
    says(
        &e,
        &["model.safetensors", "does not match the network's input"],
    );
}

#[test]
fn rooms_files_named_by_the_config_stay_inside_the_data_folder() {
    for (key, line) in [
        ("rooms_file", "rooms_file = \"room_scenes.json\""),
        ("rooms_folder", "rooms_folder = \"room_scenes\""),
    ] {
        for bad in ["../elsewhere", "/etc"] {
            let e = config_fails("rooms", ROOMS, |t| {
                t.replace(line, &format!("{key} = \"{bad}\""))
            });
            says(&e, &["exp.toml", key, bad, "must stay inside"]);
        }
    }
}

#[test]
fn a_network_without_a_model_folder_writes_no_file_when_its_loss_diverges() {
    use bidirnet::experiments::checkpoints::{CheckpointOptions, NetworkCheckpoints};
    use bidirnet::experiments::trained::train_and_evaluate;
    use bidirnet::experiments::Quiet;
    use bidirnet::training::train::TrainConfig;
    let cwd_file = Path::new("nonfinite.safetensors");
    let before = cwd_file.exists();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let inputs = ndarray::Array2::from_shape_fn((6, 4), |_| rand::Rng::random::<f32>(&mut rng));
    let train = bidirnet::data::Dataset {
        inputs,
        labels: vec![0, 1, 0, 1, 0, 1],
        class_names: vec!["a".into(), "b".into()],
        image_size: None,
    };
    // λ = 1e300 is inf in f32: the first cost is already non-finite.
    let mut cfg = TrainConfig {
        hidden_sizes: vec![3],
        weight_decay: 1e300,
        ..TrainConfig::default()
    };
    for o in cfg.stages_mut() {
        o.max_iterations = 3;
    }
    let ck = NetworkCheckpoints::none("places");
    let e = train_and_evaluate(&train, None, &cfg, 1, &mut Quiet, &ck)
        .err()
        .expect("an error");
    assert!(e.to_string().contains("non-finite"), "{e}");
    assert!(!e.to_string().contains("saved in"), "{e}");
    assert_eq!(
        cwd_file.exists(),
        before,
        "nonfinite.safetensors written into the cwd"
    );
    // Checkpoints asked for a network without a folder: refused, nothing written.
    let every = CheckpointOptions::new(Some(1), false, None);
    let ck = NetworkCheckpoints {
        args: &every,
        dir: None,
        network: "x".into(),
    };
    let e = train_and_evaluate(&train, None, &cfg, 1, &mut Quiet, &ck)
        .err()
        .expect("an error");
    assert!(e.to_string().contains("need a model folder"), "{e}");
}

// ---------- issue #15, round three: what the audit of round two still found ----------

/// A refused output folder inside the data is not created there: an empty folder in an image
/// folder would be an extra class of the next run.
#[test]
fn a_refused_output_folder_is_not_left_inside_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    for inside in [
        data.join("model"),
        data.join("new/deeper"),
        data.join("a/../m"),
    ] {
        let e = fails(&train_args(s(&data), s(&inside)));
        says(&e, &["inside the input data folder"]);
    }
    let mut left: Vec<String> = fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["a", "b"], "the data folder changed");
    assert!(!data.join("a/model").exists() && !data.join("a/m").exists());
}

/// `localize-bench` of a random 16×16 chair model over `--annotations annotations`.
fn annotations_bench(dir: &Path, annotations: &Path, extra: &[&str]) -> Output {
    let model = save_model(dir, "model", 16, &["chair", "background"]);
    let mut args = vec![
        "localize-bench",
        "--model",
        s(&model),
        "--annotations",
        s(annotations),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// Expects `out` to be a one-line error saying every one of `what`.
fn refused(out: &Output, what: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    says(&err, what);
}

/// A COCO file `dir/coco/c.json` with `categories` (JSON) and a chair box in its one image,
/// `a.png` beside it.
fn coco_dir(dir: &Path, categories: &str) -> PathBuf {
    let coco = dir.join("coco");
    fs::create_dir_all(&coco).unwrap();
    scene_png(&coco.join("a.png"));
    let json = format!(
        r#"{{"images": [{{"id": 1, "file_name": "a.png", "width": 64, "height": 64}}],
            "annotations": [{{"image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}}],
            "categories": {categories}}}"#
    );
    fs::write(coco.join("c.json"), json).unwrap();
    coco.join("c.json")
}

#[test]
fn bench_outputs_stay_out_of_the_annotated_image_folder() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    let images = coco.parent().unwrap();
    let ok = annotations_bench(dir.path(), &coco, &[]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // COCO's images are the file's folder by default, and with --images.
    let annotated = images.join("annotated");
    let json = images.join("bench.json");
    for extra in [
        vec!["--annotated", s(&annotated)],
        vec!["--json", s(&json)],
        vec!["--images", s(images), "--annotated", s(&annotated)],
    ] {
        let o = annotations_bench(dir.path(), &coco, &extra);
        refused(&o, &["inside the input data folder"]);
    }
    assert!(!annotated.exists() && !json.exists());
}

#[cfg(unix)]
#[test]
fn a_label_or_xml_file_that_is_a_fifo_or_a_device_is_refused_not_skipped() {
    let dir = tempfile::tempdir().unwrap();
    // YOLO: a.png's label file a FIFO, then /dev/zero.
    let yolo = dir.path().join("yolo");
    fs::create_dir_all(yolo.join("images/val")).unwrap();
    fs::create_dir_all(yolo.join("labels/val")).unwrap();
    scene_png(&yolo.join("images/val/a.png"));
    let yaml = yolo.join("data.yaml");
    fs::write(&yaml, "path: .\nval: images/val\nnames: [chair]\n").unwrap();
    let label = yolo.join("labels/val/a.txt");
    if !make_fifo(&label) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["a.txt", "not a regular file"],
    );
    fs::remove_file(&label).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &label).unwrap();
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["a.txt", "not a regular file"],
    );
    // Pascal VOC: one good file and one FIFO.
    let voc = dir.path().join("voc");
    fs::create_dir_all(&voc).unwrap();
    let xml = "<annotation><filename>a.png</filename><size><width>64</width>\
               <height>64</height></size><object><name>chair</name><bndbox><xmin>9</xmin>\
               <ymin>9</ymin><xmax>40</xmax><ymax>40</ymax></bndbox></object></annotation>";
    fs::write(voc.join("1.xml"), xml).unwrap();
    assert!(make_fifo(&voc.join("2.xml")));
    let images = yolo.join("images/val");
    refused(
        &annotations_bench(dir.path(), &voc, &["--images", s(&images)]),
        &["2.xml", "not a regular file"],
    );
}

#[test]
fn duplicate_class_names_or_ids_in_annotations_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let names = r#"[{"id": 1, "name": "chair"}, {"id": 2, "name": "chair"}]"#;
    refused(
        &annotations_bench(dir.path(), &coco_dir(dir.path(), names), &[]),
        &["c.json", "categories[1]", "\"chair\" given twice"],
    );
    let ids = r#"[{"id": 1, "name": "chair"}, {"id": 1, "name": "sofa"}]"#;
    refused(
        &annotations_bench(dir.path(), &coco_dir(dir.path(), ids), &[]),
        &["c.json", "categories[1]", "id 1 given twice"],
    );
    let yaml = dir.path().join("data.yaml");
    fs::write(
        &yaml,
        "val: images\nnames:\n  0: chair\n  1: sofa\n  2: chair\n",
    )
    .unwrap();
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["data.yaml", "\"chair\" given twice (classes 0 and 2)"],
    );
}

#[test]
fn annotations_of_no_image_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let coco = dir.path().join("empty.json");
    fs::write(
        &coco,
        r#"{"images": [], "annotations": [], "categories": []}"#,
    )
    .unwrap();
    refused(
        &annotations_bench(dir.path(), &coco, &[]),
        &["empty.json", "no image"],
    );
}

#[test]
fn a_class_map_entry_that_renames_nothing_is_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    let o = annotations_bench(
        dir.path(),
        &coco,
        &["--class-map", "chair=chair,couch=sofa"],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("--class-map")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    says(warnings[0], &["warning: ", "couch", "c.json"]);
    assert!(!warnings[0].contains("chair"), "{err}");
}

#[test]
fn an_ap_threshold_outside_zero_one_is_refused_naming_its_flag() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    for bad in ["-1", "0", "1.5", "NaN"] {
        // `=` keeps clap from reading "-1" as a flag.
        let flag = format!("--ap-threshold={bad}");
        refused(
            &annotations_bench(dir.path(), &coco, &[&flag]),
            &["--ap-threshold", "(0, 1]"],
        );
    }
}

// ---------- issue #26, round three: outputs, memory, models ----------

/// Runs `cmd` as [`run`] does, killing it after 60 s.
fn run_command(mut cmd: Command, what: &str) -> Output {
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
fn run_in(cwd: &Path, args: &[&str]) -> Output {
    let mut cmd = Command::new(bin());
    cmd.args(args).current_dir(cwd);
    run_command(cmd, &format!("bidirnet {args:?}"))
}

/// `bidirnet args` under `ulimit -v kib` (the address space the process may map).
fn run_under_ulimit(kib: u64, args: &[&str]) -> Output {
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(bin())
        .args(args);
    run_command(cmd, &format!("bidirnet {args:?} under ulimit -v {kib}"))
}

/// Expects `out` to be one `error:` line saying `what`, before any work (nothing on stdout).
fn refused_up_front(out: &Output, what: &[&str]) {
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

/// The arguments of `localize` of `model` on `scene`, four blocks, with `extra`.
fn localize_args<'a>(model: &'a Path, scene: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "localize",
        "--model",
        s(model),
        "--image",
        s(scene),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    args
}

#[cfg(unix)]
fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    fs::metadata(p).is_ok_and(|m| m.file_type().is_fifo())
}

#[cfg(unix)]
#[test]
fn an_output_that_is_not_a_regular_file_is_written_into_never_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    let fifo = dir.path().join("out.json");
    if !make_fifo(&fifo) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    // Nobody reads the FIFO: an error, no hang, and the FIFO stays (directly or via a link).
    let link = dir.path().join("link.json");
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    for out in [&fifo, &link] {
        let o = run(&localize_args(&model, &scene, &["--json", s(out)]));
        refused(&o, &["a FIFO that nobody reads"]);
        assert!(is_fifo(&fifo), "the FIFO was replaced");
        assert!(fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
    }
    // With a reader, the JSON goes through the FIFO.
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || fs::read_to_string(fifo).unwrap())
    };
    std::thread::sleep(Duration::from_millis(100));
    let o = run(&localize_args(&model, &scene, &["--json", s(&fifo)]));
    if !o.status.success() {
        // Releases the reader, which would wait for a writer forever.
        drop(fs::OpenOptions::new().write(true).open(&fifo));
    }
    let read = reader.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(read.contains("\"blocks_tried\""), "{read}");
    assert!(is_fifo(&fifo));
    // `-` and /proc/self/fd/1 are the standard output: no file named "-" appears.
    for stdout in ["-", "/proc/self/fd/1"] {
        let o = run_in(
            dir.path(),
            &localize_args(&model, &scene, &["--json", stdout]),
        );
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains("\"blocks_tried\""), "{stdout}: {text}");
        assert!(!dir.path().join("-").exists());
    }
    // A character device (a copy of /dev/null's node, where root may make one).
    let null = dir.path().join("null");
    let made = Command::new("mknod")
        .args([s(&null), "c", "1", "3"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|st| st.success());
    if made {
        let o = run(&localize_args(&model, &scene, &["--out", s(&null)]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        use std::os::unix::fs::FileTypeExt;
        let kind = fs::symlink_metadata(&null).unwrap().file_type();
        assert!(kind.is_char_device(), "the device was replaced");
    }
}

#[test]
fn two_outputs_naming_the_same_file_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    let x = dir.path().join("x.png");
    let o = run(&localize_args(
        &model,
        &scene,
        &["--out", s(&x), "--json", s(&x)],
    ));
    refused_up_front(&o, &["x.png", "--out and --json name the same output"]);
    #[cfg(unix)]
    {
        let link = dir.path().join("link.png");
        std::os::unix::fs::symlink(&x, &link).unwrap();
        let o = run(&localize_args(
            &model,
            &scene,
            &["--out", s(&x), "--json", s(&link)],
        ));
        refused_up_front(&o, &["--out and --json name the same output"]);
    }
    let scenes = scenes_dir(dir.path(), "s.png");
    let b = dir.path().join("b.out");
    let o = bench(
        dir.path(),
        &scenes,
        &["--json", s(&b), "--histogram", s(&b)],
    );
    refused_up_front(&o, &["--json and --histogram name the same output"]);
    let data = image_folder(dir.path());
    let m8 = save_model(dir.path(), "m8", 8, &["a", "b"]);
    let e = fails(&[
        "eval",
        "--model",
        s(&m8),
        "--data",
        s(&data),
        "--json",
        s(&x),
        "--png",
        s(&x),
    ]);
    says(&e, &["--json and --png name the same output"]);
    // fuse: --save-association onto one of the files of --out.
    let csv = |name: &str, text: &str| {
        let p = dir.path().join(name);
        fs::write(&p, text).unwrap();
        p
    };
    let (sc, ob) = (
        csv("S.csv", "id,a,b\n1,0.5,0.5\n"),
        csv("O.csv", "id,x\n1,1\n"),
    );
    let (l, t) = (
        csv("L.csv", "id,scene\n1,a\n"),
        csv("T.csv", "id,scene,objects\n1,a,x\n"),
    );
    let out = dir.path().join("fused");
    let e = fails(&[
        "fuse",
        "--scene-scores",
        s(&sc),
        "--object-scores",
        s(&ob),
        "--labels",
        s(&l),
        "--train-labels",
        s(&t),
        "--out",
        s(&out),
        "--save-association",
        s(&out.join("table2.json")),
    ]);
    says(&e, &["--out and --save-association name the same output"]);
}

#[test]
fn a_long_legal_output_name_is_written_and_a_longer_one_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    // 255 bytes, the longest legal name: its temporary must fit too.
    let longest = dir.path().join(format!("{}.json", "a".repeat(250)));
    let o = run(&localize_args(&model, &scene, &["--json", s(&longest)]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(longest.is_file());
    let longer = dir.path().join(format!("{}.json", "a".repeat(251)));
    let o = run(&localize_args(&model, &scene, &["--json", s(&longer)]));
    refused_up_front(&o, &["256 bytes long", "at most 255"]);
    // An annotated scene named after a scene file of 254 bytes: cut to fit, not failed.
    let file = format!("{}.png", "b".repeat(250));
    let scenes = scenes_dir(dir.path(), &file);
    scene_png(&scenes.join(&file));
    let annotated = dir.path().join("annotated");
    let o = bench(dir.path(), &scenes, &["--annotated", s(&annotated)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let names: Vec<String> = fs::read_dir(&annotated)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(names[0].ends_with("_sofa.png") && names[0].len() <= 255);
}

#[test]
fn training_into_an_earlier_run_removes_its_stale_figures() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    let out = dir.path().join("model");
    let mut with_test = train_args(s(&data), s(&out));
    with_test.extend_from_slice(&["--test", s(&data)]);
    let o = run(&with_test);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let confusion = out.join("confusion_after_finetune.png");
    assert!(confusion.is_file());
    // The filters of an earlier run with convolutional features.
    fs::write(out.join("filters.png"), b"stale").unwrap();
    let o = run(&train_args(s(&data), s(&out)));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for stale in [
        "confusion_before_finetune.png",
        "confusion_after_finetune.png",
        "filters.png",
    ] {
        assert!(
            !out.join(stale).exists(),
            "{stale} of the earlier run is left"
        );
    }
    assert!(out.join("model.safetensors").is_file());
}

/// A gray PNG whose header announces `w` × `h` pixels, with almost no pixel data.
fn png_header(path: &Path, w: u32, h: u32) {
    let chunk = |kind: &[u8], data: &[u8]| {
        let mut crc = flate2::Crc::new();
        crc.update(kind);
        crc.update(data);
        let mut c = (data.len() as u32).to_be_bytes().to_vec();
        c.extend_from_slice(kind);
        c.extend_from_slice(data);
        c.extend_from_slice(&crc.sum().to_be_bytes());
        c
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit gray
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00]));
    png.extend(chunk(b"IEND", &[]));
    fs::write(path, png).unwrap();
}

#[test]
fn memory_the_limit_did_not_see_is_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    // A legal image of 16384² pixels: refused from its header, not decoded.
    let big = dir.path().join("big.png");
    png_header(&big, 16384, 16384);
    let o = run(&localize_args(&model, &big, &["--max-memory", "64M"]));
    refused_up_front(
        &o,
        &[
            "big.png",
            "an image of 16384 × 16384 pixels",
            "memory limit of 64 MiB",
        ],
    );
    // The blocks classified around a hit, and the candidates --all keeps.
    let o = run(&localize_args(
        &model,
        &scene,
        &["--refine", "1000000000000"],
    ));
    refused_up_front(&o, &["--refine 1000000000000 needs about", "memory limit"]);
    let o = run(&[
        "localize",
        "--model",
        s(&model),
        "--image",
        s(&scene),
        "--all",
        "--max-blocks",
        "10000000000",
        "--threshold",
        "0.01",
    ]);
    refused_up_front(&o, &["--max-blocks 10000000000 with --all", "memory limit"]);
    // Thread counts that cannot get stacks (100 000 threads take minutes to fail).
    let o = run(&localize_args(&model, &scene, &["--threads", "100000"]));
    refused_up_front(&o, &["--threads 100000", "at most 1024"]);
    // The JSON tree of an annotation file, estimated from its text (≈ 1.5 MB here).
    let annotations: Vec<String> = (0..20_000)
        .map(|i| {
            format!(r#"{{"id": {i}, "image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}}"#)
        })
        .collect();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "sofa"}]"#);
    let text = fs::read_to_string(&coco).unwrap();
    let many = text.replace(
        r#"[{"image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}]"#,
        &format!("[{}]", annotations.join(", ")),
    );
    assert_ne!(many, text);
    fs::write(&coco, many).unwrap();
    // (Its 1.5 MB are read under a limit of 4 MiB; the estimate of its tree is 18 MB.)
    let o = annotations_bench(dir.path(), &coco, &["--max-memory", "4M"]);
    refused_up_front(
        &o,
        &[
            "c.json",
            "the JSON tree of 2 MiB of text",
            "memory limit of 4 MiB",
        ],
    );
    // A text input under its own limit (256 MiB) but over the memory limit.
    let cfg = dir.path().join("exp.toml");
    fs::write(&cfg, "#".repeat(2 << 20)).unwrap();
    let out = dir.path().join("o");
    let o = run(&[
        "poc",
        "--config",
        s(&cfg),
        "--quick",
        "--quiet",
        "--out",
        s(&out),
        "--max-memory",
        "1M",
    ]);
    refused_up_front(
        &o,
        &["exp.toml", "reading its 2 MiB", "memory limit of 1 MiB"],
    );
}

#[cfg(unix)]
#[test]
fn large_legal_inputs_under_ulimit_v_are_refused_not_aborted() {
    const KIB: u64 = 400_000; // a memory limit of 3/4 of it, 292 MiB
    let dir = tempfile::tempdir().unwrap();
    let version = run_under_ulimit(KIB, &["--version"]);
    if !version.status.success() {
        eprintln!("skipped: no `ulimit -v` here");
        return;
    }
    let check = |o: &Output, what: &[&str]| {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("memory allocation of"), "aborted: {err}");
        refused_up_front(o, what);
    };
    // A legal 8000² scene (64 MB decoded): its integral image takes 512 MB.
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("wide.png");
    GrayImage::from_pixel(8000, 8000, image::Luma([128]))
        .save(&scene)
        .unwrap();
    let o = run_under_ulimit(KIB, &localize_args(&model, &scene, &[]));
    check(
        &o,
        &["the integral image of a 8000 × 8000 scene", "memory limit"],
    );
    // Score files of 5000 scenes and 5000 objects: the association takes 1 GB.
    let header = |p: &str| (0..5000).map(|i| format!(",{p}{i}")).collect::<String>();
    let csv = |name: &str, text: String| {
        let p = dir.path().join(name);
        fs::write(&p, text).unwrap();
        p
    };
    let row = ",0".repeat(5000);
    let sc = csv("S.csv", format!("id{}\n1{row}\n", header("s")));
    let ob = csv("O.csv", format!("id{}\n1{row}\n", header("o")));
    let l = csv("L.csv", "id,scene\n1,s0\n".into());
    let t = csv("T.csv", "id,scene,objects\n1,s0,o0\n".into());
    let out = dir.path().join("fused");
    let o = run_under_ulimit(
        KIB,
        &[
            "fuse",
            "--scene-scores",
            s(&sc),
            "--object-scores",
            s(&ob),
            "--labels",
            s(&l),
            "--train-labels",
            s(&t),
            "--out",
            s(&out),
        ],
    );
    check(
        &o,
        &["fusing 5000 scenes with 5000 objects", "memory limit"],
    );
}

#[test]
fn a_flipped_bit_in_a_model_description_is_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    let weights = model.join("model.safetensors");
    let mut bytes = fs::read(&weights).unwrap();
    // "sofa" → "sofc" in the class names (quoted inside the header's JSON string): one bit,
    // 0x61 ^ 0x02 = 0x63.
    let at = bytes.windows(8).position(|w| w == br#"\"sofa\""#).unwrap() + 5;
    bytes[at] ^= 0x02;
    fs::write(&weights, bytes).unwrap();
    let e = fails(&localize_args(&model, &scene, &[]));
    says(&e, &["model.safetensors", "does not match its checksum"]);
}

#[test]
fn non_finite_weights_are_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut softmax = Softmax::init(3, 2, &mut rng);
    softmax.b[1] = f32::NAN;
    let model = Model {
        network: StackedNetwork::new(
            vec![SparseAutoencoder::<f32>::init(
                64,
                3,
                Transfer::Logsig,
                &mut rng,
            )],
            softmax,
        )
        .unwrap(),
        class_names: vec!["a".into(), "b".into()],
        preprocessing: Preprocessing::image(8, 8, "catmull-rom"),
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.path().join("m");
    save_for_bin(&model, &path);
    let data = image_folder(dir.path());
    let e = fails(&["eval", "--model", s(&path), "--data", s(&data)]);
    says(
        &e,
        &[
            "model.safetensors",
            "'softmax.bias' holds a non-finite value (NaN)",
        ],
    );
}

/// A random model of 16 inputs, described by `preprocessing`.
fn model_of(dir: &Path, name: &str, preprocessing: Preprocessing) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let model = Model {
        network: StackedNetwork::new(
            vec![SparseAutoencoder::<f32>::init(
                16,
                3,
                Transfer::Logsig,
                &mut rng,
            )],
            Softmax::init(3, 2, &mut rng),
        )
        .unwrap(),
        class_names: vec!["sofa".into(), "background".into()],
        preprocessing,
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.join(name);
    save_for_bin(&model, &path);
    path
}

#[test]
fn localize_searches_with_the_models_own_input_shape() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    // 16 inputs: not 4 × 4 images unless the model says so.
    let vector = model_of(dir.path(), "vector", Preprocessing::vector());
    let e = fails(&localize_args(&vector, &scene, &[]));
    says(&e, &["vector", "not images"]);
    let wide = model_of(
        dir.path(),
        "wide",
        Preprocessing::image(2, 8, "catmull-rom"),
    );
    let e = fails(&localize_args(&wide, &scene, &[]));
    says(&e, &["wide", "2 × 8 images", "square"]);
    let square = model_of(
        dir.path(),
        "square",
        Preprocessing::image(4, 4, "catmull-rom"),
    );
    let o = run(&localize_args(&square, &scene, &[]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = fails(&localize_args(&square, &scene, &["--target", "background"]));
    says(&e, &["--target background", "never an answer"]);
}
