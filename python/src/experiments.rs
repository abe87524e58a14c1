//! The localizer, the synthetic data and the experiments from Python: the randomized block
//! localizer (`bidirnet::vision::localize`), the proof of concept's shapes and patterns (the
//! `synth` crate) and whole experiments (`bidirnet::experiments`), each as the CLI runs it.

use crate::{finish, lib_err, threads, value_err, PyObserver, StackedModel};
use bidirnet::experiments::front_end::FrontEnd;
use bidirnet::experiments::office::OfficeExperiment;
use bidirnet::experiments::office::{self, OfficeInputs};
use bidirnet::experiments::poc::PocExperiment;
use bidirnet::experiments::{poc, reproduce, RunOptions};
use bidirnet::vision::localize::{localize as lib_localize, LocalizerConfig};
use ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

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
                    let front_end = FrontEnd {
                        features_from: features_from.clone(),
                        ..FrontEnd::default()
                    };
                    exp.apply_front_end(&front_end, quick)?;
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
    m.add_function(wrap_pyfunction!(localize, m)?)?;
    m.add_function(wrap_pyfunction!(poc_data, m)?)?;
    m.add_function(wrap_pyfunction!(run_experiment, m)?)?;
    Ok(())
}
