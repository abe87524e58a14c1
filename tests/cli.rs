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
        img.width() >= 100 && img.height() >= 100,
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
    // Format 2: model.safetensors is the authoritative file of a model directory.
    assert!(err.contains("model.safetensors"), "{err}");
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

#[test]
fn office_quick_writes_table1_and_times_the_localizer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("office");
    let stdout = ok(&[
        "office",
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(stdout.contains("| sink | 1 |"), "{stdout}");
    let t = json(&out.join("table1.json"));
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8);
    let total_test = t["testing_images"].as_u64().unwrap();
    for r in rows {
        // Each row's counts partition the test set, and TP + FN is the class's test images
        // (8 per class in the [quick] table of experiments/office.toml).
        let (tp, tn, fp, fn_) = (
            r["tp"].as_u64().unwrap(),
            r["tn"].as_u64().unwrap(),
            r["fp"].as_u64().unwrap(),
            r["fn"].as_u64().unwrap(),
        );
        assert_eq!(tp + tn + fp + fn_, total_test);
        assert_eq!(tp + fn_, 8);
        assert_eq!(r["sensitivity"].as_f64().unwrap(), tp as f64 / 8.0);
        assert_eq!(r["accuracy_after_finetune"], r["sensitivity"]);
    }
    assert_eq!(t["thesis_accuracy_after_finetune"], 0.77);
    assert!(t["after_finetune"]["confusion"].is_array());
    for f in [
        "figure12_samples.png",
        "confusion_before_finetune.png",
        "confusion_after_finetune.png",
        "localizer_histogram.png",
    ] {
        assert_png(&out.join(f));
    }
    let loc = json(&out.join("localizer.json"));
    let rate = loc["detection_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    assert_eq!(
        loc["runs"].as_array().unwrap().len() as u64,
        loc["searches"].as_u64().unwrap()
    );
    // The detector knows the 8 classes and "background", which is never an answer.
    assert_eq!(
        json(&out.join("detector_model/model.json"))["class_names"][8],
        "background"
    );
    // The saved scenes can be benchmarked again with the saved model, in both modes.
    let (one, batched) = (dir.path().join("one.json"), dir.path().join("batched.json"));
    for (batch, path) in [("1", &one), ("64", &batched)] {
        ok(&[
            "localize-bench",
            "--model",
            out.join("detector_model").to_str().unwrap(),
            "--scenes",
            out.join("scenes").to_str().unwrap(),
            "--batch",
            batch,
            "--json",
            path.to_str().unwrap(),
        ]);
    }
    let strip =
        |v: serde_json::Value| -> Vec<(serde_json::Value, serde_json::Value, serde_json::Value)> {
            v["runs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| {
                    (
                        r["found"].clone(),
                        r["iou"].clone(),
                        r["blocks_tried"].clone(),
                    )
                })
                .collect()
        };
    assert_eq!(strip(json(&one)), strip(json(&batched)));
}

#[test]
fn localize_one_scene_writes_figure14() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("office");
    ok(&[
        "office",
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let scene = out.join("scenes/scene_0000.png");
    let (png, js) = (d.join("fig14.png"), d.join("det.json"));
    ok(&[
        "localize",
        "--model",
        out.join("detector_model").to_str().unwrap(),
        "--image",
        scene.to_str().unwrap(),
        "--target",
        "sofa",
        "--max-blocks",
        "300",
        "--out",
        png.to_str().unwrap(),
        "--json",
        js.to_str().unwrap(),
    ]);
    assert_png(&png);
    let det = json(&js);
    assert_eq!(det["target"], "sofa");
    assert!(det["blocks_tried"].as_u64().unwrap() <= 300);
    let bad = bidirnet(&[
        "localize",
        "--model",
        out.join("detector_model").to_str().unwrap(),
        "--image",
        scene.to_str().unwrap(),
        "--target",
        "unicorn",
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unicorn"));
}

#[test]
fn office_on_real_photos_when_present() {
    let ikea = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ikea");
    if !ikea.join("chair").is_dir() {
        eprintln!(
            "skipped: {} is absent (development data only)",
            ikea.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ikea");
    ok(&[
        "office",
        "--data",
        ikea.to_str().unwrap(),
        "--classes",
        "chair,couch,dining_table",
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let t = json(&out.join("table1.json"));
    let names: Vec<&str> = t["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["class"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["chair", "couch", "dining_table"]);
    // [quick] holds out 8 images per class; the README's counts: 106 chairs, 40 couches, 117 tables.
    assert_eq!(t["testing_images"], 24);
    assert_eq!(t["training_images"], 106 + 40 + 117 - 24);
    assert!(!out.join("localizer.json").exists());
}

#[test]
fn reproduce_quick_fills_every_row_and_draws_every_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    ok(&[
        "reproduce",
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    for needle in [
        "poc_test1",
        "poc_test2",
        "71.5%",
        "77.0%",
        "1 to 13 s",
        "| sink | 1 |",
        "office classifier + localizer",
    ] {
        assert!(
            report.contains(needle),
            "REPORT.md lacks {needle}:\n{report}"
        );
    }
    assert!(
        !report.contains("NaN") && !report.contains("not run"),
        "{report}"
    );
    let r = json(&out.join("report.json"));
    assert_eq!(r["poc"].as_array().unwrap().len(), 2);
    // A rerun with the same seed gives the same numbers (timings aside).
    let again = dir.path().join("again");
    ok(&[
        "reproduce",
        "--quick",
        "--quiet",
        "--out",
        again.to_str().unwrap(),
    ]);
    let r2 = json(&again.join("report.json"));
    for p in 0..2 {
        for key in [
            "shapes_accuracy",
            "patterns_accuracy",
            "fused_shapes_accuracy",
            "fused_patterns_accuracy",
        ] {
            assert_eq!(r["poc"][p][key], r2["poc"][p][key], "{key}");
        }
    }
    assert_eq!(r["office"]["rows"], r2["office"]["rows"]);
    assert_eq!(
        r["localizer"]["detection_rate"],
        r2["localizer"]["detection_rate"]
    );
    assert!(r["localizer"]["searches"].as_u64().unwrap() > 0);
    // Every figure the experiments promise, checked for size and content.
    let mut figures = vec![
        "office/figure12_samples.png".to_string(),
        "office/localizer_histogram.png".into(),
        "office/figures/training_curves_office.png".into(),
        "office/figures/weights_office_layer1.png".into(),
        "office/figures/reconstructions_office.png".into(),
    ];
    for poc in ["poc1", "poc2"] {
        for set in ["shapes", "patterns"] {
            for f in [
                "samples_{}_train",
                "samples_{}_test",
                "reconstructions_{}",
                "training_curves_{}",
                "weights_{}_layer1",
            ] {
                figures.push(format!("{poc}/figures/{}.png", f.replace("{}", set)));
            }
        }
    }
    for f in &figures {
        assert_png(&out.join(f));
    }
    let annotated = std::fs::read_dir(out.join("office/localized"))
        .unwrap()
        .count();
    assert!(annotated > 0);
    // viz weights on a saved model, layer 2 (300-wide inputs become 15 × 20 tiles in full size).
    let png = dir.path().join("w2.png");
    ok(&[
        "viz",
        "weights",
        "--model",
        out.join("poc1/shapes_model").to_str().unwrap(),
        "--layer",
        "2",
        "--out",
        png.to_str().unwrap(),
    ]);
    let img = image::open(&png).unwrap();
    assert!(img.width() > 50 && img.height() > 50);
    let bad = bidirnet(&[
        "viz",
        "weights",
        "--model",
        out.join("poc1/shapes_model").to_str().unwrap(),
        "--layer",
        "3",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(1));
}

#[test]
fn bench_reports_named_workloads_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    ok(&[
        "bench",
        "--only",
        "softmax_loss_grad,extract_1000_blocks",
        "--runs",
        "1",
        "--json",
        out.to_str().unwrap(),
    ]);
    let b = json(&out);
    let s = &b["softmax_loss_grad"];
    assert_eq!(s["runs"], 1);
    assert!(s["median_ms"].as_f64().unwrap() > 0.0 && s["gflops"].as_f64().unwrap() > 0.0);
    assert!(s["final_loss"].as_f64().unwrap().is_finite());
    assert!(b["extract_1000_blocks"]["min_ms"].as_f64().unwrap() > 0.0);
    assert!(b.get("ae_loss_grad").is_none());
    let bad = bidirnet(&["bench", "--only", "nonsense"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("ae_loss_grad"));
}

#[test]
fn a_bad_experiment_config_is_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "name = 1\n").unwrap();
    let out = bidirnet(&[
        "office",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("invalid experiment config"),
        "{err}"
    );
}
