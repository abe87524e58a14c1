//! Scene lists and annotated data sets (`localize-bench --scenes` / `--annotations`: COCO,
//! YOLO, Pascal VOC; the IKEA rooms of `rooms`): entries and links outside their folder, FIFOs
//! and devices, classes and images given twice, empty names, YOLO names read as YAML,
//! `--class-map` and `--ap-threshold`, and honest reports when nothing is found.

use crate::common::fixtures::{coco_dir, ikea_dir, make_fifo, scene_png, scenes_dir, yolo_dir};
use crate::common::{config_fails, fails, refused, s, says};
use crate::{annotations_bench, bench, ROOMS};
use std::fs;
use std::path::Path;

#[test]
fn a_scene_file_outside_its_folder_is_refused_naming_the_entry() {
    let dir = tempfile::tempdir().unwrap();
    scene_png(&dir.path().join("x.png"));
    let out = dir.path().join("annotated");
    for file in ["../x.png", s(&dir.path().join("x.png"))] {
        let scenes = scenes_dir(dir.path(), file);
        let o = bench(dir.path(), &scenes, &["--annotated", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{file}: {err}");
        says(&err, &["scenes.json", file, "inside"]);
    }
    assert!(!dir.path().join("x_sofa.png").exists());
    assert!(!out.exists() || fs::read_dir(&out).unwrap().next().is_none());
}

#[test]
fn bench_statistics_over_no_correct_detection_are_null() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = scenes_dir(dir.path(), "scene.png");
    scene_png(&scenes.join("scene.png"));
    let json = dir.path().join("bench.json");
    // A threshold of 1 is never reached by a random model: no search finds anything.
    let o = bench(
        dir.path(),
        &scenes,
        &["--threshold", "1", "--json", s(&json)],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["searches"], 1);
    assert!(r["time_ms"].is_null(), "{}", r["time_ms"]);
    assert_eq!(r["detection_rate"], 0.0);
    assert!(r["time_ms_all"]["median"].is_number());
    assert_eq!(r["thesis_seconds_per_object"]["min"], 1.0);
    assert_eq!(r["thesis_seconds_per_object"]["max"], 13.0);
}

#[test]
fn a_scene_list_without_objects_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = dir.path().join("scenes");
    fs::create_dir_all(&scenes).unwrap();
    fs::write(
        scenes.join("scenes.json"),
        r#"{"width": 64, "height": 64, "scenes": []}"#,
    )
    .unwrap();
    let o = bench(dir.path(), &scenes, &[]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    says(&err, &["scenes.json", "no object to search for"]);
}

#[cfg(unix)]
#[test]
fn a_label_or_xml_file_that_is_a_fifo_or_a_device_is_refused_not_skipped() {
    let dir = tempfile::tempdir().unwrap();
    // YOLO: a.png's label file a FIFO, then /dev/zero.
    let yolo = dir.path().join("yolo");
    fs::create_dir_all(yolo.join("images/val")).unwrap();
    fs::create_dir_all(yolo.join("labels/val")).unwrap();
    scene_png(&yolo.join("images/val/a.png"));
    let yaml = yolo.join("data.yaml");
    fs::write(&yaml, "path: .\nval: images/val\nnames: [chair]\n").unwrap();
    let label = yolo.join("labels/val/a.txt");
    if !make_fifo(&label) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["a.txt", "not a regular file"],
    );
    fs::remove_file(&label).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &label).unwrap();
    // A link out of the data set since issue #26.
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["a.txt", "a symbolic link out of the data folder"],
    );
    // Pascal VOC: one good file and one FIFO.
    let voc = dir.path().join("voc");
    fs::create_dir_all(&voc).unwrap();
    let xml = "<annotation><filename>a.png</filename><size><width>64</width>\
               <height>64</height></size><object><name>chair</name><bndbox><xmin>9</xmin>\
               <ymin>9</ymin><xmax>40</xmax><ymax>40</ymax></bndbox></object></annotation>";
    fs::write(voc.join("1.xml"), xml).unwrap();
    assert!(make_fifo(&voc.join("2.xml")));
    let images = yolo.join("images/val");
    refused(
        &annotations_bench(dir.path(), &voc, &["--images", s(&images)]),
        &["2.xml", "not a regular file"],
    );
}

#[test]
fn duplicate_class_names_or_ids_in_annotations_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let names = r#"[{"id": 1, "name": "chair"}, {"id": 2, "name": "chair"}]"#;
    refused(
        &annotations_bench(dir.path(), &coco_dir(dir.path(), names), &[]),
        &["c.json", "categories[1]", "\"chair\" given twice"],
    );
    let ids = r#"[{"id": 1, "name": "chair"}, {"id": 1, "name": "sofa"}]"#;
    refused(
        &annotations_bench(dir.path(), &coco_dir(dir.path(), ids), &[]),
        &["c.json", "categories[1]", "id 1 given twice"],
    );
    let yaml = dir.path().join("data.yaml");
    fs::write(
        &yaml,
        "val: images\nnames:\n  0: chair\n  1: sofa\n  2: chair\n",
    )
    .unwrap();
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["data.yaml", "\"chair\" given twice (classes 0 and 2)"],
    );
}

#[test]
fn annotations_of_no_image_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let coco = dir.path().join("empty.json");
    fs::write(
        &coco,
        r#"{"images": [], "annotations": [], "categories": []}"#,
    )
    .unwrap();
    refused(
        &annotations_bench(dir.path(), &coco, &[]),
        &["empty.json", "no image"],
    );
}

#[test]
fn a_class_map_entry_that_renames_nothing_is_warned_about_once() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    let o = annotations_bench(
        dir.path(),
        &coco,
        &["--class-map", "chair=chair,couch=chair"],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("--class-map")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    says(warnings[0], &["warning: ", "couch", "c.json"]);
    assert!(!warnings[0].contains("chair"), "{err}");
}

#[test]
fn an_ap_threshold_outside_zero_one_is_refused_naming_its_flag() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    for bad in ["-1", "0", "1.5", "NaN"] {
        // `=` keeps clap from reading "-1" as a flag.
        let flag = format!("--ap-threshold={bad}");
        refused(
            &annotations_bench(dir.path(), &coco, &[&flag]),
            &["--ap-threshold", "(0, 1]"],
        );
    }
}

/// `localize-bench --annotations annotations --json`: the report, or the failure's stderr.
fn bench_report(dir: &Path, annotations: &Path) -> Result<serde_json::Value, String> {
    let json = dir.join("bench.json");
    let o = annotations_bench(dir, annotations, &["--json", s(&json)]);
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    Ok(serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap())
}

/// Fails on the old binary: it split `names` at every comma (a quoted name with a comma
/// became two classes, shifting every later id), refused a flow map and a `val:` list.
#[test]
fn yolo_names_are_yaml_so_quoted_commas_flow_maps_and_val_lists_keep_every_id() {
    let label = Some("1 0.5 0.5 0.5 0.5\n");
    for (yaml, splits) in [
        (
            "path: .\nval: images/val\nnames: ['dining, table', chair]  # a comment\n",
            &["val"][..],
        ),
        (
            "val: [images/a, images/b]\nnames: {0: \"dining, table\", 1: chair}\n",
            &["a", "b"][..],
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let yaml_file = yolo_dir(dir.path(), yaml, splits, label);
        let report = bench_report(dir.path(), &yaml_file).unwrap_or_else(|e| panic!("{yaml}: {e}"));
        assert_eq!(report["images"], splits.len(), "{yaml}: {report}");
        assert_eq!(report["searches"], splits.len(), "{yaml}: {report}");
        for run in report["runs"].as_array().unwrap() {
            assert_eq!(run["target"], "chair", "{yaml}");
        }
    }
}

/// Fails on the old binary: it dropped the empty YOLO name (so `chair` became class 1) and
/// took an empty COCO name.
#[test]
fn empty_class_names_are_refused_not_dropped() {
    let dir = tempfile::tempdir().unwrap();
    for yaml in [
        "val: images/val\nnames: [sofa, '', chair]\n",
        "val: images/val\nnames:\n  0: sofa\n  1:\n  2: chair\n",
    ] {
        let yaml_file = yolo_dir(dir.path(), yaml, &["val"], Some("1 0.5 0.5 0.5 0.5\n"));
        refused(
            &annotations_bench(dir.path(), &yaml_file, &[]),
            &["data.yaml", "class 1 has no name"],
        );
    }
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": " "}]"#);
    refused(
        &annotations_bench(dir.path(), &coco, &[]),
        &["c.json", "categories[0]", "empty class name"],
    );
}

/// Fails on the old binary: it searched nothing and exited 0.
#[test]
fn a_yolo_data_set_without_any_label_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = yolo_dir(
        dir.path(),
        "val: images/val\nnames: [chair]\n",
        &["val"],
        None,
    );
    let o = annotations_bench(dir.path(), &yaml, &[]);
    refused(&o, &["labels/val", "no label file for any of the 1 images"]);
    // With labels but none of the model's classes: a warning, not a silent 0.
    let dir = tempfile::tempdir().unwrap();
    let yaml = yolo_dir(
        dir.path(),
        "val: images/val\nnames: [sofa]\n",
        &["val"],
        Some(""),
    );
    let o = annotations_bench(dir.path(), &yaml, &[]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    says(&err, &["warning: ", "data.yaml", "0 searches"]);
}

fn rooms_args<'a>(data: &'a Path, out: &'a Path) -> Vec<&'a str> {
    vec![
        "rooms",
        "--data",
        s(data),
        "--quick",
        "--quiet",
        "--out",
        s(out),
    ]
}

/// Fails on the old binary: it searched and scored the COCO image twice, and kept the last
/// of two rooms of the same name.
#[test]
fn an_image_or_a_room_listed_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let coco = dir.path().join("coco");
    fs::create_dir_all(&coco).unwrap();
    scene_png(&coco.join("a.png"));
    let json = r#"{"images": [{"id": 1, "file_name": "a.png", "width": 64, "height": 64},
                              {"id": 2, "file_name": "a.png", "width": 64, "height": 64}],
                   "annotations": [{"image_id": 2, "category_id": 1, "bbox": [8, 8, 32, 32]}],
                   "categories": [{"id": 1, "name": "chair"}]}"#;
    fs::write(coco.join("c.json"), json).unwrap();
    refused(
        &annotations_bench(dir.path(), &coco.join("c.json"), &[]),
        &["c.json", "a.png", "annotated twice (images 0 and 1"],
    );
    let one_box = r#"{"id": 9, "image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}"#;
    let json = format!(
        r#"{{"images": [{{"id": 1, "file_name": "a.png", "width": 64, "height": 64}}],
            "annotations": [{one_box}, {one_box}],
            "categories": [{{"id": 1, "name": "chair"}}]}}"#
    );
    fs::write(coco.join("c.json"), json).unwrap();
    refused(
        &annotations_bench(dir.path(), &coco.join("c.json"), &[]),
        &["c.json", "annotations[1]", "id 9 given twice"],
    );
    // rooms: the IKEA layout with one room given twice.
    let data = ikea_dir(dir.path());
    fs::write(
        data.join("room_scenes.json"),
        r#"{"r1.jpg": {"place": "bedroom", "items": ["bed"]},
            "r1.jpg": {"place": "kitchen", "items": []}}"#,
    )
    .unwrap();
    let e = fails(&rooms_args(&data, &dir.path().join("o")));
    says(&e, &["room_scenes.json", "\"r1.jpg\" is listed twice"]);
    let e = config_fails("rooms", "exp.toml", ROOMS, |t| {
        t.replace(
            "{ folder = \"couch\", object = \"sofa\" }",
            "{ folder = \"chair\", object = \"sofa\" }",
        )
    });
    says(
        &e,
        &[
            "exp.toml",
            "detector.products",
            "share a folder or an object",
        ],
    );
}

/// Fails on the old binary: it warned about nothing and searched for no class (`sofa` is not
/// the model's), and read `a==b` as renaming `a` to `=b`.
#[test]
fn class_map_targets_outside_the_model_and_malformed_entries_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "couch"}]"#);
    for (map, target) in [("couch=sofa", "sofa"), ("couch=background", "background")] {
        refused(
            &annotations_bench(dir.path(), &coco, &["--class-map", map]),
            &[
                "--class-map",
                target,
                "no object class of the model",
                "chair",
            ],
        );
    }
    for bad in ["couch==chair", "couch=chair=sofa"] {
        let o = annotations_bench(dir.path(), &coco, &["--class-map", bad]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!o.status.success(), "{bad}: {err}");
        says(&err, &["is not NAME=NAME"]);
    }
    let ok = annotations_bench(dir.path(), &coco, &["--class-map", "couch=chair"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
}

/// Fails on the old binary: a label file linked to a file outside the data set had its
/// first line printed in the error, and images and VOC files linked from outside were read.
#[cfg(unix)]
#[test]
fn a_data_set_cannot_have_a_file_outside_its_folder_read_or_quoted() {
    use std::os::unix::fs::symlink;
    let dir = tempfile::tempdir().unwrap();
    let secret = dir.path().join("secret.txt");
    fs::write(&secret, "root:x:0:0:SECRET-LINE:/root:/bin/bash\n").unwrap();
    let outside_png = dir.path().join("outside.png");
    scene_png(&outside_png);
    // YOLO: the label file a link to the secret.
    let yaml = yolo_dir(
        dir.path(),
        "val: images/val\nnames: [chair]\n",
        &["val"],
        None,
    );
    let label = dir.path().join("yolo/labels/val/x.txt");
    symlink(&secret, &label).unwrap();
    let o = annotations_bench(dir.path(), &yaml, &[]);
    refused(&o, &["x.txt", "a symbolic link out of the data folder"]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("SECRET"));
    // A long line it cannot read is quoted to 40 characters.
    fs::remove_file(&label).unwrap();
    let long = format!("0 0.5 0.5 {}", "9".repeat(30) + "TAIL-NOT-QUOTED");
    fs::write(&label, &long).unwrap();
    let o = annotations_bench(dir.path(), &yaml, &[]);
    refused(&o, &["x.txt", "line 1", "expected `class cx cy w h`"]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("TAIL"));
    // The image a link out of the folder.
    fs::write(&label, "0 0.5 0.5 0.5 0.5\n").unwrap();
    let image = dir.path().join("yolo/images/val/x.png");
    fs::remove_file(&image).unwrap();
    symlink(&outside_png, &image).unwrap();
    refused(
        &annotations_bench(dir.path(), &yaml, &[]),
        &["x.png", "a symbolic link out of the data folder"],
    );
    // COCO: the image a link out of the folder.
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    let a = coco.parent().unwrap().join("a.png");
    fs::remove_file(&a).unwrap();
    symlink(&outside_png, &a).unwrap();
    refused(
        &annotations_bench(dir.path(), &coco, &[]),
        &["a.png", "a symbolic link out of the data folder"],
    );
    // Pascal VOC: an .xml a link out of the folder.
    let voc = dir.path().join("voc");
    fs::create_dir_all(&voc).unwrap();
    let xml = dir.path().join("elsewhere.xml");
    fs::write(
        &xml,
        "<annotation><filename>secret.txt</filename></annotation>",
    )
    .unwrap();
    symlink(&xml, voc.join("1.xml")).unwrap();
    refused(
        &annotations_bench(dir.path(), &voc, &["--images", s(dir.path())]),
        &["1.xml", "a symbolic link out of the data folder"],
    );
    // rooms: the labels a link out of --data.
    let data = ikea_dir(dir.path());
    symlink(&secret, data.join("room_scenes.json")).unwrap();
    let e = fails(&rooms_args(&data, &dir.path().join("o")));
    says(
        &e,
        &["room_scenes.json", "a symbolic link out of the data folder"],
    );
    // An image folder that is itself a link is the data folder: read as usual.
    fs::remove_file(&a).unwrap();
    let coco = coco_dir(dir.path(), r#"[{"id": 1, "name": "chair"}]"#);
    let linked = dir.path().join("linked");
    symlink(coco.parent().unwrap(), &linked).unwrap();
    let ok = annotations_bench(dir.path(), &coco, &["--images", s(&linked)]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
}
