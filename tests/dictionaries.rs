//! `train --config` with the other dictionaries and the dual coordinate descent head
//! (`experiments/cifar10_kmeans.toml` at a size that runs in seconds): the same model bits at
//! 1 and 2 threads, a model that `eval` reads back with the report's accuracy, and configs
//! that are refused in one line.

mod common;
use common::fixtures::colour_folder;
use common::{err, json, ok, s};
use std::path::{Path, PathBuf};

/// experiments/cifar10_kmeans.toml on 24×24 photos with 8 atoms from 600 patches, with
/// `dictionary` in place of k-means.
fn tiny_config(dir: &Path, dictionary: &str) -> PathBuf {
    let text = include_str!("../experiments/cifar10_kmeans.toml")
        .replace("size = 32", "size = 24")
        .replace("features = 1600", "features = 8")
        .replace("patches = 400000", "patches = 600")
        .replace(
            "dictionary = \"kmeans\"",
            &format!("dictionary = \"{dictionary}\""),
        );
    assert!(text.contains("features = 8") && text.contains("patches = 600"));
    let path = dir.join(format!("{dictionary}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn kmeans_and_random_patches_with_dual_cd_train_evaluate_and_repeat_across_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("photos");
    colour_folder(&data, 12, 3);
    for dictionary in ["kmeans", "random_patches"] {
        let cfg = tiny_config(tmp.path(), dictionary);
        let run = |threads: &str| {
            let out = tmp.path().join(format!("{dictionary}_{threads}"));
            let args = [
                "train",
                "--config",
                s(&cfg),
                "--data",
                s(&data),
                "--test",
                s(&data),
            ];
            ok(&[
                &args[..],
                &["--out", s(&out), "--quiet", "--threads", threads],
            ]
            .concat());
            out
        };
        let (a, b) = (run("1"), run("2"));
        let weights = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
        assert_eq!(
            weights(&a),
            weights(&b),
            "{dictionary}: 1 and 2 threads differ"
        );
        let r = json(&a.join("report.json"));
        let stages = r["stages"].as_array().unwrap();
        let optimizer = |i: usize| stages[i]["optimizer"].as_str().unwrap().to_string();
        let want = if dictionary == "kmeans" {
            "spherical k-means"
        } else {
            "random patches"
        };
        assert_eq!(
            (optimizer(0), optimizer(1)),
            (want.into(), "dual_cd".into())
        );
        assert_eq!(r["config"]["head_solver"], "dual_cd");
        // The head is saved as the usual linear layer: eval reads it back, same accuracy.
        let ej = tmp.path().join(format!("{dictionary}_eval.json"));
        ok(&[
            "eval",
            "--model",
            s(&a),
            "--data",
            s(&data),
            "--json",
            s(&ej),
        ]);
        assert_eq!(json(&ej)["accuracy"], r["test"]["accuracy"], "{dictionary}");
    }
    // dual_cd needs the squared hinge; an unknown dictionary is refused.
    let cfg = tiny_config(tmp.path(), "kmeans");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, text.replace("head_loss = \"squared_hinge\"\n", "")).unwrap();
    let args = ["train", "--config", s(&bad), "--data", s(&data), "--out"];
    let e = err(&[&args[..], &[s(&tmp.path().join("x"))]].concat());
    assert!(e.contains("needs head_loss = \"squared_hinge\""), "{e}");
    std::fs::write(&bad, text.replace("\"kmeans\"", "\"omp\"")).unwrap();
    let e = err(&[&args[..], &[s(&tmp.path().join("y"))]].concat());
    assert!(e.contains("omp") || e.contains("unknown variant"), "{e}");
}

/// report.json's `limits` and `stage_limits` on the tiny k-means run: the machine's limits
/// measured and positive, and each stage's work the formula of `bidirnet::training::work` on
/// the run's sizes (24×24×3 photos, 6×6 patches: 19×19 positions of D = 108, K = 8 atoms,
/// 2K maps with the split, a 2×2 grid: 64 features); no timing is asserted.
#[test]
fn the_report_sets_each_stage_against_the_measured_limits() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("photos");
    colour_folder(&data, 12, 3);
    let (cfg, out) = (tiny_config(tmp.path(), "kmeans"), tmp.path().join("m"));
    let args = ["train", "--config", s(&cfg), "--data", s(&data)];
    let rest = [
        "--test",
        s(&data),
        "--out",
        s(&out),
        "--quiet",
        "--threads",
        "2",
    ];
    ok(&[&args[..], &rest[..]].concat());
    let r = json(&out.join("report.json"));
    let limits = &r["limits"];
    assert!(limits["peak_gflops"].as_f64().unwrap() > 0.0, "{limits}");
    assert!(limits["bandwidth_gbs"].as_f64().unwrap() > 0.0, "{limits}");
    assert!(
        limits["peak_gflops_wall"].as_f64().unwrap() > 0.0,
        "{limits}"
    );
    assert!(
        limits["bandwidth_gbs_wall"].as_f64().unwrap() > 0.0,
        "{limits}"
    );
    assert_eq!(limits["threads"], 2);
    assert!(!limits["cpu"].as_str().unwrap().is_empty());
    let n = r["train_examples"].as_f64().unwrap();
    let nt = r["test_examples"].as_f64().unwrap();
    let (p, d, k, m, feats) = (361.0, 108.0, 8.0, 16.0, 64.0);
    let per_photo = 2.0 * p * k * d + 2.0 * 3.0 * p * d + 3.0 * p * k + 3.0 * p * m + 2.0 * p * m;
    let photo_bytes = 4.0 * (24.0 * 24.0 * 3.0 + feats);
    let km = &r["stages"][0]["optimization"];
    let iterations = km["iterations"].as_f64().unwrap();
    let updates = iterations - f64::from(u8::from(km["stop"] == "no_progress"));
    let patches = 600.0;
    let kmeans_flops =
        iterations * (2.0 * patches * k * d + patches * k) + (updates + 1.0) * 4.0 * patches * d;
    let head = &r["stages"][1]["optimization"];
    let (epochs, class_epochs) = (
        head["iterations"].as_f64().unwrap(),
        head["evaluations"].as_f64().unwrap(),
    );
    let head_flops =
        4.0 * n * (feats + 1.0) * class_epochs + 4.0 * n * feats + 4.0 * n * feats * 3.0;
    let head_bytes = 4.0 * n * feats * (epochs + 3.0);
    let want = [
        ("encoding train", n * per_photo, n * photo_bytes),
        ("encoding test", nt * per_photo, nt * photo_bytes),
        ("patch features", kmeans_flops, f64::NAN),
        ("softmax", head_flops, head_bytes),
    ];
    let stages = r["stage_limits"].as_object().unwrap();
    assert_eq!(stages.len(), want.len(), "{stages:?}");
    for (name, flops, bytes) in want {
        let st = &stages[name];
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        assert!(close(st["flops"].as_f64().unwrap(), flops), "{name}: {st}");
        assert!(
            bytes.is_nan() || close(st["bytes"].as_f64().unwrap(), bytes),
            "{name}: {st}"
        );
        assert_eq!(st["seconds"], r["seconds"][name], "{name}");
        let (seconds, limit) = (
            st["seconds"].as_f64().unwrap(),
            st["limit_seconds"].as_f64().unwrap(),
        );
        assert!(
            limit > 0.0 && close(st["ratio"].as_f64().unwrap(), seconds / limit),
            "{name}: {st}"
        );
        let cpu = st["cpu_seconds"].as_f64().unwrap();
        let want_cpu_ratio = cpu / (2.0 * limit);
        assert!(
            close(st["cpu_ratio"].as_f64().unwrap(), want_cpu_ratio),
            "{name}: {st}"
        );
        let bound = st["bound"].as_str().unwrap();
        assert_eq!(st["work"], st[bound], "{name}: {st}");
    }
}
