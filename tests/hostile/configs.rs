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
