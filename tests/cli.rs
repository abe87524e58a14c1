//! End-to-end tests of the `bidirnet` binary on small built-in data.

mod common;
use common::{bidirnet, command, json, ok};
use std::path::Path;

/// `ok` with `BIDIRNET_KERNELS` set to `kernels`.
fn bidirnet_env(args: &[&str], kernels: &str) -> String {
    let out = command()
        .args(args)
        .env("BIDIRNET_KERNELS", kernels)
        .output()
        .expect("the binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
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
    for (out, threads) in [(&a, "2"), (&b, "1")] {
        ok(&[
            "poc",
            "--test",
            "1",
            "--quick",
            "--quiet",
            "--threads",
            threads,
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
    assert_same_results(
        &a,
        &b,
        &[
            "shapes_model/model.safetensors",
            "shapes_model/model.json",
            "patterns_model/model.safetensors",
            "confusion_fused_shapes.json",
            "association.json",
            "config.resolved.toml",
        ],
        &[
            "summary.json",
            "shapes_model/report.json",
            "patterns_model/report.json",
        ],
    );
}

/// The fields of reports that are timings, the only ones allowed to differ between runs
/// (`limits` and `stage_limits` are the machine's measured limits and the stages' times
/// against them).
const TIMING_FIELDS: [&str; 7] = [
    "seconds",
    "elapsed_ms",
    "time_ms",
    "time_ms_all",
    "peak_memory_bytes",
    "limits",
    "stage_limits",
];

/// `v` without its timing fields, at any depth.
fn untimed(mut v: serde_json::Value) -> serde_json::Value {
    match &mut v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !TIMING_FIELDS.contains(&k.as_str()));
            for x in m.values_mut() {
                *x = untimed(x.take());
            }
        }
        serde_json::Value::Array(a) => {
            for x in a.iter_mut() {
                *x = untimed(x.take());
            }
        }
        _ => {}
    }
    v
}

/// The `files` are byte-identical in `a` and `b`, and the `reports` equal but for timings.
fn assert_same_results(a: &Path, b: &Path, files: &[&str], reports: &[&str]) {
    for f in files {
        let (x, y) = (std::fs::read(a.join(f)), std::fs::read(b.join(f)));
        assert!(
            x.as_ref().unwrap() == y.as_ref().unwrap(),
            "{f} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
    for f in reports {
        assert_eq!(
            untimed(json(&a.join(f))),
            untimed(json(&b.join(f))),
            "{f} differs (timings aside) between {} and {}",
            a.display(),
            b.display()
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

/// experiments/office.toml with two mining rounds of 3 iterations, written into `dir`.
fn office_config_with_mining(dir: &Path) -> std::path::PathBuf {
    let cfg = dir.join("office.toml");
    let mining = "[detector.mining]\nrounds = 2\nblocks_per_scene = 20\nthreshold = 0.5\n\
                  max_negative_iou = 0.3\nmin_positive_iou = 0.6\nper_scene = 2\n\
                  iterations = 3\n[detector.scenes]";
    let text = include_str!("../experiments/office.toml").replace("[detector.scenes]", mining);
    std::fs::write(&cfg, text).unwrap();
    cfg
}

#[test]
fn office_quick_with_mining_resumed_after_the_detector_ends_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = office_config_with_mining(dir.path());
    let args = [
        "office",
        "--config",
        cfg.to_str().unwrap(),
        "--quick",
        "--quiet",
    ];
    // With 3-iteration checkpoints, the 56th is the detector's last, at the end of its
    // fine-tuning: the mining rounds come after it and are run again on resume (measured).
    let (a, b) = straight_and_resumed(dir.path(), &args, "56", "detector_model", |_| ());
    assert_same_results(
        &a,
        &b,
        &[
            "model/model.safetensors",
            "detector_model/model.safetensors",
        ],
        &["detector_model/report.json"],
    );
}

#[test]
fn office_quick_with_mining_fine_tunes_the_detector_once_more_per_round() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = office_config_with_mining(dir.path());
    let out = dir.path().join("office");
    ok(&[
        "office",
        "--config",
        cfg.to_str().unwrap(),
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = json(&out.join("detector_model/report.json"));
    let stages: Vec<&str> = report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["stage"].as_str().unwrap())
        .collect();
    // 2 auto-encoders, the softmax, fine-tuning, then one fine-tuning per mining round.
    assert_eq!(stages.len(), 6, "{stages:?}");
    assert_eq!(&stages[3..], ["fine-tuning"; 3]);
    for s in &report["stages"].as_array().unwrap()[4..] {
        assert!(s["optimization"]["iterations"].as_u64().unwrap() <= 3);
    }
    assert!(json(&out.join("localizer.json"))["detection_rate"].is_number());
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
    // --quick never takes the default CIFAR-10 folder, even where it is there.
    assert!(r["self_taught"].is_null(), "{}", r["self_taught"]);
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
    use bidirnet::kernels::dispatch::{KernelPath, ENV};
    let ran = KernelPath::resolve(std::env::var(ENV).ok().as_deref()).0;
    assert_eq!(b["kernels"], ran.name(), "the JSON names the path that ran");
    let forced = bidirnet_env(
        &["bench", "--only", "softmax_loss_grad", "--runs", "1"],
        "scalar",
    );
    assert!(forced.contains("kernels: scalar"), "{forced}");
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

/// The IKEA development data, when present (`../shared/data/ikea` from the repository root).
fn ikea_rooms() -> Option<std::path::PathBuf> {
    let ikea = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ikea");
    if ikea.join("room_scenes.json").is_file() && ikea.join("chair").is_dir() {
        Some(ikea)
    } else {
        eprintln!(
            "skipped: {} is absent (development data only)",
            ikea.display()
        );
        None
    }
}

#[test]
fn rooms_quick_writes_table2_per_fold_and_fuse_reruns_it() {
    let Some(ikea) = ikea_rooms() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rooms");
    let stdout = ok(&[
        "rooms",
        "--data",
        ikea.to_str().unwrap(),
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(stdout.contains("Oracle objects"), "{stdout}");
    let r = json(&out.join("report.json"));
    // room_scenes.json: 215 rooms, of which Hallway (4) and Laundry (2) are dropped by
    // experiments/rooms.toml.
    assert_eq!(r["rooms"], 209);
    assert_eq!(
        r["dropped_places"],
        serde_json::json!({"Hallway": 4, "Laundry": 2})
    );
    assert_eq!(r["places"].as_array().unwrap().len(), 7);
    let folds = r["per_fold"].as_array().unwrap();
    assert_eq!(folds.len(), 5);
    let tested: u64 = folds
        .iter()
        .map(|f| f["test_rooms"].as_u64().unwrap())
        .sum();
    assert_eq!(tested, 209);
    for source in ["oracle", "localizer"] {
        let rows = r["summary"][source].as_array().unwrap();
        let methods: Vec<&str> = rows.iter().map(|m| m["method"].as_str().unwrap()).collect();
        assert_eq!(methods, ["scene_classifier", "case1", "case2"]);
        for m in rows {
            for key in [
                "recall",
                "precision",
                "f1",
                "accuracy",
                "multiclass_accuracy",
            ] {
                let v = m[key]["mean"].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&v), "{source} {key} = {v}");
                assert!(m[key]["std"].as_f64().unwrap() >= 0.0);
            }
        }
    }
    // The place classifier is the same under both evidence sources.
    assert_eq!(
        r["summary"]["oracle"][0]["multiclass_accuracy"],
        r["summary"]["localizer"][0]["multiclass_accuracy"]
    );
    let table = std::fs::read_to_string(out.join("TABLE2.md")).unwrap();
    assert!(
        table.contains("0.8561") && table.contains("Localizer objects"),
        "{table}"
    );
    // Only chair, sofa and table can be detected: every other localizer column is 0.
    let fold1 = out.join("fold_1");
    let localized = std::fs::read_to_string(fold1.join("object_scores_localizer.csv")).unwrap();
    let header: Vec<&str> = localized.lines().next().unwrap().split(',').collect();
    for line in localized.lines().skip(1) {
        for (name, v) in header.iter().zip(line.split(',')).skip(1) {
            let v: f64 = v.parse().unwrap();
            let detectable = ["chair", "sofa", "table"].contains(name);
            assert!(detectable || v == 0.0, "{name} = {v}");
            assert!((0.0..=1.0).contains(&v));
        }
    }
    // `bidirnet fuse` on fold 1's files gives fold 1's Table 2, for both evidence sources.
    for source in ["oracle", "localizer"] {
        let fused = dir.path().join(format!("fuse_{source}"));
        let path = |name: &str| fold1.join(name).to_str().unwrap().to_string();
        ok(&[
            "fuse",
            "--scene-scores",
            &path("scene_scores.csv"),
            "--object-scores",
            &path(&format!("object_scores_{source}.csv")),
            "--labels",
            &path("labels.csv"),
            "--train-labels",
            &path("train_labels.csv"),
            "--out",
            fused.to_str().unwrap(),
        ]);
        assert_eq!(
            json(&fused.join("table2.json")),
            folds[0]["table2"][source],
            "{source}"
        );
    }
    let m = json(&fold1.join("association.json"));
    assert_eq!(m["scene_names"], r["places"]);
    assert_eq!(m["object_names"], r["objects"]);
}

#[test]
fn rooms_without_the_ikea_data_says_what_is_needed() {
    let dir = tempfile::tempdir().unwrap();
    let out = bidirnet(&[
        "rooms",
        "--data",
        dir.path().join("no_ikea").to_str().unwrap(),
        "--quick",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("no_ikea") && err.contains("IKEA data are needed"),
        "{err}"
    );
    let out = bidirnet(&["rooms", "--folds", "1", "--out", "o"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 2 folds"));
}

/// Writes the small shapes data set (6 training, 3 test images per class) into `dir`.
fn small_data(dir: &Path) -> (String, String) {
    let data = dir.join("data");
    ok(&[
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--train-per-class",
        "6",
        "--test-per-class",
        "3",
    ]);
    let p = |s: &str| data.join("shapes").join(s).to_str().unwrap().to_string();
    (p("train"), p("test"))
}

/// A small `train` command line (2500-30-20-9, 15 + 15 + 15 + 10 iterations).
fn train_args<'a>(data: &'a (String, String), optimizer: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--data",
        &data.0,
        "--test",
        &data.1,
        "--hidden",
        "30,20",
        "--max-epochs",
        "15",
        "--finetune-epochs",
        "10",
        "--optimizer",
        optimizer,
        "--quiet",
        "--out",
        out,
    ]
}

const TRAIN_FILES: [&str; 2] = ["model.safetensors", "model.json"];

#[test]
fn train_repeats_exactly_across_runs_and_thread_counts() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let outs: Vec<String> = ["a", "b", "c"]
        .iter()
        .map(|n| dir.path().join(n).to_str().unwrap().to_string())
        .collect();
    for (out, threads) in outs.iter().zip(["2", "2", "1"]) {
        let mut args = train_args(&data, "scg", out);
        args.extend(["--threads", threads]);
        ok(&args);
    }
    for other in &outs[1..] {
        assert_same_results(
            Path::new(&outs[0]),
            Path::new(other),
            &TRAIN_FILES,
            &["report.json"],
        );
    }
}

#[test]
fn office_quick_repeats_exactly_across_thread_counts() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, threads) in [(&a, "2"), (&b, "1")] {
        let out = out.to_str().unwrap();
        ok(&[
            "office",
            "--quick",
            "--quiet",
            "--threads",
            threads,
            "--out",
            out,
        ]);
    }
    assert_same_results(
        &a,
        &b,
        &[
            "model/model.safetensors",
            "detector_model/model.safetensors",
            "table1.md",
            "scenes/scenes.json",
        ],
        &[
            "table1.json",
            "localizer.json",
            "model/report.json",
            "detector_model/report.json",
        ],
    );
}

#[test]
fn train_resumed_after_any_checkpoint_ends_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    for optimizer in ["lbfgs", "scg", "adam"] {
        let straight = dir.path().join(format!("{optimizer}_straight"));
        ok(&train_args(&data, optimizer, straight.to_str().unwrap()));
        // Checkpoints on, never interrupted: the same model, and no checkpoint left behind.
        let on = dir.path().join(format!("{optimizer}_on"));
        let mut args = train_args(&data, optimizer, on.to_str().unwrap());
        args.extend(["--checkpoint-every", "4"]);
        ok(&args);
        assert_same_results(&straight, &on, &TRAIN_FILES, &["report.json"]);
        assert!(!on.join("checkpoint.safetensors").exists());
        // Every 4 iterations: 3 per 15-iteration stage + its end, 2 + 1 in fine-tuning, so
        // 1 lands in autoencoder 1, 6 in autoencoder 2, 11 in the softmax, 14 in fine-tuning.
        for (k, stage) in [
            ("1", "autoencoder 1"),
            ("6", "autoencoder 2"),
            ("11", "softmax"),
            ("14", "fine-tuning"),
        ] {
            let out = dir.path().join(format!("{optimizer}_{k}"));
            let out_s = out.to_str().unwrap();
            let mut args = train_args(&data, optimizer, out_s);
            args.extend(["--checkpoint-every", "4", "--stop-after-checkpoints", k]);
            let stopped = bidirnet(&args);
            assert_eq!(
                stopped.status.code(),
                Some(3),
                "{optimizer}, stop after {k}"
            );
            let c =
                bidirnet::training::checkpoint::read::<f32>(&out.join("checkpoint.safetensors"))
                    .unwrap();
            assert_eq!(
                c.state.current.unwrap().name,
                stage,
                "{optimizer}, stop after {k}"
            );
            assert!(!out.join("model.safetensors").exists());
            let mut args = train_args(&data, optimizer, out_s);
            args.extend(["--checkpoint-every", "4", "--resume"]);
            ok(&args);
            assert_same_results(&straight, &out, &TRAIN_FILES, &["report.json"]);
            assert!(!out.join("checkpoint.safetensors").exists());
        }
    }
}

#[test]
fn resuming_with_other_settings_is_a_one_line_error_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let out = dir.path().join("m");
    let out_s = out.to_str().unwrap();
    let mut args = train_args(&data, "lbfgs", out_s);
    args.extend(["--checkpoint-every", "5", "--stop-after-checkpoints", "2"]);
    assert_eq!(bidirnet(&args).status.code(), Some(3));
    for (flag, value, named) in [
        ("--hidden", "31,20", "config.hidden_sizes"),
        ("--seed", "2", "seed"),
        ("--sparsity-proportion", "0.2", "config.sparsity_target"),
    ] {
        let mut args = train_args(&data, "lbfgs", out_s);
        args.extend([flag, value, "--resume"]);
        let r = bidirnet(&args);
        assert_eq!(r.status.code(), Some(1));
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains("checkpoint.safetensors") && err.contains(named),
            "{flag}: {err}"
        );
    }
    let r = bidirnet(&[&train_args(&data, "lbfgs", "elsewhere")[..], &["--resume"]].concat());
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("no checkpoint to resume"));
}

#[test]
fn a_non_finite_loss_saves_the_last_finite_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_data(dir.path());
    let out = dir.path().join("m");
    // λ = 1e300 is inf in f32: the cost of the initial weights is already non-finite.
    let mut args = train_args(&data, "lbfgs", out.to_str().unwrap());
    args.extend(["--l2-weight-regularization", "1e300"]);
    let r = bidirnet(&args);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    let saved = out.join("nonfinite.safetensors");
    assert!(
        err.contains("non-finite") && err.contains(saved.to_str().unwrap()),
        "{err}"
    );
    let c = bidirnet::training::checkpoint::read::<f32>(&saved).unwrap();
    assert_eq!(
        c.kind,
        bidirnet::training::checkpoint::CheckpointKind::NonFinite
    );
    let cur = c.state.current.unwrap();
    assert_eq!(cur.name, "autoencoder 1");
    assert!(cur.optimizer.is_none());
    // θ of a 2500 → 30 auto-encoder: W1, W2 (30 × 2500 each), b1 (30), b2 (2500).
    assert_eq!(cur.theta.len(), 2 * 30 * 2500 + 30 + 2500);
    assert!(cur.theta.iter().all(|v| v.is_finite()) && cur.theta.iter().any(|&v| v != 0.0));
}

/// Runs `args` into `dir/a` uninterrupted, and into `dir/b` with a checkpoint every 3
/// iterations, stopped after the `stop`-th (written in the model folder `stopped_in`, whose
/// checkpoint the resumed run then deletes), checked by `when_stopped`, and resumed.
fn straight_and_resumed(
    dir: &Path,
    args: &[&str],
    stop: &str,
    stopped_in: &str,
    when_stopped: impl Fn(&Path),
) -> (std::path::PathBuf, std::path::PathBuf) {
    let (a, b) = (dir.join("a"), dir.join("b"));
    let run = |out: &Path, extra: &[&str]| {
        let mut all = args.to_vec();
        all.extend(["--out", out.to_str().unwrap()]);
        all.extend(extra);
        bidirnet(&all)
    };
    assert!(run(&a, &[]).status.success());
    let r = run(
        &b,
        &["--checkpoint-every", "3", "--stop-after-checkpoints", stop],
    );
    assert_eq!(r.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&r.stderr).contains(stopped_in));
    let checkpoint = b.join(stopped_in).join("checkpoint.safetensors");
    assert!(checkpoint.exists());
    when_stopped(&b);
    assert!(run(&b, &["--checkpoint-every", "3", "--resume"])
        .status
        .success());
    assert!(!checkpoint.exists());
    (a, b)
}

#[test]
fn poc_quick_resumed_in_the_second_network_ends_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    // With 3-iteration checkpoints, the 40th is in the patterns network (measured).
    let (a, b) = straight_and_resumed(
        dir.path(),
        &["poc", "--quick", "--quiet"],
        "40",
        "patterns_model",
        |b| assert!(b.join("shapes_model/checkpoint.safetensors").exists()),
    );
    assert_same_results(
        &a,
        &b,
        &[
            "shapes_model/model.safetensors",
            "patterns_model/model.safetensors",
            "confusion_fused_patterns.json",
        ],
        &[
            "summary.json",
            "shapes_model/report.json",
            "patterns_model/report.json",
        ],
    );
}
