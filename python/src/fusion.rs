//! The bidirectional association from Python: the thesis' association matrix and fusion
//! (Algorithms 1 and 2, `bidirnet::fusion::bam::Association`) and Kosko's BAM
//! (`bidirnet::fusion::bam::Bam`).

use crate::{lib_err, value_err};
use bidirnet::fusion::bam::{Association as LibAssociation, Bam as LibBam};
use ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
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

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Association>()?;
    m.add_class::<Bam>()?;
    Ok(())
}
