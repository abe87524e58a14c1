//! Results and output folders (issue #35): a standard output that cannot be written is one
//! error line, not a panic; an output folder is replaced whole or not at all, never written
//! over a folder of another kind or over an input; what is saved loads.

use crate::common::fixtures::{image_folder, office_folder};
use crate::common::{bin, fails, refused, refused_up_front, run, run_under_ulimit, s, says};
use crate::train_args;
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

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

/// Every file under `dir` (relative name → bytes); a folder holds no bytes.
pub(crate) fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut files = BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            if p.is_dir() {
                todo.push(p);
                files.insert(rel, None);
            } else {
                files.insert(rel, Some(fs::read(&p).unwrap()));
            }
        }
    }
    files
}

/// No hidden stage of an output folder is left beside it.
pub(crate) fn no_stage_left(parent: &Path) {
    for entry in fs::read_dir(parent).unwrap() {
        let name = entry.unwrap().file_name();
        let name = name.to_string_lossy();
        assert!(
            !name.starts_with('.'),
            "{name} left in {}",
            parent.display()
        );
    }
}

/// `features --quick` on gray 24×24 office images into `out`, with `extra` options.
fn features(images: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "features",
        "--data",
        s(images),
        "--gray",
        "--size",
        "24",
        "--quick",
        "--quiet",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// [`train_args`] on 24×24 images.
fn train24<'a>(data: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut args = train_args(data, out);
    let size = args.iter().position(|a| *a == "--size").unwrap();
    args[size + 1] = "24";
    args
}

pub(crate) fn succeeded(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Fails on the old binary: the failed run had already replaced `model.safetensors` (and
/// `report.json`) when its confusion matrix could not be written.
#[test]
fn a_training_that_fails_half_way_leaves_the_earlier_model_folder_whole() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    let out = dir.path().join("model");
    let with_test = |seed: &'static str| {
        let mut args = train_args(s(&data), s(&out));
        args.extend_from_slice(&["--test", s(&data), "--seed", seed]);
        run(&args)
    };
    succeeded(&with_test("1"));
    // The last file the next run writes cannot be written: a folder holds its name.
    let confusion = out.join("confusion_after_finetune.png");
    fs::remove_file(&confusion).unwrap();
    fs::create_dir(&confusion).unwrap();
    let before = snapshot(&out);
    let o = with_test("7");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["confusion_after_finetune.png", "is a folder"]);
    assert!(
        !err.contains(".model.tmp"),
        "the error names the stage: {err}"
    );
    assert!(snapshot(&out) == before, "the earlier model folder changed");
    no_stage_left(dir.path());
    // Once the way is clear, the run replaces the folder whole, and resumes as before.
    fs::remove_dir(&confusion).unwrap();
    succeeded(&with_test("7"));
    assert!(snapshot(&out) != before && confusion.is_file());
    no_stage_left(dir.path());
}

/// Fails on the old binary: the new tensors sat beside the earlier `report.json` (whose sha256
/// named the old ones), and `train` / `features` wrote over a folder of the other kind or
/// over their input.
#[test]
fn a_features_folder_is_replaced_whole_and_never_by_another_kind() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("unlabelled");
    office_folder(&images, 4, 3);
    let feats = dir.path().join("feats");
    succeeded(&features(&images, &feats, &[]));
    let filters = feats.join("filters.png");
    fs::remove_file(&filters).unwrap();
    fs::create_dir(&filters).unwrap();
    let before = snapshot(&feats);
    let o = features(&images, &feats, &["--seed", "9"]);
    refused(&o, &["filters.png", "is a folder"]);
    assert!(
        snapshot(&feats) == before,
        "the earlier features folder changed"
    );
    no_stage_left(dir.path());
    fs::remove_dir(&filters).unwrap();
    let before = snapshot(&feats);

    let labelled = dir.path().join("labelled");
    office_folder(&labelled, 4, 5);
    let model = dir.path().join("model");
    let borrow = |out: &Path| {
        let mut args = train24(s(&labelled), s(out));
        args.extend_from_slice(&["--features-from", s(&feats)]);
        run(&args)
    };
    succeeded(&borrow(&model));
    let trained = snapshot(&model);
    refused_up_front(&borrow(&feats), &["feats", "inside the input data folder"]);
    refused_up_front(
        &run(&train24(s(&labelled), s(&feats))),
        &["feats", "holds a features directory", "give another folder"],
    );
    refused_up_front(
        &features(&images, &model, &[]),
        &["model", "holds a model directory", "give another folder"],
    );
    assert!(snapshot(&feats) == before && snapshot(&model) == trained);
}

/// Fails on the old binary: `--train-per-class` spoke of test examples; a recorded features
/// file too large to read was "no longer there".
#[test]
fn what_train_saves_loads_and_borrowed_features_are_named_right() {
    let dir = tempfile::tempdir().unwrap();
    let labelled = dir.path().join("labelled");
    office_folder(&labelled, 4, 5);
    let model = dir.path().join("model");
    let mut args = train24(s(&labelled), s(&model));
    args.extend_from_slice(&["--train-per-class", "1000000"]);
    let e = fails(&args);
    says(
        &e,
        &[
            "--train-per-class 1000000",
            "4 training examples",
            "at most 3",
        ],
    );
    assert!(!e.contains("test examples"), "{e}");

    let images = dir.path().join("unlabelled");
    office_folder(&images, 4, 3);
    let feats = dir.path().join("feats");
    succeeded(&features(&images, &feats, &[]));
    let borrow = |out: &Path| {
        let mut args = train24(s(&labelled), s(out));
        args.extend_from_slice(&["--features-from", s(&feats)]);
        run(&args)
    };
    succeeded(&borrow(&model));
    let eval = ["eval", "--model", s(&model), "--data", s(&labelled)];
    // A features file of 2 GiB (sparse) at the recorded path: not read whole at `eval`.
    let file = feats.join("features.safetensors");
    fs::File::create(&file).unwrap().set_len(2 << 30).unwrap();
    let o = run_under_ulimit(1_500_000, &eval);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    says(
        &err,
        &["changed since this model was trained", "2147483648 bytes"],
    );
    assert!(!err.contains("no longer there"), "{err}");
}
