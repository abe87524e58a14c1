//! Saving and loading trained networks: a model directory holds
//!
//! - `model.safetensors`: every weight, named `encoder{l}.weight` (hₗ, hₗ₋₁), `encoder{l}.bias`,
//!   `decoder{l}.weight` (hₗ₋₁, hₗ), `decoder{l}.bias` for l = 1..L, `softmax.weight` (k, h_L)
//!   and `softmax.bias`, little-endian F32 or F64, and in the header's `__metadata__` under
//!   [`META_KEY`] the [`ModelMeta`] — layer sizes, transfer functions, hyper-parameters, class
//!   names, preprocessing, bidirnet version, and a checksum of the tensors;
//! - `model.json`: the same [`ModelMeta`], as a readable copy.
//!
//! **Checksums.** The description holds the FNV-1a 64 of the tensors' bytes and, last, that of
//! its own text (`description_checksum`, computed with 16 zeros in its place), so one flipped
//! bit anywhere in the file, a stride or a class name as much as a weight, is refused at load.
//! A model saved before the description checksum existed has none, and loads as before. A
//! weight that is not finite (NaN, ±∞, or an F64 beyond f32's range in an f32 network) is
//! refused at load: every prediction would be NaN.
//!
//! **One authoritative file** (format 2). Each file is written atomically (temporary file +
//! rename), weights first, and the loader reads only `model.safetensors`: a run killed
//! between the two renames leaves the new weights file, complete and self-describing, next to
//! the previous `model.json` copy, which is ignored. So a killed save always leaves a loadable
//! model, the old one or the new one. Format 1 (no embedded description; `model.json` is
//! authoritative and checksums the whole weights file) is still read.
//!
//! **Format 3** is format 2 with convolutional features in front of the network
//! ([`crate::network::conv`]): the description gains `features` (the geometry), and six
//! tensors follow the softmax's, `features.zca_mean` (d), `features.zca` (d, d),
//! `features.weight` (K, d), `features.bias` (K), `features.feature_mean` and
//! `features.feature_std` (K·g²), d = p²c. A model of RGB images (`preprocessing.image_channels
//! = 3`, channels last) is format 3 too. Gray models without features are written as format 2.

use crate::error::{Error, Result};
use crate::io::write_atomic;
use crate::kernels::real::Real;
use crate::network::activation::Transfer;
use crate::network::autoencoder::SparseAutoencoder;
use crate::network::conv::{ConvFeatures, ConvGeometry, ConvParts};
use crate::network::softmax::Softmax;
use crate::network::stack::StackedNetwork;
use ndarray::{Array1, Array2, ArrayView2, CowArray, Ix2};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// The newest model format this version reads and writes (1 is read too).
pub const FORMAT_VERSION: u32 = 3;
/// The format of a model without convolutional features (what bidirnet wrote before 3).
pub const DENSE_FORMAT_VERSION: u32 = 2;
/// File names inside a model directory.
pub const WEIGHTS_FILE: &str = crate::io::FolderKind::Model.marker();
pub const META_FILE: &str = "model.json";
/// The `__metadata__` key of `model.safetensors` that holds the model description (format 2).
pub const META_KEY: &str = "bidirnet.model";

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
    /// 3 for RGB images (channels last, format 3); absent for gray ones.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_channels: Option<usize>,
}

impl Preprocessing {
    /// Grayscale S×S images scaled to [0, 1] (the thesis' 50×50).
    pub fn image(height: usize, width: usize, resize_filter: &str) -> Self {
        Self {
            kind: "image".into(),
            image_height: Some(height),
            image_width: Some(width),
            resize_filter: Some(resize_filter.into()),
            image_channels: None,
        }
    }
    /// [`Preprocessing::image`] with `channels` 1 (gray, the same) or 3 (RGB).
    pub fn image_with_channels(
        height: usize,
        width: usize,
        channels: usize,
        resize_filter: &str,
    ) -> Self {
        Self {
            image_channels: (channels != 1).then_some(channels),
            ..Self::image(height, width, resize_filter)
        }
    }
    /// 1 (gray) or 3 (RGB): the channels of the images this model reads.
    pub fn channels(&self) -> usize {
        self.image_channels.unwrap_or(1)
    }
    /// Feature vectors used as they are.
    pub fn vector() -> Self {
        Self {
            kind: "vector".into(),
            image_height: None,
            image_width: None,
            resize_filter: None,
            image_channels: None,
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
    /// The convolutional features in front of the network (format 3), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<ConvGeometry>,
    /// FNV-1a 64, as 16 hex digits, of the tensors' bytes concatenated in the order of the
    /// module doc (format 2), or of the whole `model.safetensors` file (format 1).
    pub weights_checksum: String,
    /// FNV-1a 64, as 16 hex digits, of this description's text with 16 zeros in its place
    /// (the last field); absent in models saved before it, which load unchecked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description_checksum: Option<String>,
}

/// A network with its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct Model<F: Real> {
    pub network: StackedNetwork<F>,
    pub class_names: Vec<String>,
    pub preprocessing: Preprocessing,
    pub training: serde_json::Value,
    /// Convolutional features computed from the raw input before the network, if any.
    pub features: Option<ConvFeatures>,
}

impl<F: Real> Model<F> {
    /// The length of a raw input row: the image's for a model with features, else the
    /// network's input size.
    pub fn raw_input_len(&self) -> usize {
        match &self.features {
            Some(f) => f.geometry.input_len(),
            None => self.network.input_size(),
        }
    }

    /// The network's inputs for raw input rows: the features of each, or the rows themselves.
    pub fn inputs<'a>(&self, raw: ArrayView2<'a, f32>) -> CowArray<'a, f32, Ix2> {
        match &self.features {
            Some(f) => CowArray::from(f.transform(raw)),
            None => CowArray::from(raw),
        }
    }

    /// Writes `dir/model.safetensors` (weights and description) then the `dir/model.json`
    /// copy, each atomically; a model that [`Model::load`] would refuse (a weight that is not
    /// finite, a NaN standardization of borrowed features) is refused before anything is
    /// written, by the load's own checks on the bytes about to be written.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let weights_path = dir.join(WEIGHTS_FILE);
        let (bytes, json) = self.to_bytes(&weights_path)?;
        if let Err(e) = Self::from_safetensors(&bytes, &weights_path) {
            let why = match e {
                Error::Format { message, .. } => message,
                other => other.to_string(),
            };
            return Err(Error::format(
                dir,
                format!("not saved: the model would not load ({why})"),
            ));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        write_atomic(&weights_path, &bytes)?;
        write_atomic(&dir.join(META_FILE), json.as_bytes())
    }

    /// The bytes of `model.safetensors` and the text of `model.json`; `path` names the
    /// weights file in errors.
    pub fn to_bytes(&self, path: &Path) -> Result<(Vec<u8>, String)> {
        let tensors = self.tensors();
        let mut meta = self.meta(&format!("{:016x}", tensors_checksum(&tensors)));
        let json = described(&mut meta, path)?;
        let header = HashMap::from([(META_KEY.to_string(), json.clone())]);
        Ok((serialize_tensors::<F>(&tensors, Some(header), path)?, json))
    }

    /// Loads a model directory written by [`Model::save`] (or a format-1 one), checking
    /// every shape.
    ///
    /// # Errors
    /// [`Error::Io`] if `model.safetensors` (or, for format 1, `model.json`) cannot be read;
    /// [`Error::Format`] naming the file if it is truncated, not safetensors, from a newer
    /// format, or inconsistent (a missing tensor, a wrong shape or dtype, a checksum mismatch).
    pub fn load(dir: &Path) -> Result<Self> {
        let weights_path = dir.join(WEIGHTS_FILE);
        let bytes = read_weights(&weights_path)?;
        if has_embedded_meta(&bytes, &weights_path)? {
            return Self::from_safetensors(&bytes, &weights_path);
        }
        let meta_path = dir.join(META_FILE);
        let text = crate::io::read_text(&meta_path)?;
        Self::from_v1(&bytes, &text, &weights_path, &meta_path)
    }

    /// A format-2 model from the bytes of its `model.safetensors` alone; `path` names it in
    /// errors.
    pub fn from_safetensors(bytes: &[u8], path: &Path) -> Result<Self> {
        let tensors = parse_safetensors(bytes, path)?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
        let text = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(META_KEY))
            .ok_or_else(|| {
                Error::format(path, format!("no model description under '{META_KEY}'"))
            })?;
        let meta = parse_meta(text, path)?;
        let network = read_network(&tensors, &meta, path)?;
        let features = match &meta.features {
            Some(g) => Some(read_features(&tensors, g, path)?),
            None => None,
        };
        // Over the bytes as stored (every tensor is there: read_network found them all).
        let sum = tensor_names(meta.layers.len(), meta.features.is_some())
            .iter()
            .filter_map(|name| tensors.tensor(name).ok())
            .fold(FNV_OFFSET, |h, view| fnv1a64_update(h, view.data()));
        if format!("{sum:016x}") != meta.weights_checksum {
            return Err(Error::format(
                path,
                "the tensors do not match the checksum of their description (corrupt file)",
            ));
        }
        let mut model = Self::assemble(network, meta);
        model.features = features;
        Ok(model)
    }

    /// A format-1 model: `model.json` is authoritative and checksums the whole weights file.
    pub fn from_v1(
        bytes: &[u8],
        json: &str,
        weights_path: &Path,
        meta_path: &Path,
    ) -> Result<Self> {
        let meta = parse_meta(json, meta_path)?;
        if format!("{:016x}", fnv1a64(bytes)) != meta.weights_checksum {
            return Err(Error::format(
                weights_path,
                "does not match the checksum in model.json (the two files come from different saves)",
            ));
        }
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| {
            Error::format(weights_path, format!("not a valid safetensors file: {e}"))
        })?;
        let network = read_network(&tensors, &meta, weights_path)?;
        Ok(Self::assemble(network, meta))
    }

    fn assemble(network: StackedNetwork<F>, meta: ModelMeta) -> Self {
        Self {
            network,
            class_names: meta.class_names,
            preprocessing: meta.preprocessing,
            training: meta.training,
            features: None,
        }
    }

    fn meta(&self, weights_checksum: &str) -> ModelMeta {
        ModelMeta {
            format: "bidirnet-model".into(),
            format_version: if self.features.is_some()
                || self.preprocessing.image_channels.is_some()
            {
                FORMAT_VERSION
            } else {
                DENSE_FORMAT_VERSION
            },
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
            features: self.features.as_ref().map(|f| f.geometry.clone()),
            weights_checksum: weights_checksum.to_string(),
            description_checksum: None,
        }
    }

    /// Every tensor as (name, shape, little-endian bytes), in the order of the module doc.
    fn tensors(&self) -> Vec<NamedTensor> {
        let mut named = Vec::new();
        let mut push = |name: String, shape: &[usize], data: &mut dyn Iterator<Item = F>| {
            named.push((name, shape.to_vec(), to_le_bytes(data)));
        };
        for (i, ae) in self.network.autoencoders.iter().enumerate() {
            let l = i + 1;
            push(
                format!("encoder{l}.weight"),
                ae.w1.shape(),
                &mut ae.w1.iter().copied(),
            );
            push(
                format!("encoder{l}.bias"),
                ae.b1.shape(),
                &mut ae.b1.iter().copied(),
            );
            push(
                format!("decoder{l}.weight"),
                ae.w2.shape(),
                &mut ae.w2.iter().copied(),
            );
            push(
                format!("decoder{l}.bias"),
                ae.b2.shape(),
                &mut ae.b2.iter().copied(),
            );
        }
        let sm = &self.network.softmax;
        push(
            "softmax.weight".into(),
            sm.w.shape(),
            &mut sm.w.iter().copied(),
        );
        push(
            "softmax.bias".into(),
            sm.b.shape(),
            &mut sm.b.iter().copied(),
        );
        if let Some(f) = &self.features {
            let p = &f.parts;
            let lit = |v: &f32| F::lit(*v as f64);
            push(
                FEATURE_TENSORS[0].into(),
                p.zca_mean.shape(),
                &mut p.zca_mean.iter().map(lit),
            );
            push(
                FEATURE_TENSORS[1].into(),
                p.zca.shape(),
                &mut p.zca.iter().map(lit),
            );
            push(
                FEATURE_TENSORS[2].into(),
                p.weights.shape(),
                &mut p.weights.iter().map(lit),
            );
            push(
                FEATURE_TENSORS[3].into(),
                p.bias.shape(),
                &mut p.bias.iter().map(lit),
            );
            let (m, sd) = (&p.feature_mean, &p.feature_std);
            push(FEATURE_TENSORS[4].into(), m.shape(), &mut m.iter().map(lit));
            push(
                FEATURE_TENSORS[5].into(),
                sd.shape(),
                &mut sd.iter().map(lit),
            );
        }
        named
    }
}

/// The tensors of the convolutional features (format 3), in order.
const FEATURE_TENSORS: [&str; 6] = [
    "features.zca_mean",
    "features.zca",
    "features.weight",
    "features.bias",
    "features.feature_mean",
    "features.feature_std",
];

/// The tensor names of an `layers`-layer model, in the order of the module doc (the order
/// of [`Model::tensors`] and of the checksum).
fn tensor_names(layers: usize, features: bool) -> Vec<String> {
    let mut names = Vec::new();
    for l in 1..=layers {
        for part in ["encoder", "decoder"] {
            names.push(format!("{part}{l}.weight"));
            names.push(format!("{part}{l}.bias"));
        }
    }
    names.extend(["softmax.weight".to_string(), "softmax.bias".to_string()]);
    if features {
        names.extend(FEATURE_TENSORS.map(String::from));
    }
    names
}

/// The convolutional features of a format-3 model, every shape checked.
fn read_features(t: &SafeTensors, g: &ConvGeometry, path: &Path) -> Result<ConvFeatures> {
    g.check()
        .map_err(|m| Error::format(path, format!("features: {m}")))?;
    let d = g.patch_len();
    let k = t
        .tensor(FEATURE_TENSORS[3])
        .map_err(|_| Error::format(path, format!("tensor '{}' is missing", FEATURE_TENSORS[3])))?
        .shape()
        .first()
        .copied()
        .unwrap_or(0);
    let pooled = k * g.maps_per_filter() * g.grid * g.grid;
    let v32 = |name: &str, len: usize| -> Result<Array1<f32>> {
        Ok(vector::<f64>(t, name, len, path)?.mapv(|v| v as f32))
    };
    let m32 = |name: &str, shape: (usize, usize)| -> Result<Array2<f32>> {
        Ok(matrix::<f64>(t, name, shape, path)?.mapv(|v| v as f32))
    };
    let parts = ConvParts {
        zca_mean: v32(FEATURE_TENSORS[0], d)?,
        zca: m32(FEATURE_TENSORS[1], (d, d))?,
        weights: m32(FEATURE_TENSORS[2], (k, d))?,
        bias: v32(FEATURE_TENSORS[3], k)?,
        feature_mean: v32(FEATURE_TENSORS[4], pooled)?,
        feature_std: v32(FEATURE_TENSORS[5], pooled)?,
    };
    ConvFeatures::new(g.clone(), parts).map_err(|m| Error::format(path, format!("features: {m}")))
}

/// The description checksum's place while the checksum is computed.
const UNSUMMED: &str = "0000000000000000";

/// The end of a description's text (pretty JSON and a newline): its checksum, the last field.
fn checksum_tail(hex: &str) -> String {
    format!(",\n  \"description_checksum\": \"{hex}\"\n}}\n")
}

/// The text of `meta` (pretty JSON and a newline) with its description checksum: the FNV-1a
/// 64 of the text with [`UNSUMMED`] in the checksum's place. With the tensors' checksum
/// inside it, one flipped bit anywhere in the file is refused at load.
fn described(meta: &mut ModelMeta, path: &Path) -> Result<String> {
    meta.description_checksum = Some(UNSUMMED.into());
    let mut json = serde_json::to_string_pretty(&meta)
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
    json.push('\n');
    let unsummed = checksum_tail(UNSUMMED);
    let head = json
        .strip_suffix(&unsummed)
        .ok_or_else(|| Error::format(path, "the description does not end with its checksum"))?;
    let sum = format!("{:016x}", fnv1a64(json.as_bytes()));
    let text = format!("{head}{}", checksum_tail(&sum));
    meta.description_checksum = Some(sum);
    Ok(text)
}

/// Checks a description's text against its `description_checksum`, if it has one (a model
/// saved by an earlier version has not, and loads unchecked).
fn check_description_checksum(text: &str, meta: &ModelMeta, path: &Path) -> Result<()> {
    let Some(sum) = &meta.description_checksum else {
        return Ok(());
    };
    let matches = text.strip_suffix(&checksum_tail(sum)).is_some_and(|head| {
        let h = fnv1a64_update(FNV_OFFSET, head.as_bytes());
        let h = fnv1a64_update(h, checksum_tail(UNSUMMED).as_bytes());
        format!("{h:016x}") == *sum
    });
    if !matches {
        return Err(Error::format(
            path,
            "the model description does not match its checksum (corrupt file)",
        ));
    }
    Ok(())
}

/// The bytes of a weights file, refused before reading when the file and the network built
/// from it (its values once more, as f32 or f64) exceed the memory limit; the read stops
/// at the size announced (a file that grows meanwhile is refused).
fn read_weights(path: &Path) -> Result<Vec<u8>> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    crate::io::check_memory(
        &format!("{}: the model", path.display()),
        len.saturating_mul(2),
    )?;
    crate::io::read_limited(path, len)
}

/// (name, shape, little-endian bytes) of one tensor.
type NamedTensor = (String, Vec<usize>, Vec<u8>);

/// FNV-1a 64 of the tensors' bytes, concatenated in order.
fn tensors_checksum(tensors: &[NamedTensor]) -> u64 {
    tensors
        .iter()
        .fold(FNV_OFFSET, |h, (_, _, bytes)| fnv1a64_update(h, bytes))
}

fn serialize_tensors<F: Real>(
    named: &[NamedTensor],
    header: Option<HashMap<String, String>>,
    path: &Path,
) -> Result<Vec<u8>> {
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
    safetensors::serialize(views, &header)
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))
}

fn parse_safetensors<'a>(bytes: &'a [u8], path: &Path) -> Result<SafeTensors<'a>> {
    SafeTensors::deserialize(bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))
}

/// Whether the safetensors file `bytes` carries a model description (format 2); a file that
/// is not safetensors at all (truncated, say) is an error here, before any checksum talk.
fn has_embedded_meta(bytes: &[u8], path: &Path) -> Result<bool> {
    let (_, header) = SafeTensors::read_metadata(bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
    Ok(header
        .metadata()
        .as_ref()
        .is_some_and(|m| m.contains_key(META_KEY)))
}

/// Reads and checks a `model.json` file (format 1 or 2).
pub fn read_meta(path: &Path) -> Result<ModelMeta> {
    let text = crate::io::read_text(path)?;
    parse_meta(&text, path)
}

/// Parses and checks a model description; `path` names its file in errors.
pub fn parse_meta(text: &str, path: &Path) -> Result<ModelMeta> {
    let version: serde_json::Value = serde_json::from_str(text)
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
    for (i, name) in meta.class_names.iter().enumerate() {
        if name.is_empty() || meta.class_names[..i].contains(name) {
            return Err(Error::format(
                path,
                format!("class name {name:?} is empty or given twice"),
            ));
        }
    }
    check_channels(&meta).map_err(|m| Error::format(path, m))?;
    check_input_size(&meta, path)?;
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
    check_description_checksum(text, &meta, path)?;
    Ok(meta)
}

/// The image channels of the preprocessing: 1 or 3, and those of the features if any.
fn check_channels(meta: &ModelMeta) -> std::result::Result<(), String> {
    let c = meta.preprocessing.channels();
    if c != 1 && c != 3 {
        return Err(format!(
            "preprocessing.image_channels = {c}; images have 1 or 3 channels"
        ));
    }
    match &meta.features {
        Some(g) if g.channels != c => Err(format!(
            "features read {} channel(s), the preprocessing gives {c}",
            g.channels
        )),
        _ => Ok(()),
    }
}

/// The description's image size against its network: an image model's height × width (times
/// its channels) is its raw input's length — the network's input, or the
/// features' input, whose tensors do not depend on the image size — and one input of that
/// size must fit the memory limit, so that a description cannot ask for huge inputs.
fn check_input_size(meta: &ModelMeta, path: &Path) -> Result<()> {
    let p = &meta.preprocessing;
    let raw = match &meta.features {
        Some(g) => g
            .image_height
            .checked_mul(g.image_width)
            .and_then(|n| n.checked_mul(g.channels)),
        None => Some(meta.layer_sizes[0]),
    };
    let image = match (p.kind.as_str(), p.image_height, p.image_width) {
        ("image", Some(h), Some(w)) => h.checked_mul(w).map(|n| (h, w, n)),
        ("vector", None, None) if meta.features.is_none() => return Ok(()),
        _ => {
            return Err(Error::format(
                path,
                format!(
                    "preprocessing {:?} is neither an image of a size nor a vector",
                    p.kind
                ),
            ))
        }
    };
    // check_channels has made the two agree.
    let channels = meta.features.as_ref().map_or(p.channels(), |g| g.channels);
    match (image, raw) {
        (Some((h, w, n)), Some(r)) if n.checked_mul(channels) == Some(r) => {
            crate::io::check_memory(
                &format!("{}: an input of {h} × {w} pixels", path.display()),
                (r as u64).saturating_mul(8),
            )
        }
        _ => Err(Error::format(
            path,
            format!(
                "preprocessing image {:?} × {:?} does not match the network's input",
                p.image_height, p.image_width
            ),
        )),
    }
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
    let values: Vec<F> = match view.dtype() {
        Dtype::F32 => data
            .chunks_exact(4)
            .map(|c| F::lit(f32::from_le_bytes(c.try_into().unwrap()) as f64))
            .collect(),
        Dtype::F64 => data
            .chunks_exact(8)
            .map(|c| F::lit(f64::from_le_bytes(c.try_into().unwrap())))
            .collect(),
        other => {
            return Err(Error::format(
                path,
                format!("tensor '{name}' has dtype {other:?}, expected F32 or F64"),
            ))
        }
    };
    // Checked as the network will hold them: an F64 value beyond f32's range is infinite in
    // an f32 network.
    match values.iter().position(|v| !v.as_f64().is_finite()) {
        Some(i) => Err(Error::format(
            path,
            format!(
                "tensor '{name}' holds a non-finite value ({}) at index {i}; every prediction \
                 would be NaN",
                values[i].as_f64()
            ),
        )),
        None => Ok(values),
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

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a, 64 bits: a cheap checksum of the weights.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    fnv1a64_update(FNV_OFFSET, bytes)
}

/// [`fnv1a64`] of the concatenated `items` (e.g. `to_le_bytes()` of each value), without
/// collecting them into one buffer.
pub fn fnv1a64_iter<const N: usize>(items: impl IntoIterator<Item = [u8; N]>) -> u64 {
    items
        .into_iter()
        .fold(FNV_OFFSET, |h, b| fnv1a64_update(h, &b))
}

/// Continues an FNV-1a 64 hash `h` over `bytes`.
fn fnv1a64_update(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| {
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
            features: None,
        }
    }

    #[test]
    fn fnv1a64_iter_equals_the_hash_of_the_collected_bytes() {
        let values = [1.5f32, -0.0, f32::MAX, 3e-41];
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(
            fnv1a64_iter(values.iter().map(|v| v.to_le_bytes())),
            fnv1a64(&bytes)
        );
        assert_eq!(fnv1a64_iter(std::iter::empty::<[u8; 8]>()), fnv1a64(&[]));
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

    /// `model.safetensors` bytes for `m` with the tensors edited, stored as `dtype`, the
    /// description's checksum matching the edited tensors and `version` as format version.
    fn crafted(
        m: &Model<f32>,
        edit: impl FnOnce(&mut Vec<NamedTensor>),
        dtype: Dtype,
        version: u32,
    ) -> Vec<u8> {
        let mut tensors = m.tensors();
        edit(&mut tensors);
        let mut meta = m.meta(&format!("{:016x}", tensors_checksum(&tensors)));
        meta.format_version = version;
        let json = serde_json::to_string(&meta).unwrap();
        let views: Vec<_> = tensors
            .iter()
            .map(|(n, s, d)| (n.clone(), TensorView::new(dtype, s.clone(), d).unwrap()))
            .collect();
        let header = HashMap::from([(META_KEY.to_string(), json)]);
        safetensors::serialize(views, &Some(header)).unwrap()
    }

    fn load_err(bytes: &[u8]) -> String {
        let e =
            Model::<f32>::from_safetensors(bytes, Path::new("dir/model.safetensors")).unwrap_err();
        assert!(matches!(e, Error::Format { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("model.safetensors"), "{msg}");
        msg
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
        let e = Model::<f32>::load(dir.path()).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("model.safetensors"), "{e}");
    }

    #[test]
    fn wrong_shape_dtype_version_or_bits_are_refused() {
        let m = model(&mut ChaCha8Rng::seed_from_u64(4));
        let good = crafted(&m, |_| {}, Dtype::F32, FORMAT_VERSION);
        assert_eq!(
            Model::<f32>::from_safetensors(&good, Path::new("m")).unwrap(),
            m
        );
        // softmax.bias with k + 1 = 3 entries instead of 2.
        let longer = |t: &mut Vec<NamedTensor>| {
            let last = t.last_mut().unwrap();
            last.1 = vec![3];
            last.2.extend_from_slice(&0f32.to_le_bytes());
        };
        let e = load_err(&crafted(&m, longer, Dtype::F32, FORMAT_VERSION));
        assert!(e.contains("softmax.bias") && e.contains("shape [3]"), "{e}");
        let e = load_err(&crafted(&m, |t| drop(t.remove(0)), Dtype::F32, 2));
        assert!(e.contains("'encoder1.weight' is missing"), "{e}");
        // The same bytes labelled I32: a dtype error, not garbage weights.
        let e = load_err(&crafted(&m, |_| {}, Dtype::I32, FORMAT_VERSION));
        assert!(e.contains("dtype I32"), "{e}");
        let e = load_err(&crafted(&m, |_| {}, Dtype::F32, FORMAT_VERSION + 1));
        assert!(e.contains("newer") && e.contains("upgrade"), "{e}");
        // One flipped bit in the last weight: caught by the checksum.
        let mut flipped = good.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert!(load_err(&flipped).contains("checksum"));
        assert!(load_err(&good[..good.len() - 1]).contains("not a valid safetensors"));
        assert!(load_err(b"").contains("not a valid safetensors"));
    }

    /// A format-1 directory: weights without description, `model.json` checksums the file.
    fn save_v1(m: &Model<f32>, dir: &Path) -> String {
        let bytes = serialize_tensors::<f32>(&m.tensors(), None, dir).unwrap();
        let mut meta = m.meta(&format!("{:016x}", fnv1a64(&bytes)));
        meta.format_version = 1;
        std::fs::write(dir.join(WEIGHTS_FILE), &bytes).unwrap();
        let json = serde_json::to_string_pretty(&meta).unwrap();
        std::fs::write(dir.join(META_FILE), &json).unwrap();
        json
    }

    #[test]
    fn format_1_models_still_load_and_their_errors_name_model_json() {
        let m = model(&mut ChaCha8Rng::seed_from_u64(5));
        let dir = tempfile::tempdir().unwrap();
        let json = save_v1(&m, dir.path());
        assert_eq!(Model::<f32>::load(dir.path()).unwrap(), m);
        let meta = dir.path().join(META_FILE);
        std::fs::write(
            &meta,
            json.replace("\"format_version\": 1", "\"format_version\": 7"),
        )
        .unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.json") && e.contains("newer"), "{e}");
        std::fs::remove_file(&meta).unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.json"), "{e}");
        // Weights of another save under a format-1 model.json: the checksum catches it.
        save_v1(&m, dir.path());
        let other = model(&mut ChaCha8Rng::seed_from_u64(6));
        let bytes = serialize_tensors::<f32>(&other.tensors(), None, dir.path()).unwrap();
        std::fs::write(dir.path().join(WEIGHTS_FILE), bytes).unwrap();
        let e = Model::<f32>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("different saves"), "{e}");
    }

    #[test]
    fn a_stale_model_json_is_ignored_and_the_weights_file_stands_alone() {
        let (a, b) = (
            model(&mut ChaCha8Rng::seed_from_u64(1)),
            model(&mut ChaCha8Rng::seed_from_u64(2)),
        );
        let dir = tempfile::tempdir().unwrap();
        a.save(dir.path()).unwrap();
        // A save of `b` killed between its two renames: new weights, old model.json.
        let (bytes, _) = b.to_bytes(dir.path()).unwrap();
        std::fs::write(dir.path().join(WEIGHTS_FILE), bytes).unwrap();
        assert_eq!(Model::<f32>::load(dir.path()).unwrap(), b);
        std::fs::remove_file(dir.path().join(META_FILE)).unwrap();
        assert_eq!(Model::<f32>::load(dir.path()).unwrap(), b);
        // The copy is the embedded description, byte for byte.
        b.save(dir.path()).unwrap();
        let (_, json) = b.to_bytes(dir.path()).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join(META_FILE)).unwrap(),
            json
        );
    }

    /// A 4×4 image model: preprocessing, class names and layer sizes all in the header.
    fn image_model(rng: &mut ChaCha8Rng) -> Model<f32> {
        let aes = vec![SparseAutoencoder::init(16, 3, Transfer::Logsig, rng)];
        Model {
            network: StackedNetwork::new(aes, Softmax::init(3, 2, rng)).unwrap(),
            class_names: vec!["sofa".into(), "background".into()],
            preprocessing: Preprocessing::image(4, 4, "catmull-rom"),
            training: serde_json::json!({"seed": 1, "weight_decay": 0.0001}),
            features: None,
        }
    }

    #[test]
    fn every_flipped_bit_of_the_header_is_refused() {
        let m = image_model(&mut ChaCha8Rng::seed_from_u64(8));
        let (good, json) = m.to_bytes(Path::new("m")).unwrap();
        assert!(json.contains("\"description_checksum\": \""), "{json}");
        assert_eq!(
            Model::<f32>::from_safetensors(&good, Path::new("m")).unwrap(),
            m
        );
        // The 8-byte header length, then the JSON header with the description in it.
        let header_end = 8 + u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut loaded = Vec::new();
        for i in 0..header_end {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[i] ^= 1 << bit;
                if Model::<f32>::from_safetensors(&bad, Path::new("m")).is_ok() {
                    loaded.push((
                        i,
                        bit,
                        String::from_utf8_lossy(&good[i..i + 1]).into_owned(),
                    ));
                }
            }
        }
        assert!(loaded.is_empty(), "flips that loaded: {loaded:?}");
        // The message of a flip inside the description: the stride of the example, a class
        // name here ("sofa" → "sofc").
        // Quoted inside the header's JSON string: \"sofa\".
        let at = good.windows(8).position(|w| w == br#"\"sofa\""#).unwrap() + 5;
        let mut bad = good.clone();
        bad[at] ^= 0x02;
        let e = load_err(&bad);
        assert!(e.contains("does not match its checksum"), "{e}");
    }

    #[test]
    fn a_description_saved_before_its_checksum_still_loads() {
        let m = image_model(&mut ChaCha8Rng::seed_from_u64(8));
        // `crafted` writes the description without `description_checksum`, as bidirnet did.
        let old = crafted(&m, |_| {}, Dtype::F32, DENSE_FORMAT_VERSION);
        assert_eq!(
            Model::<f32>::from_safetensors(&old, Path::new("m")).unwrap(),
            m
        );
    }

    #[test]
    fn non_finite_weights_are_refused_at_load() {
        let m = model(&mut ChaCha8Rng::seed_from_u64(4));
        let nan_bias = |t: &mut Vec<NamedTensor>| {
            let last = t.last_mut().unwrap();
            last.2[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
        };
        let e = load_err(&crafted(&m, nan_bias, Dtype::F32, FORMAT_VERSION));
        assert!(
            e.contains("'softmax.bias' holds a non-finite value (NaN) at index 1"),
            "{e}"
        );
        // F64 weights beyond f32's range are infinite in an f32 network.
        let huge = |t: &mut Vec<NamedTensor>| {
            for (_, _, bytes) in t.iter_mut() {
                let values: Vec<f32> = bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                *bytes = values
                    .iter()
                    .flat_map(|v| f64::from(*v).to_le_bytes())
                    .collect();
            }
            t[0].2[..8].copy_from_slice(&1e300f64.to_le_bytes());
        };
        let e = load_err(&crafted(&m, huge, Dtype::F64, FORMAT_VERSION));
        assert!(
            e.contains("'encoder1.weight' holds a non-finite value (inf)"),
            "{e}"
        );
    }

    #[test]
    fn checksum_order_is_the_tensor_order() {
        let m = model(&mut ChaCha8Rng::seed_from_u64(3));
        let names: Vec<String> = m.tensors().into_iter().map(|t| t.0).collect();
        assert_eq!(names, tensor_names(2, false));
    }

    #[test]
    fn fnv_reference_values() {
        // FNV-1a 64 test vectors (Fowler–Noll–Vo reference): "" and "a".
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    }
}
