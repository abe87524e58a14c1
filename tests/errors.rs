//! Bad input, one test per case: the `bidirnet` binary must answer every one with a single
//! line `error: <file>: <what is wrong>` and exit status 1 — never a panic, a hang or a
//! huge allocation. (Score CSVs for `fuse` — NaN, wrong column count — are covered in
//! `tests/fuse.rs`, `bad_inputs_are_one_line_errors_naming_file_and_line`.)

mod common;
use bidirnet::data::model_io::{Preprocessing, META_KEY, WEIGHTS_FILE};
use common::fixtures::{folder, gzip, idx, jpeg, png, png_header_only};
use common::models::{save_model, save_random_model};
use common::{command, config_fails, fails, s, says};
use image::{GrayImage, Luma};
use std::collections::HashMap;
use std::fs;
use std::path::Path;
use std::process::Command;

/// `eval` of a good model on the image folder `data`.
fn eval_fails(dir: &Path, data: &Path) -> String {
    let model = save_model(dir, "model", 50, &["a", "b"]);
    fails(&["eval", "--model", s(&model), "--data", s(data)])
}

// ---------- IDX ----------

/// `train` on IDX `images` (and `labels`): data errors come before any training.
fn train_idx_fails(images: &[u8], labels: Option<&[u8]>, gz: bool) -> String {
    let dir = tempfile::tempdir().unwrap();
    let img = dir
        .path()
        .join(if gz { "images.idx.gz" } else { "images.idx" });
    fs::write(&img, images).unwrap();
    let lab = dir.path().join("labels.idx");
    fs::write(&lab, labels.unwrap_or(&idx(8, &[2], &[0, 1]))).unwrap();
    let out = dir.path().join("out");
    fails(&[
        "train",
        "--data",
        s(&img),
        "--labels",
        s(&lab),
        "--out",
        s(&out),
        "--quiet",
    ])
}

fn two_images() -> Vec<u8> {
    idx(8, &[2, 2, 2], &[0, 1, 2, 3, 4, 5, 6, 7])
}

#[test]
fn idx_wrong_magic() {
    let mut b = two_images();
    b[0] = b'P';
    says(
        &train_idx_fails(&b, None, false),
        &["images.idx", "not an IDX file"],
    );
}

#[test]
fn idx_wrong_type_code() {
    let b = idx(0x0D, &[2, 2, 2], &[0; 32]);
    says(
        &train_idx_fails(&b, None, false),
        &["images.idx", "0x0d (f32) is not supported"],
    );
}

#[test]
fn idx_truncated_data() {
    let b = two_images();
    says(
        &train_idx_fails(&b[..b.len() - 3], None, false),
        &["images.idx", "truncated"],
    );
}

#[test]
fn idx_dimensions_overflow() {
    let b = idx(8, &[u32::MAX, u32::MAX, u32::MAX], &[]);
    says(
        &train_idx_fails(&b, None, false),
        &["images.idx", "overflow"],
    );
}

#[test]
fn idx_dimensions_exceed_the_file() {
    // 60000 × 28 × 28 announced (47 MB), 8 bytes present: refused before reading.
    let b = idx(8, &[60_000, 28, 28], &[0; 8]);
    says(
        &train_idx_fails(&b, None, false),
        &["images.idx", "the file holds 8"],
    );
}

#[test]
fn idx_gzip_header_claims_more_than_the_stream_can_hold() {
    // 4·10⁹ bytes announced in a gzip file of a few dozen bytes.
    let b = gzip(&idx(8, &[4000, 1000, 1000], &[0; 16]));
    says(
        &train_idx_fails(&b, None, true),
        &["images.idx.gz", "more than this gzip file can hold"],
    );
}

#[test]
fn idx_gzip_truncated_stream() {
    let b = gzip(&two_images());
    let e = train_idx_fails(&b[..b.len() - 12], None, true);
    says(&e, &["images.idx.gz", "truncated gzip stream"]);
}

#[test]
fn idx_label_count_differs_from_images() {
    let labels = idx(8, &[3], &[0, 1, 1]);
    says(
        &train_idx_fails(&two_images(), Some(&labels), false),
        &["labels.idx", "3 labels for 2 images"],
    );
}

// ---------- image folders ----------

#[test]
fn folder_without_class_folders() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("flat");
    fs::create_dir_all(&root).unwrap();
    fs::write(root.join("x.png"), png(&GrayImage::new(4, 4))).unwrap();
    says(
        &eval_fails(dir.path(), &root),
        &["flat", "no class sub-folder"],
    );
}

#[test]
fn folder_with_an_empty_class() {
    let dir = tempfile::tempdir().unwrap();
    let root = folder(dir.path(), &[]);
    fs::create_dir_all(root.join("c")).unwrap();
    says(
        &eval_fails(dir.path(), &root),
        &["images/c", "no image file"],
    );
}

#[test]
fn folder_with_a_single_class() {
    let dir = tempfile::tempdir().unwrap();
    let root = folder(dir.path(), &[]);
    fs::remove_dir_all(root.join("b")).unwrap();
    says(
        &eval_fails(dir.path(), &root),
        &["images", "found 1 class folder(s)"],
    );
}

#[test]
fn folder_with_a_corrupt_jpeg() {
    let dir = tempfile::tempdir().unwrap();
    let mut bad = jpeg(&GrayImage::from_pixel(32, 32, Luma([90])));
    let n = bad.len();
    bad.truncate(n / 2);
    bad.extend_from_slice(&[0xff, 0xd9]); // a JPEG end marker after half the scan data
    let root = folder(dir.path(), &[("cut.jpg", &bad)]);
    says(
        &eval_fails(dir.path(), &root),
        &["cut.jpg", "cannot decode image"],
    );
}

#[test]
fn folder_with_a_truncated_png() {
    let dir = tempfile::tempdir().unwrap();
    let good = png(&GrayImage::from_fn(40, 40, |x, y| Luma([(x * y) as u8])));
    let root = folder(dir.path(), &[("cut.png", &good[..good.len() / 2])]);
    says(
        &eval_fails(dir.path(), &root),
        &["cut.png", "cannot decode image"],
    );
}

#[test]
fn folder_with_a_non_image_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = folder(dir.path(), &[("notes.txt", b"hello")]);
    says(
        &eval_fails(dir.path(), &root),
        &["notes.txt", "not an image file"],
    );
}

#[test]
fn folder_with_a_20000_pixel_image_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let root = folder(
        dir.path(),
        &[("huge.png", &png_header_only(20_000, 20_000))],
    );
    says(
        &eval_fails(dir.path(), &root),
        &[
            "huge.png",
            "exceeds limit (at most 16384 pixels a side and 512 MiB)",
        ],
    );
}

#[test]
fn folder_of_1x1_images_is_fine() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("tiny");
    for c in ["a", "b"] {
        fs::create_dir_all(root.join(c)).unwrap();
        fs::write(root.join(c).join("dot.png"), png(&GrayImage::new(1, 1))).unwrap();
    }
    let model = save_model(dir.path(), "model", 50, &["a", "b"]);
    let out = command()
        .args(["eval", "--model", s(&model), "--data", s(&root)])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("(2 examples)"));
}

#[cfg(unix)]
#[test]
fn folder_with_a_symlink_loop() {
    let dir = tempfile::tempdir().unwrap();
    let root = folder(dir.path(), &[]);
    std::os::unix::fs::symlink("loop", root.join("b/loop")).unwrap();
    says(&eval_fails(dir.path(), &root), &["loop", "symbolic links"]);
}

#[cfg(unix)]
#[test]
fn a_fifo_is_refused_not_waited_on() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("images.idx");
    let made = Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    let e = fails(&[
        "train",
        "--data",
        s(&fifo),
        "--out",
        s(&dir.path().join("o")),
        "--quiet",
    ]);
    says(&e, &["images.idx", "not a regular file"]);
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    let e = fails(&["localize", "--model", s(&m), "--image", s(&fifo)]);
    says(&e, &["images.idx", "not a regular file"]);
}

// ---------- model directories ----------

fn eval_model_fails(model: &Path) -> String {
    let dir = tempfile::tempdir().unwrap();
    let data = folder(dir.path(), &[]);
    fails(&["eval", "--model", s(model), "--data", s(&data)])
}

#[test]
fn model_without_weights_file() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    fs::remove_file(m.join(WEIGHTS_FILE)).unwrap();
    says(
        &eval_model_fails(&m),
        &["model.safetensors", "No such file"],
    );
}

#[test]
fn model_with_truncated_weights() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    let w = m.join(WEIGHTS_FILE);
    let bytes = fs::read(&w).unwrap();
    fs::write(&w, &bytes[..bytes.len() - 100]).unwrap();
    says(
        &eval_model_fails(&m),
        &["model.safetensors", "not a valid safetensors file"],
    );
}

/// Rewrites `model.safetensors` of `m`: every tensor through `tensor`, the description
/// through `meta`.
fn rewrite(
    m: &Path,
    tensor: impl Fn(&str, Vec<usize>) -> (safetensors::Dtype, Vec<usize>),
    meta: impl Fn(String) -> String,
) {
    let w = m.join(WEIGHTS_FILE);
    let bytes = fs::read(&w).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let text = header.metadata().as_ref().unwrap()[META_KEY].clone();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let views: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(name, v)| {
            let (dtype, shape) = tensor(&name, v.shape().to_vec());
            let view = safetensors::tensor::TensorView::new(dtype, shape, v.data()).unwrap();
            (name, view)
        })
        .collect();
    let header = HashMap::from([(META_KEY.to_string(), meta(text))]);
    fs::write(&w, safetensors::serialize(views, &Some(header)).unwrap()).unwrap();
}

#[test]
fn model_tensor_with_wrong_shape() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    // softmax.weight (2, 3) stored as (3, 2): the same bytes, so only the shape check sees it.
    rewrite(
        &m,
        |name, shape| {
            let shape = if name == "softmax.weight" {
                vec![3, 2]
            } else {
                shape
            };
            (safetensors::Dtype::F32, shape)
        },
        |t| t,
    );
    says(
        &eval_model_fails(&m),
        &[
            "model.safetensors",
            "'softmax.weight' has shape [3, 2], expected [2, 3]",
        ],
    );
}

#[test]
fn model_tensor_with_wrong_dtype() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    rewrite(&m, |_, shape| (safetensors::Dtype::I32, shape), |t| t);
    says(
        &eval_model_fails(&m),
        &["model.safetensors", "dtype I32, expected F32 or F64"],
    );
}

#[test]
fn model_from_a_newer_format_version() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    rewrite(
        &m,
        |_, shape| (safetensors::Dtype::F32, shape),
        |t| t.replace("\"format_version\": 2", "\"format_version\": 9"),
    );
    says(
        &eval_model_fails(&m),
        &["model.safetensors", "format version 9 is newer"],
    );
}

#[test]
fn eval_model_input_differs_from_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    let img = dir.path().join("images.idx");
    fs::write(&img, two_images()).unwrap();
    let lab = dir.path().join("labels.idx");
    fs::write(&lab, idx(8, &[2], &[0, 1])).unwrap();
    let e = fails(&[
        "eval",
        "--model",
        s(&m),
        "--data",
        s(&img),
        "--labels",
        s(&lab),
    ]);
    says(
        &e,
        &[
            "images.idx",
            "inputs have 4 values but the model expects 2500",
        ],
    );
}

#[test]
fn localize_model_input_is_not_an_image() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_random_model(dir.path(), "m", 7, &["a", "b"], Preprocessing::vector());
    let scene = dir.path().join("scene.png");
    fs::write(&scene, png(&GrayImage::new(64, 48))).unwrap();
    let e = fails(&["localize", "--model", s(&m), "--image", s(&scene)]);
    // Its description says so (7 values are a vector's); the localizer never guesses a side.
    says(&e, &["m", "the model reads \"vector\" inputs, not images"]);
}

#[test]
fn localize_scene_of_20000_pixels_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    let scene = dir.path().join("scene.png");
    fs::write(&scene, png_header_only(20_000, 20_000)).unwrap();
    let e = fails(&["localize", "--model", s(&m), "--image", s(&scene)]);
    says(&e, &["scene.png", "at most 16384 pixels a side"]);
}

#[test]
fn an_io_error_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let e = eval_model_fails(&dir.path().join("absent"));
    says(&e, &["absent/model.safetensors", "No such file"]);
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
}

#[test]
fn localize_scene_is_not_an_image() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 50, &["a", "b"]);
    let scene = dir.path().join("scene.png");
    fs::write(&scene, b"not a picture").unwrap();
    let e = fails(&["localize", "--model", s(&m), "--image", s(&scene)]);
    says(&e, &["scene.png", "image"]);
}

// ---------- configs and options ----------

fn poc_config_fails(edit: impl Fn(&str) -> String) -> String {
    config_fails(
        "poc",
        "exp.toml",
        include_str!("../experiments/poc_test1.toml"),
        edit,
    )
}

fn office_config_fails(edit: impl Fn(&str) -> String) -> String {
    config_fails(
        "office",
        "office.toml",
        include_str!("../experiments/office.toml"),
        edit,
    )
}

#[test]
fn config_unknown_key() {
    let e = poc_config_fails(|t| t.replace("[fusion]", "[fusion]\ntop_kk = 2"));
    says(&e, &["exp.toml", "unknown field `top_kk`"]);
}

#[test]
fn config_unknown_key_in_the_localizer_table() {
    let e = office_config_fails(|t| {
        t.replace(
            "[detector.localizer]",
            "[detector.localizer]\nthreshhold = 0.5",
        )
    });
    says(&e, &["office.toml", "unknown field `threshhold`"]);
}

#[test]
fn config_sparsity_proportion_outside_0_1() {
    let e = poc_config_fails(|t| t.replace("[network]", "[network]\nsparsity_target = 1.0"));
    says(&e, &["exp.toml", "sparsity"]);
}

#[test]
fn config_negative_regularization() {
    let e = poc_config_fails(|t| {
        t.replace("softmax_weight_decay = 1e-3", "softmax_weight_decay = -0.1")
    });
    says(
        &e,
        &["exp.toml", "softmax weight decay must be finite and ≥ 0"],
    );
}

#[test]
fn config_zero_hidden_units_in_quick() {
    let e = poc_config_fails(|t| t.replace("hidden_sizes = [40, 40]", "hidden_sizes = [40, 0]"));
    says(&e, &["exp.toml", "quick.hidden_sizes"]);
}

#[test]
fn config_negative_crop_jitter() {
    // Before validation, this reached `random_range(1.1..=0.9)` and panicked mid-run.
    let e = office_config_fails(|t| t.replace("crop_jitter = 0.08", "crop_jitter = -0.1"));
    says(
        &e,
        &["office.toml", "detector.crop_jitter must be in [0, 0.9]"],
    );
}

#[test]
fn config_mining_ranges() {
    let mining = "[detector.mining]\nrounds = 1\nblocks_per_scene = 10\nthreshold = 0.5\n\
                  max_negative_iou = 0.3\nmin_positive_iou = 0.6\nper_scene = 2\n\
                  iterations = 5\n[detector.scenes]";
    let e = office_config_fails(|t| {
        t.replace(
            "[detector.scenes]",
            &mining.replace("threshold = 0.5", "threshold = 1.5"),
        )
    });
    says(
        &e,
        &["office.toml", "detector.mining.threshold must be in [0, 1]"],
    );
    let e = office_config_fails(|t| {
        t.replace(
            "[detector.scenes]",
            &mining.replace("min_positive_iou = 0.6", "min_positive_iou = 0.2"),
        )
    });
    says(
        &e,
        &[
            "office.toml",
            "detector.mining.min_positive_iou must be in [0.3, 1]",
        ],
    );
}

#[test]
fn config_top_k_out_of_range() {
    let e = poc_config_fails(|t| t.replace("top_k = 3", "top_k = 0"));
    says(&e, &["exp.toml", "fusion.top_k must be in 1..=9"]);
}

#[test]
fn cli_out_of_range_hyper_parameters() {
    let train =
        |option: &str| fails(&["train", "--data", "nowhere", "--out", "nowhere-out", option]);
    says(
        &train("--sparsity-proportion=0"),
        &["sparsity proportion", "(0, 1), got 0"],
    );
    says(
        &train("--sparsity-proportion=1.5"),
        &["sparsity proportion", "got 1.5"],
    );
    says(
        &train("--l2-weight-regularization=-1"),
        &["L2 weight regularization", "got -1"],
    );
    says(
        &train("--sparsity-regularization=-2"),
        &["sparsity regularization", "got -2"],
    );
    says(&train("--hidden=0"), &["hidden size", "at least 1"]);
}
