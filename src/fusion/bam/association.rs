//! The thesis' scene–object association (Algorithm 1) and its fusion with two classifiers
//! (Algorithm 2, chapter 5 Cases 1 and 2). The reading of the pseudo-code is documented, line
//! by line, in the [module header](super).

use crate::error::{Error, Result};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The number of scene candidates kept by Algorithm 2, line 4 (`max3`).
pub const DEFAULT_TOP_K: usize = 3;

/// The JSON layout version written by [`Association::save_json`].
pub const FORMAT_VERSION: u32 = 1;

/// The association between `S` scenes and `O` objects learnt by Algorithm 1.
///
/// `m1` (`S × S`), `m2` (`S × O`), `m3` (`S`) and `m` (`S × O`) are the thesis' matrices;
/// `scene_counts`, `object_counts` and `cooccurrence` are the raw counts they were computed
/// from (kept so that [`Association::transposed`] can recompute the normalizations with the
/// roles swapped).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AssociationFile", into = "AssociationFile")]
pub struct Association {
    /// `A` of section 3.3: diagonal, 1 for scenes with training samples, 0 otherwise.
    pub m1: Array2<f64>,
    /// `B` of section 3.3: `P(o | s) / Σ_s' P(o | s')`, the scene posterior of each object
    /// under a uniform scene prior (each seen object's column sums to 1).
    pub m2: Array2<f64>,
    /// The number of objects associated with each scene (non-zero entries of each `m2` row).
    pub m3: Vec<usize>,
    /// The correspondence matrix `M = M1ᵀ · M2`.
    pub m: Array2<f64>,
    /// One name per scene (row).
    pub scene_names: Vec<String>,
    /// One name per object (column).
    pub object_names: Vec<String>,
    /// The number of training samples of each scene.
    pub scene_counts: Vec<usize>,
    /// The number of training samples in which each object occurs.
    pub object_counts: Vec<usize>,
    /// `n(s, o)`: the number of samples of scene `s` in which object `o` occurs.
    pub cooccurrence: Array2<usize>,
}

impl Association {
    /// Algorithm 1 on samples with one scene label each and a set of object labels each
    /// (an object listed several times in one sample counts once).
    pub fn from_labels(
        scenes: &[usize],
        objects: &[Vec<usize>],
        n_scenes: usize,
        n_objects: usize,
    ) -> Result<Self> {
        check_label_inputs(scenes, objects, n_scenes, n_objects)?;
        crate::io::check_memory(
            &format!("the association of {n_scenes} scenes × {n_objects} objects"),
            Self::memory_bytes(n_scenes, n_objects),
        )?;
        let mut scene_counts = vec![0; n_scenes];
        let mut object_counts = vec![0; n_objects];
        let mut cooccurrence = Array2::zeros((n_scenes, n_objects));
        for (&scene, sample_objects) in scenes.iter().zip(objects) {
            scene_counts[scene] += 1;
            for object in distinct(sample_objects) {
                object_counts[object] += 1;
                cooccurrence[[scene, object]] += 1;
            }
        }
        Ok(Self::from_counts(cooccurrence, scene_counts, object_counts))
    }

    /// The bytes Algorithm 1 holds for `s` scenes and `o` objects: n(s, o), P(o | s), M₂ and
    /// M (s × o each) and M₁ (s × s), 8 bytes an entry.
    pub fn memory_bytes(s: usize, o: usize) -> u64 {
        let (s, o) = (s as u64, o as u64);
        let rectangles = s.saturating_mul(o).saturating_mul(4);
        rectangles
            .saturating_add(s.saturating_mul(s))
            .saturating_mul(8)
    }

    /// Algorithm 1 on samples with exactly one label on each side (the proof of concept:
    /// sample `i` pairs `left[i]` with `right[i]`); `left` plays the scene role.
    pub fn from_pairs(
        left: &[usize],
        right: &[usize],
        n_left: usize,
        n_right: usize,
    ) -> Result<Self> {
        let right_sets: Vec<Vec<usize>> = right.iter().map(|&r| vec![r]).collect();
        Self::from_labels(left, &right_sets, n_left, n_right)
    }

    /// Replaces the default names (`scene_0`, ..., `object_0`, ...).
    pub fn with_names(
        mut self,
        scene_names: Vec<String>,
        object_names: Vec<String>,
    ) -> Result<Self> {
        if scene_names.len() != self.n_scenes() || object_names.len() != self.n_objects() {
            return Err(Error::Shape(format!(
                "{} scene names and {} object names for a {} × {} association",
                scene_names.len(),
                object_names.len(),
                self.n_scenes(),
                self.n_objects()
            )));
        }
        self.scene_names = scene_names;
        self.object_names = object_names;
        Ok(self)
    }

    /// The same samples with the roles swapped: objects become the "scenes" (a sample counts
    /// once for each distinct object it contains) and Algorithm 1 is recomputed, so that
    /// `transposed().fuse(pred_objects, pred_scenes, k)` predicts an object from scene evidence.
    pub fn transposed(&self) -> Self {
        let swapped = Self::from_counts(
            self.cooccurrence.t().to_owned(),
            self.object_counts.clone(),
            self.scene_counts.clone(),
        );
        Self {
            scene_names: self.object_names.clone(),
            object_names: self.scene_names.clone(),
            ..swapped
        }
    }

    /// `S`, the number of scenes.
    pub fn n_scenes(&self) -> usize {
        self.m.nrows()
    }

    /// `O`, the number of objects.
    pub fn n_objects(&self) -> usize {
        self.m.ncols()
    }

    /// Algorithm 1, lines 10–20, from the counts of lines 4–9.
    fn from_counts(
        cooccurrence: Array2<usize>,
        scene_counts: Vec<usize>,
        object_counts: Vec<usize>,
    ) -> Self {
        let m1 = scene_presence_matrix(&scene_counts);
        let rates = object_rates_given_scene(&cooccurrence, &scene_counts);
        let m2 = divide_by_object_commonness(&rates);
        let m3 = nonzero_per_row(&m2);
        let m = m1.t().dot(&m2);
        Self {
            m1,
            m2,
            m3,
            m,
            scene_names: default_names("scene", scene_counts.len()),
            object_names: default_names("object", object_counts.len()),
            scene_counts,
            object_counts,
            cooccurrence,
        }
    }

    /// The object evidence for each scene: `M · normalized(pred_o)` (Case 1's score).
    pub fn object_evidence(&self, pred_o: ArrayView1<f64>) -> Result<Vec<f64>> {
        check_len(pred_o.len(), self.n_objects(), "pred_o")?;
        let pred_o = normalized(pred_o, "pred_o")?;
        Ok(self.m.dot(&pred_o).to_vec())
    }

    /// Case 1 (chapter 5): the scene with the most object evidence, `argmax_s (M·pred_o)(s)`,
    /// over all scenes, unweighted by `m3`; ties go to the lowest index.
    pub fn predict_from_objects(&self, pred_o: ArrayView1<f64>) -> Result<usize> {
        Ok(argmax_lowest_index(&self.object_evidence(pred_o)?))
    }

    /// Algorithm 2's fused score per scene: for the `top_k` candidates of `pred_s`,
    /// `M1(i,i)·pred_s(i) + M1(i,i)·(M·pred_o)(i)` (both inputs normalized to sum 1);
    /// `f64::NEG_INFINITY` for every non-candidate. `top_k` larger than `S` keeps all scenes.
    pub fn fuse_scores(
        &self,
        pred_s: ArrayView1<f64>,
        pred_o: ArrayView1<f64>,
        top_k: usize,
    ) -> Result<Vec<f64>> {
        check_len(pred_s.len(), self.n_scenes(), "pred_s")?;
        if top_k == 0 {
            return Err(Error::InvalidParameter("top_k must be at least 1".into()));
        }
        let pred_s = normalized(pred_s, "pred_s")?;
        let evidence = self.object_evidence(pred_o)?;
        let mut scores = vec![f64::NEG_INFINITY; self.n_scenes()];
        for i in top_k_indices(pred_s.view(), top_k) {
            let presence = self.m1[[i, i]];
            scores[i] = presence * pred_s[i] + presence * evidence[i];
        }
        Ok(scores)
    }

    /// Case 2 (Algorithm 2, line 8): the candidate with the highest fused score; ties go to
    /// the lowest scene index.
    pub fn fuse(
        &self,
        pred_s: ArrayView1<f64>,
        pred_o: ArrayView1<f64>,
        top_k: usize,
    ) -> Result<usize> {
        Ok(argmax_lowest_index(
            &self.fuse_scores(pred_s, pred_o, top_k)?,
        ))
    }

    /// [`Association::fuse`] for every row (sample) of `pred_s` (`n × S`) and `pred_o` (`n × O`).
    pub fn fuse_batch(
        &self,
        pred_s: ArrayView2<f64>,
        pred_o: ArrayView2<f64>,
        top_k: usize,
    ) -> Result<Vec<usize>> {
        check_len(pred_o.nrows(), pred_s.nrows(), "rows of pred_o")?;
        pred_s
            .rows()
            .into_iter()
            .zip(pred_o.rows())
            .map(|(s, o)| self.fuse(s, o, top_k))
            .collect()
    }

    /// [`Association::predict_from_objects`] for every row (sample) of `pred_o` (`n × O`).
    pub fn predict_from_objects_batch(&self, pred_o: ArrayView2<f64>) -> Result<Vec<usize>> {
        pred_o
            .rows()
            .into_iter()
            .map(|o| self.predict_from_objects(o))
            .collect()
    }

    /// Writes the association as JSON (atomically), matrices as lists of rows.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::write_json(path.as_ref(), self)
    }

    /// Reads an association written by [`Association::save_json`], checking the version and
    /// every shape; a bad file is an [`Error::Format`] naming it.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = crate::io::read_text(path)?;
        serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))
    }
}

/// Algorithm 1, lines 5, 10, 13: `diag(count_s / count_s)`, i.e. 1 where a scene has samples.
fn scene_presence_matrix(scene_counts: &[usize]) -> Array2<f64> {
    let presence: Array1<f64> = scene_counts.iter().map(|&c| f64::from(c > 0)).collect();
    Array2::from_diag(&presence)
}

/// Algorithm 1, line 14: `n(s, o) / count_s = P(o | s)` (rows of unseen scenes stay 0).
fn object_rates_given_scene(cooccurrence: &Array2<usize>, scene_counts: &[usize]) -> Array2<f64> {
    Array2::from_shape_fn(cooccurrence.dim(), |(s, o)| match scene_counts[s] {
        0 => 0.0,
        count => cooccurrence[[s, o]] as f64 / count as f64,
    })
}

/// Algorithm 1, line 16: divides each column by `Σ_s P(o | s)`, the instances of `o` counted
/// with every scene weighted equally (columns of unseen objects stay 0).
fn divide_by_object_commonness(rates: &Array2<f64>) -> Array2<f64> {
    let mut m2 = rates.clone();
    for mut column in m2.columns_mut() {
        let commonness = column.sum();
        if commonness > 0.0 {
            column /= commonness;
        }
    }
    m2
}

/// Algorithm 1, line 19: the number of non-zero entries of each row.
fn nonzero_per_row(m: &Array2<f64>) -> Vec<usize> {
    m.rows()
        .into_iter()
        .map(|row| row.iter().filter(|&&v| v != 0.0).count())
        .collect()
}

/// Algorithm 2, lines 2–3: `v / Σ v`; an all-zero vector (no evidence) stays all zero.
fn normalized(v: ArrayView1<f64>, name: &str) -> Result<Array1<f64>> {
    if let Some(bad) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
        return Err(Error::InvalidParameter(format!(
            "{name} must hold finite non-negative scores, found {bad}"
        )));
    }
    let total = v.sum();
    Ok(if total > 0.0 {
        &v / total
    } else {
        v.to_owned()
    })
}

/// Algorithm 2, line 4: the indices of the `k` largest values (ties: lowest index first).
fn top_k_indices(v: ArrayView1<f64>, k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&i, &j| v[j].total_cmp(&v[i]).then(i.cmp(&j)));
    order.truncate(k);
    order
}

/// The index of the largest value; the lowest such index on ties.
fn argmax_lowest_index(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

fn distinct(labels: &[usize]) -> Vec<usize> {
    let mut unique = labels.to_vec();
    unique.sort_unstable();
    unique.dedup();
    unique
}

fn default_names(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{prefix}_{i}")).collect()
}

fn check_len(actual: usize, expected: usize, name: &str) -> Result<()> {
    if actual != expected {
        return Err(Error::Shape(format!(
            "{name} has length {actual}, expected {expected}"
        )));
    }
    Ok(())
}

fn check_label_inputs(
    scenes: &[usize],
    objects: &[Vec<usize>],
    n_scenes: usize,
    n_objects: usize,
) -> Result<()> {
    if n_scenes == 0 || n_objects == 0 {
        return Err(Error::InvalidParameter(
            "an association needs at least one scene and one object category".into(),
        ));
    }
    check_len(objects.len(), scenes.len(), "object label list")?;
    if let Some(&bad) = scenes.iter().find(|&&s| s >= n_scenes) {
        return Err(Error::InvalidParameter(format!(
            "scene label {bad} is not below {n_scenes}"
        )));
    }
    if let Some(&bad) = objects.iter().flatten().find(|&&o| o >= n_objects) {
        return Err(Error::InvalidParameter(format!(
            "object label {bad} is not below {n_objects}"
        )));
    }
    Ok(())
}

/// The JSON layout: matrices as lists of rows, with a version number.
#[derive(Serialize, Deserialize)]
struct AssociationFile {
    format_version: u32,
    scene_names: Vec<String>,
    object_names: Vec<String>,
    scene_counts: Vec<usize>,
    object_counts: Vec<usize>,
    cooccurrence: Vec<Vec<usize>>,
    m1: Vec<Vec<f64>>,
    m2: Vec<Vec<f64>>,
    m3: Vec<usize>,
    m: Vec<Vec<f64>>,
}

impl From<Association> for AssociationFile {
    fn from(a: Association) -> Self {
        AssociationFile {
            format_version: FORMAT_VERSION,
            scene_names: a.scene_names,
            object_names: a.object_names,
            scene_counts: a.scene_counts,
            object_counts: a.object_counts,
            cooccurrence: rows_of(&a.cooccurrence),
            m1: rows_of(&a.m1),
            m2: rows_of(&a.m2),
            m3: a.m3,
            m: rows_of(&a.m),
        }
    }
}

impl TryFrom<AssociationFile> for Association {
    type Error = String;

    fn try_from(f: AssociationFile) -> std::result::Result<Self, String> {
        if f.format_version != FORMAT_VERSION {
            return Err(format!(
                "format_version {} is not the supported {FORMAT_VERSION}",
                f.format_version
            ));
        }
        let (s, o) = (f.scene_names.len(), f.object_names.len());
        if s == 0 || o == 0 {
            return Err("an association needs at least one scene and one object".into());
        }
        expect_len("m3", f.m3.len(), s)?;
        expect_len("scene_counts", f.scene_counts.len(), s)?;
        expect_len("object_counts", f.object_counts.len(), o)?;
        let a = Association {
            m1: finite_matrix_of("m1", f.m1, (s, s))?,
            m2: finite_matrix_of("m2", f.m2, (s, o))?,
            m3: f.m3,
            m: finite_matrix_of("m", f.m, (s, o))?,
            cooccurrence: matrix_of("cooccurrence", f.cooccurrence, (s, o))?,
            scene_names: f.scene_names,
            object_names: f.object_names,
            scene_counts: f.scene_counts,
            object_counts: f.object_counts,
        };
        check_counts(&a)?;
        check_matrices_follow_counts(&a)?;
        Ok(a)
    }
}

/// The counts of Algorithm 1, lines 4–9, agree: an object occurs in at most every sample of
/// a scene, and in as many samples in all as it co-occurs with the scenes.
fn check_counts(a: &Association) -> std::result::Result<(), String> {
    for ((s, o), &n) in a.cooccurrence.indexed_iter() {
        if n > a.scene_counts[s] {
            return Err(format!(
                "cooccurrence[{s}][{o}] = {n} exceeds scene_counts[{s}] = {}",
                a.scene_counts[s]
            ));
        }
    }
    for (o, column) in a.cooccurrence.columns().into_iter().enumerate() {
        let total = column.iter().fold(0usize, |t, &n| t.saturating_add(n));
        if total != a.object_counts[o] {
            return Err(format!(
                "object_counts[{o}] = {} but the object co-occurs {total} times",
                a.object_counts[o]
            ));
        }
    }
    Ok(())
}

/// The stored `m1`, `m2`, `m3` and `m` are those Algorithm 1 computes from the stored counts
/// (to 1e-9; JSON decimals need not round-trip to the last bit): a file whose matrices
/// contradict its counts would fuse by numbers that no data gave.
fn check_matrices_follow_counts(a: &Association) -> std::result::Result<(), String> {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs().max(1.0);
    let differ = |name: &str, stored: &Array2<f64>, expected: &Array2<f64>| {
        let at = (stored.indexed_iter()).find(|&(ix, &v)| !close(v, expected[ix]));
        match at {
            Some(((i, j), v)) => Err(format!(
                "{name}[{i}][{j}] = {v} contradicts the counts (they give {})",
                expected[[i, j]]
            )),
            None => Ok(()),
        }
    };
    let m1 = scene_presence_matrix(&a.scene_counts);
    differ("m1", &a.m1, &m1)?;
    let m2 =
        divide_by_object_commonness(&object_rates_given_scene(&a.cooccurrence, &a.scene_counts));
    differ("m2", &a.m2, &m2)?;
    // M = M1ᵀ·M2 with M1 diagonal (checked above): row s of M2 times M1(s, s).
    let mut m = m2.clone();
    for (mut row, presence) in m.rows_mut().into_iter().zip(m1.diag()) {
        row *= *presence;
    }
    differ("m", &a.m, &m)?;
    let m3 = nonzero_per_row(&m2);
    if let Some(s) = (0..m3.len()).find(|&s| m3[s] != a.m3[s]) {
        return Err(format!(
            "m3[{s}] = {} contradicts the counts (they give {})",
            a.m3[s], m3[s]
        ));
    }
    Ok(())
}

fn rows_of<T: Clone>(m: &Array2<T>) -> Vec<Vec<T>> {
    m.rows().into_iter().map(|r| r.to_vec()).collect()
}

fn matrix_of<T: Clone>(
    name: &str,
    rows: Vec<Vec<T>>,
    (n_rows, n_cols): (usize, usize),
) -> std::result::Result<Array2<T>, String> {
    let shape_error =
        |found: String| format!("{name} should be {n_rows} × {n_cols}, found {found}");
    if rows.len() != n_rows {
        return Err(shape_error(format!("{} rows", rows.len())));
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != n_cols) {
        return Err(shape_error(format!("{} entries in row {i}", r.len())));
    }
    let flat: Vec<T> = rows.into_iter().flatten().collect();
    Array2::from_shape_vec((n_rows, n_cols), flat).map_err(|e| e.to_string())
}

fn finite_matrix_of(
    name: &str,
    rows: Vec<Vec<f64>>,
    shape: (usize, usize),
) -> std::result::Result<Array2<f64>, String> {
    let m = matrix_of(name, rows, shape)?;
    match m.iter().find(|v| !v.is_finite()) {
        Some(bad) => Err(format!("{name} holds the non-finite value {bad}")),
        None => Ok(m),
    }
}

fn expect_len(name: &str, actual: usize, expected: usize) -> std::result::Result<(), String> {
    if actual != expected {
        return Err(format!("{name} has length {actual}, expected {expected}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{arr2, aview1};

    /// Asserts that two matrices agree entry by entry to 1e-12.
    fn assert_close(actual: &Array2<f64>, expected: &Array2<f64>) {
        assert_eq!(actual.dim(), expected.dim());
        for (a, e) in actual.iter().zip(expected) {
            assert!((a - e).abs() < 1e-12, "{actual:?}\n!=\n{expected:?}");
        }
    }

    fn assert_close_vec(actual: &[f64], expected: &[f64]) {
        assert_eq!(actual.len(), expected.len());
        for (a, e) in actual.iter().zip(expected) {
            let both_infinite = a.is_infinite() && a == e;
            assert!(
                both_infinite || (a - e).abs() < 1e-12,
                "{actual:?} != {expected:?}"
            );
        }
    }

    /// The toy set: scenes 0 kitchen, 1 office, 2 bathroom; objects 0 fridge, 1 chair,
    /// 2 sink, 3 monitor. Kitchen: {fridge, sink}, {fridge, chair}, {fridge},
    /// {fridge, sink, sink} (the second sink counts once). Office: {chair, monitor}, {chair}.
    /// Bathroom: {sink}, {sink, chair}.
    fn toy() -> Association {
        let scenes = [0, 0, 0, 0, 1, 1, 2, 2];
        let objects = vec![
            vec![0, 2],
            vec![0, 1],
            vec![0],
            vec![0, 2, 2],
            vec![1, 3],
            vec![1],
            vec![2],
            vec![2, 1],
        ];
        Association::from_labels(&scenes, &objects, 3, 4).unwrap()
    }

    /// Toy M (= M2): P(o|s) divided by its column sum, worked out in `algorithm_1_on_the_toy_set`.
    fn toy_m() -> Array2<f64> {
        arr2(&[
            [1.0, 1.0 / 7.0, 1.0 / 3.0, 0.0],
            [0.0, 4.0 / 7.0, 0.0, 1.0],
            [0.0, 2.0 / 7.0, 2.0 / 3.0, 0.0],
        ])
    }

    fn identity_pairs(n: usize) -> Association {
        let labels: Vec<usize> = (0..n).collect();
        Association::from_pairs(&labels, &labels, n, n).unwrap()
    }

    #[test]
    fn algorithm_1_on_the_toy_set() {
        let a = toy();
        // Lines 4–9: 4 kitchen, 2 office, 2 bathroom samples; n(s, o) counted once per sample.
        assert_eq!(a.scene_counts, vec![4, 2, 2]);
        assert_eq!(
            a.cooccurrence,
            arr2(&[[4, 1, 2, 0], [0, 2, 0, 1], [0, 1, 2, 0]])
        );
        // Samples containing each object: fridge 4, chair 1+2+1 = 4, sink 2+2 = 4, monitor 1.
        assert_eq!(a.object_counts, vec![4, 4, 4, 1]);
        // Lines 5, 10, 13: every scene has samples, so M1 = 4/4, 2/2, 2/2 on the diagonal.
        assert_close(&a.m1, &Array2::eye(3));
        // Line 14: n(s, o) / count_s = [4,1,2,0]/4, [0,2,0,1]/2, [0,1,2,0]/2.
        let rates = object_rates_given_scene(&a.cooccurrence, &a.scene_counts);
        let expected_rates = arr2(&[
            [1.0, 0.25, 0.5, 0.0],
            [0.0, 1.0, 0.0, 0.5],
            [0.0, 0.5, 1.0, 0.0],
        ]);
        assert_close(&rates, &expected_rates);
        // Line 16: column sums 1, 0.25+1+0.5 = 1.75, 0.5+1 = 1.5, 0.5, so chair becomes
        // 0.25/1.75 = 1/7, 1/1.75 = 4/7, 0.5/1.75 = 2/7; sink 0.5/1.5 = 1/3, 1/1.5 = 2/3;
        // monitor 0.5/0.5 = 1. Already within [0, 1].
        assert_close(&a.m2, &toy_m());
        assert!(a.m2.iter().all(|&v| (0.0..=1.0).contains(&v)));
        // Line 19: non-zeros per row: kitchen 3 (fridge, chair, sink), office 2, bathroom 2.
        assert_eq!(a.m3, vec![3, 2, 2]);
        // Line 20 read as M = M1ᵀ·M2 = I·M2.
        assert_close(&a.m, &toy_m());
        assert_eq!(a.scene_names[2], "scene_2");
        let three_names = vec![String::new(); 3];
        assert!(matches!(
            a.with_names(three_names.clone(), three_names),
            Err(Error::Shape(_))
        ));
    }

    #[test]
    fn transposed_recomputes_algorithm_1_with_roles_swapped() {
        let t = toy().transposed();
        // Objects are now the "scenes", with 4, 4, 4, 1 samples; P(s | o) = n(s, o) / N_o:
        // fridge [1, 0, 0], chair [1/4, 2/4, 1/4], sink [2/4, 0, 2/4], monitor [0, 1, 0].
        // Column sums: kitchen 1 + 0.25 + 0.5 = 1.75, office 0.5 + 1 = 1.5, bathroom 0.75.
        let expected = arr2(&[
            [1.0 / 1.75, 0.0, 0.0],
            [0.25 / 1.75, 0.5 / 1.5, 0.25 / 0.75],
            [0.5 / 1.75, 0.0, 0.5 / 0.75],
            [0.0, 1.0 / 1.5, 0.0],
        ]);
        assert_close(&t.m, &expected);
        assert_close(&t.m1, &Array2::eye(4));
        assert_eq!(t.m3, vec![1, 3, 2, 1]);
        assert_eq!(t.scene_names[0], "object_0");
        assert_eq!(t.transposed(), toy());
    }

    #[test]
    fn scenes_without_samples_and_unseen_objects_get_zeros() {
        // 4 scenes, 5 objects; scene 3 and object 4 never occur.
        let a =
            Association::from_labels(&[0, 1, 2], &[vec![0], vec![1, 3], vec![2]], 4, 5).unwrap();
        assert_eq!(a.m1[[3, 3]], 0.0);
        assert_eq!(a.m3[3], 0);
        assert!(a.m.row(3).iter().all(|&v| v == 0.0));
        assert!(a.m.column(4).iter().all(|&v| v == 0.0));
        // Scene 3 is a top-3 candidate here (pred_s 0.4) but M1(3,3) = 0 scores it 0; scene 0
        // scores 0.3 + (M·pred_o)(0) = 0.3 + 0 = 0.3 (pred_o names the unseen object 4).
        let scores = a
            .fuse_scores(
                aview1(&[0.3, 0.2, 0.1, 0.4]),
                aview1(&[0.0, 0.0, 0.0, 0.0, 1.0]),
                3,
            )
            .unwrap();
        assert_close_vec(&scores, &[0.3, 0.2, f64::NEG_INFINITY, 0.0]);
    }

    #[test]
    fn case_1_predicts_from_object_evidence_alone() {
        let a = toy();
        // Chair + sink, given unnormalized as [0, 2, 2, 0] → [0, 0.5, 0.5, 0]:
        // kitchen 0.5/7 + 0.5/3 = 5/21, office 0.5·4/7 = 2/7 = 6/21, bathroom 0.5·2/7 + 0.5·2/3
        // = 10/21 → bathroom.
        let evidence = a.object_evidence(aview1(&[0.0, 2.0, 2.0, 0.0])).unwrap();
        assert_close_vec(&evidence, &[5.0 / 21.0, 6.0 / 21.0, 10.0 / 21.0]);
        assert_eq!(
            a.predict_from_objects(aview1(&[0.0, 2.0, 2.0, 0.0]))
                .unwrap(),
            2
        );
        // Chair alone: M's chair column [1/7, 4/7, 2/7] → office.
        assert_eq!(
            a.predict_from_objects(aview1(&[0.0, 1.0, 0.0, 0.0]))
                .unwrap(),
            1
        );
        // Fridge alone: column [1, 0, 0] → kitchen.
        assert_eq!(
            a.predict_from_objects(aview1(&[1.0, 0.0, 0.0, 0.0]))
                .unwrap(),
            0
        );
        let batch = arr2(&[
            [0.0, 2.0, 2.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
        ]);
        assert_eq!(
            a.predict_from_objects_batch(batch.view()).unwrap(),
            vec![2, 1, 0]
        );
    }

    #[test]
    fn object_evidence_overturns_a_wrong_top_1_within_the_candidates() {
        let a = toy();
        // True scene: bathroom. The scene classifier says kitchen 0.5, office 0.1, bathroom 0.4;
        // the object detector sees a sink: M·pred_o = sink column [1/3, 0, 2/3].
        // Scores: kitchen 0.5 + 1/3, office 0.1 + 0, bathroom 0.4 + 2/3 → bathroom.
        let (pred_s, pred_o) = ([0.5, 0.1, 0.4], [0.0, 0.0, 1.0, 0.0]);
        let scores = a
            .fuse_scores(aview1(&pred_s), aview1(&pred_o), DEFAULT_TOP_K)
            .unwrap();
        assert_close_vec(&scores, &[0.5 + 1.0 / 3.0, 0.1, 0.4 + 2.0 / 3.0]);
        assert_eq!(a.fuse(aview1(&pred_s), aview1(&pred_o), 3).unwrap(), 2);
        // With top_k = 2 the candidates are kitchen and bathroom; office is -inf.
        let top2 = a.fuse_scores(aview1(&pred_s), aview1(&pred_o), 2).unwrap();
        assert_close_vec(
            &top2,
            &[0.5 + 1.0 / 3.0, f64::NEG_INFINITY, 0.4 + 2.0 / 3.0],
        );
    }

    #[test]
    fn a_right_scene_outside_the_top_3_cannot_be_recovered() {
        let a = identity_pairs(9);
        // True class 3 is 4th in pred_s (0.3, 0.25, 0.2, 0.15, then 0.1/5 each); pred_o is
        // certain of class 3 but M = I only adds it to class 3, which is not a candidate.
        let mut pred_s = vec![0.3, 0.25, 0.2, 0.15];
        pred_s.extend([0.02; 5]);
        let mut pred_o = vec![0.0; 9];
        pred_o[3] = 1.0;
        let scores = a.fuse_scores(aview1(&pred_s), aview1(&pred_o), 3).unwrap();
        assert_eq!(scores[3], f64::NEG_INFINITY);
        assert_eq!(a.fuse(aview1(&pred_s), aview1(&pred_o), 3).unwrap(), 0);
        // With 4 candidates, class 3 scores 0.15 + 1 and wins.
        assert_eq!(a.fuse(aview1(&pred_s), aview1(&pred_o), 4).unwrap(), 3);
    }

    #[test]
    fn proof_of_concept_fusion_is_the_top_3_restricted_sum() {
        // Identity pairing of 9 classes gives M1 = M = I (each P(o|s) = δ, each column sum 1),
        // so the fused score of a candidate is pred_s(i) + pred_o(i).
        let a = identity_pairs(9);
        assert_close(&a.m, &Array2::eye(9));
        // Both classifiers are wrong (pred_s picks 1, pred_o picks 2) but class 0 is second in
        // both, as for the thesis' "3rd shape and pattern". pred_s: 0.35, 0.4, 0.05, then
        // 0.2/6 each (top 3 = {1, 0, 2}); pred_o: 0.35, 0.05, 0.4, then 0.2/6 each.
        let mut pred_s = vec![0.35, 0.4, 0.05];
        pred_s.extend([0.2 / 6.0; 6]);
        let mut pred_o = vec![0.35, 0.05, 0.4];
        pred_o.extend([0.2 / 6.0; 6]);
        let scores = a.fuse_scores(aview1(&pred_s), aview1(&pred_o), 3).unwrap();
        let mut expected = vec![f64::NEG_INFINITY; 9];
        for i in 0..3 {
            expected[i] = pred_s[i] + pred_o[i];
        }
        assert_close_vec(&scores, &expected);
        assert_eq!(a.fuse(aview1(&pred_s), aview1(&pred_o), 3).unwrap(), 0);
    }

    #[test]
    fn a_permutation_pairing_fuses_in_both_directions() {
        // 4 shapes; shape i appears in pattern (i + 1) mod 4, twice each. One-to-one pairing
        // gives M = the permutation matrix P (M[i][(i+1) mod 4] = 1) and transposed M = Pᵀ.
        let left = [0, 1, 2, 3, 0, 1, 2, 3];
        let right: Vec<usize> = left.iter().map(|&i| (i + 1) % 4).collect();
        let a = Association::from_pairs(&left, &right, 4, 4).unwrap();
        let p = Array2::from_shape_fn((4, 4), |(i, j)| f64::from(j == (i + 1) % 4));
        assert_close(&a.m, &p);
        let t = a.transposed();
        assert_close(&t.m, &p.t().to_owned());
        // Shape from pattern evidence: pred_shape 0.4 on 0, 0.45 on 1; the pattern detector
        // says pattern 1 (= shape 0) at 0.9: shape 0 scores 0.4 + 0.9, shape 1 0.45 + 0.05.
        let pred_shape = [0.4, 0.45, 0.1, 0.05];
        let pred_pattern = [0.0, 0.9, 0.05, 0.05];
        assert_eq!(
            a.fuse(aview1(&pred_shape), aview1(&pred_pattern), 3)
                .unwrap(),
            0
        );
        // Pattern from shape evidence: pred_pattern favours 1, shape evidence 0.45 on shape 1
        // (= pattern 2) lifts pattern 2 only to 0.05 + 0.45 < 0.9 + 0.4 for pattern 1.
        assert_eq!(
            t.fuse(aview1(&pred_pattern), aview1(&pred_shape), 3)
                .unwrap(),
            1
        );
    }

    #[test]
    fn inputs_are_normalized_and_checked() {
        let a = toy();
        // Scaling both inputs by 10 changes nothing (lines 2–3 normalize them).
        let once = a.fuse_scores(aview1(&[0.5, 0.1, 0.4]), aview1(&[0.0, 0.0, 1.0, 0.0]), 3);
        let scaled = a.fuse_scores(aview1(&[5.0, 1.0, 4.0]), aview1(&[0.0, 0.0, 10.0, 0.0]), 3);
        assert_close_vec(&once.unwrap(), &scaled.unwrap());
        // An all-zero pred_o adds no evidence: the scene classifier's top-1 stands.
        assert_eq!(
            a.fuse(aview1(&[0.5, 0.1, 0.4]), aview1(&[0.0; 4]), 3)
                .unwrap(),
            0
        );
        let bad = a.fuse(aview1(&[0.5, -0.1, 0.4]), aview1(&[0.0; 4]), 3);
        assert!(matches!(bad, Err(Error::InvalidParameter(_))));
        let short = a.fuse(aview1(&[0.5, 0.5]), aview1(&[0.0; 4]), 3);
        assert!(matches!(short, Err(Error::Shape(_))));
        let no_candidates = a.fuse(aview1(&[0.5, 0.1, 0.4]), aview1(&[0.0; 4]), 0);
        assert!(matches!(no_candidates, Err(Error::InvalidParameter(_))));
        assert!(matches!(
            Association::from_labels(&[0, 3], &[vec![0], vec![0]], 3, 4),
            Err(Error::InvalidParameter(_))
        ));
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        let a = identity_pairs(4);
        // pred_s = pred_o = uniform: four equal scores 0.25 + 0.25; the top 3 are 0, 1, 2.
        let uniform = [0.25; 4];
        let scores = a
            .fuse_scores(aview1(&uniform), aview1(&uniform), 3)
            .unwrap();
        assert_close_vec(&scores, &[0.5, 0.5, 0.5, f64::NEG_INFINITY]);
        assert_eq!(a.fuse(aview1(&uniform), aview1(&uniform), 3).unwrap(), 0);
        assert_eq!(a.predict_from_objects(aview1(&uniform)).unwrap(), 0);
    }

    #[test]
    fn batch_fusion_matches_row_by_row() {
        let a = toy();
        let pred_s = arr2(&[[0.5, 0.1, 0.4], [0.2, 0.7, 0.1]]);
        let pred_o = arr2(&[[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]]);
        // Row 0: the bathroom example above. Row 1: fridge → kitchen 0.2 + 1 beats office 0.7.
        assert_eq!(
            a.fuse_batch(pred_s.view(), pred_o.view(), 3).unwrap(),
            vec![2, 0]
        );
        let one_row = pred_o.slice(ndarray::s![0..1, ..]);
        assert!(matches!(
            a.fuse_batch(pred_s.view(), one_row, 3),
            Err(Error::Shape(_))
        ));
    }

    #[test]
    fn json_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("association.json");
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect();
        let a = toy()
            .with_names(
                names(&["kitchen", "office", "bathroom"]),
                names(&["fridge", "chair", "sink", "monitor"]),
            )
            .unwrap();
        a.save_json(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"format_version\": 1"));
        let back = Association::load_json(&path).unwrap();
        // Floats are compared to 1e-12: JSON decimals need not round-trip to the last bit.
        for (x, y) in [(&back.m1, &a.m1), (&back.m2, &a.m2), (&back.m, &a.m)] {
            assert_close(x, y);
        }
        assert_eq!(back.m3, a.m3);
        assert_eq!(back.cooccurrence, a.cooccurrence);
        assert_eq!(
            (back.scene_counts, back.object_counts),
            (a.scene_counts, a.object_counts)
        );
        assert_eq!(
            (back.scene_names, back.object_names),
            (a.scene_names, a.object_names)
        );
    }

    fn rewrite(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(path, v.to_string()).unwrap();
    }

    fn assert_format_error_naming(path: &Path, needle: &str) {
        match Association::load_json(path) {
            Err(Error::Format { path: p, message }) => {
                assert_eq!(p, path);
                assert!(message.contains(needle), "{message}");
            }
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    #[test]
    fn bad_files_are_format_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        toy().save_json(&path).unwrap();
        // m2 with a missing row: the toy is 3 × 4.
        rewrite(&path, |v| {
            v["m2"].as_array_mut().unwrap().pop();
        });
        assert_format_error_naming(&path, "m2 should be 3 × 4");
        toy().save_json(&path).unwrap();
        rewrite(&path, |v| v["m"][1] = serde_json::json!([0.0, 1.0]));
        assert_format_error_naming(&path, "2 entries in row 1");
        toy().save_json(&path).unwrap();
        rewrite(&path, |v| v["format_version"] = serde_json::json!(2));
        assert_format_error_naming(&path, "format_version 2");
        toy().save_json(&path).unwrap();
        rewrite(&path, |v| v["m3"] = serde_json::json!([3, 2]));
        assert_format_error_naming(&path, "m3 has length 2, expected 3");
        std::fs::write(&path, "{ not json").unwrap();
        assert_format_error_naming(&path, "");
        // Matrices or counts that contradict one another (a hand-edited file).
        for (edit, says) in [
            (
                (|v: &mut serde_json::Value| v["m"][0][0] = serde_json::json!(0.75))
                    as fn(&mut serde_json::Value),
                "m[0][0] = 0.75 contradicts the counts",
            ),
            (
                |v| v["m2"][1][1] = serde_json::json!(0.1),
                "m2[1][1] = 0.1 contradicts",
            ),
            (
                |v| v["m3"][0] = serde_json::json!(9),
                "m3[0] = 9 contradicts",
            ),
            (
                |v| v["m1"][0][1] = serde_json::json!(1.0),
                "m1[0][1] = 1 contradicts",
            ),
            (
                |v| v["object_counts"][0] = serde_json::json!(7),
                "object_counts[0] = 7",
            ),
            (
                |v| v["cooccurrence"][0][0] = serde_json::json!(100),
                "exceeds scene_counts[0]",
            ),
        ] {
            toy().save_json(&path).unwrap();
            rewrite(&path, edit);
            assert_format_error_naming(&path, says);
        }
        let missing = dir.path().join("missing.json");
        assert!(matches!(
            Association::load_json(&missing),
            Err(Error::Io { .. })
        ));
    }
}
