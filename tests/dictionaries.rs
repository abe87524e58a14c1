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
