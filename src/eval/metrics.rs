//! Classification metrics: the confusion matrix and the one-vs-rest rates of the thesis.
//!
//! For class `c` of a `k`-class confusion matrix `C` (rows = true class, columns = predicted):
//! `TP = C[c][c]`, `FN = Σ_j C[c][j] − TP`, `FP = Σ_i C[i][c] − TP`, `TN = N − TP − FN − FP`.
//! Appendix A of the thesis then defines
//!
//! - specificity `= TN / (TN + FP)`, sensitivity `= TP / (TP + FN)` (= recall),
//! - accuracy `= (TP + TN) / (TP + TN + FP + FN)` (one-vs-rest),
//! - precision `= TP / (TP + FP)`, F1 `= 2·P·R / (P + R)`,
//!
//! which Table 1 reports per class. The overall accuracy is `trace(C) / N`. The macro average
//! is the unweighted mean over classes of each per-class value (so the macro F1 is the mean of
//! the per-class F1, not the F1 of the macro precision and recall).
//!
//! **Convention**: every ratio `0/0` (a class that never occurs, never predicted, an empty
//! matrix) is defined as `0.0`, so reports never contain NaN.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Counts of (true class, predicted class) pairs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    classes: Vec<String>,
    /// `counts[true][predicted]`.
    counts: Vec<Vec<u64>>,
}

/// The one-vs-rest metrics of one class (Appendix A). The field names are a stable JSON format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassMetrics {
    pub class: String,
    pub tp: u64,
    pub tn: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    /// Examples whose true class this is (`TP + FN`).
    pub support: u64,
    pub sensitivity: f64,
    pub specificity: f64,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// One-vs-rest accuracy `(TP + TN) / N`.
    pub accuracy: f64,
}

/// Unweighted means over classes of the [`ClassMetrics`] rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MacroMetrics {
    pub sensitivity: f64,
    pub specificity: f64,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// Mean one-vs-rest accuracy (not the overall accuracy).
    pub accuracy: f64,
}

/// Everything an evaluation writes to JSON. The field names are a stable format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub classes: Vec<String>,
    /// Overall accuracy `trace(C) / N`.
    pub accuracy: f64,
    /// `confusion[true][predicted]`.
    pub confusion: Vec<Vec<u64>>,
    pub per_class: Vec<ClassMetrics>,
    #[serde(rename = "macro")]
    pub macro_avg: MacroMetrics,
}

/// `num / den`, with `0/0` (and any `x/0`) defined as `0.0`.
fn ratio(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        0.0
    } else {
        num / den
    }
}

impl ConfusionMatrix {
    /// An all-zero matrix over `classes`.
    pub fn new(classes: Vec<String>) -> Self {
        let k = classes.len();
        ConfusionMatrix {
            classes,
            counts: vec![vec![0; k]; k],
        }
    }

    /// The matrix of the pairs `(truth[i], pred[i])`.
    ///
    /// # Errors
    /// [`Error::Shape`] if the slices differ in length or an index is not a class.
    pub fn from_predictions(classes: Vec<String>, truth: &[usize], pred: &[usize]) -> Result<Self> {
        if truth.len() != pred.len() {
            return Err(Error::Shape(format!(
                "{} true labels for {} predictions",
                truth.len(),
                pred.len()
            )));
        }
        let mut cm = ConfusionMatrix::new(classes);
        let k = cm.classes.len();
        for (i, (&t, &p)) in truth.iter().zip(pred).enumerate() {
            if t >= k || p >= k {
                return Err(Error::Shape(format!(
                    "pair {i} (true {t}, predicted {p}) is outside the {k} classes"
                )));
            }
            cm.add(t, p);
        }
        Ok(cm)
    }

    /// A matrix from its counts (rows = true class), checking that it is k × k.
    ///
    /// # Errors
    /// [`Error::Shape`] if `counts` is not square with one row per class.
    pub fn from_counts(classes: Vec<String>, counts: Vec<Vec<u64>>) -> Result<Self> {
        let k = classes.len();
        if counts.len() != k || counts.iter().any(|r| r.len() != k) {
            return Err(Error::Shape(format!("confusion counts are not {k} × {k}")));
        }
        Ok(ConfusionMatrix { classes, counts })
    }

    /// Counts one example of true class `truth` predicted as `pred`.
    ///
    /// # Panics
    /// If either index is not below the number of classes.
    pub fn add(&mut self, truth: usize, pred: usize) {
        self.counts[truth][pred] += 1;
    }

    /// The number of examples counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// The overall accuracy `trace / total` (0 for an empty matrix).
    pub fn accuracy(&self) -> f64 {
        let trace: u64 = (0..self.classes.len()).map(|i| self.counts[i][i]).sum();
        ratio(trace as f64, self.total() as f64)
    }

    /// The one-vs-rest metrics of every class, in class order: one pass over the matrix for
    /// `N`, the row sums `TP + FN` and the column sums `TP + FP`, so that thousands of
    /// classes take time linear in the k² counts.
    pub fn per_class(&self) -> Vec<ClassMetrics> {
        let n = self.total();
        let mut predicted = vec![0u64; self.classes.len()]; // column sums Σ_i C[i][c]
        for row in &self.counts {
            predicted.iter_mut().zip(row).for_each(|(p, &x)| *p += x);
        }
        (0..self.classes.len())
            .map(|c| self.class_metrics(c, n, self.counts[c].iter().sum(), predicted[c]))
            .collect()
    }

    /// Class `c`'s metrics, from `N` and its row (`actual`) and column (`predicted`) sums.
    fn class_metrics(&self, c: usize, n: u64, actual: u64, predicted: u64) -> ClassMetrics {
        let tp = self.counts[c][c];
        let fn_ = actual - tp;
        let fp = predicted - tp;
        let tn = n - tp - fn_ - fp;
        let [tpf, tnf, fpf, fnf] = [tp, tn, fp, fn_].map(|x| x as f64);
        let precision = ratio(tpf, tpf + fpf);
        let recall = ratio(tpf, tpf + fnf);
        ClassMetrics {
            class: self.classes[c].clone(),
            tp,
            tn,
            fp,
            fn_,
            support: tp + fn_,
            sensitivity: recall,
            specificity: ratio(tnf, tnf + fpf),
            precision,
            recall,
            f1: ratio(2.0 * precision * recall, precision + recall),
            accuracy: ratio(tpf + tnf, n as f64),
        }
    }

    /// The unweighted mean over classes of each per-class rate (all 0 with no class).
    pub fn macro_avg(&self) -> MacroMetrics {
        let pc = self.per_class();
        let k = pc.len() as f64;
        let mean = |f: fn(&ClassMetrics) -> f64| ratio(pc.iter().map(f).sum(), k);
        MacroMetrics {
            sensitivity: mean(|m| m.sensitivity),
            specificity: mean(|m| m.specificity),
            precision: mean(|m| m.precision),
            recall: mean(|m| m.recall),
            f1: mean(|m| m.f1),
            accuracy: mean(|m| m.accuracy),
        }
    }

    /// `counts()[true][predicted]`.
    pub fn counts(&self) -> &[Vec<u64>] {
        &self.counts
    }

    /// The class names, indexed by label.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// The matrix and the per-class metrics (in %, as Table 1) as two Markdown tables.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "Accuracy: {:.2}% ({} examples)\n\n| true \\ predicted |",
            100.0 * self.accuracy(),
            self.total()
        );
        for c in &self.classes {
            s += &format!(" {c} |");
        }
        s += &format!("\n|---|{}\n", "---:|".repeat(self.classes.len()));
        for (c, row) in self.classes.iter().zip(&self.counts) {
            s += &format!("| {c} |");
            for v in row {
                s += &format!(" {v} |");
            }
            s += "\n";
        }
        s += "\n| Class | TP | TN | FP | FN | Sensitivity | Specificity | Precision | F1 | Accuracy |\n";
        s += "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        let pct = |x: f64| format!("{:.2}%", 100.0 * x);
        for m in self.per_class() {
            s += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                m.class,
                m.tp,
                m.tn,
                m.fp,
                m.fn_,
                pct(m.sensitivity),
                pct(m.specificity),
                pct(m.precision),
                pct(m.f1),
                pct(m.accuracy)
            );
        }
        let a = self.macro_avg();
        s += &format!(
            "| macro | | | | | {} | {} | {} | {} | {} |\n",
            pct(a.sensitivity),
            pct(a.specificity),
            pct(a.precision),
            pct(a.f1),
            pct(a.accuracy)
        );
        s
    }
}

impl From<&ConfusionMatrix> for EvalReport {
    fn from(cm: &ConfusionMatrix) -> Self {
        EvalReport {
            classes: cm.classes.clone(),
            accuracy: cm.accuracy(),
            confusion: cm.counts.clone(),
            per_class: cm.per_class(),
            macro_avg: cm.macro_avg(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(k: usize) -> Vec<String> {
        (0..k).map(|i| format!("c{i}")).collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    /// Rows = true class:      A  B  C
    ///                     A [ 5, 1, 0 ]   support 6
    ///                     B [ 2, 3, 1 ]   support 6
    ///                     C [ 0, 0, 4 ]   support 4      N = 16, trace = 12
    fn three_class() -> ConfusionMatrix {
        let rows = [[5, 1, 0], [2, 3, 1], [0, 0, 4]];
        let mut cm = ConfusionMatrix::new(vec!["A".into(), "B".into(), "C".into()]);
        for (t, row) in rows.iter().enumerate() {
            for (p, &n) in row.iter().enumerate() {
                (0..n).for_each(|_| cm.add(t, p));
            }
        }
        cm
    }

    #[test]
    fn three_class_by_hand() {
        let cm = three_class();
        assert_eq!(cm.total(), 16);
        assert!(close(cm.accuracy(), 12.0 / 16.0));
        let pc = cm.per_class();
        // A: TP 5, FN 1 (row 6 − 5), FP 2 (column 5+2+0 − 5), TN 16−5−1−2 = 8.
        // B: TP 3, FN 3 (6 − 3), FP 1 (column 1+3+0 − 3), TN 16−3−3−1 = 9.
        // C: TP 4, FN 0 (4 − 4), FP 1 (column 0+1+4 − 4), TN 16−4−0−1 = 11.
        let counts: Vec<_> = pc
            .iter()
            .map(|m| (m.tp, m.tn, m.fp, m.fn_, m.support))
            .collect();
        assert_eq!(
            counts,
            vec![(5, 8, 2, 1, 6), (3, 9, 1, 3, 6), (4, 11, 1, 0, 4)]
        );
        // Sensitivity TP/(TP+FN): 5/6, 3/6, 4/4. Specificity TN/(TN+FP): 8/10, 9/10, 11/12.
        // Precision TP/(TP+FP): 5/7, 3/4, 4/5. F1 = 2TP/(2TP+FP+FN): 10/13, 6/10, 8/9.
        // One-vs-rest accuracy (TP+TN)/N: 13/16, 12/16, 15/16.
        let expect = [
            (5. / 6., 8. / 10., 5. / 7., 10. / 13., 13. / 16.),
            (3. / 6., 9. / 10., 3. / 4., 6. / 10., 12. / 16.),
            (4. / 4., 11. / 12., 4. / 5., 8. / 9., 15. / 16.),
        ];
        for (m, e) in pc.iter().zip(expect) {
            assert!(close(m.sensitivity, e.0) && close(m.recall, e.0), "{m:?}");
            assert!(close(m.specificity, e.1), "{m:?}");
            assert!(close(m.precision, e.2), "{m:?}");
            assert!(close(m.f1, e.3), "{m:?}");
            assert!(close(m.accuracy, e.4), "{m:?}");
        }
        let a = cm.macro_avg();
        // Means of the three columns above.
        assert!(close(a.sensitivity, (5. / 6. + 0.5 + 1.0) / 3.0));
        assert!(close(a.specificity, (0.8 + 0.9 + 11. / 12.) / 3.0));
        assert!(close(a.precision, (5. / 7. + 0.75 + 0.8) / 3.0));
        assert!(close(a.f1, (10. / 13. + 0.6 + 8. / 9.) / 3.0));
        assert!(close(a.accuracy, 40. / 48.));
    }

    /// A matrix consistent with every row of Table 1 (TP, FN, FP per class; 25 test images
    /// per class, N = 200). The thesis does not publish its off-diagonal entries; these were
    /// chosen (by a small greedy fill) to have the table's row sums (FN) and column sums (FP).
    fn table1() -> ConfusionMatrix {
        let rows: [[u64; 8]; 8] = [
            [19, 0, 1, 0, 1, 1, 1, 2],
            [0, 22, 0, 1, 0, 0, 1, 1],
            [0, 1, 19, 0, 0, 1, 2, 2],
            [0, 0, 0, 23, 0, 1, 1, 0],
            [0, 0, 1, 0, 16, 3, 3, 2],
            [0, 1, 0, 0, 0, 18, 4, 2],
            [1, 0, 1, 1, 1, 3, 16, 2],
            [1, 1, 0, 1, 1, 0, 0, 21],
        ];
        let classes = [
            "Chair",
            "Sofa",
            "Fridge",
            "Monitor",
            "Printer",
            "Sink",
            "Staircase",
            "Table",
        ];
        let mut cm = ConfusionMatrix::new(classes.iter().map(|s| s.to_string()).collect());
        cm.counts = rows.iter().map(|r| r.to_vec()).collect();
        cm
    }

    #[test]
    fn reproduces_thesis_table_1() {
        let cm = table1();
        // "Overall testing accuracy of the network after the fine-tuning layer = 77 %".
        assert!(close(cm.accuracy(), 0.77));
        // Table 1 columns TP, TN, FP, FN, Specificity, Sensitivity (percent, as printed).
        let table = [
            (19, 173, 2, 6, "98.86", "76"),
            (22, 172, 3, 3, "98.29", "88"),
            (19, 172, 3, 6, "98.29", "76"),
            (23, 172, 3, 2, "98.29", "92"),
            (16, 172, 3, 9, "98.29", "64"),
            (18, 166, 9, 7, "94.86", "72"),
            (16, 163, 12, 9, "93.14", "64"),
            (21, 164, 11, 4, "93.71", "84"), // printed "93.7%": 164/175 = 93.714…%
        ];
        for (m, t) in cm.per_class().iter().zip(table) {
            assert_eq!(
                (m.tp, m.tn, m.fp, m.fn_),
                (t.0, t.1, t.2, t.3),
                "{}",
                m.class
            );
            assert_eq!(format!("{:.2}", 100.0 * m.specificity), t.4, "{}", m.class);
            assert_eq!(format!("{:.0}", 100.0 * m.sensitivity), t.5, "{}", m.class);
        }
        // Chair, worked out: 173 / (173 + 2) = 0.98857…, 19 / (19 + 6) = 0.76.
        let chair = &cm.per_class()[0];
        assert!(close(chair.specificity, 173.0 / 175.0));
        assert!(close(chair.sensitivity, 0.76));
    }

    #[test]
    fn zero_over_zero_is_zero() {
        // Class c2 never occurs and is never predicted: every ratio about it is 0/0.
        let cm = ConfusionMatrix::from_predictions(names(3), &[0, 1], &[0, 0]).unwrap();
        let m = &cm.per_class()[2];
        assert_eq!((m.sensitivity, m.precision, m.f1), (0.0, 0.0, 0.0));
        // c1: TP 0, FP 0 → precision 0/0 = 0; F1 = 0 (P + R = 0).
        assert_eq!(
            (cm.per_class()[1].precision, cm.per_class()[1].f1),
            (0.0, 0.0)
        );
        let empty = ConfusionMatrix::new(names(2));
        assert_eq!(empty.accuracy(), 0.0);
        assert!(empty.per_class().iter().all(|m| m.accuracy == 0.0));
        assert_eq!(ConfusionMatrix::new(vec![]).macro_avg().f1, 0.0);
    }

    #[test]
    fn from_predictions_checks_its_input() {
        let ok = ConfusionMatrix::from_predictions(names(2), &[0, 1, 1], &[0, 1, 0]).unwrap();
        assert_eq!(ok.counts(), &[vec![1, 0], vec![1, 1]]);
        assert!(ConfusionMatrix::from_predictions(names(2), &[0], &[]).is_err());
        assert!(ConfusionMatrix::from_predictions(names(2), &[0], &[2]).is_err());
    }

    #[test]
    fn report_json_uses_the_stable_field_names() {
        let cm = three_class();
        let report = EvalReport::from(&cm);
        let json = serde_json::to_value(&report).unwrap();
        for key in ["classes", "accuracy", "confusion", "per_class", "macro"] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
        let class = &json["per_class"][0];
        for key in [
            "class",
            "tp",
            "tn",
            "fp",
            "fn",
            "support",
            "sensitivity",
            "specificity",
        ] {
            assert!(class.get(key).is_some(), "missing {key}");
        }
        assert_eq!(class["fn"], 1);
        let back: EvalReport = serde_json::from_value(json).unwrap();
        assert_eq!(back, report);
        let md = cm.to_markdown();
        assert!(
            md.contains("75.00%") && md.contains("| A | 5 | 1 | 0 |"),
            "{md}"
        );
    }

    #[test]
    fn per_class_metrics_of_thousands_of_classes_take_time_linear_in_the_matrix() {
        // 3000 classes, 9·10⁶ counts: recomputing N for each class (as before issue #26)
        // adds 2.7·10¹⁰ numbers, 30 s and more; one pass over the matrix takes milliseconds.
        let k = 3000;
        let counts: Vec<Vec<u64>> = (0..k)
            .map(|t| {
                (0..k)
                    .map(|p| u64::from(t == p) + u64::from((t + 2 * p) % 7 == 0))
                    .collect()
            })
            .collect();
        let cm = ConfusionMatrix::from_counts(names(k), counts).unwrap();
        let start = std::time::Instant::now();
        let pc = cm.per_class();
        let took = start.elapsed();
        assert!(took < std::time::Duration::from_secs(5), "{took:?}");
        // Class 5 against its row and column summed here.
        let row: u64 = cm.counts()[5].iter().sum();
        let col: u64 = cm.counts().iter().map(|r| r[5]).sum();
        let m = &pc[5];
        assert_eq!((m.tp + m.fn_, m.tp + m.fp), (row, col));
        assert_eq!(m.tp + m.tn + m.fp + m.fn_, cm.total());
    }
}
