//! `bidirnet._native`: the PyO3 layer under the `bidirnet` Python package. It converts
//! arguments (numpy arrays in and out), releases the GIL around training, maps the library's
//! errors onto Python exceptions with the CLI's messages, and computes nothing itself: every
//! function calls one function of the `bidirnet` library (or of the `synth` crate).
//!
//! Numerics are float32, as on the CLI: a C-ordered float32 array is read in place (no copy);
//! any other dtype or layout is converted once.

use bidirnet::data::model_io::Model;
use bidirnet::data::Dataset;
use bidirnet::experiments::front_end::{ConvExperiment, FrontEnd, Prepared};
use bidirnet::experiments::Observer;
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::{SparseAeParams, SparseAutoencoder};
use bidirnet::network::stack::StackedNetwork;
use bidirnet::optim::{OptimizerConfig, OptimizerKind, Progress};
use bidirnet::training::features::FeaturesConfig;
use bidirnet::training::train::{
    train_autoencoder as lib_train_autoencoder, StageReport, TrainConfig, TrainObserver,
};
use ndarray::{Array1, Array2, ArrayView2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

mod conv;
mod experiments;
mod fusion;
mod threads;

// ---------------------------------------------------------------------------------------------
// Errors

/// A library error as a Python exception: file problems `OSError`, a stop `KeyboardInterrupt`
/// (the one Python raised, when there is one), anything else `ValueError`.
pub(crate) fn py_err(e: anyhow::Error, pending: Option<PyErr>) -> PyErr {
    let msg = bidirnet::experiments::one_line(&e);
    let kind = e.chain().find_map(|c| c.downcast_ref::<bidirnet::Error>());
    match kind {
        Some(bidirnet::Error::Interrupted(_)) => {
            pending.unwrap_or_else(|| PyKeyboardInterrupt::new_err(msg))
        }
        Some(bidirnet::Error::Io { .. }) | Some(bidirnet::Error::Format { .. }) => {
            PyOSError::new_err(msg)
        }
        _ if e
            .chain()
            .any(|c| c.downcast_ref::<std::io::Error>().is_some()) =>
        {
            PyOSError::new_err(msg)
        }
        _ => PyValueError::new_err(msg),
    }
}

/// The outcome of work run by [`threads::run_interruptible`]: its value, or its error (for a
/// stop, the exception Python raised). An exception raised while the work finished anyway
/// is raised too: a Ctrl-C is never lost.
pub(crate) fn finish<T>(result: anyhow::Result<T>, raised: Option<PyErr>) -> PyResult<T> {
    match (result, raised) {
        (Ok(_), Some(e)) => Err(e),
        (Ok(v), None) => Ok(v),
        (Err(e), raised) => Err(py_err(e, raised)),
    }
}

pub(crate) fn lib_err(e: bidirnet::Error) -> PyErr {
    py_err(e.into(), None)
}

pub(crate) fn value_err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

// ---------------------------------------------------------------------------------------------
// numpy in

/// A 2-D float32 matrix from numpy: borrowed when it is C-ordered float32, else converted.
pub(crate) enum Matrix<'py> {
    Borrowed(PyReadonlyArray2<'py, f32>),
    Owned(Array2<f32>),
}

impl Matrix<'_> {
    pub(crate) fn view(&self) -> ArrayView2<'_, f32> {
        match self {
            Matrix::Borrowed(a) => a.as_array(),
            Matrix::Owned(a) => a.view(),
        }
    }
}

pub(crate) fn matrix<'py>(x: &Bound<'py, PyAny>) -> PyResult<Matrix<'py>> {
    if let Ok(a) = x.cast::<PyArray2<f32>>() {
        if a.is_c_contiguous() {
            return Ok(Matrix::Borrowed(a.readonly()));
        }
        return Ok(Matrix::Owned(
            a.readonly().as_array().as_standard_layout().into_owned(),
        ));
    }
    if let Ok(a) = x.cast::<PyArray2<f64>>() {
        let a = a.readonly();
        let a = a.as_array();
        check_f32_range(a)?;
        return Ok(Matrix::Owned(a.mapv(|v| v as f32)));
    }
    Err(value_err(
        "expected a 2-D numpy array of float32 or float64",
    ))
}

/// Refuses a finite float64 value that float32 cannot hold (it would become ±inf, and the
/// probabilities NaN): the library computes in float32.
fn check_f32_range(a: ArrayView2<f64>) -> PyResult<()> {
    let beyond = a
        .indexed_iter()
        .find(|(_, &v)| v.is_finite() && (v as f32).is_infinite());
    match beyond {
        None => Ok(()),
        Some(((row, col), v)) => Err(value_err(format!(
            "invalid input: the value {v:e} (row {row}, column {col}) is beyond float32's \
             range (±{:e}); the library computes in float32",
            f32::MAX
        ))),
    }
}

// ---------------------------------------------------------------------------------------------
// Progress, Ctrl-C

/// Progress for Python (printed through Python's `print`, so notebooks show it) and Ctrl-C:
/// the thread that called waits for the work and runs Python's signal handlers every 100 ms
/// ([`threads::run_interruptible`]); the observer stops the work, between two optimizer
/// iterations, once they raised.
pub(crate) struct PyObserver {
    verbose: bool,
    network: String,
    last_print: Instant,
    pub(crate) stop: Arc<AtomicBool>,
}

impl PyObserver {
    pub(crate) fn new(verbose: bool) -> Self {
        Self {
            verbose,
            network: String::new(),
            last_print: Instant::now(),
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
    fn say(&mut self, text: &str) {
        if !self.verbose {
            return;
        }
        let text = if self.network.is_empty() {
            text.to_string()
        } else {
            format!("{} {text}", self.network)
        };
        Python::attach(|py| {
            let print = py.import("builtins").and_then(|b| b.getattr("print"));
            if let Ok(print) = print {
                let kw = PyDict::new(py);
                let _ = kw.set_item("flush", true);
                let _ = print.call((text,), Some(&kw));
            }
        });
    }
}

impl TrainObserver for PyObserver {
    fn stage_start(&mut self, stage: &str, max_iterations: usize) {
        self.say(&format!("{stage}: up to {max_iterations} iterations"));
        self.last_print = Instant::now();
    }
    fn iteration(&mut self, stage: &str, p: &Progress) {
        if self.verbose && self.last_print.elapsed() >= Duration::from_secs(1) {
            self.last_print = Instant::now();
            self.say(&format!(
                "{stage}: iteration {}/{}, loss {:.6}",
                p.iteration, p.max_iterations, p.cost
            ));
        }
    }
    fn stage_end(&mut self, stage: &str, r: &StageReport) {
        self.say(&format!(
            "{stage}: {} iterations, loss {:.6} ({:.2} s)",
            r.optimization.iterations, r.optimization.final_cost, r.seconds
        ));
    }
    fn interrupted(&mut self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

impl Observer for PyObserver {
    fn network(&mut self, network: &str) {
        self.network = network.to_string();
    }
    fn note(&mut self, text: &str) {
        self.say(text);
    }
}

// ---------------------------------------------------------------------------------------------
// Configs from MATLAB's option names (as the CLI's `bidirnet train`)

fn transfer(name: &str) -> PyResult<Transfer> {
    name.parse::<Transfer>().map_err(value_err)
}

fn optimizer(name: &str) -> PyResult<OptimizerKind> {
    name.parse::<OptimizerKind>().map_err(lib_err)
}

/// `bidirnet train`'s config from its options.
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (hidden_sizes, sparsity_proportion, sparsity_regularization, l2_weight_regularization, softmax_l2, decoder_transfer_function, optimizer_name, max_epochs, finetune_epochs))]
fn train_config_json(
    hidden_sizes: Vec<usize>,
    sparsity_proportion: f64,
    sparsity_regularization: f64,
    l2_weight_regularization: f64,
    softmax_l2: f64,
    decoder_transfer_function: &str,
    optimizer_name: &str,
    max_epochs: usize,
    finetune_epochs: usize,
) -> PyResult<String> {
    let cfg = train_config(
        hidden_sizes,
        sparsity_proportion,
        sparsity_regularization,
        l2_weight_regularization,
        softmax_l2,
        decoder_transfer_function,
        optimizer_name,
        max_epochs,
        finetune_epochs,
    )?;
    serde_json::to_string(&cfg).map_err(|e| value_err(e.to_string()))
}

#[allow(clippy::too_many_arguments)]
fn train_config(
    hidden_sizes: Vec<usize>,
    sparsity_proportion: f64,
    sparsity_regularization: f64,
    l2_weight_regularization: f64,
    softmax_l2: f64,
    decoder: &str,
    optimizer_name: &str,
    max_epochs: usize,
    finetune_epochs: usize,
) -> PyResult<TrainConfig> {
    let kind = optimizer(optimizer_name)?;
    // The library would name its own key (`pretrain.max_iterations`).
    check_epochs(max_epochs)?;
    let mut cfg = TrainConfig {
        hidden_sizes,
        sparsity_target: sparsity_proportion,
        sparsity_weight: sparsity_regularization,
        weight_decay: l2_weight_regularization,
        decoder: transfer(decoder)?,
        softmax_weight_decay: softmax_l2,
        ..TrainConfig::default()
    };
    for (opt, iters) in [
        (&mut cfg.pretrain, max_epochs),
        (&mut cfg.softmax, max_epochs),
        (&mut cfg.finetune, finetune_epochs),
    ] {
        opt.kind = kind;
        opt.max_iterations = iters;
    }
    // The estimators are stacked networks: the library's softmax-only head (no hidden layer,
    // `train --config` on fixed features) is not one of them.
    if cfg.hidden_sizes.is_empty() {
        return Err(value_err(
            "invalid parameter: at least one hidden layer is needed",
        ));
    }
    cfg.validate().map_err(lib_err)?;
    Ok(cfg)
}

/// `max_epochs` of either estimator: a stage that must run cannot run 0 iterations.
fn check_epochs(max_epochs: usize) -> PyResult<()> {
    if max_epochs == 0 {
        return Err(value_err(
            "invalid parameter: max_epochs must be ≥ 1 (an untrained stage), got 0",
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// One sparse auto-encoder

/// A trained sparse auto-encoder (float32): H = σ(X W₁ᵀ + b₁), X̂ = f(H W₂ᵀ + b₂).
#[pyclass(module = "bidirnet._native", frozen)]
struct Autoencoder {
    inner: SparseAutoencoder<f32>,
}

#[pymethods]
impl Autoencoder {
    /// An auto-encoder from its weights: w1 (h, v), b1 (h,), w2 (v, h), b2 (v,).
    #[new]
    fn new(
        w1: PyReadonlyArray2<'_, f32>,
        b1: PyReadonlyArray1<'_, f32>,
        w2: PyReadonlyArray2<'_, f32>,
        b2: PyReadonlyArray1<'_, f32>,
        decoder: &str,
    ) -> PyResult<Self> {
        let (w1, b1, w2, b2) = (
            w1.as_array().to_owned(),
            b1.as_array().to_owned(),
            w2.as_array().to_owned(),
            b2.as_array().to_owned(),
        );
        let (h, v) = w1.dim();
        if b1.len() != h || w2.dim() != (v, h) || b2.len() != v {
            return Err(value_err(format!(
                "shape mismatch: w1 {:?}, b1 {}, w2 {:?}, b2 {}",
                (h, v),
                b1.len(),
                w2.dim(),
                b2.len()
            )));
        }
        Ok(Self {
            inner: SparseAutoencoder {
                w1,
                b1,
                w2,
                b2,
                decoder: transfer(decoder)?,
            },
        })
    }
    #[getter]
    fn w1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.inner.w1.clone().into_pyarray(py)
    }
    #[getter]
    fn b1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.b1.clone().into_pyarray(py)
    }
    #[getter]
    fn w2<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.inner.w2.clone().into_pyarray(py)
    }
    #[getter]
    fn b2<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.b2.clone().into_pyarray(py)
    }
    #[getter]
    fn decoder(&self) -> &'static str {
        self.inner.decoder.name()
    }
    /// H = σ(X W₁ᵀ + b₁), on `n_threads` threads (None: the process's limit).
    #[pyo3(signature = (x, n_threads=None))]
    fn encode<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let x = matrix(x)?;
        check_cols(x.view().ncols(), self.inner.visible_size())?;
        let v = x.view();
        let (h, _) = threads::run(py, n_threads, || self.inner.encode(v))?;
        Ok(h.into_pyarray(py))
    }
    /// X̂ = f(H W₂ᵀ + b₂), on `n_threads` threads (None: the process's limit).
    #[pyo3(signature = (h, n_threads=None))]
    fn decode<'py>(
        &self,
        py: Python<'py>,
        h: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let h = matrix(h)?;
        check_cols(h.view().ncols(), self.inner.hidden_size())?;
        let v = h.view();
        let (x, _) = threads::run(py, n_threads, || self.inner.decode(v))?;
        Ok(x.into_pyarray(py))
    }
}

pub(crate) fn check_cols(got: usize, expected: usize) -> PyResult<()> {
    if got != expected {
        return Err(value_err(format!(
            "shape mismatch: inputs have {got} values but the model expects {expected}"
        )));
    }
    Ok(())
}

/// Trains one sparse auto-encoder on the rows of x (`bidirnet::training::train::train_autoencoder`)
/// on `n_threads` threads (None: the process's limit); returns it with its stage report as
/// JSON and the number of threads it ran on.
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (x, hidden_size, sparsity_proportion, sparsity_regularization, l2_weight_regularization, decoder_transfer_function, optimizer_name, max_epochs, seed, verbose, n_threads=None))]
fn train_autoencoder(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    hidden_size: usize,
    sparsity_proportion: f64,
    sparsity_regularization: f64,
    l2_weight_regularization: f64,
    decoder_transfer_function: &str,
    optimizer_name: &str,
    max_epochs: usize,
    seed: u64,
    verbose: bool,
    n_threads: Option<usize>,
) -> PyResult<(Autoencoder, String, usize)> {
    let params = SparseAeParams {
        hidden_size,
        sparsity_target: sparsity_proportion,
        sparsity_weight: sparsity_regularization,
        weight_decay: l2_weight_regularization,
        decoder: transfer(decoder_transfer_function)?,
    };
    params.validate().map_err(lib_err)?;
    check_epochs(max_epochs)?;
    let opt = OptimizerConfig {
        kind: optimizer(optimizer_name)?,
        max_iterations: max_epochs,
        ..OptimizerConfig::default()
    };
    opt.validate().map_err(lib_err)?;
    let x = matrix(x)?;
    let v = x.view();
    let mut obs = PyObserver::new(verbose);
    let stop = obs.stop.clone();
    let (result, threads, raised) = threads::run_interruptible(py, n_threads, &stop, || {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        lib_train_autoencoder(v, &params, &opt, "autoencoder", &mut rng, &mut obs)
    })?;
    let (ae, report) = finish(result.map_err(anyhow::Error::from), raised)?;
    let json = serde_json::to_string(&report).map_err(|e| value_err(e.to_string()))?;
    Ok((Autoencoder { inner: ae }, json, threads))
}

// ---------------------------------------------------------------------------------------------
// Stacked networks and model directories

/// A trained stacked network with its description: the CLI's model directory in memory.
#[pyclass(module = "bidirnet._native", frozen)]
struct StackedModel {
    inner: Model<f32>,
}

impl StackedModel {
    /// `f` on the network's inputs for the raw rows `x` (checked against the model's raw input
    /// length; through the model's features, if any), without the GIL, on `n_threads`.
    fn on_inputs<T: Send>(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        n_threads: Option<usize>,
        f: impl FnOnce(&StackedNetwork<f32>, ArrayView2<f32>) -> T + Send,
    ) -> PyResult<T> {
        let x = matrix(x)?;
        check_cols(x.view().ncols(), self.inner.raw_input_len())?;
        let v = x.view();
        let (out, _) = threads::run(py, n_threads, || {
            f(&self.inner.network, self.inner.inputs(v).view())
        })?;
        Ok(out)
    }
}

#[pymethods]
impl StackedModel {
    /// Loads a model directory (`model.safetensors`), as `bidirnet eval --model DIR`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: Model::load(&path).map_err(lib_err)?,
        })
    }
    /// Writes the model directory (`model.safetensors` and `model.json`), atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(lib_err)
    }
    /// The bytes of `model.safetensors` (for pickling).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let (bytes, _) = self
            .inner
            .to_bytes(Path::new("<pickle>"))
            .map_err(lib_err)?;
        Ok(PyBytes::new(py, &bytes))
    }
    /// A model from the bytes of a `model.safetensors`.
    #[staticmethod]
    fn from_bytes(bytes: &[u8]) -> PyResult<Self> {
        Ok(Self {
            inner: Model::from_safetensors(bytes, Path::new("<pickle>")).map_err(lib_err)?,
        })
    }
    #[getter]
    fn class_names(&self) -> Vec<String> {
        self.inner.class_names.clone()
    }
    /// The length of a raw input row (the image's for a model with convolutional features).
    #[getter]
    fn input_size(&self) -> usize {
        self.inner.raw_input_len()
    }
    /// Whether convolutional features stand between the raw rows and the network.
    #[getter]
    fn has_conv_features(&self) -> bool {
        self.inner.features.is_some()
    }
    /// The `training` record of the description (seed and config) as JSON.
    #[getter]
    fn training_json(&self) -> String {
        self.inner.training.to_string()
    }
    /// The preprocessing: (kind, image height, image width, channels).
    #[getter]
    fn preprocessing(&self) -> (String, Option<usize>, Option<usize>, usize) {
        let p = &self.inner.preprocessing;
        (p.kind.clone(), p.image_height, p.image_width, p.channels())
    }
    /// The auto-encoders, in order.
    #[getter]
    fn autoencoders(&self) -> Vec<Autoencoder> {
        self.inner
            .network
            .autoencoders
            .iter()
            .map(|a| Autoencoder { inner: a.clone() })
            .collect()
    }
    /// The softmax head (W (k, h_L), b (k,)).
    #[getter]
    fn softmax<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>) {
        let s = &self.inner.network.softmax;
        (s.w.clone().into_pyarray(py), s.b.clone().into_pyarray(py))
    }
    /// The class probabilities, one row per input: softmax(W h_L(x) + b).
    #[pyo3(signature = (x, n_threads=None))]
    fn predict_proba<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let p = self.on_inputs(py, x, n_threads, |net, v| net.predict_proba(v))?;
        Ok(p.into_pyarray(py))
    }
    /// The class indices (into `class_names`) of the most probable classes.
    #[pyo3(signature = (x, n_threads=None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let p = self.on_inputs(py, x, n_threads, |net, v| net.predict(v))?;
        Ok(Array1::from_iter(p.into_iter().map(|c| c as i64)).into_pyarray(py))
    }
    /// The last hidden features h_L(x).
    #[pyo3(signature = (x, n_threads=None))]
    fn features<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let f = self.on_inputs(py, x, n_threads, |net, v| net.features(v))?;
        Ok(f.into_pyarray(py))
    }
}

/// Trains a stacked network as `bidirnet train` does
/// (`bidirnet::experiments::trained::train_and_evaluate`): greedy pre-training, softmax head,
/// fine-tuning, evaluated on (x_test, y_test) before and after fine-tuning when given.
/// Runs on `n_threads` threads (None: the process's limit). Returns the model,
/// `report.json`'s text and the number of threads it ran on.
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (x, labels, class_names, config_json, seed, image_shape=None, x_test=None, y_test=None, verbose=false, front_end_json=None, conv_params_json=None, decoder=None, n_threads=None))]
fn train_classifier(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    labels: Vec<usize>,
    class_names: Vec<String>,
    config_json: &str,
    seed: u64,
    image_shape: Option<Vec<usize>>,
    x_test: Option<&Bound<'_, PyAny>>,
    y_test: Option<Vec<usize>>,
    verbose: bool,
    front_end_json: Option<&str>,
    conv_params_json: Option<&str>,
    decoder: Option<&str>,
    n_threads: Option<usize>,
) -> PyResult<(StackedModel, String, usize)> {
    let mut cfg: TrainConfig =
        serde_json::from_str(config_json).map_err(|e| value_err(format!("invalid config: {e}")))?;
    let front_end: FrontEnd = match front_end_json {
        Some(j) => {
            serde_json::from_str(j).map_err(|e| value_err(format!("invalid front end: {e}")))?
        }
        None => FrontEnd::default(),
    };
    let mut features = FeaturesConfig::default();
    let applied = front_end
        .apply_to_network(&mut cfg, &mut features)
        .map_err(|e| py_err(e.into(), None))?;
    if let Some(params) = conv_params_json {
        features = with_conv_params(features, params)?;
    }
    if let Some(d) = decoder {
        cfg.decoder = d.parse().map_err(value_err)?;
    }
    if let (Some(c), Some(shape)) = (applied.channels, image_shape.as_deref()) {
        let have = if shape.len() == 3 { shape[2] } else { 1 };
        if have != c {
            return Err(value_err(format!(
                "features_from={:?}: the features are for {c}-channel images, image_shape \
                 {shape:?} has {have} (load_dataset(..., color={}))",
                front_end
                    .features_from
                    .unwrap_or_default()
                    .display()
                    .to_string(),
                if c == 3 { "True" } else { "False" }
            )));
        }
    }
    let image = match image_shape.as_deref() {
        None => None,
        Some(&[h, w]) | Some(&[h, w, 1]) | Some(&[h, w, 3]) => Some((h, w)),
        Some(other) => {
            return Err(value_err(format!(
                "image_shape {other:?} must be (height, width) or (height, width, 1 or 3)"
            )))
        }
    };
    let dataset = |x: &Bound<'_, PyAny>, labels: Vec<usize>| -> PyResult<Dataset<f32>> {
        let m = matrix(x)?;
        let inputs = match m {
            Matrix::Owned(a) => a,
            Matrix::Borrowed(a) => a.as_array().to_owned(),
        };
        let ds = Dataset {
            inputs,
            labels,
            class_names: class_names.clone(),
            image_size: image,
        };
        ds.validate().map_err(lib_err)?;
        Ok(ds)
    };
    let train = dataset(x, labels)?;
    let test = match (x_test, y_test) {
        (Some(x), Some(y)) => Some(dataset(x, y)?),
        (None, None) => None,
        _ => return Err(value_err("x_test and y_test go together")),
    };
    if let Some(shape) = &image_shape {
        let values: usize = shape.iter().product();
        if values != train.n_features() {
            return Err(value_err(format!(
                "image_shape {shape:?} does not match the {} input values",
                train.n_features()
            )));
        }
    }
    let mut obs = PyObserver::new(verbose);
    // The CLI's check (`bidirnet train`), on the labels `y`: one class is a ValueError.
    bidirnet::experiments::check_training_classes(&train, "y", &mut obs)
        .map_err(|e| py_err(e, None))?;
    let stop = obs.stop.clone();
    let (result, threads, raised) = threads::run_interruptible(py, n_threads, &stop, || {
        let features = Prepared::load(&features)?;
        bidirnet::experiments::trained::train_and_evaluate_in_memory_with(
            &train,
            test.as_ref(),
            &cfg,
            &features,
            seed,
            &mut obs,
        )
    })?;
    let trained = finish(result, raised)?;
    let report = serde_json::to_string(&trained.report).map_err(|e| value_err(e.to_string()))?;
    Ok((
        StackedModel {
            inner: trained.model,
        },
        report,
        threads,
    ))
}

/// experiments/conv.toml's front end with `overrides` (a JSON object of its `[features]`
/// keys) applied and checked, and the decoder it gives the network: (features JSON, decoder).
#[pyfunction]
fn conv_features_json(overrides: &str) -> PyResult<(String, String)> {
    let conv = ConvExperiment::builtin().map_err(lib_err)?;
    let features = with_conv_params(conv.features, overrides)?;
    let json = serde_json::to_string(&features).map_err(|e| value_err(e.to_string()))?;
    Ok((json, conv.decoder.name().to_string()))
}

/// The conv front end `features` with `overrides` (a JSON object of its `[features]` keys,
/// the estimator's `conv_params`) applied and checked.
fn with_conv_params(features: FeaturesConfig, overrides: &str) -> PyResult<FeaturesConfig> {
    if features.is_dense() || features.from.is_some() {
        return Err(value_err(
            "conv_params is for features='conv' without features_from",
        ));
    }
    let mut table = serde_json::to_value(&features).map_err(|e| value_err(e.to_string()))?;
    let given: serde_json::Map<String, serde_json::Value> = serde_json::from_str(overrides)
        .map_err(|e| value_err(format!("conv_params must be a dict: {e}")))?;
    for (key, value) in given {
        match table.get_mut(&key) {
            Some(slot) if key != "kind" => *slot = value,
            _ => return Err(value_err(format!("conv_params: unknown key '{key}'"))),
        }
    }
    let features: FeaturesConfig =
        serde_json::from_value(table).map_err(|e| value_err(format!("conv_params: {e}")))?;
    features
        .validate()
        .map_err(|e| value_err(format!("conv_params: {e}")))?;
    Ok(features)
}

/// `bidirnet features --data DATA.. [--config FILE] [--size S] [--gray] [--max-images N]
/// [--conv-features K] [--patches N] [--quick] [--seed S] --out OUT`: patch features learned
/// without labels (`bidirnet::experiments::self_taught::learn_features`), written as a
/// features directory; on `n_threads` threads (None: the process's limit). Returns its
/// `report.json` as text.
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (data, out, config=None, size=None, gray=false, max_images=None, conv_features=None, patches=None, quick=false, seed=None, verbose=false, n_threads=None))]
fn learn_features(
    py: Python<'_>,
    data: Vec<PathBuf>,
    out: PathBuf,
    config: Option<PathBuf>,
    size: Option<usize>,
    gray: bool,
    max_images: Option<usize>,
    conv_features: Option<usize>,
    patches: Option<usize>,
    quick: bool,
    seed: Option<u64>,
    verbose: bool,
    n_threads: Option<usize>,
) -> PyResult<String> {
    use bidirnet::experiments::self_taught::{self as st, FeaturesOptions};
    use bidirnet::experiments::trained::TrainExperiment;
    let options = FeaturesOptions {
        size,
        gray,
        max_images,
        conv_features,
        patches,
        quick,
        seed,
    };
    let mut obs = PyObserver::new(verbose);
    let stop = obs.stop.clone();
    let (result, _, raised) =
        threads::run_interruptible(py, n_threads, &stop, || -> anyhow::Result<String> {
            let exp = match &config {
                Some(p) => bidirnet::experiments::config::read::<TrainExperiment>(p)?,
                None => TrainExperiment::cifar10()?,
            };
            let (_, report) = st::run(&exp, data.clone(), &options, &out, &mut obs)?;
            Ok(serde_json::to_string(&report)?)
        })?;
    finish(result, raised)
}

/// A labelled data set read as the CLI reads `--data` (an image folder or an IDX file, with
/// `--labels`; `color` as `--color`): (X float32 (n, d), y int64, class names, image shape or
/// None); read on `n_threads` threads (None: the process's limit).
#[allow(clippy::type_complexity)]
#[pyfunction]
#[pyo3(signature = (path, labels=None, size=50, color=false, n_threads=None))]
fn load_dataset<'py>(
    py: Python<'py>,
    path: PathBuf,
    labels: Option<PathBuf>,
    size: usize,
    color: bool,
    n_threads: Option<usize>,
) -> PyResult<(
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<i64>>,
    Vec<String>,
    Option<(usize, usize)>,
)> {
    let (ds, _) = threads::run(py, n_threads, || {
        let channels = if color { 3 } else { 1 };
        bidirnet::experiments::load_dataset(&path, labels.as_deref(), size, channels)
    })?;
    let ds = ds.map_err(|e| py_err(e, None))?;
    let y = Array1::from_iter(ds.labels.iter().map(|&c| c as i64));
    Ok((
        ds.inputs.into_pyarray(py),
        y.into_pyarray(py),
        ds.class_names,
        ds.image_size,
    ))
}

/// `classes.json` read and checked by the library's one reader
/// ([`bidirnet::data::classes::read_classes`]): (its dtype, its labels as a list); a file that
/// is not one raises `OSError` (or `ValueError` for an I/O-free refusal) in one line.
#[pyfunction]
fn read_classes(py: Python<'_>, path: PathBuf) -> PyResult<(String, Py<PyAny>)> {
    use bidirnet::data::classes::Labels;
    let r = bidirnet::data::classes::read_classes(&path).map_err(lib_err)?;
    let labels = match r.labels {
        Labels::Int(v) => v.into_pyobject(py)?.into_any().unbind(),
        Labels::UInt(v) => v.into_pyobject(py)?.into_any().unbind(),
        Labels::Bool(v) => v.into_pyobject(py)?.into_any().unbind(),
        Labels::Float(v) => v.into_pyobject(py)?.into_any().unbind(),
        Labels::Text(v) => v.into_pyobject(py)?.into_any().unbind(),
    };
    Ok((r.dtype, labels))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    threads::size_matmul_pool();
    m.add_class::<Autoencoder>()?;
    m.add_class::<StackedModel>()?;
    m.add_function(wrap_pyfunction!(train_autoencoder, m)?)?;
    m.add_function(wrap_pyfunction!(conv_features_json, m)?)?;
    m.add_function(wrap_pyfunction!(train_classifier, m)?)?;
    m.add_function(wrap_pyfunction!(train_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(learn_features, m)?)?;
    m.add_function(wrap_pyfunction!(read_classes, m)?)?;
    conv::register(m)?;
    fusion::register(m)?;
    experiments::register(m)?;
    threads::register(m)?;
    Ok(())
}
