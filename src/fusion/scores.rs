//! CSV inputs of `bidirnet fuse` and the thesis' Table 2 (chapter 5, "Comparison of
//! Techniques"): a scene classifier alone, Case 1 (objects through the association `M` only)
//! and Case 2 (Algorithm 2: scene scores plus objects through `M`, top-k candidates).
//!
//! # CSV formats
//!
//! Every file is comma-separated with one header line; fields are trimmed of spaces, blank
//! lines are skipped, and a `"` anywhere is an error (no quoting is supported). Ids are
//! arbitrary strings and must be unique within a file.
//!
//! - **Scene scores** `S.csv`: header `id,<scene 1>,...,<scene S>`, then one row per sample:
//!   its id and one finite non-negative score per scene (e.g. a place classifier's softmax).
//! - **Object scores** `O.csv`: header `id,<object 1>,...,<object O>`, then one finite
//!   non-negative score per object per sample (e.g. a detector's best confidence per class).
//! - **Labels** `L.csv`: header `id,scene`: the true scene (a class name of `S.csv`'s header)
//!   of each test sample. Every id of `L.csv` must be in `S.csv` and in `O.csv`, and every id
//!   of `S.csv` and `O.csv` must be in `L.csv` (an extra row is an error naming the id).
//!   The output keeps the row order of `L.csv`.
//! - **Training labels** `T.csv`: header `id,scene,objects`: one training sample per row, its
//!   scene name and the `;`-separated names of the objects it contains (may be empty). Algorithm 1
//!   ([`Association::from_labels`]) builds `M` from them; an object listed twice counts once.
//!
//! Scene and object names must be unique within a header. A bad file is an
//! [`Error::Format`] naming the file and the 1-based line (`line 1` is the header).
//!
//! # Table 2: how the figures are averaged
//!
//! For each method a [`ConfusionMatrix`] over the scene classes (in `S.csv`'s header order) is
//! built from the test samples, and each class `c` is scored one-vs-rest as in Appendix A
//! (see [`crate::eval::metrics`]). Then, with `K` the number of scene classes:
//!
//! - `recall` = `(1/K) Σ_c TP_c / (TP_c + FN_c)`;
//! - `precision` = `(1/K) Σ_c TP_c / (TP_c + FP_c)`;
//! - `f1` = `(1/K) Σ_c F1_c` (the mean of the per-class F1, as [`crate::eval::metrics`] defines it);
//! - `f1_of_macro_pr` = `2·recall·precision / (recall + precision)` of the two means above:
//!   this is what the thesis' Table 2 reports (e.g. `2·0.5286·0.9433 / (0.5286 + 0.9433) =
//!   0.6775` for Places205), so both are given;
//! - `accuracy` = `(1/K) Σ_c (TP_c + TN_c) / N`, the **one-vs-rest accuracy averaged over
//!   classes**. This is the only reading under which the thesis' 94.8% accuracy can go with a
//!   recall of 0.53: with many classes every class has many true negatives;
//! - `multiclass_accuracy` = `trace(C) / N`, the plain fraction of samples classified right
//!   (not in the thesis; given beside the others).
//!
//! Every `0/0` (a class never predicted, never present) is `0.0`, as in [`crate::eval::metrics`].
//! A class absent from the test labels still counts in the means `K`.
//!
//! # Output files (written by `bidirnet fuse`)
//!
//! - `predictions.csv`: header `id,truth,scene_classifier,case1,case2`, one row per sample of
//!   `L.csv` in its order, class names as in `S.csv`'s header.
//! - `table2.json`: a [`Table2`]: `format` (`"bidirnet-table2"`), `version` (1), `top_k`,
//!   `n_samples`, `classes`, `averaging` (a sentence), and `methods`: one [`MethodRow`] per
//!   method, in the order `scene_classifier`, `case1`, `case2`, with the fields `method`,
//!   `label`, `recall`, `precision`, `f1`, `f1_of_macro_pr`, `accuracy`,
//!   `multiclass_accuracy` and `report` (the full [`EvalReport`]: confusion matrix,
//!   per-class and macro metrics).
//! - `table2.md`: the same numbers as a Markdown table (rates to 4 decimals, accuracies in %).
//!
//! # In memory, and across folds
//!
//! [`FusionInputs::new`] builds the same inputs from arrays (checked as the files are), and
//! [`FusionInputs::to_csv`] / [`training_labels_csv`] write them back in the formats above, so
//! a driver that computes scores itself (`bidirnet rooms`) shares [`evaluate`] with
//! `bidirnet fuse` and leaves files `fuse` can rerun. [`summarize_folds`] averages the Table 2
//! of several cross-validation folds: each figure's mean and sample standard deviation
//! ([`MeanStd`]) over folds, each fold's figure being the per-class mean above.
//!
//! # Predictions
//!
//! - scene classifier: `argmax_s S(s)` (the lowest index on ties);
//! - Case 1: [`Association::predict_from_objects`] (`argmax_s (M·normalized(O))(s)`; with all
//!   object scores 0 every scene scores 0 and the first scene is predicted);
//! - Case 2: [`Association::fuse`] with `top_k` candidates.

use crate::error::{Error, Result};
use crate::eval::metrics::{ConfusionMatrix, EvalReport};
use crate::fusion::bam::Association;
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The `format` field of `table2.json`.
pub const TABLE2_FORMAT: &str = "bidirnet-table2";
/// The `version` field of `table2.json`.
pub const TABLE2_VERSION: u32 = 1;

/// The averaging, in words, written into `table2.json`.
pub const AVERAGING: &str = "recall, precision, f1 and accuracy are unweighted means over \
scene classes of the one-vs-rest per-class values (Appendix A); f1_of_macro_pr is the harmonic \
mean of the mean precision and mean recall (the thesis' Table 2 F1); multiclass_accuracy is \
trace(confusion) / n_samples";

/// One CSV line: its 1-based line number and its trimmed fields.
struct Line {
    number: usize,
    fields: Vec<String>,
}

/// Splits the CSV text of `path` into its header and data lines (blank lines skipped).
fn parse_csv(text: &str, path: &Path) -> Result<(Line, Vec<Line>)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let number = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        if raw.contains('"') {
            return Err(Error::format(
                path,
                format!(
                    "line {number}: quotes are not supported (plain comma-separated fields only)"
                ),
            ));
        }
        let fields = raw.split(',').map(|f| f.trim().to_string()).collect();
        lines.push(Line { number, fields });
    }
    if lines.is_empty() {
        return Err(Error::format(
            path,
            "empty file (a header line is required)",
        ));
    }
    let header = lines.remove(0);
    Ok((header, lines))
}

fn line_error(path: &Path, line: usize, msg: impl std::fmt::Display) -> Error {
    Error::format(path, format!("line {line}: {msg}"))
}

fn check_width(path: &Path, line: &Line, expected: usize) -> Result<()> {
    if line.fields.len() != expected {
        return Err(line_error(
            path,
            line.number,
            format!(
                "{} columns, expected {expected} as in the header",
                line.fields.len()
            ),
        ));
    }
    Ok(())
}

fn check_id(path: &Path, line: &Line, seen: &mut HashMap<String, usize>) -> Result<()> {
    let id = &line.fields[0];
    if id.is_empty() {
        return Err(line_error(path, line.number, "empty id"));
    }
    if let Some(first) = seen.insert(id.clone(), line.number) {
        return Err(line_error(
            path,
            line.number,
            format!("duplicate id '{id}' (first on line {first})"),
        ));
    }
    Ok(())
}

/// Checks that the header starts with the expected column names and that class names are
/// unique and non-empty.
fn check_header(path: &Path, header: &Line, fixed: &[&str], classes: bool) -> Result<()> {
    for (i, name) in fixed.iter().enumerate() {
        if header.fields.get(i).map(String::as_str) != Some(*name) {
            return Err(line_error(
                path,
                header.number,
                format!(
                    "the header must start with '{}', found '{}'",
                    fixed.join(","),
                    header.fields.join(",")
                ),
            ));
        }
    }
    if classes {
        let names = &header.fields[fixed.len()..];
        if names.is_empty() {
            return Err(line_error(
                path,
                header.number,
                "no class columns after 'id'",
            ));
        }
        for (i, name) in names.iter().enumerate() {
            if name.is_empty() {
                return Err(line_error(path, header.number, "an empty class name"));
            }
            if names[..i].contains(name) {
                return Err(line_error(
                    path,
                    header.number,
                    format!("class name '{name}' appears twice"),
                ));
            }
        }
    } else if header.fields.len() != fixed.len() {
        return Err(line_error(
            path,
            header.number,
            format!("the header must be exactly '{}'", fixed.join(",")),
        ));
    }
    Ok(())
}

/// A score file (`S.csv` or `O.csv`): class names, sample ids and an `n × K` score matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreTable {
    /// The file it was read from (for messages).
    pub path: PathBuf,
    /// The class names of the header, in column order.
    pub classes: Vec<String>,
    /// One id per row.
    pub ids: Vec<String>,
    /// The 1-based line of each row.
    pub lines: Vec<usize>,
    /// `scores[[row, class]]`, finite and non-negative.
    pub scores: Array2<f64>,
}

impl ScoreTable {
    /// Reads and validates a score file (see the [module docs](self)).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::parse(&crate::io::read_text(path)?, path)
    }

    /// [`ScoreTable::read`] of the text of `path`.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let (header, rows) = parse_csv(text, path)?;
        check_header(path, &header, &["id"], true)?;
        let classes: Vec<String> = header.fields[1..].to_vec();
        let width = header.fields.len();
        // Rows × header columns, allocated before any row is checked: bounded first.
        let cells = (rows.len() as u64).saturating_mul(classes.len() as u64);
        crate::io::check_memory(
            &format!(
                "{}: {} rows of {} scores",
                path.display(),
                rows.len(),
                classes.len()
            ),
            cells.saturating_mul(8),
        )?;
        let zeros =
            crate::io::try_zeroed(&format!("{}", path.display()), rows.len() * classes.len())?;
        let mut scores = Array2::from_shape_vec((rows.len(), classes.len()), zeros)
            .map_err(|e| Error::format(path, e.to_string()))?;
        let mut seen = HashMap::new();
        let mut ids = Vec::with_capacity(rows.len());
        let mut lines = Vec::with_capacity(rows.len());
        for (r, line) in rows.iter().enumerate() {
            check_width(path, line, width)?;
            check_id(path, line, &mut seen)?;
            for (c, field) in line.fields[1..].iter().enumerate() {
                let value: f64 = field.parse().map_err(|_| {
                    line_error(
                        path,
                        line.number,
                        format!("'{field}' (column '{}') is not a number", classes[c]),
                    )
                })?;
                if !value.is_finite() || value < 0.0 {
                    return Err(line_error(
                        path,
                        line.number,
                        format!(
                            "score {value} (column '{}') must be finite and non-negative",
                            classes[c]
                        ),
                    ));
                }
                scores[[r, c]] = value;
            }
            ids.push(line.fields[0].clone());
            lines.push(line.number);
        }
        Ok(Self {
            path: path.to_path_buf(),
            classes,
            ids,
            lines,
            scores,
        })
    }
}

/// The test labels `L.csv`: one id and one scene name per row.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelTable {
    /// One id per row, in file order.
    pub ids: Vec<String>,
    /// The scene name of each row.
    pub scenes: Vec<String>,
    /// The 1-based line of each row.
    pub lines: Vec<usize>,
}

impl LabelTable {
    /// Reads `L.csv` (header `id,scene`), checking ids are unique.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::parse(&crate::io::read_text(path)?, path)
    }

    /// [`LabelTable::read`] of the text of `path`.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let (header, rows) = parse_csv(text, path)?;
        check_header(path, &header, &["id", "scene"], false)?;
        let mut seen = HashMap::new();
        let mut out = Self {
            ids: Vec::new(),
            scenes: Vec::new(),
            lines: Vec::new(),
        };
        for line in &rows {
            check_width(path, line, 2)?;
            check_id(path, line, &mut seen)?;
            out.ids.push(line.fields[0].clone());
            out.scenes.push(line.fields[1].clone());
            out.lines.push(line.number);
        }
        Ok(out)
    }
}

/// The index of `name` in `classes`, or an error naming the file, line and known names.
fn class_index(
    path: &Path,
    line: usize,
    what: &str,
    name: &str,
    classes: &[String],
) -> Result<usize> {
    classes.iter().position(|c| c == name).ok_or_else(|| {
        line_error(
            path,
            line,
            format!("unknown {what} '{name}' (known: {})", classes.join(", ")),
        )
    })
}

/// Reads `T.csv` (header `id,scene,objects`) into the scene label and the object labels of
/// each training sample, as indices into `scene_names` and `object_names`.
pub fn read_training_labels(
    path: impl AsRef<Path>,
    scene_names: &[String],
    object_names: &[String],
) -> Result<(Vec<usize>, Vec<Vec<usize>>)> {
    let path = path.as_ref();
    parse_training_labels(
        &crate::io::read_text(path)?,
        path,
        scene_names,
        object_names,
    )
}

/// [`read_training_labels`] of the text of `path`.
pub fn parse_training_labels(
    text: &str,
    path: &Path,
    scene_names: &[String],
    object_names: &[String],
) -> Result<(Vec<usize>, Vec<Vec<usize>>)> {
    let (header, rows) = parse_csv(text, path)?;
    check_header(path, &header, &["id", "scene", "objects"], false)?;
    if rows.is_empty() {
        return Err(Error::format(path, "no training samples after the header"));
    }
    let mut seen = HashMap::new();
    let mut scenes = Vec::with_capacity(rows.len());
    let mut objects = Vec::with_capacity(rows.len());
    for line in &rows {
        check_width(path, line, 3)?;
        check_id(path, line, &mut seen)?;
        scenes.push(class_index(
            path,
            line.number,
            "scene",
            &line.fields[1],
            scene_names,
        )?);
        let list = &line.fields[2];
        let mut sample = Vec::new();
        if !list.is_empty() {
            for name in list.split(';').map(str::trim) {
                if name.is_empty() {
                    return Err(line_error(
                        path,
                        line.number,
                        "an empty object name in the list",
                    ));
                }
                sample.push(class_index(
                    path,
                    line.number,
                    "object",
                    name,
                    object_names,
                )?);
            }
        }
        objects.push(sample);
    }
    Ok((scenes, objects))
}

/// The test inputs aligned by id, in the order of `L.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionInputs {
    /// Sample ids, in `L.csv` order.
    pub ids: Vec<String>,
    /// The scene class names (`S.csv`'s header).
    pub scene_names: Vec<String>,
    /// The object class names (`O.csv`'s header).
    pub object_names: Vec<String>,
    /// The true scene index of each sample.
    pub truth: Vec<usize>,
    /// `n × S` scene scores, rows in `ids` order.
    pub scene_scores: Array2<f64>,
    /// `n × O` object scores, rows in `ids` order.
    pub object_scores: Array2<f64>,
}

impl FusionInputs {
    /// Reads the three files and matches their rows by id (see the [module docs](self)).
    pub fn read(
        scene_path: impl AsRef<Path>,
        object_path: impl AsRef<Path>,
        labels_path: impl AsRef<Path>,
    ) -> Result<Self> {
        let labels_path = labels_path.as_ref();
        let scenes = ScoreTable::read(scene_path)?;
        let objects = ScoreTable::read(object_path)?;
        let labels = LabelTable::read(labels_path)?;
        Self::align(&scenes, &objects, &labels, labels_path)
    }

    /// Matches the rows of `scenes` and `objects` to `labels` by id.
    pub fn align(
        scenes: &ScoreTable,
        objects: &ScoreTable,
        labels: &LabelTable,
        labels_path: &Path,
    ) -> Result<Self> {
        if labels.ids.is_empty() {
            return Err(Error::format(labels_path, "no samples after the header"));
        }
        let mut truth = Vec::with_capacity(labels.ids.len());
        for (scene, &line) in labels.scenes.iter().zip(&labels.lines) {
            truth.push(class_index(
                labels_path,
                line,
                "scene",
                scene,
                &scenes.classes,
            )?);
        }
        let scene_scores = gather(scenes, labels, labels_path)?;
        let object_scores = gather(objects, labels, labels_path)?;
        Ok(Self {
            ids: labels.ids.clone(),
            scene_names: scenes.classes.clone(),
            object_names: objects.classes.clone(),
            truth,
            scene_scores,
            object_scores,
        })
    }

    /// In-memory inputs (the path `bidirnet rooms` takes), checked as [`FusionInputs::read`]
    /// checks the files: at least one sample, unique non-empty ids, unique non-empty class
    /// names, `truth < S`, an `n × S` and an `n × O` matrix of finite non-negative scores.
    /// Ids and names must also be writable as CSV fields (no `,`, `"`, `;` or line break;
    /// no leading or trailing space), so that [`FusionInputs::to_csv`] reads back the same.
    pub fn new(
        ids: Vec<String>,
        scene_names: Vec<String>,
        object_names: Vec<String>,
        truth: Vec<usize>,
        scene_scores: Array2<f64>,
        object_scores: Array2<f64>,
    ) -> Result<Self> {
        let n = ids.len();
        if n == 0 {
            return Err(Error::InvalidParameter("no samples to fuse".into()));
        }
        check_fields("id", &ids)?;
        check_fields("scene name", &scene_names)?;
        check_fields("object name", &object_names)?;
        check_len(truth.len(), n, "true scenes")?;
        if let Some(&bad) = truth.iter().find(|&&t| t >= scene_names.len()) {
            return Err(Error::InvalidParameter(format!(
                "true scene {bad} is not below the {} scenes",
                scene_names.len()
            )));
        }
        check_scores("scene", &scene_scores, (n, scene_names.len()))?;
        check_scores("object", &object_scores, (n, object_names.len()))?;
        Ok(Self {
            ids,
            scene_names,
            object_names,
            truth,
            scene_scores,
            object_scores,
        })
    }

    /// The three files of the [module docs](self) as text: `S.csv`, `O.csv`, `L.csv`.
    /// Scores are written in Rust's shortest round-trip form, so reading them back gives
    /// the same `f64`s.
    pub fn to_csv(&self) -> FusionCsv {
        let labels = self
            .truth
            .iter()
            .map(|&t| vec![self.scene_names[t].clone()])
            .collect::<Vec<_>>();
        FusionCsv {
            scene_scores: table_csv(&["id"], &self.scene_names, &self.ids, |r| {
                self.scene_scores
                    .row(r)
                    .iter()
                    .map(f64::to_string)
                    .collect()
            }),
            object_scores: table_csv(&["id"], &self.object_names, &self.ids, |r| {
                self.object_scores
                    .row(r)
                    .iter()
                    .map(f64::to_string)
                    .collect()
            }),
            labels: table_csv(&["id", "scene"], &[], &self.ids, |r| labels[r].clone()),
        }
    }

    /// Algorithm 1 on the training labels of `T.csv`, named with these classes.
    pub fn build_association(&self, train_path: impl AsRef<Path>) -> Result<Association> {
        let (scenes, objects) =
            read_training_labels(train_path, &self.scene_names, &self.object_names)?;
        Association::from_labels(
            &scenes,
            &objects,
            self.scene_names.len(),
            self.object_names.len(),
        )?
        .with_names(self.scene_names.clone(), self.object_names.clone())
    }

    /// Fails unless `assoc` (read from `path`) has exactly these scene and object names, in
    /// the same order.
    pub fn check_association(&self, assoc: &Association, path: &Path) -> Result<()> {
        if assoc.scene_names != self.scene_names {
            return Err(Error::format(
                path,
                format!(
                    "the association's scenes {:?} differ from the scene score columns {:?}",
                    assoc.scene_names, self.scene_names
                ),
            ));
        }
        if assoc.object_names != self.object_names {
            return Err(Error::format(
                path,
                format!(
                    "the association's objects {:?} differ from the object score columns {:?}",
                    assoc.object_names, self.object_names
                ),
            ));
        }
        Ok(())
    }
}

/// The text of the three input files of `bidirnet fuse` (see [`FusionInputs::to_csv`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FusionCsv {
    /// `S.csv`: `id,<scene 1>,...`.
    pub scene_scores: String,
    /// `O.csv`: `id,<object 1>,...`.
    pub object_scores: String,
    /// `L.csv`: `id,scene`.
    pub labels: String,
}

/// `T.csv` (header `id,scene,objects`) for training samples given as indices, as
/// [`read_training_labels`] reads it back; ids and names are checked as in
/// [`FusionInputs::new`].
pub fn training_labels_csv(
    ids: &[String],
    scenes: &[usize],
    objects: &[Vec<usize>],
    scene_names: &[String],
    object_names: &[String],
) -> Result<String> {
    check_fields("id", ids)?;
    check_fields("scene name", scene_names)?;
    check_fields("object name", object_names)?;
    check_len(scenes.len(), ids.len(), "training scenes")?;
    check_len(objects.len(), ids.len(), "training object lists")?;
    let name = |names: &[String], i: usize, what: &str| {
        names.get(i).cloned().ok_or_else(|| {
            Error::InvalidParameter(format!("{what} {i} is not below {}", names.len()))
        })
    };
    let mut rows = Vec::with_capacity(ids.len());
    for (&s, list) in scenes.iter().zip(objects) {
        let listed: Result<Vec<String>> = list
            .iter()
            .map(|&o| name(object_names, o, "object"))
            .collect();
        rows.push(vec![name(scene_names, s, "scene")?, listed?.join(";")]);
    }
    Ok(table_csv(&["id", "scene", "objects"], &[], ids, |r| {
        rows[r].clone()
    }))
}

/// A CSV text: the header `fixed` + `classes`, then `id,<fields of row r>` per id.
fn table_csv(
    fixed: &[&str],
    classes: &[String],
    ids: &[String],
    fields: impl Fn(usize) -> Vec<String>,
) -> String {
    let mut header: Vec<&str> = fixed.to_vec();
    header.extend(classes.iter().map(String::as_str));
    let mut s = header.join(",");
    s.push('\n');
    for (r, id) in ids.iter().enumerate() {
        s.push_str(id);
        for f in fields(r) {
            s.push(',');
            s.push_str(&f);
        }
        s.push('\n');
    }
    s
}

/// Checks that `values` are unique, non-empty and safe as CSV fields.
fn check_fields(what: &str, values: &[String]) -> Result<()> {
    if values.is_empty() {
        return Err(Error::InvalidParameter(format!("no {what}s")));
    }
    for (i, v) in values.iter().enumerate() {
        if v.is_empty() || v.trim() != v || v.contains([',', '"', ';', '\n', '\r']) {
            return Err(Error::InvalidParameter(format!(
                "{what} '{v}' cannot be a CSV field (empty, padded, or holding , \" ; or a line break)"
            )));
        }
        if values[..i].contains(v) {
            return Err(Error::InvalidParameter(format!(
                "{what} '{v}' appears twice"
            )));
        }
    }
    Ok(())
}

fn check_len(actual: usize, expected: usize, what: &str) -> Result<()> {
    if actual != expected {
        return Err(Error::Shape(format!(
            "{actual} {what} for {expected} samples"
        )));
    }
    Ok(())
}

/// Checks an `(n, k)` score matrix of finite non-negative values.
fn check_scores(what: &str, scores: &Array2<f64>, shape: (usize, usize)) -> Result<()> {
    if scores.dim() != shape {
        return Err(Error::Shape(format!(
            "{what} scores are {:?}, expected {shape:?} (samples × classes)",
            scores.dim()
        )));
    }
    if let Some(bad) = scores.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
        return Err(Error::InvalidParameter(format!(
            "{what} score {bad} must be finite and non-negative"
        )));
    }
    Ok(())
}

/// The rows of `table` in the order of `labels`; every id must match one-to-one.
fn gather(table: &ScoreTable, labels: &LabelTable, labels_path: &Path) -> Result<Array2<f64>> {
    let index: HashMap<&str, usize> = table
        .ids
        .iter()
        .enumerate()
        .map(|(i, id)| (id.as_str(), i))
        .collect();
    let label_ids: HashMap<&str, ()> = labels.ids.iter().map(|id| (id.as_str(), ())).collect();
    for (id, &line) in table.ids.iter().zip(&table.lines) {
        if !label_ids.contains_key(id.as_str()) {
            return Err(line_error(
                &table.path,
                line,
                format!("id '{id}' is not in {}", labels_path.display()),
            ));
        }
    }
    let mut out = Array2::zeros((labels.ids.len(), table.classes.len()));
    for (r, (id, &line)) in labels.ids.iter().zip(&labels.lines).enumerate() {
        let Some(&i) = index.get(id.as_str()) else {
            return Err(line_error(
                labels_path,
                line,
                format!("id '{id}' is not in {}", table.path.display()),
            ));
        };
        out.row_mut(r).assign(&table.scores.row(i));
    }
    Ok(out)
}

/// The index of the largest value; the lowest such index on ties.
fn argmax(v: ndarray::ArrayView1<f64>) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// One row of Table 2. The field names are a stable JSON format (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRow {
    /// `scene_classifier`, `case1` or `case2`.
    pub method: String,
    /// A human-readable name.
    pub label: String,
    /// Mean over classes of the one-vs-rest recall.
    pub recall: f64,
    /// Mean over classes of the one-vs-rest precision.
    pub precision: f64,
    /// Mean over classes of the per-class F1.
    pub f1: f64,
    /// `2·recall·precision / (recall + precision)` of the means (Table 2's F1).
    pub f1_of_macro_pr: f64,
    /// Mean over classes of the one-vs-rest accuracy (Table 2's accuracy).
    pub accuracy: f64,
    /// `trace(confusion) / n`.
    pub multiclass_accuracy: f64,
    /// The confusion matrix with per-class and macro metrics.
    pub report: EvalReport,
}

impl MethodRow {
    fn new(
        method: &str,
        label: &str,
        classes: &[String],
        truth: &[usize],
        pred: &[usize],
    ) -> Result<Self> {
        let cm = ConfusionMatrix::from_predictions(classes.to_vec(), truth, pred)?;
        let report = EvalReport::from(&cm);
        let m = &report.macro_avg;
        let pr = m.precision + m.recall;
        Ok(Self {
            method: method.into(),
            label: label.into(),
            recall: m.recall,
            precision: m.precision,
            f1: m.f1,
            f1_of_macro_pr: if pr == 0.0 {
                0.0
            } else {
                2.0 * m.precision * m.recall / pr
            },
            accuracy: m.accuracy,
            multiclass_accuracy: report.accuracy,
            report,
        })
    }
}

/// `table2.json` (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table2 {
    /// Always [`TABLE2_FORMAT`].
    pub format: String,
    /// Always [`TABLE2_VERSION`].
    pub version: u32,
    /// The number of Case 2 candidates.
    pub top_k: usize,
    /// The number of test samples.
    pub n_samples: usize,
    /// The scene classes, in `S.csv`'s order.
    pub classes: Vec<String>,
    /// How the figures are averaged, in words ([`AVERAGING`]).
    pub averaging: String,
    /// `scene_classifier`, `case1`, `case2`, in that order.
    pub methods: Vec<MethodRow>,
}

impl Table2 {
    /// The table as Markdown: rates to 4 decimals, accuracies in % to 2 decimals.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "# Table 2: comparison of techniques\n\n{} test samples, {} scene classes, top-k = {}.\n\n\
             | Method | Recall | Precision | F1 | F1 (of mean P, R) | Accuracy (one-vs-rest, mean) | Accuracy (multi-class) |\n\
             |---|---|---|---|---|---|---|\n",
            self.n_samples,
            self.classes.len(),
            self.top_k
        );
        for m in &self.methods {
            let _ = writeln!(
                s,
                "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2}% | {:.2}% |",
                m.label,
                m.recall,
                m.precision,
                m.f1,
                m.f1_of_macro_pr,
                100.0 * m.accuracy,
                100.0 * m.multiclass_accuracy
            );
        }
        s.push_str(
            "\nRecall, precision, F1 and the first accuracy are unweighted means over scene \
             classes of the one-vs-rest values of Appendix A; \"F1 (of mean P, R)\" is the \
             harmonic mean of the mean precision and mean recall, as the thesis' Table 2 \
             reports it; the multi-class accuracy is the fraction of samples classified right.\n",
        );
        s
    }
}

/// The predictions of the three methods and Table 2.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionOutcome {
    /// Sample ids, in `L.csv` order.
    pub ids: Vec<String>,
    /// The scene class names.
    pub classes: Vec<String>,
    /// True scene of each sample.
    pub truth: Vec<usize>,
    /// `argmax` of the scene scores.
    pub scene_classifier: Vec<usize>,
    /// Case 1: objects through `M` only.
    pub case1: Vec<usize>,
    /// Case 2: Algorithm 2 with `top_k` candidates.
    pub case2: Vec<usize>,
    /// The metrics.
    pub table2: Table2,
}

impl FusionOutcome {
    /// `predictions.csv`: `id,truth,scene_classifier,case1,case2` with class names.
    pub fn predictions_csv(&self) -> String {
        let mut s = String::from("id,truth,scene_classifier,case1,case2\n");
        for i in 0..self.ids.len() {
            let _ = writeln!(
                s,
                "{},{},{},{},{}",
                self.ids[i],
                self.classes[self.truth[i]],
                self.classes[self.scene_classifier[i]],
                self.classes[self.case1[i]],
                self.classes[self.case2[i]]
            );
        }
        s
    }
}

/// Runs the scene classifier, Case 1 and Case 2 on `inputs` and scores them.
pub fn evaluate(inputs: &FusionInputs, assoc: &Association, top_k: usize) -> Result<FusionOutcome> {
    if top_k == 0 {
        return Err(Error::InvalidParameter("--top-k must be at least 1".into()));
    }
    if assoc.n_scenes() != inputs.scene_names.len()
        || assoc.n_objects() != inputs.object_names.len()
    {
        return Err(Error::Shape(format!(
            "a {} × {} association for {} scenes and {} objects",
            assoc.n_scenes(),
            assoc.n_objects(),
            inputs.scene_names.len(),
            inputs.object_names.len()
        )));
    }
    let scene_classifier: Vec<usize> = inputs.scene_scores.rows().into_iter().map(argmax).collect();
    let case1 = assoc.predict_from_objects_batch(inputs.object_scores.view())?;
    let case2 = assoc.fuse_batch(
        inputs.scene_scores.view(),
        inputs.object_scores.view(),
        top_k,
    )?;
    let classes = &inputs.scene_names;
    let methods = vec![
        MethodRow::new(
            "scene_classifier",
            "Scene classifier (argmax of scene scores)",
            classes,
            &inputs.truth,
            &scene_classifier,
        )?,
        MethodRow::new(
            "case1",
            "Case 1: objects with the association M",
            classes,
            &inputs.truth,
            &case1,
        )?,
        MethodRow::new(
            "case2",
            "Case 2: scene scores and objects with M (Algorithm 2)",
            classes,
            &inputs.truth,
            &case2,
        )?,
    ];
    Ok(FusionOutcome {
        ids: inputs.ids.clone(),
        classes: classes.clone(),
        truth: inputs.truth.clone(),
        scene_classifier,
        case1,
        case2,
        table2: Table2 {
            format: TABLE2_FORMAT.into(),
            version: TABLE2_VERSION,
            top_k,
            n_samples: inputs.ids.len(),
            classes: classes.clone(),
            averaging: AVERAGING.into(),
            methods,
        },
    })
}

/// The mean and the sample standard deviation (`n − 1` in the denominator; 0 for one value)
/// of one figure across folds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// `(1/n) Σ xᵢ`.
    pub mean: f64,
    /// `√(Σ (xᵢ − mean)² / (n − 1))`.
    pub std: f64,
}

impl MeanStd {
    /// Of `values` (at least one).
    fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let squares: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
        let std = if values.len() > 1 {
            (squares / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, std }
    }
}

/// One method's Table 2 figures across folds (the fields of [`MethodRow`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// `scene_classifier`, `case1` or `case2`.
    pub method: String,
    /// A human-readable name.
    pub label: String,
    pub recall: MeanStd,
    pub precision: MeanStd,
    pub f1: MeanStd,
    pub f1_of_macro_pr: MeanStd,
    pub accuracy: MeanStd,
    pub multiclass_accuracy: MeanStd,
}

/// Each method's figures averaged over the folds' tables: every fold's Table 2 is computed on
/// its own test samples (means over classes as in the [module docs](self)), then each figure
/// is averaged over folds with its standard deviation.
///
/// # Errors
/// [`Error::InvalidParameter`] if `tables` is empty or the tables do not list the same
/// methods and classes in the same order.
pub fn summarize_folds(tables: &[Table2]) -> Result<Vec<MethodSummary>> {
    let Some(first) = tables.first() else {
        return Err(Error::InvalidParameter("no folds to summarize".into()));
    };
    let methods: Vec<&str> = first.methods.iter().map(|m| m.method.as_str()).collect();
    for (f, t) in tables.iter().enumerate() {
        let these: Vec<&str> = t.methods.iter().map(|m| m.method.as_str()).collect();
        if these != methods || t.classes != first.classes {
            return Err(Error::InvalidParameter(format!(
                "fold {} has methods {these:?} and classes {:?}, fold 1 {methods:?} and {:?}",
                f + 1,
                t.classes,
                first.classes
            )));
        }
    }
    let summary = |i: usize, field: fn(&MethodRow) -> f64| {
        MeanStd::of(
            &tables
                .iter()
                .map(|t| field(&t.methods[i]))
                .collect::<Vec<_>>(),
        )
    };
    Ok(first
        .methods
        .iter()
        .enumerate()
        .map(|(i, m)| MethodSummary {
            method: m.method.clone(),
            label: m.label.clone(),
            recall: summary(i, |r| r.recall),
            precision: summary(i, |r| r.precision),
            f1: summary(i, |r| r.f1),
            f1_of_macro_pr: summary(i, |r| r.f1_of_macro_pr),
            accuracy: summary(i, |r| r.accuracy),
            multiclass_accuracy: summary(i, |r| r.multiclass_accuracy),
        })
        .collect())
}

/// Markdown rows `| label | recall | precision | F1 | F1 (of mean P, R) | accuracy |
/// multi-class accuracy |`, each figure as `mean ± std` (rates to 3 decimals, accuracies in %
/// to 1 decimal), under the same header as [`Table2::to_markdown`].
pub fn summary_markdown(rows: &[MethodSummary]) -> String {
    let rate = |m: MeanStd| format!("{:.3} ± {:.3}", m.mean, m.std);
    let pct = |m: MeanStd| format!("{:.1}% ± {:.1}", 100.0 * m.mean, 100.0 * m.std);
    let mut s = String::from(
        "| Method | Recall | Precision | F1 | F1 (of mean P, R) | Accuracy (one-vs-rest, mean) | Accuracy (multi-class) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r.label,
            rate(r.recall),
            rate(r.precision),
            rate(r.f1),
            rate(r.f1_of_macro_pr),
            pct(r.accuracy),
            pct(r.multiclass_accuracy)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn err_of<T: std::fmt::Debug>(r: Result<T>) -> String {
        r.unwrap_err().to_string()
    }

    #[test]
    fn score_table_parses_and_trims() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "s.csv", "id, a ,b\r\nx,0.5,1\n\ny, 0 ,2e-1\n");
        let t = ScoreTable::read(&p).unwrap();
        assert_eq!(t.classes, ["a", "b"]);
        assert_eq!(t.ids, ["x", "y"]);
        // Line 3 is blank and skipped, so the second row is on line 4.
        assert_eq!(t.lines, [2, 4]);
        assert_eq!(t.scores, ndarray::array![[0.5, 1.0], [0.0, 0.2]]);
    }

    #[test]
    fn bad_scores_name_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        for (text, needle) in [
            ("id,a,b\nx,1,NaN\n", "line 2: score NaN"),
            ("id,a,b\nx,1,2\ny,inf,0\n", "line 3: score inf"),
            ("id,a,b\nx,-1,0\n", "line 2: score -1"),
            ("id,a,b\nx,1\n", "line 2: 2 columns, expected 3"),
            ("id,a,b\nx,1,zz\n", "line 2: 'zz'"),
            (
                "id,a,b\nx,1,2\nx,0,0\n",
                "line 3: duplicate id 'x' (first on line 2)",
            ),
            ("id,a,a\nx,1,2\n", "line 1: class name 'a' appears twice"),
            ("id,a,b\n\"x\",1,2\n", "line 2: quotes are not supported"),
            ("name,a\nx,1\n", "line 1: the header must start with 'id'"),
            ("\n\n", "empty file"),
        ] {
            let p = write(d.path(), "s.csv", text);
            let e = err_of(ScoreTable::read(&p));
            assert!(e.contains("s.csv") && e.contains(needle), "{text:?}: {e}");
        }
        let e = err_of(ScoreTable::read(d.path().join("missing.csv")));
        assert!(e.contains("missing.csv"), "{e}");
    }

    #[test]
    fn training_labels_map_names_and_allow_empty_lists() {
        let d = tempfile::tempdir().unwrap();
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let (sc, ob) = (names(&["k", "o"]), names(&["cup", "pc"]));
        let p = write(
            d.path(),
            "t.csv",
            "id,scene,objects\n1,k,cup;pc\n2,o,\n3,o, pc \n",
        );
        let (s, o) = read_training_labels(&p, &sc, &ob).unwrap();
        assert_eq!(s, [0, 1, 1]);
        assert_eq!(o, vec![vec![0, 1], vec![], vec![1]]);
        let p = write(d.path(), "t.csv", "id,scene,objects\n1,k,cup;lamp\n");
        let e = err_of(read_training_labels(&p, &sc, &ob));
        assert!(e.contains("t.csv: line 2: unknown object 'lamp'"), "{e}");
        let p = write(d.path(), "t.csv", "id,scene,objects\n1,beach,cup\n");
        let e = err_of(read_training_labels(&p, &sc, &ob));
        assert!(e.contains("line 2: unknown scene 'beach'"), "{e}");
    }

    #[test]
    fn ids_must_match_one_to_one() {
        let d = tempfile::tempdir().unwrap();
        let s = write(d.path(), "s.csv", "id,k,o\na,1,0\nb,0,1\n");
        let o = write(d.path(), "o.csv", "id,cup\nb,1\na,0\n");
        let l = write(d.path(), "l.csv", "id,scene\nb,o\na,k\n");
        let inputs = FusionInputs::read(&s, &o, &l).unwrap();
        // Rows follow l.csv's order: b then a.
        assert_eq!(inputs.ids, ["b", "a"]);
        assert_eq!(inputs.truth, [1, 0]);
        assert_eq!(inputs.scene_scores, ndarray::array![[0.0, 1.0], [1.0, 0.0]]);
        assert_eq!(inputs.object_scores, ndarray::array![[1.0], [0.0]]);
        let l2 = write(d.path(), "l2.csv", "id,scene\nb,o\n");
        let e = err_of(FusionInputs::read(&s, &o, &l2));
        assert!(e.contains("s.csv: line 2: id 'a' is not in"), "{e}");
        let l3 = write(d.path(), "l3.csv", "id,scene\nb,o\na,k\nc,k\n");
        let e = err_of(FusionInputs::read(&s, &o, &l3));
        assert!(e.contains("l3.csv: line 4: id 'c' is not in"), "{e}");
        let l4 = write(d.path(), "l4.csv", "id,scene\nb,beach\na,k\n");
        let e = err_of(FusionInputs::read(&s, &o, &l4));
        assert!(e.contains("l4.csv: line 2: unknown scene 'beach'"), "{e}");
    }

    #[test]
    fn method_row_averages_one_vs_rest() {
        // 3 classes, truth [0, 1, 2], prediction [0, 0, 2]. One-vs-rest (N = 3):
        // class 0: TP 1, FP 1, FN 0, TN 1 -> R 1, P 1/2, F1 2/3, acc 2/3;
        // class 1: TP 0, FP 0, FN 1, TN 2 -> R 0, P 0 (0/0), F1 0, acc 2/3;
        // class 2: TP 1, FP 0, FN 0, TN 2 -> R 1, P 1, F1 1, acc 1.
        let classes: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let m = MethodRow::new("x", "x", &classes, &[0, 1, 2], &[0, 0, 2]).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(m.recall, 2.0 / 3.0));
        assert!(close(m.precision, 0.5));
        assert!(close(m.f1, 5.0 / 9.0)); // (2/3 + 0 + 1) / 3
        assert!(close(m.f1_of_macro_pr, 4.0 / 7.0)); // 2·(2/3)·(1/2) / (2/3 + 1/2)
        assert!(close(m.accuracy, 7.0 / 9.0)); // (2/3 + 2/3 + 1) / 3
        assert!(close(m.multiclass_accuracy, 2.0 / 3.0));
        // The thesis' Table 2 F1 is the same harmonic mean of its mean P and R: Places205
        // row, recall 0.5286 and precision 0.9433 give 0.6775.
        let (r, p) = (0.5286_f64, 0.9433_f64);
        assert!((2.0 * r * p / (r + p) - 0.6775).abs() < 5e-5);
    }

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// 4 test rooms over the scenes kitchen, office, bath and the objects sink, pc, cup.
    fn small_inputs() -> FusionInputs {
        FusionInputs::new(
            names(&["r1", "r2", "r3", "r4"]),
            names(&["kitchen", "office", "bath"]),
            names(&["sink", "pc", "cup"]),
            vec![0, 1, 2, 2],
            ndarray::array![
                [0.3, 0.5, 0.2],
                [0.1, 0.6, 0.3],
                [0.45, 0.1, 0.45],
                [1.0 / 3.0, 0.1, 0.2]
            ],
            ndarray::array![
                [1.0, 0.0, 0.5],
                [0.0, 0.9, 0.1],
                [0.8, 0.0, 0.0],
                [0.0, 0.0, 0.0]
            ],
        )
        .unwrap()
    }

    #[test]
    fn in_memory_and_csv_paths_give_the_same_table_2() {
        let inputs = small_inputs();
        let (train_ids, train_scenes, train_objects) = (
            names(&["t1", "t2", "t3", "t4"]),
            vec![0, 0, 1, 2],
            vec![vec![0, 2], vec![0], vec![1, 2], vec![0]],
        );
        let assoc = Association::from_labels(&train_scenes, &train_objects, 3, 3)
            .unwrap()
            .with_names(inputs.scene_names.clone(), inputs.object_names.clone())
            .unwrap();
        let in_memory = evaluate(&inputs, &assoc, 2).unwrap();
        let d = tempfile::tempdir().unwrap();
        let csv = inputs.to_csv();
        let s = write(d.path(), "s.csv", &csv.scene_scores);
        let o = write(d.path(), "o.csv", &csv.object_scores);
        let l = write(d.path(), "l.csv", &csv.labels);
        let t_text = training_labels_csv(
            &train_ids,
            &train_scenes,
            &train_objects,
            &inputs.scene_names,
            &inputs.object_names,
        )
        .unwrap();
        assert_eq!(t_text.lines().nth(1), Some("t1,kitchen,sink;cup"));
        let t = write(d.path(), "t.csv", &t_text);
        let read = FusionInputs::read(&s, &o, &l).unwrap();
        // 1/3 is written in its shortest round-trip form and read back to the same bits.
        assert_eq!(read, inputs);
        let from_csv = evaluate(&read, &read.build_association(&t).unwrap(), 2).unwrap();
        assert_eq!(from_csv, in_memory);
        // Not a trivial case: on r1 (a kitchen) the scene scores say office, and the objects
        // (sink 2/3, cup 1/3 after normalization) through M give kitchen 2/3·1/2 + 1/3·1/3 =
        // 4/9 against office 1/3·2/3 = 2/9, so Case 1 and Case 2 (0.3 + 4/9 > 0.5 + 2/9) say
        // kitchen.
        let m = &in_memory;
        assert_eq!((m.scene_classifier[0], m.case1[0], m.case2[0]), (1, 0, 0));
    }

    #[test]
    fn in_memory_inputs_are_checked() {
        let ok = small_inputs();
        let with = |edit: &dyn Fn(&mut FusionInputs)| {
            let mut i = ok.clone();
            edit(&mut i);
            FusionInputs::new(
                i.ids,
                i.scene_names,
                i.object_names,
                i.truth,
                i.scene_scores,
                i.object_scores,
            )
        };
        for (edit, needle) in [
            (
                &(|i: &mut FusionInputs| i.ids[1] = "r1".into()) as &dyn Fn(&mut FusionInputs),
                "'r1' appears twice",
            ),
            (
                &|i: &mut FusionInputs| i.ids[0] = "a,b".into(),
                "cannot be a CSV field",
            ),
            (
                &|i: &mut FusionInputs| i.object_names[0] = "x;y".into(),
                "'x;y'",
            ),
            (&|i: &mut FusionInputs| i.truth[0] = 3, "true scene 3"),
            (
                &|i: &mut FusionInputs| i.object_scores[[0, 0]] = -1.0,
                "score -1",
            ),
            (
                &|i: &mut FusionInputs| i.scene_scores[[1, 1]] = f64::NAN,
                "score NaN",
            ),
            (
                &|i: &mut FusionInputs| i.scene_scores = Array2::zeros((4, 2)),
                "expected (4, 3)",
            ),
        ] {
            let e = err_of(with(edit));
            assert!(e.contains(needle), "{e}");
        }
    }

    fn table_with(accuracies: &[f64]) -> Vec<Table2> {
        let classes = names(&["a", "b"]);
        accuracies
            .iter()
            .map(|&acc| {
                let mut row =
                    MethodRow::new("case2", "Case 2", &classes, &[0, 1], &[0, 1]).unwrap();
                row.multiclass_accuracy = acc;
                Table2 {
                    format: TABLE2_FORMAT.into(),
                    version: TABLE2_VERSION,
                    top_k: 3,
                    n_samples: 2,
                    classes: classes.clone(),
                    averaging: AVERAGING.into(),
                    methods: vec![row],
                }
            })
            .collect()
    }

    #[test]
    fn folds_are_summarized_by_mean_and_sample_std() {
        // 0.5, 0.7, 0.9: mean 0.7, sample variance (0.04 + 0 + 0.04) / 2 = 0.04, std 0.2.
        let s = summarize_folds(&table_with(&[0.5, 0.7, 0.9])).unwrap();
        assert_eq!(s.len(), 1);
        assert!((s[0].multiclass_accuracy.mean - 0.7).abs() < 1e-12);
        assert!((s[0].multiclass_accuracy.std - 0.2).abs() < 1e-12);
        // Every fold perfect: recall 1 ± 0.
        assert_eq!(
            s[0].recall,
            MeanStd {
                mean: 1.0,
                std: 0.0
            }
        );
        assert_eq!(
            summarize_folds(&table_with(&[0.4])).unwrap()[0]
                .multiclass_accuracy
                .std,
            0.0
        );
        assert!(summary_markdown(&s).contains("| Case 2 | 1.000 ± 0.000 |"));
        assert!(summary_markdown(&s).contains("| 70.0% ± 20.0 |"));
        assert!(summarize_folds(&[]).is_err());
        let mut mixed = table_with(&[0.5, 0.6]);
        mixed[1].methods[0].method = "case1".into();
        assert!(err_of(summarize_folds(&mixed)).contains("fold 2"));
    }
}
