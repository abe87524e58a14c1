//! Saving and loading trained networks: a model directory holds
//!
//! - `model.safetensors`: every weight, named `encoder{l}.weight` (hₗ, hₗ₋₁), `encoder{l}.bias`,
//!   `decoder{l}.weight` (hₗ₋₁, hₗ), `decoder{l}.bias` for l = 1..L, `softmax.weight` (k, h_L)
//!   and `softmax.bias`, little-endian F32 or F64;
//! - `model.json`: [`ModelMeta`] — layer sizes, transfer functions, hyper-parameters, class
//!   names, input size and preprocessing, bidirnet version, and a checksum of the weights file.
//!
//! Each file is written atomically (temporary file + rename), weights first: the checksum in
//! `model.json` ties it to the weights file it was written with, so a run killed between the
//! two renames is detected at load time instead of pairing new weights with old metadata.

use crate::activation::Transfer;
use crate::autoencoder::SparseAutoencoder;
use crate::error::{Error, Result};
use crate::io::{write_atomic, write_json};
use crate::real::Real;
use crate::softmax::Softmax;
use crate::stack::StackedNetwork;
use ndarray::{Array1, Array2};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The newest `model.json` format this version reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// File names inside a model directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
pub const META_FILE: &str = "model.json";

/// How raw inputs become the network's input vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocessing {
    /// "image": grayscale, resize to height × width, scale to [0, 1]; "vector": used as is.
    pub kind: String,
    /// Image height (rows) when `kind` is "image".
    pub image_height: Option<usize>,
    /// Image width (columns) when `kind` is "image".
    pub image_width: Option<usize>,
    /// The resampling filter of the resize.
    pub resize_filter: Option<String>,
}

impl Preprocessing {
    /// Grayscale S×S images scaled to [0, 1] (the thesis' 50×50).
    pub fn image(height: usize, width: usize, resize_filter: &str) -> Self {
        Self {
            kind: "image".into(),
            image_height: Some(height),
            image_width: Some(width),
            resize_filter: Some(resize_filter.into()),
        }
    }
    /// Feature vectors used as they are.
    pub fn vector() -> Self {
        Self {
            kind: "vector".into(),
            image_height: None,
            image_width: None,
            resize_filter: None,
        }
    }
}

/// One auto-encoder layer as described in `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerMeta {
    pub hidden_size: usize,
    pub encoder_transfer: Transfer,
    pub decoder_transfer: Transfer,
}

/// Everything about a model except its weights (`model.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// Always "bidirnet-model".
    pub format: String,
    /// [`FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// The bidirnet version that wrote the model.
    pub bidirnet_version: String,
    /// dtype of the weights ("F32" or "F64").
    pub dtype: String,
    /// [v, h₁, …, h_L, k].
    pub layer_sizes: Vec<usize>,
    /// The auto-encoder layers, input side first.
    pub layers: Vec<LayerMeta>,
    /// Class names, index = class label.
    pub class_names: Vec<String>,
    /// How inputs are prepared.
    pub preprocessing: Preprocessing,
    /// The resolved training configuration (free-form, for the record).
    pub training: serde_json::Value,
    /// FNV-1a 64 of `model.safetensors`, as 16 hex digits.
    pub weights_checksum: String,
}

/// A network with its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct Model<F: Real> {
    pub network: StackedNetwork<F>,
    pub class_names: Vec<String>,
    pub preprocessing: Preprocessing,
    pub training: serde_json::Value,
}

impl<F: Real> Model<F> {
    /// Writes `dir/model.safetensors` then `dir/model.json`, each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let weights_path = dir.join(WEIGHTS_FILE);
        let bytes = self.weights_bytes(&weights_path)?;
        write_atomic(&weights_path, &bytes)?;
        write_json(&dir.join(META_FILE), &self.meta(&bytes))
    }

    /// Loads a model directory written by [`Model::save`], checking every shape.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta_path = dir.join(META_FILE);
        let meta = read_meta(&meta_path)?;
        let weights_path = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights_path).map_err(|e| Error::io(&weights_path, e))?;
        if format!("{:016x}", fnv1a64(&bytes)) != meta.weights_checksum {
            return Err(Error::format(
                &weights_path,
                "does not match the checksum in model.json (the two files come from different saves)",
            ));
        }
        let tensors = SafeTensors::deserialize(&bytes).map_err(|e| {
            Error::format(&weights_path, format!("not a valid safetensors file: {e}"))
        })?;
        let network = read_network(&tensors, &meta, &weights_path)?;
        Ok(Self {
            network,
            class_names: meta.class_names,
            preprocessing: meta.preprocessing,
            training: meta.training,
        })
    }

    fn meta(&self, weights: &[u8]) -> ModelMeta {
        ModelMeta {
            format: "bidirnet-model".into(),
            format_version: FORMAT_VERSION,
            bidirnet_version: env!("CARGO_PKG_VERSION").into(),
            dtype: F::DTYPE.into(),
            layer_sizes: self.network.layer_sizes(),
            layers: self
                .network
                .autoencoders
                .iter()
                .map(|ae| LayerMeta {
                    hidden_size: ae.hidden_size(),
                    encoder_transfer: Transfer::Logsig,
                    decoder_transfer: ae.decoder,
                })
                .collect(),
            class_names: self.class_names.clone(),
            preprocessing: self.preprocessing.clone(),
            training: self.training.clone(),
            weights_checksum: format!("{:016x}", fnv1a64(weights)),
        }
    }

    fn weights_bytes(&self, path: &Path) -> Result<Vec<u8>> {
        let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>, data: &mut dyn Iterator<Item = F>| {
            named.push((name, shape, to_le_bytes(data)));
        };
        for (i, ae) in self.network.autoencoders.iter().enumerate() {
            let l = i + 1;
            push(
                format!("encoder{l}.weight"),
                ae.w1.shape().to_vec(),
                &mut ae.w1.iter().copied(),
            );
            push(
                format!("encoder{l}.bias"),
                vec![ae.b1.len()],
                &mut ae.b1.iter().copied(),
            );
            push(
                format!("decoder{l}.weight"),
                ae.w2.shape().to_vec(),
                &mut ae.w2.iter().copied(),
            );
            push(
                format!("decoder{l}.bias"),
                vec![ae.b2.len()],
                &mut ae.b2.iter().copied(),
            );
        }
        let sm = &self.network.softmax;
        push(
            "softmax.weight".into(),
            sm.w.shape().to_vec(),
            &mut sm.w.iter().copied(),
        );
        push(
            "softmax.bias".into(),
            vec![sm.b.len()],
            &mut sm.b.iter().copied(),
        );
        let dtype = if F::DTYPE == "F32" {
            Dtype::F32
        } else {
            Dtype::F64
        };
        let views = named
            .iter()
            .map(|(n, s, d)| TensorView::new(dtype, s.clone(), d).map(|v| (n.clone(), v)))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::format(path, format!("cannot build tensors: {e}")))?;
        safetensors::serialize(views, &None)
            .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))
    }
}

/// Reads and checks `model.json`.
pub fn read_meta(path: &Path) -> Result<ModelMeta> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let version: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("invalid JSON: {e}")))?;
    if let Some(v) = version.get("format_version").and_then(|v| v.as_u64()) {
        if v > FORMAT_VERSION as u64 {
            return Err(Error::format(
                path,
                format!("format version {v} is newer than this bidirnet reads ({FORMAT_VERSION}); upgrade bidirnet"),
            ));
        }
    }
    let meta: ModelMeta = serde_json::from_value(version)
        .map_err(|e| Error::format(path, format!("invalid model description: {e}")))?;
    let sizes = &meta.layer_sizes;
    if sizes.len() < 2 || sizes.contains(&0) || meta.layers.len() + 2 != sizes.len() {
        return Err(Error::format(
            path,
            format!("inconsistent layer sizes {sizes:?}"),
        ));
    }
    if meta.class_names.len() != *sizes.last().unwrap() {
        return Err(Error::format(
            path,
            format!(
                "{} class names for {} outputs",
                meta.class_names.len(),
                sizes.last().unwrap()
            ),
        ));
    }
    Ok(meta)
}

fn read_network<F: Real>(
    t: &SafeTensors,
    meta: &ModelMeta,
    path: &Path,
) -> Result<StackedNetwork<F>> {
    let sizes = &meta.layer_sizes;
    let mut aes = Vec::new();
    for (i, layer) in meta.layers.iter().enumerate() {
        let (v, h, l) = (sizes[i], sizes[i + 1], i + 1);
        if layer.hidden_size != h {
            return Err(Error::format(
                path,
                format!("layer {l}: hidden size disagrees with layer_sizes"),
            ));
        }
        aes.push(SparseAutoencoder {
            w1: matrix(t, &format!("encoder{l}.weight"), (h, v), path)?,
            b1: vector(t, &format!("encoder{l}.bias"), h, path)?,
            w2: matrix(t, &format!("decoder{l}.weight"), (v, h), path)?,
            b2: vector(t, &format!("decoder{l}.bias"), v, path)?,
            decoder: layer.decoder_transfer,
        });
    }
    let (d, k) = (sizes[sizes.len() - 2], sizes[sizes.len() - 1]);
    let softmax = Softmax {
        w: matrix(t, "softmax.weight", (k, d), path)?,
        b: vector(t, "softmax.bias", k, path)?,
    };
    StackedNetwork::new(aes, softmax).map_err(|e| Error::format(path, e.to_string()))
}

fn tensor_values<F: Real>(
    t: &SafeTensors,
    name: &str,
    shape: &[usize],
    path: &Path,
) -> Result<Vec<F>> {
    let view = t
        .tensor(name)
        .map_err(|_| Error::format(path, format!("tensor '{name}' is missing")))?;
    if view.shape() != shape {
        return Err(Error::format(
            path,
            format!(
                "tensor '{name}' has shape {:?}, expected {shape:?}",
                view.shape()
            ),
        ));
    }
    let data = view.data();
    match view.dtype() {
        Dtype::F32 => Ok(data
            .chunks_exact(4)
            .map(|c| F::lit(f32::from_le_bytes(c.try_into().unwrap()) as f64))
            .collect()),
        Dtype::F64 => Ok(data
            .chunks_exact(8)
            .map(|c| F::lit(f64::from_le_bytes(c.try_into().unwrap())))
            .collect()),
        other => Err(Error::format(
            path,
            format!("tensor '{name}' has dtype {other:?}, expected F32 or F64"),
        )),
    }
}

fn matrix<F: Real>(
    t: &SafeTensors,
    name: &str,
    shape: (usize, usize),
    path: &Path,
) -> Result<Array2<F>> {
    let values = tensor_values(t, name, &[shape.0, shape.1], path)?;
    Ok(Array2::from_shape_vec(shape, values).expect("shape checked"))
}

fn vector<F: Real>(t: &SafeTensors, name: &str, len: usize, path: &Path) -> Result<Array1<F>> {
    Ok(Array1::from(tensor_values(t, name, &[len], path)?))
}

fn to_le_bytes<F: Real>(values: &mut dyn Iterator<Item = F>) -> Vec<u8> {
    let mut out = Vec::new();
    for v in values {
        if F::DTYPE == "F32" {
            out.extend_from_slice(&(v.as_f64() as f32).to_le_bytes());
        } else {
            out.extend_from_slice(&v.as_f64().to_le_bytes());
        }
    }
    out
}

/// FNV-1a, 64 bits: a cheap checksum that ties `model.json` to its weights file.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn model(rng: &mut ChaCha8Rng) -> Model<f32> {
        let aes = vec![
            SparseAutoencoder::init(6, 4, Transfer::Logsig, rng),
            SparseAutoencoder::init(4, 3, Transfer::Purelin, rng),
        ];
        Model {
            network: StackedNetwork::new(aes, Softmax::init(3, 2, rng)).unwrap(),
            class_names: vec!["a".into(), "b".into()],
            preprocessing: Preprocessing::vector(),
            training: serde_json::json!({"seed": 1}),
        }
    }

    #[test]
    fn save_load_predicts_the_same() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let m = model(&mut rng);
        let dir = tempfile::tempdir().unwrap();
        m.save(dir.path()).unwrap();
        let back = Model::<f32>::load(dir.path()).unwrap();
        assert_eq!(back, m);
        let x = Array2::from_shape_simple_fn((5, 6), || rng.random_range(0.0f32..1.0));
        assert_eq!(
            back.network.predict_proba(x.view()),
            m.network.predict_proba(x.view())
        );
    }

    #[test]
    fn load_errors_name_the_file() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let dir = tempfile::tempdir().unwrap();
        model(&mut rng).save(dir.path()).unwrap();
        let weights = dir.path().join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).unwrap();
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.safetensors"), "{e}");
        std::fs::remove_file(&weights).unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.safetensors"), "{e}");

        let meta = dir.path().join(META_FILE);
        let text = std::fs::read_to_string(&meta)
            .unwrap()
            .replace("\"format_version\": 1", "\"format_version\": 7");
        std::fs::write(&meta, text).unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.json") && e.contains("newer"), "{e}");
    }

    #[test]
    fn fnv_reference_values() {
        // FNV-1a 64 test vectors (Fowler–Noll–Vo reference): "" and "a".
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    }
}
