//! Experiment configs and command-line options: values refused at validation (scene sizes, zero
//! iterations or `[quick]` sizes, missing optimizer tables, files outside the data folder,
//! class maps outside the classes) and nonsensical option combinations.

use crate::common::{config_fails, fails, s, says};
use crate::{OFFICE, POC, ROOMS};
use std::fs;

#[test]
fn a_scene_wider_than_the_image_limits_is_refused_at_validation() {
    let e = config_fails("office", "exp.toml", OFFICE, |t| {
        t.replace(
            "[detector.scenes]        # synth::SceneConfig\nwidth = 320",
            "[detector.scenes]\nwidth = 20000",
        )
    });
    says(
        &e,
        &["exp.toml", "detector.scenes", "20000", "image limits"],
    );
}

#[test]
fn bench_with_zero_runs_is_refused() {
    let e = fails(&["bench", "--runs", "0", "--only", "gemm_roofline"]);
    says(&e, &["--runs"]);
}

#[test]
fn poc_test_with_config_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("exp.toml");
    fs::write(&cfg, POC).unwrap();
    let out = dir.path().join("o");
    let e = fails(&[
        "poc",
        "--test",
        "2",
        "--config",
        s(&cfg),
        "--quick",
        "--out",
        s(&out),
    ]);
    says(&e, &["--test 2", "--config"]);
}

#[test]
fn a_missing_optimizer_table_is_refused() {
    let e = config_fails("poc", "exp.toml", POC, |t| {
        t.replace("[network.softmax]\nkind = \"lbfgs\"\n", "")
            .replace(
                "max_iterations = 200\n[network.finetune]",
                "[network.finetune]",
            )
    });
    says(&e, &["exp.toml", "[network.softmax]"]);
    let e = config_fails("poc", "exp.toml", POC, |t| {
        t.replacen(
            "[network.pretrain]\nkind = \"lbfgs\"\n",
            "[network.pretrain]\n",
            1,
        )
    });
    says(&e, &["exp.toml", "[network.pretrain] must name its `kind`"]);
}

#[test]
fn zero_iterations_are_refused() {
    let e = config_fails("poc", "exp.toml", POC, |t| {
        t.replacen(
            "[network.pretrain]\nkind = \"lbfgs\"\nmax_iterations = 100",
            "[network.pretrain]\nkind = \"lbfgs\"\nmax_iterations = 0",
            1,
        )
    });
    says(&e, &["exp.toml", "pretrain.max_iterations"]);
    let e = config_fails("office", "exp.toml", OFFICE, |t| {
        t.replace("max_iterations = 20", "max_iterations = 0")
    });
    says(&e, &["exp.toml", "max_iterations"]);
}

#[test]
fn rooms_files_named_by_the_config_stay_inside_the_data_folder() {
    for (key, line) in [
        ("rooms_file", "rooms_file = \"room_scenes.json\""),
        ("rooms_folder", "rooms_folder = \"room_scenes\""),
    ] {
        for bad in ["../elsewhere", "/etc"] {
            let e = config_fails("rooms", "exp.toml", ROOMS, |t| {
                t.replace(line, &format!("{key} = \"{bad}\""))
            });
            says(&e, &["exp.toml", key, bad, "must stay inside"]);
        }
    }
}

const REAL_DETECTOR: &str = include_str!("../../experiments/real_detector.toml");

/// `text` with the value of `key` in the `[quick]` table set to `value`.
fn with_quick(text: &str, key: &str, value: toml::Value) -> String {
    let mut table: toml::Table = text.parse().unwrap();
    table["quick"].as_table_mut().unwrap()[key] = value;
    toml::to_string(&table).unwrap()
}

/// Fails on the old code: a `[quick]` size of 0 was refused only by what it fed (naming
/// another key, `quick: data.train_per_class`), or not at all (`max_images`), and a
/// `[class_map]` onto a class outside `classes` was taken.
#[test]
fn experiment_configs_refuse_zero_quick_sizes_and_class_maps_outside_their_classes() {
    use bidirnet::experiments::config::parse;
    use bidirnet::experiments::office::OfficeExperiment;
    use bidirnet::experiments::poc::PocExperiment;
    use bidirnet::experiments::real_detector::RealDetectorExperiment;
    use bidirnet::experiments::rooms::RoomsExperiment;
    type Parse = fn(&str) -> Result<(), String>;
    fn check<T: bidirnet::experiments::config::Experiment>(t: &str) -> Result<(), String> {
        parse::<T>(t, "exp.toml")
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
    let configs: [(&str, &str, Parse); 4] = [
        ("poc", POC, check::<PocExperiment>),
        ("office", OFFICE, check::<OfficeExperiment>),
        ("rooms", ROOMS, check::<RoomsExperiment>),
        (
            "real_detector",
            REAL_DETECTOR,
            check::<RealDetectorExperiment>,
        ),
    ];
    for (name, text, check) in configs {
        check(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let quick: toml::Table = text.parse::<toml::Table>().unwrap()["quick"]
            .as_table()
            .unwrap()
            .clone();
        for (key, value) in quick {
            let zero = match value {
                toml::Value::Integer(_) => toml::Value::Integer(0),
                toml::Value::Array(_) => toml::Value::Array(vec![toml::Value::Integer(0)]),
                _ => continue,
            };
            let e = check(&with_quick(text, &key, zero)).expect_err(&format!("{name} {key}"));
            assert!(
                e.contains("exp.toml") && e.contains(&format!("quick.{key}")),
                "{name} {key}: {e}"
            );
        }
    }
    let e = check::<RealDetectorExperiment>(
        &REAL_DETECTOR.replace("sofa = \"couch\"", "sofa = \"settee\""),
    )
    .unwrap_err();
    says(
        &e,
        &["exp.toml", "class_map.\"sofa\" = \"settee\"", "`classes`"],
    );
}

const CIFAR10: &str = include_str!("../../experiments/cifar10.toml");

/// Fails on the old binary: `[features.optimizer] max_iterations = 0` learned nothing (the
/// patch auto-encoder's random filters were saved as features), and `threshold = 1e30`
/// zeroed every feature; both ran to the end without a word.
#[test]
fn features_that_learn_nothing_or_answer_nothing_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::fixtures::image_folder(dir.path());
    let out = dir.path().join("f");
    let cfg = dir.path().join("exp.toml");
    for (from, to, expected) in [
        (
            "[features.optimizer]\nkind = \"lbfgs\"\nmax_iterations = 200",
            "[features.optimizer]\nkind = \"lbfgs\"\nmax_iterations = 0",
            &[
                "features.optimizer.max_iterations must be at least 1",
                "random filters",
            ][..],
        ),
        (
            "threshold = 0.25",
            "threshold = 1e30",
            &["features.threshold = 1000000000000000000000000000000 zeroes every feature"][..],
        ),
    ] {
        let text = CIFAR10.replacen(from, to, 1);
        assert_ne!(text, CIFAR10);
        fs::write(&cfg, text).unwrap();
        let e = fails(&[
            "features",
            "--data",
            s(&data),
            "--config",
            s(&cfg),
            "--quiet",
            "--out",
            s(&out),
        ]);
        says(&e, expected);
        assert!(!out.join("report.json").exists());
    }
}

/// Fails on the old binary: `--precision bf16` on a CPU without AMX ran f32 and recorded
/// bf16 in the model.
#[test]
fn a_bf16_run_without_amx_records_f32() {
    let cpuinfo = fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    if cpuinfo.contains("amx_tile") {
        return; // bf16 runs here as bf16.
    }
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::fixtures::image_folder(dir.path());
    let out = dir.path().join("m");
    let mut args = crate::train_args(s(&data), s(&out));
    args.extend(["--precision", "bf16"]);
    let o = crate::common::run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("precision bf16 needs AMX"), "{err}");
    let model = crate::common::json(&out.join("model.json"));
    // f32, the default, is not written.
    let precision = &model["training"]["config"]["precision"];
    assert!(precision.is_null() || precision == "f32", "{precision}");
}

/// Fails on the old binary: a calibration fitted on the one block of the one held-out photo
/// was folded into the saved head without a word.
#[test]
fn a_calibration_on_too_few_blocks_is_refused_and_a_thin_one_warned() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let out = dir.path().join("det");
    let cfg = dir.path().join("exp.toml");
    let base = crate::tiny_detector(&data, "4", "4", "20")
        + "[calibration]\nphotos = 0.5\nl2 = 0.01\nmax_iterations = 5\n";
    // Two photos (the second a copy of the first), so that one is held out.
    fs::copy(data.join("coco/a.png"), data.join("coco/b.png")).unwrap();
    let coco = fs::read_to_string(data.join("coco/c.json"))
        .unwrap()
        .replace(
            r#"[{"id": 1, "file_name": "a.png", "width": 64, "height": 64}]"#,
            r#"[{"id": 1, "file_name": "a.png", "width": 64, "height": 64},
            {"id": 2, "file_name": "b.png", "width": 64, "height": 64}]"#,
        );
    let coco = coco.replace(
        r#"[{"image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}]"#,
        r#"[{"image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]},
            {"image_id": 2, "category_id": 1, "bbox": [8, 8, 32, 32]}]"#,
    );
    fs::write(data.join("coco/c.json"), coco).unwrap();
    let args = [
        "detector",
        "--config",
        s(&cfg),
        "--data",
        s(&data),
        "--out",
        s(&out),
        "--quiet",
    ];
    // Two crops of the object, no near miss, no background: 2 blocks for 4 parameters.
    let one = base
        .replace("near_misses_per_object = 1", "near_misses_per_object = 0")
        .replace("background_per_scene = 4", "background_per_scene = 0");
    fs::write(&cfg, one).unwrap();
    let e = fails(&args);
    says(
        &e,
        &["calibration: 2 blocks", "fewer than the 4 parameters"],
    );
    // 2 crops, 1 near miss, 4 background blocks: 7 blocks, 2 of the chair.
    fs::write(&cfg, &base).unwrap();
    let o = crate::common::run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    // (2 of the chair; the near miss and the background blocks are placed where they fit.)
    assert!(err.contains("warning: calibration: class "), "{err}");
    assert!(err.contains("held-out blocks (fewer than 10)"), "{err}");
}
