//! Every experiment run through the library (`bidirnet::experiments`), as another front end
//! than the CLI would: progress arrives through an observer, the typed report comes back, and
//! the files are the CLI's, byte for byte.

mod common;
use bidirnet::experiments::checkpoints::CheckpointOptions;
use bidirnet::experiments::front_end::Prepared;
use bidirnet::experiments::office::OfficeExperiment;
use bidirnet::experiments::office::OfficeInputs;
use bidirnet::experiments::poc::PocExperiment;
use bidirnet::experiments::rooms::RoomsExperiment;
use bidirnet::experiments::{bench, office, poc, reproduce, rooms, Observer, RunOptions};
use bidirnet::kernels::precision::Precision;
use bidirnet::optim::Progress;
use bidirnet::training::train::{StageReport, TrainObserver};
use bidirnet::Error;
use common::fixtures::{colour_folder, office_folder};
use common::ok;
use std::path::Path;

/// Records what a run reports.
#[derive(Default)]
struct Recorder {
    network: String,
    /// (network, stage) of every stage that ended.
    ended: Vec<(String, String)>,
    iterations: usize,
    notes: Vec<String>,
}

impl TrainObserver for Recorder {
    fn iteration(&mut self, _stage: &str, _p: &Progress) {
        self.iterations += 1;
    }
    fn stage_end(&mut self, stage: &str, _r: &StageReport) {
        self.ended.push((self.network.clone(), stage.to_string()));
    }
}

impl Observer for Recorder {
    fn network(&mut self, network: &str) {
        self.network = network.to_string();
    }
    fn note(&mut self, text: &str) {
        self.notes.push(text.to_string());
    }
}

fn same_bytes(a: &Path, b: &Path, files: &[&str]) {
    for f in files {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs between the library's run and the CLI's"
        );
    }
}

#[test]
fn poc_through_the_library_reports_progress_and_writes_the_clis_files() {
    let dir = tempfile::tempdir().unwrap();
    let (lib, cli) = (dir.path().join("lib"), dir.path().join("cli"));
    let exp = PocExperiment::builtin(1).unwrap().quick();
    let opts = RunOptions {
        quick: true,
        ..RunOptions::new(exp.seed, &lib)
    };
    let mut rec = Recorder::default();
    let summary = poc::run(&exp, &opts, &mut rec).unwrap();
    // 9 classes × 6 test images per class in the [quick] table of experiments/poc_test1.toml.
    assert_eq!(summary.test_pairs, 54);
    assert!((0.0..=1.0).contains(&summary.fused_shapes_accuracy));
    // Two networks, each with 2 auto-encoders, the softmax and fine-tuning.
    let shapes: Vec<_> = rec.ended.iter().filter(|(n, _)| n == "shapes:").collect();
    let patterns: Vec<_> = rec.ended.iter().filter(|(n, _)| n == "patterns:").collect();
    assert_eq!((shapes.len(), patterns.len(), rec.ended.len()), (4, 4, 8));
    assert!(
        rec.iterations > 0 && rec.notes[0].contains("poc_test1"),
        "{:?}",
        rec.notes
    );
    ok(&["poc", "--quick", "--quiet", "--out", cli.to_str().unwrap()]);
    same_bytes(
        &lib,
        &cli,
        &[
            "shapes_model/model.safetensors",
            "patterns_model/model.safetensors",
            "association.json",
            "confusion_fused_patterns.json",
            "config.resolved.toml",
        ],
    );
}

#[test]
fn a_run_stopped_after_k_checkpoints_is_an_interrupted_error_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let exp = PocExperiment::builtin(2).unwrap().quick();
    let opts = |out: &Path, every, resume, stop| RunOptions {
        quick: true,
        checkpoints: CheckpointOptions::new(every, resume, stop),
        ..RunOptions::new(exp.seed, out)
    };
    let (straight, stopped) = (dir.path().join("straight"), dir.path().join("stopped"));
    let full = poc::run(
        &exp,
        &opts(&straight, None, false, None),
        &mut Recorder::default(),
    );
    let err = poc::run(
        &exp,
        &opts(&stopped, Some(5), false, Some(3)),
        &mut Recorder::default(),
    )
    .unwrap_err();
    match err.downcast_ref::<Error>() {
        Some(Error::Interrupted(m)) => assert!(m.contains("stopped after 3 checkpoints"), "{m}"),
        _ => panic!("not an interruption: {err:#}"),
    }
    assert!(
        !stopped.join("summary.json").exists(),
        "a stopped run wrote its summary"
    );
    let resumed = poc::run(
        &exp,
        &opts(&stopped, Some(5), true, None),
        &mut Recorder::default(),
    );
    assert_eq!(
        full.unwrap().fused_shapes_accuracy,
        resumed.unwrap().fused_shapes_accuracy
    );
    same_bytes(
        &straight,
        &stopped,
        &[
            "shapes_model/model.safetensors",
            "patterns_model/model.safetensors",
        ],
    );
    assert!(!stopped.join("shapes_model/checkpoint.safetensors").exists());
}

#[test]
fn office_through_the_library_gives_table1_and_the_localizer() {
    let dir = tempfile::tempdir().unwrap();
    let exp = OfficeExperiment::builtin().unwrap().quick();
    let inputs = OfficeInputs::builtin(true);
    let opts = RunOptions {
        quick: true,
        ..RunOptions::new(exp.seed, dir.path())
    };
    let mut rec = Recorder::default();
    let s = office::run(&exp, &inputs, &opts, &mut rec).unwrap();
    assert_eq!(s.table.rows.len(), 8);
    let bench = s
        .localizer
        .expect("the built-in data has a localizer stage");
    assert_eq!(bench.searches, bench.runs.len());
    assert!(rec.ended.iter().any(|(n, _)| n == "office:"));
    assert!(rec.ended.iter().any(|(n, _)| n == "detector:"));
    for f in [
        "table1.json",
        "table1.md",
        "localizer.json",
        "model/model.safetensors",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
}

#[test]
fn reproduce_through_the_library_returns_what_report_json_holds() {
    let dir = tempfile::tempdir().unwrap();
    let r = reproduce::run(Some(4), true, dir.path(), &mut Recorder::default()).unwrap();
    assert_eq!((r.poc.len(), r.seed, r.quick), (2, 4, true));
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(
        written["office"]["rows"].as_array().unwrap().len(),
        r.office.rows.len()
    );
    let md = std::fs::read_to_string(dir.path().join("REPORT.md")).unwrap();
    assert_eq!(md, reproduce::report_markdown(&r));
    // Every figure the report points to exists, and the HTML page carries them inline.
    let figures: Vec<&str> = md
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("![")
                .and_then(|l| l.split("](").nth(1))
        })
        .map(|l| l.trim_end_matches(')'))
        .collect();
    assert!(figures.len() >= 8, "{figures:?}");
    for f in &figures {
        assert!(
            dir.path().join(f).is_file(),
            "REPORT.md points to missing {f}"
        );
    }
    assert!(
        md.contains("bidirnet rooms"),
        "REPORT.md does not say that rooms is not run"
    );
    let html = std::fs::read_to_string(dir.path().join("REPORT.html")).unwrap();
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        figures.len()
    );
    assert!(html.contains("<table>") && !html.contains("src=\"poc1/"));
}

#[test]
fn rooms_through_the_library_when_the_ikea_data_is_present() {
    let ikea = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ikea");
    if !ikea.join("room_scenes.json").is_file() {
        eprintln!(
            "skipped: {} is absent (development data only)",
            ikea.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut exp = RoomsExperiment::builtin().unwrap().quick();
    exp.folds = 2;
    let opts = RunOptions {
        quick: true,
        ..RunOptions::new(exp.seed, dir.path())
    };
    let r = rooms::run(&exp, &ikea, &opts, &mut Recorder::default()).unwrap();
    assert_eq!(r.per_fold.len(), 2);
    assert!(dir.path().join("TABLE2.md").is_file());
}

#[test]
fn bench_names_its_workloads_and_refuses_unknown_ones() {
    assert!(bench::workload_names().contains(&"gemm_2048"));
    let err = bench::run(&["nope".into()], 1, 0, Precision::F32, &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("unknown workload 'nope'"), "{err}");
}

/// Convolutional features (5×5 patches, stride 2, 12 features) under an 8-unit network, each
/// stage a few iterations: small enough for a test.
fn tiny_conv() -> (
    bidirnet::training::features::FeaturesConfig,
    bidirnet::training::train::TrainConfig,
) {
    use bidirnet::training::features::{FeatureKind, FeaturesConfig};
    use bidirnet::training::train::TrainConfig;
    let features = FeaturesConfig {
        kind: FeatureKind::Conv,
        patch_size: 5,
        stride: 2,
        features: 12,
        patches: 500,
        ..FeaturesConfig::default()
    }
    .quick();
    let mut cfg = TrainConfig {
        hidden_sizes: vec![8],
        ..TrainConfig::default()
    };
    for o in cfg.stages_mut() {
        o.max_iterations = 15;
    }
    (features, cfg)
}

#[test]
fn a_conv_model_trains_saves_loads_and_evaluates_the_same() {
    use bidirnet::data::model_io::Model;
    use bidirnet::experiments::checkpoints::NetworkCheckpoints;
    use bidirnet::experiments::trained::{save_trained, train_and_evaluate_with};
    let dir = tempfile::tempdir().unwrap();
    let (train_dir, test_dir) = (dir.path().join("train"), dir.path().join("test"));
    let (train, test) = (
        office_folder(&train_dir, 10, 1),
        office_folder(&test_dir, 5, 2),
    );
    let (features, cfg) = tiny_conv();
    let off = CheckpointOptions::off();
    let ck = NetworkCheckpoints {
        args: &off,
        dir: Some(dir.path().join("model")),
        network: "model".into(),
    };
    let model_dir = ck.dir.clone().unwrap();
    let mut rec = Recorder::default();
    let features = Prepared::load(&features).unwrap();
    let t =
        train_and_evaluate_with(&train, Some(&test), &cfg, &features, 7, &mut rec, &ck).unwrap();
    assert_eq!(t.report.stages[0].stage, "patch features");
    assert_eq!(t.model.network.input_size(), 12 * 2 * 2);
    assert_eq!(t.model.raw_input_len(), 24 * 24);
    save_trained(&t, &model_dir, "conv").unwrap();
    let loaded = Model::<f32>::load(&model_dir).unwrap();
    assert_eq!(loaded, t.model);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(model_dir.join("model.json")).unwrap()).unwrap();
    assert_eq!(meta["format_version"], 3);
    assert_eq!(meta["features"]["patch_size"], 5);
    let x = test.inputs.view();
    let p = |m: &Model<f32>| m.network.predict_proba(m.inputs(x).view());
    assert_eq!(p(&loaded), p(&t.model));
    // The CLI's eval reads the same model and finds the report's accuracy.
    let json = dir.path().join("eval.json");
    ok(&[
        "eval",
        "--model",
        model_dir.to_str().unwrap(),
        "--data",
        test_dir.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let e: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let want = t.report.after_finetune.as_ref().unwrap().accuracy;
    assert_eq!(e["accuracy"].as_f64().unwrap(), want);
}

#[test]
fn colour_models_train_save_load_and_evaluate_the_same() {
    use bidirnet::data::model_io::Model;
    use bidirnet::experiments::checkpoints::NetworkCheckpoints;
    use bidirnet::experiments::trained::{save_trained, train_and_evaluate_with};
    let dir = tempfile::tempdir().unwrap();
    let (train_dir, test_dir) = (dir.path().join("train"), dir.path().join("test"));
    colour_folder(&train_dir, 10, 1);
    colour_folder(&test_dir, 5, 2);
    let load = |d: &Path| {
        let classes: Vec<String> = ["sink", "stairs", "printer"].map(String::from).to_vec();
        bidirnet::data::load_image_folder_channels::<f32>(d, Some(&classes), 24, 3).unwrap()
    };
    let (train, test) = (load(&train_dir), load(&test_dir));
    assert_eq!((train.channels(), train.n_features()), (3, 24 * 24 * 3));
    // Convolutional features on 5×5×3 patches, through the library.
    let (features, cfg) = tiny_conv();
    let off = CheckpointOptions::off();
    let model_dir = dir.path().join("conv");
    let ck = NetworkCheckpoints {
        args: &off,
        dir: Some(model_dir.clone()),
        network: "model".into(),
    };
    let features = Prepared::load(&features).unwrap();
    let t = train_and_evaluate_with(
        &train,
        Some(&test),
        &cfg,
        &features,
        7,
        &mut Recorder::default(),
        &ck,
    )
    .unwrap();
    assert_eq!(
        t.model.features.as_ref().unwrap().geometry.patch_len(),
        5 * 5 * 3
    );
    assert_eq!(t.model.raw_input_len(), 24 * 24 * 3);
    save_trained(&t, &model_dir, "conv").unwrap();
    let loaded = Model::<f32>::load(&model_dir).unwrap();
    assert_eq!(loaded, t.model);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(model_dir.join("model.json")).unwrap()).unwrap();
    assert_eq!(
        (
            meta["format_version"].as_u64(),
            meta["preprocessing"]["image_channels"].as_u64()
        ),
        (Some(3), Some(3))
    );
    let x = test.inputs.view();
    let p = |m: &Model<f32>| m.network.predict_proba(m.inputs(x).view());
    assert_eq!(p(&loaded), p(&t.model));
    // The CLI's eval reads the folder in colour because the model says so.
    let json = dir.path().join("eval.json");
    let path = |p: &Path| p.to_str().unwrap().to_string();
    ok(&[
        "eval",
        "--model",
        &path(&model_dir),
        "--data",
        &path(&test_dir),
        "--json",
        &path(&json),
    ]);
    let e: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(
        e["accuracy"].as_f64().unwrap(),
        t.report.after_finetune.as_ref().unwrap().accuracy
    );
    // A dense colour model from the CLI: 3·S² inputs, and its filters drawn in colour.
    let dense = dir.path().join("dense");
    ok(&[
        "train",
        "--data",
        &path(&train_dir),
        "--test",
        &path(&test_dir),
        "--color",
        "--size",
        "12",
        "--hidden",
        "10",
        "--max-epochs",
        "20",
        "--finetune-epochs",
        "5",
        "--quiet",
        "--out",
        &path(&dense),
    ]);
    let m = Model::<f32>::load(&dense).unwrap();
    assert_eq!(
        (m.network.input_size(), m.preprocessing.channels()),
        (12 * 12 * 3, 3)
    );
    let png = dir.path().join("w.png");
    ok(&[
        "viz",
        "weights",
        "--model",
        &path(&dense),
        "--out",
        &path(&png),
    ]);
    let img = image::open(&png).unwrap().to_rgb8();
    assert!(
        img.pixels().any(|p| p[0] != p[1] || p[1] != p[2]),
        "colour filters drawn in gray"
    );
    // IDX data cannot be read in colour (an existing file: a missing one is named as such).
    let idx = dir.path().join("x.idx");
    std::fs::write(&idx, [0u8, 0, 8, 3, 0, 0, 0, 0]).unwrap();
    let err = bidirnet::experiments::load_dataset(&idx, None, 12, 3).unwrap_err();
    assert!(err.to_string().contains("IDX images are gray"), "{err}");
}
