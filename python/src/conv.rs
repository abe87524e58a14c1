//! `ConvTransform`: the pooled, standardized convolutional features of a features directory
//! (`bidirnet features --out`) for `bidirnet.ConvFeatures`. Fitted on a task's images
//! ([`PatchFeatures::fit`]: the mean and σ of each pooled feature), or rebuilt from a fit's
//! statistics ([`PatchFeatures::with_standardization`]) where it runs, a cluster's worker
//! say. Each image is encoded on its own, so that any split of the rows into chunks gives the
//! same bits as one call.

use crate::threads;
use crate::{check_cols, lib_err, matrix, value_err};
use bidirnet::network::conv::ConvFeatures;
use bidirnet::training::self_taught::PatchFeatures;
use bidirnet::training::train::Silent;
use ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A fitted transform of `height` × `width` images through a features directory's filters.
#[pyclass(module = "bidirnet._native", frozen)]
pub(crate) struct ConvTransform {
    inner: ConvFeatures,
    /// The sha256 of the directory's `features.safetensors` (what the statistics belong to).
    sha256: String,
}

/// The features of `dir`, with their sha256.
fn load(dir: &std::path::Path) -> PyResult<(PatchFeatures, String)> {
    let b = PatchFeatures::load(dir).map_err(lib_err)?;
    Ok((b.features, b.sha256))
}

#[pymethods]
impl ConvTransform {
    /// Fits the standardization on `images` ((n, height·width·c) values in [0, 1]) on
    /// `n_threads` threads; returns the transform and the images' features.
    #[staticmethod]
    #[pyo3(signature = (features_dir, images, height, width, n_threads=None))]
    fn fit<'py>(
        py: Python<'py>,
        features_dir: PathBuf,
        images: &Bound<'py, PyAny>,
        height: usize,
        width: usize,
        n_threads: Option<usize>,
    ) -> PyResult<(Self, Bound<'py, PyArray2<f32>>)> {
        let (features, sha256) = load(&features_dir)?;
        let x = matrix(images)?;
        let v = x.view();
        let (fitted, _) = threads::run(py, n_threads, || {
            features.fit(v, (height, width), &mut Silent)
        })?;
        let fitted = fitted.map_err(lib_err)?;
        let out = fitted.train_features.into_pyarray(py);
        let inner = fitted.features;
        Ok((Self { inner, sha256 }, out))
    }

    /// The transform a fit gave, from its statistics (`feature_mean`, `feature_std`) and the
    /// sha256 of the features file it was fitted with (refused when the directory changed).
    #[staticmethod]
    fn rebuild(
        features_dir: PathBuf,
        height: usize,
        width: usize,
        feature_mean: PyReadonlyArray1<f32>,
        feature_std: PyReadonlyArray1<f32>,
        sha256: String,
    ) -> PyResult<Self> {
        let (features, found) = load(&features_dir)?;
        if found != sha256 {
            return Err(value_err(format!(
                "{}: the features changed since the transform was fitted (sha256 {found}, \
                 fitted with {sha256})",
                features_dir.display()
            )));
        }
        let mean = Array1::from(feature_mean.as_array().to_vec());
        let std = Array1::from(feature_std.as_array().to_vec());
        let inner = features
            .with_standardization((height, width), mean, std)
            .map_err(lib_err)?;
        Ok(Self { inner, sha256 })
    }

    /// The standardized pooled features of `images`, one row each, on `n_threads` threads.
    #[pyo3(signature = (images, n_threads=None))]
    fn transform<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        n_threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let x = matrix(images)?;
        check_cols(x.view().ncols(), self.inner.geometry.input_len())?;
        let v = x.view();
        let (out, _) = threads::run(py, n_threads, || self.inner.transform(v))?;
        Ok(out.into_pyarray(py))
    }

    /// The mean of each pooled feature over the images it was fitted on.
    #[getter]
    fn feature_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.parts.feature_mean.clone().into_pyarray(py)
    }

    /// The standard deviation of each pooled feature over the images it was fitted on.
    #[getter]
    fn feature_std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.parts.feature_std.clone().into_pyarray(py)
    }

    /// The length of an output row: (maps)·g².
    #[getter]
    fn n_features_out(&self) -> usize {
        self.inner.output_len()
    }

    /// The length of an input row: height·width·channels.
    #[getter]
    fn input_len(&self) -> usize {
        self.inner.geometry.input_len()
    }

    #[getter]
    fn sha256(&self) -> String {
        self.sha256.clone()
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ConvTransform>()
}
