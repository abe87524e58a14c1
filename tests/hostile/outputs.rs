//! Output files and folders: checked before any work (a file where a folder is expected,
//! read-only, inside the input data, two outputs naming one file, names too long), never a FIFO
//! or a device replaced, no stale figure of an earlier run left, and a quick run never mixed
//! into the results of a full one.

use crate::common::fixtures::{coco_dir, image_folder, make_fifo, scene_png, scenes_dir};
use crate::common::models::save_model;
use crate::common::{fails, refused, refused_up_front, run, run_in, s, says};
use crate::{annotations_bench, bench, localize_args, train_args};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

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
    write_resolved_config(&opts.out, &opts, &serde_json::json!({"name": "x"})).unwrap();
    let text = fs::read_to_string(opts.out.join("config.resolved.toml")).unwrap();
    assert!(text.starts_with("# bidirnet run: quick\n"), "{text}");
    assert!(check_run_mode(&opts.out, true).is_ok());
    assert!(check_run_mode(&opts.out, false).is_err());
    // The resolved config stays a valid TOML file.
    assert!(text.parse::<toml::Table>().is_ok());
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
