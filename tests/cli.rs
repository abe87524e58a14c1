//! End-to-end tests of the `bidirnet` binary on small built-in data.

use std::path::Path;
use std::process::Command;

fn bidirnet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bidirnet"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = bidirnet(args);
    assert!(
        out.status.success(),
        "bidirnet {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn assert_png(path: &Path) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(
        img.width() >= 200 && img.height() >= 200,
        "{} is too small",
        path.display()
    );
    let first = *img.get_pixel(0, 0);
    assert!(
        img.pixels().any(|p| *p != first),
        "{} is blank",
        path.display()
    );
}

#[test]
fn poc_quick_writes_every_output_and_repeats_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        ok(&[
            "poc",
            "--test",
            "1",
            "--quick",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let summary = json(&a.join("summary.json"));
    for key in [
        "shapes_accuracy",
        "patterns_accuracy",
        "fused_shapes_accuracy",
        "fused_patterns_accuracy",
    ] {
        let v = summary[key].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "{key} = {v}");
    }
    // 9 classes × 6 test images per class in the [quick] table of experiments/poc_test1.toml.
    assert_eq!(summary["test_pairs"], 54);
    for name in ["shapes", "patterns", "fused_shapes", "fused_patterns"] {
        let e = json(&a.join(format!("confusion_{name}.json")));
        assert_eq!(e["classes"].as_array().unwrap().len(), 9);
        assert_png(&a.join(format!("confusion_{name}.png")));
    }
    assert!(a.join("shapes_model/model.safetensors").exists());
    assert!(a.join("config.resolved.toml").exists());
    // Same seed ⇒ same models and numbers (timings aside), whatever the thread count.
    for f in [
        "shapes_model/model.safetensors",
        "patterns_model/model.safetensors",
        "confusion_fused_shapes.json",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn synth_train_eval_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    ok(&[
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--train-per-class",
        "6",
        "--test-per-class",
        "3",
    ]);
    assert_eq!(
        std::fs::read_dir(data.join("shapes/train"))
            .unwrap()
            .count(),
        9
    );
    let model = d.join("model");
    let stdout = ok(&[
        "train",
        "--data",
        data.join("shapes/train").to_str().unwrap(),
        "--test",
        data.join("shapes/test").to_str().unwrap(),
        "--hidden",
        "30,20",
        "--max-epochs",
        "15",
        "--finetune-epochs",
        "10",
        "--optimizer",
        "lbfgs",
        "--quiet",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(stdout.contains("after fine-tuning"), "{stdout}");
    let report = json(&model.join("report.json"));
    let after = report["after_finetune"]["accuracy"].as_f64().unwrap();
    assert!(report["before_finetune"]["per_class"][0]["fn"].is_u64());
    let meta = json(&model.join("model.json"));
    assert_eq!(meta["layer_sizes"], serde_json::json!([2500, 30, 20, 9]));
    // The loaded model predicts exactly what the trained one did.
    let eval_json = d.join("eval.json");
    ok(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.join("shapes/test").to_str().unwrap(),
        "--json",
        eval_json.to_str().unwrap(),
    ]);
    let e = json(&eval_json);
    assert_eq!(e["accuracy"].as_f64().unwrap(), after);
    assert_eq!(e["confusion"], report["after_finetune"]["confusion"]);
}

#[test]
fn errors_are_one_line_and_nonzero() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let out = bidirnet(&[
        "eval",
        "--model",
        missing.to_str().unwrap(),
        "--data",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("model.json"), "{err}");
    let out = bidirnet(&[
        "train",
        "--data",
        "x",
        "--sparsity-proportion",
        "1.5",
        "--out",
        "y",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sparsity proportion"));
}
