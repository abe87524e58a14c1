//! End-to-end tests of `bidirnet fuse` through the binary, on a case worked out by hand.

mod common;
use common::bidirnet;
use std::path::{Path, PathBuf};
use std::process::Output;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

// Training labels (Algorithm 1). Scenes kitchen (k), office (o), bathroom (b); objects cup,
// monitor, sink.
//   t1 kitchen {cup}; t2 kitchen {cup, sink}; t3 office {monitor, cup}; t4 bathroom {sink}.
// count_s = (k 2, o 1, b 1), all > 0, so M1 = I and M = M2.
// n(s, o):      cup monitor sink        P(o | s) = n / count_s:  cup monitor sink
//   k            2     0      1           k                       1     0     1/2
//   o            1     1      0           o                       1     1      0
//   b            0     0      1           b                       0     0      1
// Column sums of P(o | s): cup 2, monitor 1, sink 3/2, so M = M2 =
//   k (1/2, 0, 1/3);  o (1/2, 1, 0);  b (0, 0, 2/3).
const TRAIN: &str = "id,scene,objects\nt1,kitchen,cup\nt2,kitchen,cup;sink\nt3,office,monitor;cup\nt4,bathroom,sink\n";

// Test samples (Algorithm 2 normalizes both score vectors to sum 1; all S rows already do).
// s1 kitchen: S (0.7, 0.2, 0.1) -> classifier kitchen.
//   O (0.9, 0.3, 0) -> (3/4, 1/4, 0); M·O = k 3/8, o 3/8 + 1/4 = 5/8, b 0 -> Case 1 office (wrong).
//   Case 2 (top 3 = all): k 0.7 + 3/8 = 1.075, o 0.2 + 5/8 = 0.825, b 0.1 -> kitchen.
// s2 office: S (0.5, 0.4, 0.1) -> classifier kitchen (wrong).
//   O (0, 0.8, 0) -> (0, 1, 0); M·O = (0, 1, 0) -> Case 1 office.
//   Case 2: k 0.5, o 0.4 + 1 = 1.4, b 0.1 -> office (fixed by the objects).
// s3 bathroom: S (0.1, 0.1, 0.8) -> classifier bathroom.
//   O (0.2, 0, 0.6) -> (1/4, 0, 3/4); M·O = k 1/8 + 1/4 = 3/8, o 1/8, b 1/2 -> Case 1 bathroom.
//   Case 2: b 0.8 + 1/2 = 1.3 is the largest -> bathroom.
const SCENES: &str = "id,kitchen,office,bathroom\ns1,0.7,0.2,0.1\ns2,0.5,0.4,0.1\ns3,0.1,0.1,0.8\n";
// Rows deliberately in another order than the labels: matching is by id.
const OBJECTS: &str = "id,cup,monitor,sink\ns3,0.2,0,0.6\ns1,0.9,0.3,0\ns2,0,0.8,0\n";
const LABELS: &str = "id,scene\ns1,kitchen\ns2,office\ns3,bathroom\n";

struct Case {
    dir: tempfile::TempDir,
}

impl Case {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in [
            ("train.csv", TRAIN),
            ("s.csv", SCENES),
            ("o.csv", OBJECTS),
            ("l.csv", LABELS),
        ] {
            write(dir.path(), name, text);
        }
        Case { dir }
    }
    fn p(&self, name: &str) -> String {
        self.dir.path().join(name).to_string_lossy().into_owned()
    }
    fn fuse(&self, extra: &[&str]) -> Output {
        let (s, o, l, out) = (
            self.p("s.csv"),
            self.p("o.csv"),
            self.p("l.csv"),
            self.p("out"),
        );
        let mut args = vec![
            "fuse",
            "--scene-scores",
            &s,
            "--object-scores",
            &o,
            "--labels",
            &l,
            "--out",
            &out,
        ];
        args.extend_from_slice(extra);
        bidirnet(&args)
    }
    fn fails(&self, extra: &[&str]) -> String {
        let out = self.fuse(extra);
        assert!(!out.status.success(), "should fail");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "one-line error: {err}");
        err
    }
}

fn ok(out: Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn close(a: &serde_json::Value, b: f64) -> bool {
    (a.as_f64().unwrap() - b).abs() < 1e-12
}

#[test]
fn hand_worked_case_predictions_and_table2() {
    let c = Case::new();
    let train = c.p("train.csv");
    let m = c.p("m.json");
    ok(c.fuse(&["--train-labels", &train, "--save-association", &m]));
    let pred = std::fs::read_to_string(c.dir.path().join("out/predictions.csv")).unwrap();
    // The per-sample arithmetic is in the comments of TRAIN and SCENES.
    assert_eq!(
        pred,
        "id,truth,scene_classifier,case1,case2\n\
         s1,kitchen,kitchen,office,kitchen\n\
         s2,office,kitchen,office,office\n\
         s3,bathroom,bathroom,bathroom,bathroom\n"
    );
    let t: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(c.dir.path().join("out/table2.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(t["format"], "bidirnet-table2");
    assert_eq!(t["version"], 1);
    assert_eq!(t["top_k"], 3);
    assert_eq!(t["n_samples"], 3);
    let methods = t["methods"].as_array().unwrap();
    let names: Vec<&str> = methods
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["scene_classifier", "case1", "case2"]);
    // Scene classifier: truth (k, o, b), predicted (k, k, b); N = 3, one-vs-rest:
    //   kitchen TP 1 FP 1 FN 0 TN 1: R 1, P 1/2, F1 2/3, acc 2/3
    //   office  TP 0 FP 0 FN 1 TN 2: R 0, P 0 (0/0), F1 0, acc 2/3
    //   bathroom TP 1 FP 0 FN 0 TN 2: R 1, P 1, F1 1, acc 1
    // Means: R 2/3, P 1/2, F1 5/9, acc 7/9; F1 of the means 2·(2/3)(1/2)/(7/6) = 4/7;
    // multi-class accuracy 2/3.
    // Case 1: predicted (o, o, b): kitchen and office swap roles, so the same figures.
    for m in &methods[..2] {
        assert!(close(&m["recall"], 2.0 / 3.0), "{m}");
        assert!(close(&m["precision"], 0.5), "{m}");
        assert!(close(&m["f1"], 5.0 / 9.0), "{m}");
        assert!(close(&m["f1_of_macro_pr"], 4.0 / 7.0), "{m}");
        assert!(close(&m["accuracy"], 7.0 / 9.0), "{m}");
        assert!(close(&m["multiclass_accuracy"], 2.0 / 3.0), "{m}");
    }
    assert_eq!(
        methods[0]["report"]["confusion"],
        serde_json::json!([[1, 0, 0], [1, 0, 0], [0, 0, 1]])
    );
    assert_eq!(
        methods[1]["report"]["confusion"],
        serde_json::json!([[0, 1, 0], [0, 1, 0], [0, 0, 1]])
    );
    // Case 2 is right on all three samples: every figure is 1.
    for f in [
        "recall",
        "precision",
        "f1",
        "f1_of_macro_pr",
        "accuracy",
        "multiclass_accuracy",
    ] {
        assert!(close(&methods[2][f], 1.0), "{f}");
    }
    let md = std::fs::read_to_string(c.dir.path().join("out/table2.md")).unwrap();
    // 2/3 -> 0.6667, 7/9 -> 77.78%, 2/3 -> 66.67%.
    assert!(
        md.contains("| 0.6667 | 0.5000 | 0.5556 | 0.5714 | 77.78% | 66.67% |"),
        "{md}"
    );
    assert!(
        md.contains("| 1.0000 | 1.0000 | 1.0000 | 1.0000 | 100.00% | 100.00% |"),
        "{md}"
    );

    // The saved association gives the same outputs; --top-k 1 makes Case 2 the classifier.
    let pred_path = c.dir.path().join("out/predictions.csv");
    std::fs::remove_file(&pred_path).unwrap();
    ok(c.fuse(&["--association", &m]));
    assert_eq!(std::fs::read_to_string(&pred_path).unwrap(), pred);
    ok(c.fuse(&["--association", &m, "--top-k", "1"]));
    assert_eq!(
        std::fs::read_to_string(&pred_path).unwrap(),
        "id,truth,scene_classifier,case1,case2\n\
         s1,kitchen,kitchen,office,kitchen\n\
         s2,office,kitchen,office,kitchen\n\
         s3,bathroom,bathroom,bathroom,bathroom\n"
    );
}

#[test]
fn bad_inputs_are_one_line_errors_naming_file_and_line() {
    let c = Case::new();
    let train = c.p("train.csv");
    let t = ["--train-labels", train.as_str()];
    // A NaN score on line 3 of s.csv (the row of s2).
    write(c.dir.path(), "s.csv", &SCENES.replace("0.5,0.4", "0.5,NaN"));
    let e = c.fails(&t);
    assert!(e.contains("s.csv: line 3: score NaN"), "{e}");
    // A missing column on line 2 of o.csv.
    write(c.dir.path(), "s.csv", SCENES);
    write(
        c.dir.path(),
        "o.csv",
        &OBJECTS.replace("s3,0.2,0,0.6", "s3,0.2,0"),
    );
    let e = c.fails(&t);
    assert!(e.contains("o.csv: line 2: 3 columns, expected 4"), "{e}");
    // An unknown scene name on line 4 of l.csv.
    write(c.dir.path(), "o.csv", OBJECTS);
    write(
        c.dir.path(),
        "l.csv",
        &LABELS.replace("s3,bathroom", "s3,beach"),
    );
    let e = c.fails(&t);
    assert!(e.contains("l.csv: line 4: unknown scene 'beach'"), "{e}");
    // A duplicate id on line 3 of l.csv.
    write(
        c.dir.path(),
        "l.csv",
        &LABELS.replace("s2,office", "s1,office"),
    );
    let e = c.fails(&t);
    assert!(e.contains("l.csv: line 3: duplicate id 's1'"), "{e}");
    // An id of s.csv that l.csv lacks.
    write(c.dir.path(), "l.csv", "id,scene\ns1,kitchen\ns2,office\n");
    let e = c.fails(&t);
    assert!(e.contains("s.csv: line 4: id 's3' is not in"), "{e}");
    // An unknown object in the training labels, an empty file, a missing file.
    write(c.dir.path(), "l.csv", LABELS);
    write(
        c.dir.path(),
        "train.csv",
        &TRAIN.replace("t4,bathroom,sink", "t4,bathroom,towel"),
    );
    let e = c.fails(&t);
    assert!(
        e.contains("train.csv: line 5: unknown object 'towel'"),
        "{e}"
    );
    write(c.dir.path(), "train.csv", "");
    let e = c.fails(&t);
    assert!(e.contains("train.csv: empty file"), "{e}");
    let missing = c.p("nope.json");
    let e = c.fails(&["--association", &missing]);
    assert!(e.contains("nope.json"), "{e}");
    write(c.dir.path(), "train.csv", TRAIN);
    let e = c.fails(&["--train-labels", &train, "--top-k", "0"]);
    assert!(e.contains("--top-k must be at least 1"), "{e}");
    // Neither --train-labels nor --association.
    let out = c.fuse(&[]);
    assert!(!out.status.success());
}
