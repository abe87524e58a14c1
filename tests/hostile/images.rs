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

/// A pickled batch `{'labels': [0, 1, …], 'data': <n uint8 images>}` (protocol 2), with
/// `extra` spliced in as further dict entries (opcodes pushing a key and a value).
fn pickle_batch(n: usize, images: usize, extra: &[u8]) -> Vec<u8> {
    let labels: Vec<u8> = (0..n).map(|i| (i % 2) as u8).collect();
    let mut p = bidirnet::data::cifar::write::pickle(&labels, &vec![7u8; images * 3072]);
    let end = p.len() - 2; // before SETITEMS, STOP
    p.splice(end..end, extra.iter().copied());
    p
}

/// Fails on the old binary: the memo bomb aborted under `ulimit -v` (each of its 4000
/// references to a 1 MB string was copied: 4 GB), the deep lists overflowed the stack, the
/// 5 MB literal took minutes, the bad literal was echoed whole, and the int8 and protocol-5
/// batches were read as uint8 or refused with a wrong message.
#[test]
fn pickles_that_cost_more_than_their_size_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m");
    let batch = |name: &str, bytes: Vec<u8>| {
        let p = dir.path().join(name).join("test_batch");
        fs::create_dir_all(p.parent().unwrap()).unwrap();
        fs::write(&p, bytes).unwrap();
        p
    };
    // 4000 references to a 1 MB string, then a shape that does not match its bytes.
    let mut memo = b"U\x09filenames](B".to_vec();
    memo.extend((1u32 << 20).to_le_bytes());
    memo.extend(vec![b'x'; 1 << 20]);
    memo.extend(b"q\x00");
    for _ in 0..3999 {
        memo.extend(b"h\x00");
    }
    memo.push(b'e');
    let p = batch("memo", pickle_batch(2, 1, &memo));
    let o = crate::common::run_under_ulimit(400_000, &train_args(s(&p), s(&out)));
    crate::common::refused_up_front(&o, &["test_batch", "'data' holds 3072 bytes"]);
    // Lists nested 10 000 deep.
    let deep = [&b"U\x04deep"[..], &[b']'; 10_000], &[b'a'; 9_999]].concat();
    let e = fails(&train_args(
        s(&batch("deep", pickle_batch(2, 2, &deep))),
        s(&out),
    ));
    says(&e, &["test_batch", "nested more than 64 deep"]);
    // A decimal LONG of 5 million digits, a bad INT literal of 2 MB.
    for (name, op, fill) in [("long", b'L', b'9'), ("junk", b'I', b'x')] {
        let mut lit = vec![b'U', 1, b'n', op];
        lit.extend(vec![fill; 5 << 20]);
        lit.extend(b"\n");
        let e = fails(&train_args(
            s(&batch(name, pickle_batch(2, 2, &lit))),
            s(&out),
        ));
        says(&e, &["test_batch", "longer than 302 characters"]);
        assert!(e.len() < 400, "{} bytes: {}", e.len(), &e[..400]);
    }
    // int8 data in numpy's own form; a protocol-5 batch (pickle.HIGHEST_PROTOCOL) is read.
    let labels: Vec<u8> = (0..8).map(|i| (i % 2) as u8).collect();
    let imgs: Vec<u8> = (0..8 * 3072).map(|i| (i * 7 % 251) as u8).collect();
    let int8 = bidirnet::data::cifar::write::pickle5(&labels, &imgs, "i1");
    let e = fails(&train_args(s(&batch("int8", int8)), s(&out)));
    says(&e, &["test_batch", "its dtype is int8"]);
    let p5 = bidirnet::data::cifar::write::pickle5(&labels, &imgs, "u1");
    let o = run(&train_args(s(&batch("p5", p5)), s(&out)));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Fails on the old binary: `batches.meta.txt` was read through a link out of the data folder
/// (`/etc/passwd`'s lines became the class names, written into `model.json` and printed),
/// and a FIFO or dangling link in its place was passed over for the default names.
#[test]
fn cifar_meta_links_out_of_the_data_folder_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m");
    let data = dir.path().join("cifar-10-batches-bin");
    fs::create_dir_all(&data).unwrap();
    let labels: Vec<u8> = (0..4).map(|i| (i % 2) as u8).collect();
    let images = vec![9u8; 4 * 3072];
    let batch = bidirnet::data::cifar::write::binary(&labels, &images);
    fs::write(data.join("test_batch.bin"), &batch).unwrap();
    for i in 1..=5 {
        fs::write(data.join(format!("data_batch_{i}.bin")), &batch).unwrap();
    }
    let meta = data.join("batches.meta.txt");
    let outside = dir.path().join("passwd");
    fs::write(
        &outside,
        "root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1::/:/bin/sh\n",
    )
    .unwrap();
    std::os::unix::fs::symlink(&outside, &meta).unwrap();
    let e = fails(&train_args(s(&data), s(&out)));
    says(
        &e,
        &["batches.meta.txt", "a symbolic link out of the data folder"],
    );
    assert!(!e.contains("root:x"), "{e}");
    // A dangling link is named, not replaced by the default names.
    fs::remove_file(&meta).unwrap();
    std::os::unix::fs::symlink(dir.path().join("absent"), &meta).unwrap();
    let e = fails(&train_args(s(&data), s(&out)));
    says(&e, &["batches.meta.txt"]);
    // A link inside the folder is read.
    fs::remove_file(&meta).unwrap();
    fs::write(data.join("names.txt"), "cat\ndog\n").unwrap();
    std::os::unix::fs::symlink("names.txt", &meta).unwrap();
    let o = run(&train_args(s(&data), s(&out)));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let model = fs::read_to_string(out.join("model.json")).unwrap();
    assert!(model.contains("\"dog\""), "{model}");
}
