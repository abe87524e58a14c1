//! What a newcomer meets in the first hour (issue #18): class names in any script drawn whole
//! in the figures, `eval`'s output, the hint for a folder of train/test splits, and the
//! named fields of `localize --json`'s `best`.

mod common;
use bidirnet::eval::metrics::ConfusionMatrix;
use bidirnet::figures::confusion_canvas;
use bidirnet::figures::text::has_glyphs;
use common::fixtures::named_image_folder;
use common::{bidirnet, ok, s};

/// A 3-class matrix whose class names are `names`.
fn matrix(names: [&str; 3]) -> ConfusionMatrix {
    let mut cm = ConfusionMatrix::new(names.iter().map(|n| n.to_string()).collect());
    for (t, p) in [(0, 0), (0, 1), (1, 1), (2, 2), (2, 0), (1, 1)] {
        cm.add(t, p);
    }
    cm
}

#[test]
fn confusion_matrix_draws_non_ascii_names_whole() {
    let names = ["größe", "стул", "hourglass_with_a_long_name"];
    assert!(names.iter().all(|n| has_glyphs(n)));
    let fig = confusion_canvas(&matrix(names), "Test set").unwrap();
    // Each row label is the whole name (no "hourg~"), and every text lies inside the image.
    for (i, n) in names.iter().enumerate() {
        let label = format!("{} {n}", i + 1);
        assert!(fig.texts.iter().any(|t| t.text == label), "{label} missing");
    }
    assert!(fig.outside().is_empty(), "{:?}", fig.outside());
    // Drawn as glyphs of their own, not as '?' (the 8×8 font drew both alike).
    let asked = confusion_canvas(&matrix(["gr??e", "????", names[2]]), "Test set").unwrap();
    assert_eq!(asked.img.dimensions(), fig.img.dimensions());
    assert_ne!(asked.img, fig.img);
}

#[test]
fn eval_prints_the_accuracy_once_and_has_no_seed() {
    let dir = tempfile::tempdir().unwrap();
    let (data, model, png) = (
        dir.path().join("data"),
        dir.path().join("model"),
        dir.path().join("cm.png"),
    );
    named_image_folder(&data, &["größe", "стул"]);
    let train = [
        "train",
        "--data",
        s(&data),
        "--size",
        "8",
        "--hidden",
        "4",
        "--max-epochs",
        "3",
        "--finetune-epochs",
        "3",
        "--quiet",
        "--out",
        s(&model),
    ];
    ok(&train);
    let out = ok(&[
        "eval",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--png",
        s(&png),
    ]);
    assert_eq!(out.to_lowercase().matches("accuracy: ").count(), 1, "{out}");
    assert!(
        out.contains("(6 examples)") && out.contains("стул"),
        "{out}"
    );
    assert!(image::open(&png).is_ok());
    let seeded = bidirnet(&[
        "eval",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--seed",
        "2",
    ]);
    assert_eq!(
        seeded.status.code(),
        Some(2),
        "--seed should be refused by the parser"
    );
}

#[test]
fn a_folder_of_train_test_splits_gets_a_hint() {
    let (dir, outside) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for split in ["train", "test"] {
        named_image_folder(&dir.path().join(split), &["a", "b"]);
    }
    // The model folder outside the data (an output inside it is refused first).
    let out = bidirnet(&[
        "train",
        "--data",
        s(dir.path()),
        "--out",
        s(&outside.path().join("m")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let (train, test) = (dir.path().join("train"), dir.path().join("test"));
    let hint = format!("--data {} --test {}", train.display(), test.display());
    assert!(
        err.contains("no image file") && err.contains(&hint),
        "{err}"
    );
}

#[test]
fn localize_json_names_the_best_block() {
    let dir = tempfile::tempdir().unwrap();
    let office = dir.path().join("office");
    ok(&["office", "--quick", "--quiet", "--out", s(&office)]);
    let js = dir.path().join("det.json");
    let scene = office.join("scenes/scene_0000.png");
    let model = office.join("detector_model");
    // A threshold no block reaches: nothing found, but the best block is still reported.
    ok(&[
        "localize",
        "--model",
        s(&model),
        "--image",
        s(&scene),
        "--threshold",
        "1",
        "--max-blocks",
        "50",
        "--json",
        s(&js),
    ]);
    let det: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    let best = &det["best"];
    let classes: Vec<String> = {
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).unwrap())
                .unwrap();
        serde_json::from_value(m["class_names"].clone()).unwrap()
    };
    let class = best["class"].as_u64().unwrap() as usize;
    assert_eq!(best["class_name"], classes[class].as_str(), "{det}");
    assert!(best["probability"].as_f64().unwrap() > 0.0, "{det}");
    assert!(best["block"]["w"].as_u64().unwrap() > 0, "{det}");
    assert_eq!(det["found"], false);
}
