//! `bidirnet train --config` on CIFAR-10 batches that the tests write themselves (binary and
//! pickle, three classes, a few images each): the command of issue #23 end to end, small.

use bidirnet::data::cifar::{write, IMAGE_BYTES};
mod common;
use common::{bidirnet, json, ok};
use std::path::Path;

/// `n` planar images of `label`: class 0 reddish, 1 greenish, 2 bluish, with a per-image
/// pattern so that no two are equal.
fn images(labels: &[u8], seed: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(labels.len() * IMAGE_BYTES);
    for (i, &l) in labels.iter().enumerate() {
        for c in 0..3 {
            for p in 0..1024 {
                let base = if c == l as usize { 170 } else { 60 };
                let wave = (p * (3 + i + seed) + c * 29) % 53;
                out.push((base + wave) as u8);
            }
        }
    }
    out
}

/// A batch folder of three classes in the binary (`pickle` false) or Python form.
fn batches(dir: &Path, pickle: bool) {
    std::fs::create_dir_all(dir).unwrap();
    let labels: Vec<u8> = (0..9).map(|i| (i % 3) as u8).collect();
    let batch = |labels: &[u8], seed| {
        let imgs = images(labels, seed);
        if pickle {
            write::pickle(labels, &imgs)
        } else {
            write::binary(labels, &imgs)
        }
    };
    let suffix = if pickle { "" } else { ".bin" };
    for b in 1..=5 {
        std::fs::write(
            dir.join(format!("data_batch_{b}{suffix}")),
            batch(&labels, b),
        )
        .unwrap();
    }
    std::fs::write(
        dir.join(format!("test_batch{suffix}")),
        batch(&labels[..6], 9),
    )
    .unwrap();
    if pickle {
        std::fs::write(
            dir.join("batches.meta"),
            write::pickle_meta(&["red", "green", "blue"]),
        )
        .unwrap();
    } else {
        std::fs::write(dir.join("batches.meta.txt"), "red\ngreen\nblue\n").unwrap();
    }
}

/// experiments/cifar10.toml at a size that runs in a second.
fn tiny_config(dir: &Path) -> std::path::PathBuf {
    let text = include_str!("../experiments/cifar10.toml")
        .replace("features = 1600", "features = 6")
        .replace("patches = 50000", "patches = 400")
        .replace("max_iterations = 200", "max_iterations = 5")
        .replace("max_iterations = 300", "max_iterations = 30");
    assert!(text.contains("features = 6") && text.contains("patches = 400"));
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn train_config_on_batches_reports_test_accuracy_and_repeats_across_forms_and_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let (bin, pkl) = (tmp.path().join("bin"), tmp.path().join("pkl"));
    batches(&bin, false);
    batches(&pkl, true);
    let cfg = tiny_config(tmp.path());
    let run = |data: &Path, out: &str, threads: &str| {
        let out = tmp.path().join(out);
        let d = data.to_str().unwrap();
        let stdout = ok(&[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--data",
            d,
            "--test",
            d,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--threads",
            threads,
        ]);
        assert!(stdout.contains("test accuracy: "), "{stdout}");
        out
    };
    let a = run(&bin, "a", "2");
    let r = json(&a.join("report.json"));
    assert_eq!(r["train_examples"], 45);
    assert_eq!(r["test_examples"], 6);
    assert_eq!(r["classes"][2], "blue");
    assert!(r["config"]["hidden_sizes"].as_array().unwrap().is_empty());
    assert!(r["after_finetune"].is_null());
    let acc = r["test"]["accuracy"].as_f64().unwrap();
    assert_eq!(acc, r["before_finetune"]["accuracy"].as_f64().unwrap());
    assert_eq!(r["test"]["per_class"].as_array().unwrap().len(), 3);
    for part in [
        "reading",
        "patch features",
        "encoding train",
        "encoding test",
        "softmax",
        "total",
    ] {
        assert!(
            r["seconds"][part].as_f64().unwrap() >= 0.0,
            "seconds.{part}: {r}"
        );
    }
    assert!(r["peak_memory_bytes"].as_u64().unwrap() > 1 << 20);
    assert!(a.join("confusion_before_finetune.png").is_file());
    // The same bits from the pickles and with one thread.
    let b = run(&pkl, "b", "2");
    let c = run(&bin, "c", "1");
    let weights = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert_eq!(weights(&a), weights(&b), "binary and pickle batches differ");
    assert_eq!(weights(&a), weights(&c), "1 and 2 threads differ");
    // eval reads the folder's test batch.
    let ej = tmp.path().join("eval.json");
    let (m, d) = (a.to_str().unwrap(), bin.to_str().unwrap());
    ok(&[
        "eval",
        "--model",
        m,
        "--data",
        d,
        "--json",
        ej.to_str().unwrap(),
    ]);
    assert_eq!(json(&ej)["accuracy"].as_f64().unwrap(), acc);
}

#[test]
fn command_line_options_override_the_config() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("bin");
    batches(&data, false);
    let cfg = tiny_config(tmp.path());
    let out = tmp.path().join("o");
    ok(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--conv-features",
        "3",
        "--softmax-l2",
        "0.5",
        "--train-per-class",
        "4",
        "--seed",
        "7",
    ]);
    let r = json(&out.join("report.json"));
    assert_eq!(r["config"]["softmax_weight_decay"], 0.5);
    assert_eq!(r["seed"], 7);
    assert_eq!(r["train_examples"], 12);
    let m = json(&out.join("model.json"));
    assert_eq!(m["training"]["features"]["features"], 3, "{m}");
    assert_eq!(m["features"]["encoder"], "soft_threshold", "{m}");
}

#[test]
fn a_malformed_batch_is_one_line_naming_the_file_and_the_record() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("bin");
    batches(&data, false);
    let file = data.join("data_batch_3.bin");
    let mut bytes = std::fs::read(&file).unwrap();
    bytes.truncate(bytes.len() - 10);
    std::fs::write(&file, bytes).unwrap();
    let cfg = tiny_config(tmp.path());
    let out = bidirnet(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        tmp.path().join("o").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("data_batch_3.bin") && err.contains("record 8: truncated"),
        "{err}"
    );
    assert!(!tmp.path().join("o").join("model.json").exists());
}

#[test]
fn flips_double_the_training_photos_from_the_flag_or_the_config_and_archives_read_as_folders() {
    use bidirnet::data::cifar_archive::write::archive;
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("bin");
    batches(&data, false);
    // The same batches as the authors ship them: one .tar.gz.
    let members: Vec<(String, Vec<u8>)> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| {
            (
                e.file_name().into_string().unwrap(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    let members: Vec<(&str, Vec<u8>)> = members.iter().map(|(n, b)| (&n[..], b.clone())).collect();
    let tgz = tmp.path().join("cifar-10-binary.tar.gz");
    std::fs::write(&tgz, archive(&members, true)).unwrap();
    let cfg = tiny_config(tmp.path());
    let with_flips_key = tmp.path().join("flips.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains("[data]\n"));
    std::fs::write(
        &with_flips_key,
        text.replace("[data]\n", "[data]\nflips = true\n"),
    )
    .unwrap();
    let run = |cfg: &Path, data: &Path, out: &str, extra: &[&str]| {
        let out = tmp.path().join(out);
        let (c, d) = (cfg.to_str().unwrap(), data.to_str().unwrap());
        let mut args = vec!["train", "--config", c, "--data", d, "--test", d];
        args.extend([
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--train-per-class",
            "4",
        ]);
        args.extend(extra);
        ok(&args);
        out
    };
    let plain = run(&cfg, &data, "plain", &[]);
    let flag = run(&cfg, &data, "flag", &["--flips"]);
    let key = run(&with_flips_key, &data, "key", &[]);
    let packed = run(&cfg, &tgz, "packed", &["--flips"]);
    assert_eq!(json(&plain.join("report.json"))["train_examples"], 12);
    assert_eq!(json(&flag.join("report.json"))["train_examples"], 24);
    assert_eq!(json(&packed.join("report.json"))["test_examples"], 6);
    let weights = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert_ne!(weights(&plain), weights(&flag), "--flips changed nothing");
    assert_eq!(
        weights(&flag),
        weights(&key),
        "[data] flips and --flips differ"
    );
    assert_eq!(
        weights(&flag),
        weights(&packed),
        "the archive and its folder differ"
    );
    // experiments/cifar10_small.toml flips from its own [data] table.
    let small = tmp.path().join("small.toml");
    let text = include_str!("../experiments/cifar10_small.toml")
        .replace("features = 1600", "features = 6")
        .replace("patches = 400000", "patches = 400");
    assert!(text.contains("features = 6") && text.contains("patches = 400\n"));
    std::fs::write(&small, text).unwrap();
    let small = run(&small, &data, "small", &[]);
    let r = json(&small.join("report.json"));
    assert_eq!(r["train_examples"], 24, "{r}");
    assert_eq!(r["config"]["softmax_weight_decay"], 0.1, "{r}");
}
