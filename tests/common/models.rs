//! Small random models for the CLI to load, saved as the binary under test reads them.

use bidirnet::data::model_io::{Model, Preprocessing, META_FILE, META_KEY, WEIGHTS_FILE};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::{Path, PathBuf};

/// A random model (seed 7) of `inputs` → 3 → the classes `classes`, described by
/// `preprocessing`, saved in `dir/name` (by [`save_for_bin`]).
pub fn save_random_model(
    dir: &Path,
    name: &str,
    inputs: usize,
    classes: &[&str],
    preprocessing: Preprocessing,
) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let ae = SparseAutoencoder::<f32>::init(inputs, 3, Transfer::Logsig, &mut rng);
    let model = Model {
        network: StackedNetwork::new(vec![ae], Softmax::init(3, classes.len(), &mut rng)).unwrap(),
        class_names: classes.iter().map(|c| c.to_string()).collect(),
        preprocessing,
        training: serde_json::Value::Null,
        features: None,
    };
    let path = dir.join(name);
    save_for_bin(&model, &path);
    path
}

/// A random model for `side`×`side` images with the classes `classes`, saved in `dir/name`.
pub fn save_model(dir: &Path, name: &str, side: usize, classes: &[&str]) -> PathBuf {
    save_random_model(
        dir,
        name,
        side * side,
        classes,
        Preprocessing::image(side, side, "catmull-rom"),
    )
}

/// A random model of 16 inputs (classes sofa, background), described by `preprocessing`.
pub fn model_of(dir: &Path, name: &str, preprocessing: Preprocessing) -> PathBuf {
    save_random_model(dir, name, 16, &["sofa", "background"], preprocessing)
}

/// Saves `model` into `path` as the binary under test reads it: for an older build
/// (`BIDIRNET_BIN`), without the description checksum it does not know, as it wrote models
/// (the form this build still loads). Written from [`Model::to_bytes`], without the checks
/// of [`Model::save`]: the hostile tests save models that the load must refuse.
pub fn save_for_bin(model: &Model<f32>, path: &Path) {
    let (bytes, json) = model.to_bytes(&path.join(WEIGHTS_FILE)).unwrap();
    fs::create_dir_all(path).unwrap();
    fs::write(path.join(WEIGHTS_FILE), bytes).unwrap();
    fs::write(path.join(META_FILE), json).unwrap();
    if std::env::var_os("BIDIRNET_BIN").is_none() {
        return;
    }
    let weights = path.join(WEIGHTS_FILE);
    let bytes = fs::read(&weights).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let text = &header.metadata().as_ref().unwrap()[META_KEY];
    let mut meta: serde_json::Value = serde_json::from_str(text).unwrap();
    meta.as_object_mut().unwrap().remove("description_checksum");
    let text = serde_json::to_string_pretty(&meta).unwrap() + "\n";
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let info = std::collections::HashMap::from([(META_KEY.to_string(), text)]);
    fs::write(
        &weights,
        safetensors::serialize(st.tensors(), &Some(info)).unwrap(),
    )
    .unwrap();
}
