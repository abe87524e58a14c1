//! Self-taught learning end to end (issue #25): `bidirnet features` learns features without
//! labels on one data set, `train --features-from` and `office --features-from` borrow them
//! for another, the model records where they came from, and `eval` and `localize-bench` check
//! it; `reproduce --cifar` adds the self-taught row.

mod common;
use common::{bidirnet, err, json, ok};
use std::path::Path;

fn sha256(path: &Path) -> String {
    bidirnet::training::self_taught::sha256_hex(&std::fs::read(path).unwrap())
}

/// Built-in office objects (gray 50×50 PNGs) in `dir`, `n` per class.
fn office_images(dir: &Path, n: &str, seed: &str) {
    ok(&[
        "synth",
        "--what",
        "office",
        "--train-per-class",
        n,
        "--seed",
        seed,
        "--out",
        dir.to_str().unwrap(),
    ]);
}

/// Gray features learned (quick) on office images of seed 7, in `dir/feats`.
fn learn(dir: &Path) -> std::path::PathBuf {
    let unlabelled = dir.join("unlabelled");
    office_images(&unlabelled, "6", "7");
    let feats = dir.join("feats");
    let stdout = ok(&[
        "features",
        "--data",
        unlabelled.to_str().unwrap(),
        "--gray",
        "--size",
        "24",
        "--quick",
        "--quiet",
        "--out",
        feats.to_str().unwrap(),
    ]);
    assert!(stdout.contains("learned from 48 images"), "{stdout}");
    feats
}

#[test]
fn features_are_learned_saved_borrowed_recorded_and_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    for f in [
        "features.safetensors",
        "features.json",
        "filters.png",
        "report.json",
    ] {
        assert!(feats.join(f).is_file(), "{f} missing");
    }
    let meta = json(&feats.join("features.json"));
    assert_eq!(meta["format"], "bidirnet-features");
    assert_eq!(meta["channels"], 1);
    assert_eq!(meta["config"]["features"], 32);
    assert_eq!(meta["source"]["images"], 48);
    let report = json(&feats.join("report.json"));
    let digest = sha256(&feats.join("features.safetensors"));
    assert_eq!(report["sha256"], digest.as_str());

    // A labelled task of another seed borrows them: only the network is trained.
    let labelled = tmp.path().join("labelled");
    office_images(&labelled, "5", "3");
    let model = tmp.path().join("model");
    let run = |out: &Path, threads: &str| {
        ok(&[
            "train",
            "--data",
            labelled.to_str().unwrap(),
            "--size",
            "24",
            "--features-from",
            feats.to_str().unwrap(),
            "--hidden",
            "8",
            "--max-epochs",
            "5",
            "--finetune-epochs",
            "5",
            "--threads",
            threads,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    run(&model, "2");
    let m = json(&model.join("model.json"));
    let from = &m["training"]["features_from"];
    assert_eq!(from["sha256"], digest.as_str());
    assert!(Path::new(from["path"].as_str().unwrap()).is_absolute());
    assert_eq!(m["training"]["features"]["features"], 32);
    assert_eq!(m["features"]["image_height"], 24);
    // No patch auto-encoder stage: the features were not learned again.
    let stages = json(&model.join("report.json"))["stages"].clone();
    assert!(stages
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["stage"] != "patch features"));
    // The same model on one thread.
    let one = tmp.path().join("one");
    run(&one, "1");
    assert_eq!(
        sha256(&model.join("model.safetensors")),
        sha256(&one.join("model.safetensors"))
    );

    // eval says whether the features at the recorded path are still those.
    let data = labelled.to_str().unwrap();
    let eval = |m: &Path| bidirnet(&["eval", "--model", m.to_str().unwrap(), "--data", data]);
    let said = String::from_utf8_lossy(&eval(&model).stderr).into_owned();
    assert!(said.contains("unchanged"), "{said}");
    let mut bytes = std::fs::read(feats.join("features.safetensors")).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(feats.join("features.safetensors"), &bytes).unwrap();
    let out = eval(&model);
    assert!(out.status.success(), "the model carries its own copy");
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        said.contains("changed since this model was trained"),
        "{said}"
    );
}

#[test]
fn office_borrows_features_for_its_classifier() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    let out = tmp.path().join("office");
    ok(&[
        "office",
        "--quick",
        "--features-from",
        feats.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let m = json(&out.join("model/model.json"));
    let digest = sha256(&feats.join("features.safetensors"));
    assert_eq!(m["training"]["features_from"]["sha256"], digest.as_str());
    assert_eq!(m["features"]["channels"], 1);

    // The committed experiment: a head on the borrowed features and the mirror images, here
    // fine-tuned through the features as `--finetune-features` asks.
    let tuned = tmp.path().join("office_borrowed");
    ok(&[
        "office",
        "--quick",
        "--config",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/experiments/office_borrowed.toml"
        ),
        "--features-from",
        feats.to_str().unwrap(),
        "--pool-grid",
        "3",
        "--finetune-features",
        "3",
        "--quiet",
        "--out",
        tuned.to_str().unwrap(),
    ]);
    let m = json(&tuned.join("model/model.json"));
    assert_eq!(m["features"]["grid"], 3);
    assert_eq!(m["training"]["config"]["finetune_features"], true);
    let report = json(&tuned.join("model/report.json"));
    assert_eq!(report["config"]["finetune"]["max_iterations"], 3);
    let table = json(&tuned.join("table1.json"));
    assert_eq!(
        report["train_examples"],
        2 * table["training_images"].as_u64().unwrap()
    );
    let table = std::fs::read_to_string(tuned.join("table1.md")).unwrap();
    assert!(table.contains("after fine-tuning"), "{table}");
}

/// `office --flips`: the classifier trains on each photo and its mirror image, Table 1
/// counts the photos, the resolved config records it, and the test images stay as they are.
#[test]
fn office_trains_on_mirror_images_with_flips() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    let photos = tmp.path().join("photos");
    office_images(&photos, "5", "3");
    let run = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        let mut args = vec![
            "office",
            "--data",
            photos.to_str().unwrap(),
            "--test-per-class",
            "2",
            "--quick",
            "--features-from",
            feats.to_str().unwrap(),
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        ok(&args);
        out
    };
    let (plain, flipped) = (run("plain", &[]), run("flipped", &["--flips"]));
    let photos_per_run = 8 * 3;
    for out in [&plain, &flipped] {
        let table = json(&out.join("table1.json"));
        assert_eq!(table["training_images"], photos_per_run);
        assert_eq!(table["testing_images"], 8 * 2);
    }
    let examples = |out: &Path| json(&out.join("model/report.json"))["train_examples"].clone();
    assert_eq!(examples(&plain), photos_per_run);
    assert_eq!(examples(&flipped), 2 * photos_per_run);
    let resolved = |out: &Path| std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    assert!(resolved(&flipped).contains("flips = true"));
    assert!(!resolved(&plain).contains("flips"));
}

#[test]
fn borrowed_features_that_do_not_fit_the_task_are_refused_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    // A model directory is not a features directory.
    let labelled = tmp.path().join("labelled");
    office_images(&labelled, "3", "3");
    let model = tmp.path().join("model");
    let d = labelled.to_str().unwrap();
    let common = [
        "--size",
        "24",
        "--hidden",
        "4",
        "--max-epochs",
        "2",
        "--quiet",
    ];
    let mut args = vec!["train", "--data", d, "--out", model.to_str().unwrap()];
    args.extend(common);
    ok(&args);
    let mut bad = vec!["train", "--data", d, "--out", "/nonexistent/x"];
    bad.extend(["--features-from", model.to_str().unwrap()]);
    let e = err(&bad);
    assert!(e.contains("model directory"), "{e}");
    // K is the borrowed features'.
    let mut bad = vec![
        "train",
        "--data",
        d,
        "--out",
        "/nonexistent/x",
        "--conv-features",
        "9",
    ];
    bad.extend(["--features-from", feats.to_str().unwrap()]);
    let e = err(&bad);
    assert!(e.contains("--conv-features"), "{e}");
    // A truncated features file names itself.
    let cut = tmp.path().join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    let bytes = std::fs::read(feats.join("features.safetensors")).unwrap();
    std::fs::write(cut.join("features.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let mut bad = vec!["train", "--data", d, "--out", "/nonexistent/x"];
    bad.extend(["--features-from", cut.to_str().unwrap()]);
    let e = err(&bad);
    assert!(e.contains("features.safetensors"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // A --data folder that is not there (the default features are in colour) says so.
    let out = tmp.path().join("f");
    let e = err(&[
        "features",
        "--data",
        "/nonexistent/photos",
        "--quick",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        e.contains("/nonexistent/photos") && e.contains("No such file"),
        "{e}"
    );
}

/// An experiment file whose `[features]` the localizer's integral images can pool (gray,
/// mean pooling, σ encoder): experiments/cifar10.toml with those keys changed.
fn mean_pooled_config(dir: &Path) -> std::path::PathBuf {
    let text = include_str!("../experiments/cifar10.toml")
        .replace("pooling = \"sum\"", "pooling = \"mean\"")
        .replace("encoder = \"soft_threshold\"", "encoder = \"sigmoid\"")
        .replace("threshold = 0.25\n", "")
        .replace("split = true\n", "")
        .replace("color = true", "color = false")
        .replace("size = 32", "size = 24");
    let path = dir.join("mean.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn localize_bench_checks_the_features_it_is_given_and_records_them() {
    let tmp = tempfile::tempdir().unwrap();
    let t = |p: &str| tmp.path().join(p);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let config = mean_pooled_config(tmp.path());
    office_images(&t("unlabelled"), "6", "7");
    office_images(&t("labelled"), "5", "3");
    let learn = |data: &str, out: &str| {
        let c = s(&config);
        ok(&[
            "features",
            "--data",
            &s(&t(data)),
            "--config",
            &c,
            "--quick",
            "--quiet",
            "--out",
            &s(&t(out)),
        ])
    };
    learn("unlabelled", "feats");
    learn("labelled", "other");
    let train = |extra: &[&str], out: &str| {
        let mut args = vec!["train".to_string(), "--data".into(), s(&t("labelled"))];
        for a in [
            "--size",
            "24",
            "--hidden",
            "8",
            "--max-epochs",
            "5",
            "--finetune-epochs",
            "5",
        ] {
            args.push(a.into());
        }
        args.extend(extra.iter().map(|a| a.to_string()));
        args.extend(["--quiet".into(), "--out".into(), s(&t(out))]);
        ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    };
    train(&["--features-from", &s(&t("feats"))], "borrowed");
    train(&["--features", "conv", "--conv-features", "4"], "own");
    ok(&[
        "synth",
        "--what",
        "scenes",
        "--scenes",
        "2",
        "--seed",
        "5",
        "--out",
        &s(&t("scenes")),
    ]);
    let bench = |model: &str, extra: &[&str], json: &str| {
        let (m, sc, j) = (s(&t(model)), s(&t("scenes")), s(&t(json)));
        let mut args = vec!["localize-bench", "--model", &m, "--scenes", &sc];
        args.extend(["--max-blocks", "20", "--json", &j]);
        args.extend(extra);
        bidirnet(&args)
    };
    let digest = sha256(&t("feats").join("features.safetensors"));

    // Checked against the directory given: the JSON says which features, and that they held.
    let out = bench(
        "borrowed",
        &["--features-from", &s(&t("feats"))],
        "checked.json",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        said.contains("unchanged") && said.contains(&digest[..12]),
        "{said}"
    );
    let f = json(&t("checked.json"))["features"].clone();
    assert_eq!(f["sha256"], digest.as_str());
    assert_eq!(f["checked"], true);
    assert_eq!(f["at_recorded_path"], "unchanged");
    assert!(f["path"].as_str().unwrap().ends_with("feats"), "{f}");

    // Without the option the record alone is reported.
    let out = bench("borrowed", &[], "recorded.json");
    assert!(out.status.success());
    let f = json(&t("recorded.json"))["features"].clone();
    assert_eq!(
        (f["sha256"].as_str(), f["checked"].as_bool()),
        (Some(digest.as_str()), Some(false))
    );
    // A model without borrowed features writes the JSON it always wrote.
    let out = bench("own", &[], "own.json");
    assert!(out.status.success());
    assert!(json(&t("own.json")).get("features").is_none());

    // Other features, or a model that borrowed none: refused in one line, before any search.
    for (model, dir, needle) in [
        ("borrowed", "other", "trained on other features"),
        ("own", "feats", "without borrowed features"),
    ] {
        let out = bench(
            model,
            &["--features-from", &s(&t(dir))],
            &format!("{model}-{dir}.json"),
        );
        assert!(
            !out.status.success(),
            "{model} with {dir} should be refused"
        );
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(needle), "{e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        assert!(!t(&format!("{model}-{dir}.json")).exists());
    }

    // The features at the recorded path replaced: the bench still runs the model's own copy,
    // and says so.
    let mut bytes = std::fs::read(t("feats").join("features.safetensors")).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(t("feats").join("features.safetensors"), &bytes).unwrap();
    let out = bench("borrowed", &[], "changed.json");
    assert!(out.status.success());
    assert_eq!(
        json(&t("changed.json"))["features"]["at_recorded_path"],
        "changed"
    );
    let e = String::from_utf8_lossy(
        &bench("borrowed", &["--features-from", &s(&t("feats"))], "x.json").stderr,
    )
    .into_owned();
    assert!(e.contains("trained on other features"), "{e}");
}

#[test]
fn reproduce_with_a_cifar_folder_adds_the_self_taught_row_beside_the_others() {
    let tmp = tempfile::tempdir().unwrap();
    // Stand-in photos (the row reads any image folder, labels ignored): 480 generated images.
    let photos = tmp.path().join("photos");
    office_images(&photos, "60", "9");
    let out = tmp.path().join("results");
    ok(&[
        "reproduce",
        "--quick",
        "--cifar",
        photos.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let r = json(&out.join("report.json"));
    let st = &r["self_taught"];
    assert_eq!(st["features"]["source"]["images"], 400);
    assert_eq!(
        st["features_config"]["features"],
        r["office_conv_features"]["features"]
    );
    // The same split as the row without borrowed features, and the model records the features.
    assert_eq!(
        st["office"]["testing_images"],
        r["office_conv"]["testing_images"]
    );
    assert_eq!(
        st["office"]["training_images"],
        r["office_conv"]["training_images"]
    );
    let feats = out.join("self_taught/features");
    let m = json(&out.join("self_taught/model/model.json"));
    assert_eq!(
        m["training"]["features_from"]["sha256"],
        sha256(&feats.join("features.safetensors")).as_str()
    );
    assert!(!out.join("self_taught/localizer.json").exists());
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let row = report
        .lines()
        .find(|l| l.contains("(self-taught, borrowed)"))
        .unwrap_or_else(|| panic!("no self-taught row:\n{report}"));
    let acc = st["office"]["accuracy_after_finetune"].as_f64().unwrap();
    assert!(row.contains(&format!("{:.1}%", 100.0 * acc)), "{row}");
    // The thesis' rows are still there.
    assert!(report.contains("| pixels (the thesis') |"), "{report}");

    // A --cifar folder that is not there is refused before any experiment runs.
    let e = err(&[
        "reproduce",
        "--quick",
        "--cifar",
        "/nonexistent/cifar",
        "--quiet",
        "--out",
        tmp.path().join("r2").to_str().unwrap(),
    ]);
    assert!(e.contains("--cifar /nonexistent/cifar"), "{e}");
    assert!(!tmp.path().join("r2/poc1").exists());
}

#[test]
fn reproduce_takes_the_default_cifar_folder_only_for_a_full_run() {
    use bidirnet::experiments::reproduce::{cifar_folder, DEFAULT_CIFAR};
    let given = Path::new("/somewhere/cifar");
    assert_eq!(cifar_folder(Some(given), true).as_deref(), Some(given));
    assert_eq!(cifar_folder(None, true), None);
    let full = cifar_folder(None, false);
    assert_eq!(full.is_some(), Path::new(DEFAULT_CIFAR).is_dir());
}

/// `--finetune-features N`: the filters are trained with the network (issue #25 item 2); the
/// saved model carries the fine-tuned filters (eval on the test images gives the report's
/// accuracy after fine-tuning), the run records it, and it is the same on 1 and 2 threads.
#[test]
fn finetuning_through_the_features_trains_the_filters() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    let (labelled, test) = (tmp.path().join("labelled"), tmp.path().join("test"));
    office_images(&labelled, "5", "3");
    office_images(&test, "3", "4");
    let run = |out: &Path, threads: &str| {
        ok(&[
            "train",
            "--data",
            labelled.to_str().unwrap(),
            "--test",
            test.to_str().unwrap(),
            "--size",
            "24",
            "--features-from",
            feats.to_str().unwrap(),
            "--hidden",
            "8",
            "--max-epochs",
            "5",
            "--finetune-features",
            "4",
            "--threads",
            threads,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let model = tmp.path().join("model");
    run(&model, "2");
    let report = json(&model.join("report.json"));
    let stages: Vec<String> = (report["stages"].as_array().unwrap().iter())
        .map(|s| s["stage"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        stages.last().unwrap(),
        "fine-tuning through features",
        "{stages:?}"
    );
    assert!(!stages.iter().any(|s| s == "fine-tuning"), "{stages:?}");
    assert_eq!(report["config"]["finetune_features"], true);
    let m = json(&model.join("model.json"));
    assert_eq!(m["training"]["config"]["finetune_features"], true);
    assert_eq!(m["training"]["config"]["finetune"]["max_iterations"], 4);

    // The model's filters moved away from the borrowed ones.
    let borrowed = bidirnet::training::self_taught::PatchFeatures::load(&feats).unwrap();
    let loaded = bidirnet::data::model_io::Model::<f32>::load(&model).unwrap();
    let tuned = loaded.features.as_ref().unwrap();
    assert_eq!(tuned.parts.zca, borrowed.features.zca);
    let moved = (tuned.parts.weights.iter().zip(&borrowed.features.weights))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-6, "the filters did not move ({moved})");

    // eval of the saved model gives the accuracy the run reported after fine-tuning.
    let eval_json = tmp.path().join("eval.json");
    ok(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        test.to_str().unwrap(),
        "--json",
        eval_json.to_str().unwrap(),
    ]);
    assert_eq!(
        json(&eval_json)["accuracy"],
        report["after_finetune"]["accuracy"]
    );

    let one = tmp.path().join("one");
    run(&one, "1");
    assert_eq!(
        sha256(&model.join("model.safetensors")),
        sha256(&one.join("model.safetensors"))
    );

    // Pixels have no filters to fine-tune.
    let said = err(&[
        "train",
        "--data",
        labelled.to_str().unwrap(),
        "--size",
        "24",
        "--hidden",
        "4",
        "--max-epochs",
        "2",
        "--finetune-features",
        "2",
        "--quiet",
        "--out",
        tmp.path().join("dense").to_str().unwrap(),
    ]);
    assert!(
        said.contains("finetune_features needs convolutional features"),
        "{said}"
    );
    assert_eq!(said.trim().lines().count(), 1, "{said}");
}

/// `--pool-grid G`: the borrowed filters pooled over the task's grid; recorded; refused
/// without `--features-from`.
#[test]
fn borrowed_features_take_the_tasks_pooling_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let feats = learn(tmp.path());
    let labelled = tmp.path().join("labelled");
    office_images(&labelled, "3", "3");
    let model = tmp.path().join("model");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "train",
            "--data",
            labelled.to_str().unwrap(),
            "--size",
            "24",
            "--hidden",
            "4",
            "--max-epochs",
            "2",
            "--finetune-epochs",
            "0",
            "--quiet",
            "--out",
            model.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let f = feats.to_str().unwrap();
    let run = args(&["--features-from", f, "--pool-grid", "3"]);
    ok(&run.iter().map(String::as_str).collect::<Vec<_>>());
    let m = json(&model.join("model.json"));
    assert_eq!(m["features"]["grid"], 3);
    assert_eq!(m["training"]["features"]["pool_grid"], 3);
    // 32 filters, soft threshold or not, on 3 × 3 cells.
    let per_filter = m["features"]["split"].as_bool().unwrap_or(false) as u64 + 1;
    assert_eq!(m["layer_sizes"][0].as_u64().unwrap(), 32 * per_filter * 9);
    let alone = args(&["--pool-grid", "3"]);
    let said = err(&alone.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(said.contains("--features-from"), "{said}");
}
