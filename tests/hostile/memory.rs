//! Memory the input decides: networks, images, IDX headers, scene and block counts, JSON trees,
//! score files and thread counts above the memory limit (`--max-memory`, or 3/4 of `ulimit -v`)
//! are refused up front with what they would need, never allocated or aborted on.

use crate::common::fixtures::{coco_dir, idx, image_folder, png_header, scene_png};
use crate::common::models::save_model;
use crate::common::{config_fails, fails, refused_up_front, run, run_under_ulimit, s, says};
use crate::{annotations_bench, localize_args, train_args, POC};
use image::GrayImage;
use std::fs;
use std::process::Output;

#[test]
fn sizes_above_the_memory_limit_are_refused_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    // An experiment asking for a network of 10⁶ × 10⁶ weights.
    let e = config_fails("poc", "exp.toml", POC, |t| {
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
    let header = idx(8, &[40, 100, 100], &[]);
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

/// Fails on the old binary: the detector's `[sampling]`, `[data.rooms]` and `[mining]`
/// counts were never estimated, so a billion blocks were cut until the allocation aborted
/// (here under `ulimit -v`, whose 3/4 is the memory limit).
#[test]
fn detector_block_counts_above_the_memory_limit_are_refused_before_any_block() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("det");
    let cfg = dir.path().join("exp.toml");
    let data = dir.path().join("data");
    for (background, rooms, mining, table) in [
        ("1000000000", "4", "20", "[sampling]"),
        ("4", "1000000000", "20", "[data.rooms] blocks_per_room"),
        ("4", "4", "1000000000", "[mining] blocks_per_scene"),
    ] {
        fs::write(&cfg, crate::tiny_detector(&data, background, rooms, mining)).unwrap();
        let o = run_under_ulimit(
            2_000_000,
            &[
                "detector",
                "--config",
                s(&cfg),
                "--data",
                s(&data),
                "--out",
                s(&out),
                "--quiet",
            ],
        );
        refused_up_front(&o, &["exp.toml", "the detector's", table, "memory limit"]);
    }
    // Sane counts train.
    fs::write(&cfg, crate::tiny_detector(&data, "4", "4", "20")).unwrap();
    let o = run(&[
        "detector",
        "--config",
        s(&cfg),
        "--data",
        s(&data),
        "--out",
        s(&out),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Fails on the old binary: the office localizer's `[detector.mining] blocks_per_scene` was
/// never estimated, so the run trained its classifier and aborted in the first mining round
/// (here under `ulimit -v`), and a huge `[detector]` count was "the run" without its table.
#[test]
fn office_detector_tables_above_the_memory_limit_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("office.toml");
    let out = dir.path().join("office");
    let mining =
        "\n[detector.mining]\nrounds = 1\nblocks_per_scene = 1000000000\nthreshold = 0.9\n\
                  max_negative_iou = 0.3\nmin_positive_iou = 0.6\nper_scene = 3\niterations = 2\n\
                  [detector.conv] ";
    let cases = [
        (
            crate::OFFICE.replacen("\n[detector.conv] ", mining, 1),
            "[detector.mining] blocks_per_scene",
        ),
        (
            crate::OFFICE.replacen(
                "background_per_scene = 3",
                "background_per_scene = 1000000000",
                1,
            ),
            "[detector] background_per_scene",
        ),
    ];
    for (text, table) in cases {
        assert_ne!(text, crate::OFFICE);
        fs::write(&cfg, text).unwrap();
        let o = run_under_ulimit(
            4_000_000,
            &[
                "office",
                "--quick",
                "--quiet",
                "--config",
                s(&cfg),
                "--out",
                s(&out),
            ],
        );
        refused_up_front(
            &o,
            &["office.toml", "localizer's detector", table, "memory limit"],
        );
        assert!(!out.join("model").exists(), "{table}: trained first");
    }
}
