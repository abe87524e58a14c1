//! The rest of the toolkit from Python: the association and fusion of the thesis
//! (Algorithms 1 and 2, `bidirnet::fusion::bam::Association`), Kosko's BAM
//! (`bidirnet::fusion::bam::Bam`), the randomized block localizer
//! (`bidirnet::vision::localize`), the synthetic proof-of-concept data (the `synth` crate)
//! and the experiments (`bidirnet::experiments`).

use crate::{finish, lib_err, threads, value_err, PyObserver, StackedModel};
use bidirnet::experiments::config::{OfficeExperiment, PocExperiment};
use bidirnet::experiments::office::{self, OfficeInputs};
use bidirnet::experiments::self_taught::borrow_features;
use bidirnet::experiments::{poc, reproduce, RunOptions};
use bidirnet::fusion::bam::{Association as LibAssociation, Bam as LibBam};
use bidirnet::vision::localize::{localize as lib_localize, LocalizerConfig};
use ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn rows_f64(a: &PyReadonlyArray2<'_, f64>) -> ndarray::Array2<f64> {
    a.as_array().to_owned()
}

/// The association between S scenes and O objects learnt by Algorithm 1, and its fusion
/// (Algorithm 2).
#[pyclass(module = "bidirnet._native", frozen)]
struct Association {
    inner: LibAssociation,
}

#[pymethods]
impl Association {
    /// Algorithm 1 on samples with one scene label and a set of object labels each.
    #[staticmethod]
    fn from_labels(
        scenes: Vec<usize>,
        objects: Vec<Vec<usize>>,
        n_scenes: usize,
        n_objects: usize,
    ) -> PyResult<Self> {
        Ok(Self {
            inner: LibAssociation::from_labels(&scenes, &objects, n_scenes, n_objects)
                .map_err(lib_err)?,
        })
    }
    /// Algorithm 1 on pairs: sample i pairs left[i] (the scene role) with right[i].
    #[staticmethod]
    fn from_pairs(
        left: Vec<usize>,
        right: Vec<usize>,
        n_left: usize,
        n_right: usize,
    ) -> PyResult<Self> {
        Ok(Self {
            inner: LibAssociation::from_pairs(&left, &right, n_left, n_right).map_err(lib_err)?,
        })
    }
    /// Reads an association written by `save_json` (or the CLI).
    #[staticmethod]
    fn load_json(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: LibAssociation::load_json(&path).map_err(lib_err)?,
        })
    }
    fn save_json(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save_json(&path).map_err(lib_err)
    }
    /// The same samples with the roles swapped (objects become the scenes).
    fn transposed(&self) -> Self {
        Self {
            inner: self.inner.transposed(),
        }
    }
    fn with_names(&self, scene_names: Vec<String>, object_names: Vec<String>) -> PyResult<Self> {
        Ok(Self {
            inner: self
                .inner
                .clone()
                .with_names(scene_names, object_names)
                .map_err(lib_err)?,
        })
    }
    #[getter]
    fn m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.m.clone().into_pyarray(py)
    }
    #[getter]
    fn m1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.m1.clone().into_pyarray(py)
    }
    #[getter]
    fn m2<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.m2.clone().into_pyarray(py)
    }
    #[getter]
    fn m3(&self) -> Vec<usize> {
        self.inner.m3.clone()
    }
    #[getter]
    fn scene_names(&self) -> Vec<String> {
        self.inner.scene_names.clone()
    }
    #[getter]
    fn object_names(&self) -> Vec<String> {
        self.inner.object_names.clone()
    }
    /// Algorithm 2's fused scores of every row: (n, S), -inf outside the top_k candidates.
    fn fuse_scores<'py>(
        &self,
        py: Python<'py>,
        pred_s: PyReadonlyArray2<'py, f64>,
        pred_o: PyReadonlyArray2<'py, f64>,
        top_k: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (s, o) = (rows_f64(&pred_s), rows_f64(&pred_o));
        if s.nrows() != o.nrows() {
            return Err(value_err(format!(
                "shape mismatch: {} rows of pred_s, {} of pred_o",
                s.nrows(),
                o.nrows()
            )));
        }
        let mut out = Array2::<f64>::zeros((s.nrows(), self.inner.n_scenes()));
        for (i, (rs, ro)) in s.rows().into_iter().zip(o.rows()).enumerate() {
            let scores = self.inner.fuse_scores(rs, ro, top_k).map_err(lib_err)?;
            out.row_mut(i).assign(&Array1::from(scores));
        }
        Ok(out.into_pyarray(py))
    }
    /// Algorithm 2 (Case 2) on every row: the fused scene index.
    fn fuse<'py>(
        &self,
        py: Python<'py>,
        pred_s: PyReadonlyArray2<'py, f64>,
        pred_o: PyReadonlyArray2<'py, f64>,
        top_k: usize,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let r = self
            .inner
            .fuse_batch(pred_s.as_array(), pred_o.as_array(), top_k)
            .map_err(lib_err)?;
        Ok(Array1::from_iter(r.into_iter().map(|c| c as i64)).into_pyarray(py))
    }
    /// Case 1 on every row: argmax_s (M · normalized(pred_o))(s).
    fn predict_from_objects<'py>(
        &self,
        py: Python<'py>,
        pred_o: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let r = self
            .inner
            .predict_from_objects_batch(pred_o.as_array())
            .map_err(lib_err)?;
        Ok(Array1::from_iter(r.into_iter().map(|c| c as i64)).into_pyarray(py))
    }
}

/// Kosko's bidirectional associative memory, M = Σ aᵢᵀ bᵢ over bipolar patterns.
#[pyclass(module = "bidirnet._native", frozen)]
struct Bam {
    inner: LibBam,
}

fn bits(a: &PyReadonlyArray2<'_, u8>) -> Array2<u8> {
    a.as_array().to_owned()
}

#[pymethods]
impl Bam {
    /// Stores the pairs (a[i], b[i]) of binary (0/1) patterns, one per row.
    #[new]
    fn new(a: PyReadonlyArray2<'_, u8>, b: PyReadonlyArray2<'_, u8>) -> PyResult<Self> {
        Ok(Self {
            inner: LibBam::train(&bits(&a), &bits(&b)).map_err(lib_err)?,
        })
    }
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.matrix().clone().into_pyarray(py)
    }
    /// Recalls the stable pair from a bipolar (±1) a: (a, b, rounds).
    fn recall_pair(&self, a: Vec<i8>) -> PyResult<(Vec<i8>, Vec<i8>, usize)> {
        self.inner.recall_pair(&a).map_err(lib_err)
    }
    /// Recalls the stable pair from a bipolar (±1) b: (a, b, rounds).
    fn recall_pair_from_b(&self, b: Vec<i8>) -> PyResult<(Vec<i8>, Vec<i8>, usize)> {
        self.inner.recall_pair_from_b(&b).map_err(lib_err)
    }
    /// E(a, b) = -a M bᵀ.
    fn energy(&self, a: Vec<i8>, b: Vec<i8>) -> PyResult<f64> {
        self.inner.energy(&a, &b).map_err(lib_err)
    }
}

/// The randomized block localizer (section 4.2) on a grayscale uint8 scene (H, W):
/// the detection as JSON; on `n_threads` threads (None: the process's limit).
#[pyfunction]
#[pyo3(signature = (model, scene, input_side, config_json, seed, n_threads=None))]
fn localize(
    py: Python<'_>,
    model: &StackedModel,
    scene: PyReadonlyArray2<'_, u8>,
    input_side: usize,
    config_json: &str,
    seed: u64,
    n_threads: Option<usize>,
) -> PyResult<String> {
    let cfg: LocalizerConfig = serde_json::from_str(config_json)
        .map_err(|e| value_err(format!("invalid localizer config: {e}")))?;
    let a = scene.as_array();
    let (h, w) = a.dim();
    let raw: Vec<u8> = a.iter().copied().collect();
    let img = image::GrayImage::from_raw(w as u32, h as u32, raw)
        .ok_or_else(|| value_err("the scene must be a 2-D uint8 array"))?;
    let net = &model.inner.network;
    let (det, _) = threads::run(py, n_threads, || {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        lib_localize(net, &img, input_side, &cfg, &mut rng)
    })?;
    let det = det.map_err(lib_err)?;
    serde_json::to_string(&det).map_err(|e| value_err(e.to_string()))
}

/// The proof of concept's data (the `synth` crate, `generate_poc_seeded`) from a `PocConfig`
/// as JSON ("" for the default): {set: (images uint8 (n, size, size), labels int64)} for
/// shapes_train, shapes_test, patterns_train, patterns_test.
#[allow(clippy::type_complexity)]
#[pyfunction]
#[pyo3(signature = (config_json, seed))]
fn poc_data<'py>(
    py: Python<'py>,
    config_json: &str,
    seed: u64,
) -> PyResult<Vec<(String, Bound<'py, PyArray3<u8>>, Bound<'py, PyArray1<i64>>)>> {
    let cfg: synth::PocConfig = if config_json.is_empty() {
        synth::PocConfig::default()
    } else {
        serde_json::from_str(config_json)
            .map_err(|e| value_err(format!("invalid PocConfig: {e}")))?
    };
    let data = py
        .detach(|| synth::generate_poc_seeded(&cfg, seed))
        .map_err(|e| value_err(e.to_string()))?;
    let s = cfg.size as usize;
    let mut out = Vec::new();
    for (kind, split, samples) in data.sets() {
        let mut pixels = Vec::with_capacity(samples.len() * s * s);
        for x in samples {
            pixels.extend_from_slice(x.image.as_raw());
        }
        let images = Array3::from_shape_vec((samples.len(), s, s), pixels)
            .map_err(|e| value_err(e.to_string()))?;
        let labels = Array1::from_iter(samples.iter().map(|x| x.label as i64));
        let name = format!("{}_{split}", format!("{kind:?}").to_lowercase());
        out.push((name, images.into_pyarray(py), labels.into_pyarray(py)));
    }
    Ok(out)
}

/// Runs an experiment of the library ("poc" with test 1 or 2; "office" on the built-in
/// objects, its classifier on the borrowed features of `features_from` when given; or
/// "reproduce", its self-taught row on `cifar`, by default the CLI's) into `out`, as the
/// CLI's sub-command does, on `n_threads` threads (None: the process's limit); returns its
/// summary as JSON.
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (name, out, quick=false, seed=None, test=1, verbose=false, n_threads=None, features_from=None, cifar=None, no_cifar=false))]
fn run_experiment(
    py: Python<'_>,
    name: &str,
    out: PathBuf,
    quick: bool,
    seed: Option<u64>,
    test: u32,
    verbose: bool,
    n_threads: Option<usize>,
    features_from: Option<PathBuf>,
    cifar: Option<PathBuf>,
    no_cifar: bool,
) -> PyResult<String> {
    if !["poc", "office", "reproduce"].contains(&name) {
        return Err(value_err(format!(
            "unknown experiment {name:?} (expected poc, office or reproduce)"
        )));
    }
    if features_from.is_some() && name != "office" {
        return Err(value_err(format!(
            "features_from: {name} does not borrow features (office does, as `bidirnet office \
             --features-from`; reproduce's self-taught row learns its own: cifar=)"
        )));
    }
    if (cifar.is_some() || no_cifar) && name != "reproduce" {
        return Err(value_err(format!(
            "cifar: only reproduce has a self-taught row, not {name}"
        )));
    }
    let mut obs = PyObserver::new(verbose);
    let stop = obs.stop.clone();
    let (result, _, raised) =
        threads::run_interruptible(py, n_threads, &stop, || -> anyhow::Result<String> {
            match name {
                "poc" => {
                    let exp = PocExperiment::builtin(test)?;
                    let exp = if quick { exp.quick() } else { exp };
                    let opts = RunOptions {
                        seed: seed.unwrap_or(exp.seed),
                        quick,
                        out: out.clone(),
                        checkpoints: Default::default(),
                    };
                    let s = poc::run(&exp, &opts, &mut obs)?;
                    Ok(serde_json::to_string(&s)?)
                }
                "office" => {
                    let mut exp = OfficeExperiment::builtin()?;
                    if quick {
                        exp = exp.quick();
                    }
                    if let Some(dir) = &features_from {
                        let channels = borrow_features(dir, &mut exp.network, &mut exp.features)?;
                        exp.data.color = channels == 3;
                    }
                    bidirnet::io::prepare_out(&out, &[])?;
                    let opts = RunOptions {
                        seed: seed.unwrap_or(exp.seed),
                        quick,
                        out: out.clone(),
                        checkpoints: Default::default(),
                    };
                    let inputs = OfficeInputs::builtin(true);
                    let s = office::run(&exp, &inputs, &opts, &mut obs)?;
                    let summary = serde_json::json!({
                        "table1": s.table,
                        "localizer": s.localizer,
                        "seconds": s.seconds,
                    });
                    Ok(summary.to_string())
                }
                _ => {
                    let cifar = match no_cifar {
                        true => None,
                        false => reproduce::cifar_folder(cifar.as_deref(), quick),
                    };
                    let r =
                        reproduce::run_with_cifar(seed, quick, cifar.as_deref(), &out, &mut obs)?;
                    Ok(serde_json::to_string(&r)?)
                }
            }
        })?;
    finish(result, raised)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Association>()?;
    m.add_class::<Bam>()?;
    m.add_function(wrap_pyfunction!(localize, m)?)?;
    m.add_function(wrap_pyfunction!(poc_data, m)?)?;
    m.add_function(wrap_pyfunction!(run_experiment, m)?)?;
    Ok(())
}
