//! Model folders: class names given twice, a localizer model without a background class, a
//! description that disagrees with its network or its checksum, non-finite weights, the input
//! shape the model describes, and no file written for a network without a model folder.

use crate::common::fixtures::{image_folder, scene_png};
use crate::common::models::{model_of, save_for_bin, save_model};
use crate::common::{fails, run, s, says};
use crate::localize_args;
use bidirnet::data::model_io::{Model, Preprocessing};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::Path;

#[test]
fn duplicate_class_names_in_a_model_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 16, &["sofa", "sofa"]);
    let img = dir.path().join("s.png");
    scene_png(&img);
    let e = fails(&["localize", "--model", s(&m), "--image", s(&img), "--quiet"]);
    says(&e, &["\"sofa\"", "given twice"]);
}

#[test]
fn a_localizer_model_without_background_is_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    let m = save_model(dir.path(), "m", 16, &["sofa", "chair"]);
    let img = dir.path().join("s.png");
    scene_png(&img);
    let o = run(&[
        "localize",
        "--model",
        s(&m),
        "--image",
        s(&img),
        "--max-blocks",
        "4",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    says(&err, &["no \"background\" class"]);
}

#[test]
fn a_model_description_that_disagrees_with_its_network_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let ae = SparseAutoencoder::<f32>::init(16, 3, Transfer::Logsig, &mut rng);
    let model = Model {
        network: StackedNetwork::new(vec![ae], Softmax::init(3, 2, &mut rng)).unwrap(),
        class_names: vec!["a".into(), "b".into()],
        // 100 000 × 100 000 pixels for a network of 16 inputs: every image resized to 40 GB.
        preprocessing: Preprocessing::image(100_000, 100_000, "catmull-rom"),
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.path().join("m");
    crate::common::models::save_for_bin(&model, &path);
    let data = image_folder(dir.path());
    let e = fails(&["eval", "--model", s(&path), "--data", s(&data)]);
    says(
        &e,
        &["model.safetensors", "does not match the network's input"],
    );
}

#[test]
fn a_network_without_a_model_folder_writes_no_file_when_its_loss_diverges() {
    use bidirnet::experiments::checkpoints::{CheckpointOptions, NetworkCheckpoints};
    use bidirnet::experiments::trained::train_and_evaluate;
    use bidirnet::experiments::Quiet;
    use bidirnet::training::train::TrainConfig;
    let cwd_file = Path::new("nonfinite.safetensors");
    let before = cwd_file.exists();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let inputs = ndarray::Array2::from_shape_fn((6, 4), |_| rand::Rng::random::<f32>(&mut rng));
    let train = bidirnet::data::Dataset {
        inputs,
        labels: vec![0, 1, 0, 1, 0, 1],
        class_names: vec!["a".into(), "b".into()],
        image_size: None,
    };
    // λ = 1e300 is inf in f32: the first cost is already non-finite.
    let mut cfg = TrainConfig {
        hidden_sizes: vec![3],
        weight_decay: 1e300,
        ..TrainConfig::default()
    };
    for o in cfg.stages_mut() {
        o.max_iterations = 3;
    }
    let ck = NetworkCheckpoints::none("places");
    let e = train_and_evaluate(&train, None, &cfg, 1, &mut Quiet, &ck)
        .err()
        .expect("an error");
    assert!(e.to_string().contains("non-finite"), "{e}");
    assert!(!e.to_string().contains("saved in"), "{e}");
    assert_eq!(
        cwd_file.exists(),
        before,
        "nonfinite.safetensors written into the cwd"
    );
    // Checkpoints asked for a network without a folder: refused, nothing written.
    let every = CheckpointOptions::new(Some(1), false, None);
    let ck = NetworkCheckpoints {
        args: &every,
        dir: None,
        network: "x".into(),
    };
    let e = train_and_evaluate(&train, None, &cfg, 1, &mut Quiet, &ck)
        .err()
        .expect("an error");
    assert!(e.to_string().contains("need a model folder"), "{e}");
}

#[test]
fn a_flipped_bit_in_a_model_description_is_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "m", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    let weights = model.join("model.safetensors");
    let mut bytes = fs::read(&weights).unwrap();
    // "sofa" → "sofc" in the class names (quoted inside the header's JSON string): one bit,
    // 0x61 ^ 0x02 = 0x63.
    let at = bytes.windows(8).position(|w| w == br#"\"sofa\""#).unwrap() + 5;
    bytes[at] ^= 0x02;
    fs::write(&weights, bytes).unwrap();
    let e = fails(&localize_args(&model, &scene, &[]));
    says(&e, &["model.safetensors", "does not match its checksum"]);
}

#[test]
fn non_finite_weights_are_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut softmax = Softmax::init(3, 2, &mut rng);
    softmax.b[1] = f32::NAN;
    let model = Model {
        network: StackedNetwork::new(
            vec![SparseAutoencoder::<f32>::init(
                64,
                3,
                Transfer::Logsig,
                &mut rng,
            )],
            softmax,
        )
        .unwrap(),
        class_names: vec!["a".into(), "b".into()],
        preprocessing: Preprocessing::image(8, 8, "catmull-rom"),
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.path().join("m");
    save_for_bin(&model, &path);
    let data = image_folder(dir.path());
    let e = fails(&["eval", "--model", s(&path), "--data", s(&data)]);
    says(
        &e,
        &[
            "model.safetensors",
            "'softmax.bias' holds a non-finite value (NaN)",
        ],
    );
}

#[test]
fn localize_searches_with_the_models_own_input_shape() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.png");
    scene_png(&scene);
    // 16 inputs: not 4 × 4 images unless the model says so.
    let vector = model_of(dir.path(), "vector", Preprocessing::vector());
    let e = fails(&localize_args(&vector, &scene, &[]));
    says(&e, &["vector", "not images"]);
    let wide = model_of(
        dir.path(),
        "wide",
        Preprocessing::image(2, 8, "catmull-rom"),
    );
    let e = fails(&localize_args(&wide, &scene, &[]));
    says(&e, &["wide", "2 × 8 images", "square"]);
    let square = model_of(
        dir.path(),
        "square",
        Preprocessing::image(4, 4, "catmull-rom"),
    );
    let o = run(&localize_args(&square, &scene, &[]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = fails(&localize_args(&square, &scene, &["--target", "background"]));
    says(&e, &["--target background", "never an answer"]);
}
