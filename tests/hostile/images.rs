//! Training data (image folders, IDX files, `synth`): a training set of one class, a class
//! without examples, images linked from outside the data folder, and `synth` asked for no
//! image.

use crate::common::fixtures::{idx, image_folder};
use crate::common::{fails, run, s, says};
use crate::train_args;
use std::fs;

#[test]
fn a_training_set_of_one_class_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // (Image folders of one class folder were refused already.) IDX labels all 0, and a
    // folder whose second class folder holds no image.
    let px: Vec<u8> = (0..4 * 16).map(|i| (i * 37 % 256) as u8).collect();
    let images = dir.path().join("images.idx");
    let labels = dir.path().join("labels.idx");
    fs::write(&images, idx(8, &[4, 4, 4], &px)).unwrap();
    fs::write(&labels, idx(8, &[4], &[0, 0, 0, 0])).unwrap();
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
    fs::write(&images, idx(8, &[6, 4, 4], &px)).unwrap();
    fs::write(&labels, idx(8, &[6], &[0, 0, 0, 2, 2, 2])).unwrap();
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

/// Fails on the old binary: it read the images linked from outside `--data` without a word.
/// A folder of links is a common way to build a data set, so they are read, with a warning.
#[cfg(unix)]
#[test]
fn images_linked_from_outside_the_data_folder_are_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_folder(dir.path());
    for i in 0..2 {
        let outside = dir.path().join(format!("outside{i}.png"));
        fs::copy(data.join("a/0.png"), &outside).unwrap();
        let link = data.join(format!("b/link{i}.png"));
        std::os::unix::fs::symlink(&outside, &link).unwrap();
    }
    let out = dir.path().join("model");
    let o = run(&train_args(s(&data), s(&out)));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("symbolic link"))
        .collect();
    assert_eq!(warnings.len(), 1, "{err}");
    says(warnings[0], &["warning: ", "2 images", "link0.png"]);
}

/// Fails on the old binary: both wrote a data set without a class's images and exited 0.
#[test]
fn synth_refuses_zero_images_per_class_like_zero_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    for (what, flag) in [
        ("poc", "--train-per-class"),
        ("poc", "--test-per-class"),
        ("office", "--train-per-class"),
    ] {
        let e = fails(&["synth", "--what", what, flag, "0", "--out", s(&out)]);
        says(&e, &[flag, "at least 1"]);
    }
    assert!(!out.exists());
}
