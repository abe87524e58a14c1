//! Issue #14: annotated photos (COCO, YOLO, VOC, scenes.json), `localize --all` and the
//! AP@0.5 of `localize-bench --annotations`, on tiny scenes made here with a hand-made
//! "bright square" detector, and (when present) the real photos of ../shared/data/real-boxes.

mod common;
use bidirnet::data::annotations::{read_annotations, Annotations, ClassMap, LabeledBox};
use bidirnet::data::model_io::{Model, Preprocessing};
use bidirnet::experiments::annotated::{bench_annotations, ApSettings};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use bidirnet::vision::localize::LocalizerConfig;
use common::command;
use image::{GrayImage, Luma};
use ndarray::{array, Array1, Array2};
use std::path::Path;

const SIDE: usize = 8;

/// Classes ["background", "bright"]: "bright" when the block's mean exceeds ~0.85 (encoder
/// units σ(±(20·mean − 17)), the head reads their difference ×3).
fn bright_model() -> Model<f32> {
    let v = SIDE * SIDE;
    let g = 20.0 / v as f32;
    let mut w1 = Array2::zeros((2, v));
    w1.row_mut(0).fill(-g);
    w1.row_mut(1).fill(g);
    let ae = SparseAutoencoder {
        w1,
        b1: Array1::from(vec![17.0, -17.0]),
        w2: Array2::zeros((v, 2)),
        b2: Array1::zeros(v),
        decoder: Transfer::Logsig,
    };
    let head = Softmax {
        w: array![[3.0, -3.0], [-3.0, 3.0]],
        b: Array1::zeros(2),
    };
    Model {
        network: StackedNetwork::new(vec![ae], head).unwrap(),
        class_names: vec!["background".into(), "bright".into()],
        preprocessing: Preprocessing::image(SIDE, SIDE, "catmull-rom"),
        training: serde_json::json!({}),
        features: None,
    }
}

/// A black `w×h` scene with white rectangles.
fn scene(w: u32, h: u32, rects: &[(u32, u32, u32, u32)]) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let on = rects
            .iter()
            .any(|&(rx, ry, rw, rh)| x >= rx && x < rx + rw && y >= ry && y < ry + rh);
        Luma([if on { 255 } else { 0 }])
    })
}

/// A file name, width, height and white rectangles `(x, y, w, h)`.
type Photo = (&'static str, u32, u32, Vec<(u32, u32, u32, u32)>);

/// Three photos: one white 48×44 box, two boxes (one 44×48), and none (a negative); written
/// as PNGs into `dir/images`, with the COCO, YOLO and VOC annotations of the same boxes.
fn write_data_sets(dir: &Path) {
    let images = dir.join("images/val");
    std::fs::create_dir_all(&images).unwrap();
    let photos: [Photo; 3] = [
        ("a.png", 160, 120, vec![(90, 40, 48, 44)]),
        ("b.png", 200, 120, vec![(10, 10, 44, 48), (130, 60, 48, 48)]),
        ("c.png", 160, 120, vec![]),
    ];
    let mut coco_images = vec![];
    let mut coco_boxes = vec![];
    std::fs::create_dir_all(dir.join("labels/val")).unwrap();
    std::fs::create_dir_all(dir.join("voc")).unwrap();
    for (i, (name, w, h, rects)) in photos.iter().enumerate() {
        scene(*w, *h, rects).save(images.join(name)).unwrap();
        coco_images
            .push(serde_json::json!({"id": i + 1, "file_name": name, "width": w, "height": h}));
        let mut yolo = String::new();
        let mut voc = format!(
            "<annotation><filename>{name}</filename><size><width>{w}</width><height>{h}</height></size>"
        );
        for &(x, y, bw, bh) in rects {
            coco_boxes.push(serde_json::json!({
                "id": coco_boxes.len() + 1, "image_id": i + 1, "category_id": 7,
                "bbox": [x, y, bw, bh], "iscrowd": 0
            }));
            let (fw, fh) = (f64::from(*w), f64::from(*h));
            yolo += &format!(
                "0 {} {} {} {}\n",
                (f64::from(x) + f64::from(bw) / 2.0) / fw,
                (f64::from(y) + f64::from(bh) / 2.0) / fh,
                f64::from(bw) / fw,
                f64::from(bh) / fh
            );
            voc += &format!(
                "<object><name>light</name><difficult>0</difficult><bndbox><xmin>{}</xmin>\
                 <ymin>{}</ymin><xmax>{}</xmax><ymax>{}</ymax></bndbox></object>",
                x + 1,
                y + 1,
                x + bw,
                y + bh
            );
        }
        if !rects.is_empty() {
            std::fs::write(dir.join(format!("labels/val/{}.txt", &name[..1])), yolo).unwrap();
        }
        voc += "</annotation>";
        std::fs::write(dir.join(format!("voc/{}.xml", &name[..1])), voc).unwrap();
    }
    let coco = serde_json::json!({
        "images": coco_images,
        "annotations": coco_boxes,
        "categories": [{"id": 7, "name": "light"}, {"id": 9, "name": "other"}],
    });
    std::fs::write(dir.join("coco.json"), coco.to_string()).unwrap();
    std::fs::write(
        dir.join("data.yaml"),
        "path: .\nval: images/val\nnames:\n  0: light\n",
    )
    .unwrap();
}

fn boxes(a: &Annotations) -> Vec<(String, Vec<LabeledBox>)> {
    let mut v: Vec<_> = a
        .images
        .iter()
        .map(|i| (i.name.clone(), i.boxes.clone()))
        .collect();
    v.sort_by(|x, y| x.0.cmp(&y.0));
    v
}

#[test]
fn coco_yolo_and_voc_give_the_same_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data_sets(d);
    let images = d.join("images/val");
    let coco = read_annotations(&d.join("coco.json"), Some(&images)).unwrap();
    let yolo = read_annotations(&d.join("data.yaml"), None).unwrap();
    let voc = read_annotations(&d.join("voc"), Some(&images)).unwrap();
    assert_eq!(coco.images.len(), 3);
    assert_eq!((coco.images[1].width, coco.images[1].height), (200, 120));
    assert_eq!(
        coco.images[1].boxes[0],
        LabeledBox {
            class: "light".into(),
            x: 10.0,
            y: 10.0,
            w: 44.0,
            h: 48.0,
            ignore: false
        }
    );
    assert_eq!(boxes(&coco), boxes(&voc));
    // YOLO's fractions round-trip through decimal text: equal to 1e-9 pixel.
    for ((n1, b1), (n2, b2)) in boxes(&coco).iter().zip(boxes(&yolo)) {
        assert_eq!((n1, b1.len()), (&n2, b2.len()));
        for (p, q) in b1.iter().zip(&b2) {
            let close = [(p.x, q.x), (p.y, q.y), (p.w, q.w), (p.h, q.h)]
                .iter()
                .all(|(a, b)| (a - b).abs() < 1e-9);
            assert!(close && p.class == q.class, "{p:?} vs {q:?}");
        }
    }
    // YOLO read the sizes from the PNG headers.
    assert_eq!((yolo.images[1].width, yolo.images[1].height), (200, 120));
    assert_eq!(coco.class_names(), ["light"]);
    // Ratios 48/44, 44/48, 48/48 sorted: 0.917, 1, 1.091; the median of three is 1.
    assert_eq!(coco.aspect_quantiles(1), [1.0]);
    assert_eq!(coco.aspect_quantiles(3), [44.0 / 48.0, 1.0, 48.0 / 44.0]);
    let mut renamed = coco.clone();
    renamed.rename_classes(&"light=bright".parse::<ClassMap>().unwrap());
    assert_eq!(renamed.class_names(), ["bright"]);
}

#[test]
fn bad_annotations_are_one_line_errors_naming_file_and_entry() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data_sets(d);
    let images = d.join("images/val");
    let coco = std::fs::read_to_string(d.join("coco.json")).unwrap();
    let cases = [
        (
            r#""bbox":[90,40,48,44]"#,
            r#""bbox":[170,40,48,44]"#,
            "outside the 160×120 image",
        ),
        (
            r#""bbox":[90,40,48,44]"#,
            r#""bbox":[90,40,-5,44]"#,
            "must be positive",
        ),
        (r#""image_id":1"#, r#""image_id":42"#, "unknown image id 42"),
        (
            r#""category_id":7"#,
            r#""category_id":8"#,
            "unknown category id 8",
        ),
        (
            r#""file_name":"a.png""#,
            r#""file_name":"../a.png""#,
            "must stay inside",
        ),
    ];
    for (from, to, message) in cases {
        assert!(coco.contains(from), "{from}");
        let path = d.join("bad.json");
        std::fs::write(&path, coco.replacen(from, to, 1)).unwrap();
        let e = read_annotations(&path, Some(&images))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.json") && e.contains(message) && !e.contains('\n'),
            "{e}"
        );
        let entry = ["annotations[0]", "images[0]", "\"../a.png\""];
        assert!(entry.iter().any(|n| e.contains(n)), "{e}");
    }
    // YOLO: an unknown class id, a box past the border.
    let label = d.join("labels/val/a.txt");
    std::fs::write(&label, "3 0.5 0.5 0.1 0.1\n").unwrap();
    let e = read_annotations(&d.join("data.yaml"), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a.txt") && e.contains("line 1") && e.contains("unknown class id 3"),
        "{e}"
    );
    // A box crossing the border is clipped to the image; one wholly outside it is refused.
    std::fs::write(&label, "0 0.95 0.5 0.2 0.1\n").unwrap();
    let clipped = read_annotations(&d.join("data.yaml"), None).unwrap();
    let b = &clipped.images[0].boxes[0];
    assert_eq!((b.x, b.x + b.w), (136.0, 160.0), "{b:?}");
    std::fs::write(&label, "0 1.2 0.5 0.2 0.1\n").unwrap();
    let e = read_annotations(&d.join("data.yaml"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.txt") && e.contains("outside"), "{e}");
    // VOC: an image not in the folder, then a broken file.
    let voc = d.join("voc/c.xml");
    std::fs::write(&voc, "<annotation><filename>zzz.png</filename><object><name>x</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object></annotation>").unwrap();
    let e = read_annotations(&d.join("voc"), Some(&images))
        .unwrap_err()
        .to_string();
    assert!(e.contains("zzz.png"), "{e}");
    std::fs::write(&voc, "<annotation>").unwrap();
    let e = read_annotations(&d.join("voc"), Some(&images))
        .unwrap_err()
        .to_string();
    assert!(e.contains("c.xml") && e.contains("not valid XML"), "{e}");
    let e = read_annotations(&d.join("images"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no .xml file"), "{e}");
}

#[test]
fn the_built_in_scenes_json_stays_readable() {
    let dir = tempfile::tempdir().unwrap();
    let out = command()
        .args(["synth", "--what", "scenes", "--scenes", "3", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let index = synth::read_scenes_json(&dir.path().join("scenes.json")).unwrap();
    for path in [dir.path().join("scenes.json"), dir.path().to_path_buf()] {
        let a = read_annotations(&path, None).unwrap();
        assert_eq!(a.images.len(), 3);
        for (img, entry) in a.images.iter().zip(&index.scenes) {
            assert_eq!(img.boxes.len(), entry.objects.len());
            for (b, o) in img.boxes.iter().zip(&entry.objects) {
                assert_eq!(
                    (b.class.as_str(), b.x, b.w),
                    (o.class.name(), f64::from(o.x), f64::from(o.w))
                );
            }
        }
    }
}

#[test]
fn bench_scores_a_detector_that_finds_every_box() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data_sets(d);
    let mut ann = read_annotations(&d.join("coco.json"), Some(&d.join("images/val"))).unwrap();
    ann.rename_classes(&"light=bright".parse().unwrap());
    // Blocks of 0.35–0.45 of the shorter side (120): 42–54 px, as the boxes.
    let base = LocalizerConfig {
        min_block: 0.35,
        max_block: 0.45,
        ..LocalizerConfig::default()
    };
    let r = bench_annotations(
        &bright_model(),
        &ann,
        &base,
        &ApSettings::default(),
        3,
        None,
    )
    .unwrap();
    // One search per (image, class): a and b hold "bright"; c is a negative.
    assert_eq!((r.images, r.negatives, r.searches), (3, 1, 2));
    assert_eq!(
        r.search_rate,
        Some(1.0),
        "{:?}",
        r.runs.iter().map(|s| s.iou).collect::<Vec<_>>()
    );
    let c = &r.per_class[0];
    assert_eq!((c.class.as_str(), c.ground_truth), ("bright", 3));
    // Every box is found (recall 1); NMS at 0.5 can leave a second box on a square, ranked
    // below the best ones, so AP is high but need not be exactly 1.
    assert_eq!(c.recall, Some(1.0));
    assert!(c.ap50.unwrap() > 0.7, "{:?}", c.ap50);
    // Without the class map, "light" is not a model class: nothing to score.
    let plain = read_annotations(&d.join("coco.json"), Some(&d.join("images/val"))).unwrap();
    let r = bench_annotations(
        &bright_model(),
        &plain,
        &base,
        &ApSettings::default(),
        3,
        None,
    )
    .unwrap();
    assert_eq!(
        (r.searches, r.negatives, r.classes_left_out.clone()),
        (0, 3, vec!["light".to_string()])
    );
}

#[test]
fn cli_localize_all_and_bench_on_annotations() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data_sets(d);
    let model = d.join("model");
    bright_model().save(&model).unwrap();
    let run = |args: &[&str]| {
        let out = command().args(args).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (js, pr, annotated) = (d.join("bench.json"), d.join("pr.png"), d.join("annotated"));
    let (code, stdout, stderr) = run(&[
        "localize-bench",
        "--model",
        &s(&model),
        "--annotations",
        &s(&d.join("data.yaml")),
        "--class-map",
        "light=bright",
        "--min-block",
        "0.35",
        "--max-block",
        "0.45",
        "--json",
        &s(&js),
        "--pr-curve",
        &s(&pr),
        "--annotated",
        &s(&annotated),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("search rate 100.0%"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert_eq!(report["per_class"][0]["class"], "bright");
    assert!(report["per_class"][0]["ap50"].as_f64().unwrap() > 0.7);
    assert_eq!(report["negatives"], 1);
    assert!(image::open(&pr).unwrap().width() > 100);
    assert_eq!(std::fs::read_dir(&annotated).unwrap().count(), 3);
    // localize --all on photo b finds both squares.
    let out_json = d.join("all.json");
    let (code, _, stderr) = run(&[
        "localize",
        "--model",
        &s(&model),
        "--image",
        &s(&d.join("images/val/b.png")),
        "--all",
        "--min-block",
        "0.35",
        "--max-block",
        "0.45",
        "--nms-iou",
        "0.1",
        "--json",
        &s(&out_json),
        "--out",
        &s(&d.join("all.png")),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let all: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let xs: Vec<u64> = all["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["block"]["x"].as_u64().unwrap())
        .collect();
    assert!(
        xs.len() == 2 && xs.iter().any(|&x| x < 40) && xs.iter().any(|&x| x > 100),
        "{xs:?}"
    );
    // A bad class map, and --images without --annotations, are one-line errors.
    let (code, _, stderr) = run(&[
        "localize-bench",
        "--model",
        &s(&model),
        "--annotations",
        &s(&d.join("coco.json")),
        "--class-map",
        "light",
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("NAME=NAME"), "{stderr}");
    let (code, _, stderr) = run(&[
        "localize-bench",
        "--model",
        &s(&model),
        "--scenes",
        &s(d),
        "--images",
        &s(d),
    ]);
    assert_eq!(code, Some(1));
    assert!(
        stderr.contains("go with --annotations") && stderr.lines().count() == 1,
        "{stderr}"
    );
}

/// The real photos of ../shared/data/real-boxes (development data): every annotation reads
/// without error, with the documented image and box counts.
#[test]
fn real_boxes_read_when_present() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real-boxes");
    if !root.join("coco128/data.yaml").is_file() {
        eprintln!(
            "skipped: {} is absent (development data only)",
            root.display()
        );
        return;
    }
    let yolo = read_annotations(
        &root.join("coco128/data.yaml"),
        Some(&root.join("coco128/images/val2017")),
    )
    .unwrap();
    let coco = read_annotations(
        &root.join("tiny_coco/annotations/instances_val2017.json"),
        Some(&root.join("tiny_coco/val2017")),
    )
    .unwrap();
    assert_eq!((yolo.images.len(), coco.images.len()), (128, 50));
    for a in [&yolo, &coco] {
        assert!(a.class_names().iter().any(|c| c == "chair"));
    }
}

/// A `bidirnet detector` experiment on the photos of [`write_data_sets`]: "light" boxes,
/// trained on the COCO file, the threshold chosen on the YOLO one; pixels, few iterations.
const TINY_DETECTOR: &str = r#"
name = "tiny"
reproduces = "test"
seed = 3
classes = ["light"]
input_side = 8
aspect_ratios = 2
min_object_side = 8
[data]
[[data.train]]
annotations = "coco.json"
images = "images/val"
[[data.val]]
annotations = "data.yaml"
[sampling]
crops_per_object = 6
crop_jitter = 0.05
near_misses_per_object = 2
near_miss_offset = 0.7
near_miss_scale = [0.6, 2.0]
background_per_scene = 12
max_background_iou = 0.3
[network]
hidden_sizes = [6]
sparsity_target = 0.1
sparsity_weight = 1.0
weight_decay = 0.001
decoder = "logsig"
softmax_weight_decay = 1e-3
finetune_encoder_weight_decay = 0.0
[network.pretrain]
kind = "lbfgs"
max_iterations = 30
[network.softmax]
kind = "lbfgs"
max_iterations = 30
[network.finetune]
kind = "lbfgs"
max_iterations = 30
[localizer]
threshold = 0.9
max_blocks = 300
min_block = 0.35
max_block = 0.45
batch = 64
resample = "area"
[mining]
rounds = 1
blocks_per_scene = 20
threshold = 0.9
max_negative_iou = 0.3
min_positive_iou = 0.6
per_scene = 2
iterations = 10
[choose]
thresholds = [0.6, 0.9]
[quick]
max_images = 2
hidden_sizes = [4]
max_iterations = 5
"#;

#[test]
fn detector_trains_on_annotated_photos_and_chooses_its_threshold_on_others() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    let config = d.join("tiny.toml");
    std::fs::write(&config, TINY_DETECTOR).unwrap();
    let out = d.join("det");
    let run = |config: &Path| {
        command()
            .args(["detector", "--quiet", "--config"])
            .arg(config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run(&config);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let chosen = report["chosen_threshold"].as_f64().unwrap();
    assert!(chosen == 0.6 || chosen == 0.9, "{report}");
    assert_eq!(report["thresholds"].as_array().unwrap().len(), 2);
    assert_eq!(report["train_photos"], 3);
    assert_eq!(report["aspect_ratios"].as_array().unwrap().len(), 2);
    // 3 boxes × 6 crops of "light"; background blocks besides.
    assert_eq!(report["training_images"]["light"], 18);
    let val: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("val_0.json")).unwrap()).unwrap();
    assert_eq!(val["images"], 3);
    assert_eq!(val["per_class"][0]["class"], "light");
    assert!(out.join("val_0_pr.png").is_file() && out.join("model/model.safetensors").is_file());
    // The model is a detector the localizer takes: a "background" class after "light".
    let model = Model::<f32>::load(&out.join("model")).unwrap();
    assert_eq!(model.class_names, vec!["light", "background"]);

    // A data path leaving --data is refused, naming the entry, before any training.
    let escaping = d.join("escaping.toml");
    std::fs::write(
        &escaping,
        TINY_DETECTOR.replace("\"coco.json\"", "\"../coco.json\""),
    )
    .unwrap();
    let o = run(&escaping);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("\"../coco.json\"") && stderr.lines().count() == 1,
        "{stderr}"
    );
}

#[test]
fn detector_quick_on_the_real_photos_when_present() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if !root.join("real-boxes/coco128/data.yaml").is_file() || !root.join("ikea").is_dir() {
        eprintln!(
            "skipped: {} is absent (development data only)",
            root.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("det");
    let o = command()
        .args(["detector", "--quick", "--quiet", "--data"])
        .arg(&root)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    // Two training and two validation sources of 6 photos each (--quick), 6 rooms; 20% of
    // the 12 training photos held out for the calibration.
    assert_eq!(report["train_photos"], 10);
    assert_eq!(report["calibration_photos"], 2);
    assert_eq!(report["negative_rooms"], 6);
    assert_eq!(report["val"].as_array().unwrap().len(), 2);
    let model = Model::<f32>::load(&out.join("model")).unwrap();
    assert!(
        model.features.is_some(),
        "the built-in config reads conv features"
    );
}

/// [`TINY_DETECTOR`] with the issue #25 options: `[augment]`, more background from the
/// photo without boxes (c.png), and the rooms' mining switch absent (no rooms here).
fn tiny_detector_with(extra_data: &str, tables: &str) -> String {
    TINY_DETECTOR
        .replace("[data]\n", &format!("[data]\n{extra_data}"))
        .replace("[choose]", &format!("{tables}\n[choose]"))
}

fn run_detector(
    config: &Path,
    data: &Path,
    out: &Path,
    more: &[&std::ffi::OsStr],
) -> serde_json::Value {
    let o = command()
        .args(["detector", "--quiet", "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .args(more)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// The standard error of a `detector` run of the config `text` on `data` that must fail
/// before any work (its output folder `d/refused` never made).
fn refused_detector(d: &Path, data: &Path, text: &str) -> String {
    let config = d.join("refused.toml");
    std::fs::write(&config, text).unwrap();
    let o = command()
        .args(["detector", "--quiet", "--config"])
        .arg(&config)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(d.join("refused"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(!d.join("refused").exists(), "{e}");
    e
}

#[test]
fn detector_augments_positives_and_takes_more_background_from_photos_without_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    let plain = d.join("plain.toml");
    std::fs::write(&plain, TINY_DETECTOR).unwrap();
    let base = run_detector(&plain, &data, &d.join("plain"), &[]);
    let more = d.join("more.toml");
    std::fs::write(
        &more,
        tiny_detector_with(
            "background_per_negative_photo = 7\n",
            "[augment]\nflips = true\ncrops = 2\ncrop_fraction = 0.2\n",
        ),
    )
    .unwrap();
    let r = run_detector(&more, &data, &d.join("more"), &[]);
    // 3 boxes × 6 crops, each with its mirror image and 2 crops: 18 × 4.
    assert_eq!(base["training_images"]["light"], 18);
    assert_eq!(r["training_images"]["light"], 72);
    // c.png holds no box: 7 more background blocks from it (a photo without boxes always
    // has room for them), the rest drawn as before.
    assert_eq!(r["negative_photos"], 1);
    let bg = |v: &serde_json::Value| v["training_images"]["background"].as_u64().unwrap();
    assert_eq!(bg(&r), bg(&base) + 7);
    // A bad crop fraction is refused before any work, naming the key.
    let bad = tiny_detector_with(
        "",
        "[augment]\nflips = true\ncrops = 1\ncrop_fraction = 1.5\n",
    );
    let stderr = refused_detector(d, &data, &bad);
    assert!(stderr.contains("crop_fraction"), "{stderr}");
}

#[test]
fn detector_on_borrowed_rgb_sum_pooled_features_is_calibrated_and_records_them() {
    use bidirnet::training::features::{FeatureKind, FeaturesConfig};
    use bidirnet::training::self_taught::{sha256_hex, PatchFeatures, FEATURES_FILE};
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    // A features directory of the CIFAR-10 kind, small: RGB 4×4 patches at stride 2, 6
    // filters, the soft threshold with the polarity split, 2×2 sum pooling.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let images = Array2::from_shape_simple_fn((20, 8 * 8 * 3), || rng.random_range(0.0f32..1.0));
    let cfg = FeaturesConfig {
        kind: FeatureKind::Conv,
        patch_size: 4,
        stride: 2,
        features: 6,
        grid: 2,
        pooling: bidirnet::network::conv::Pooling::Sum,
        encoder: bidirnet::network::conv::Encoder::SoftThreshold,
        threshold: 0.25,
        split: true,
        patches: 400,
        ..FeaturesConfig::default()
    };
    let (features, _) = PatchFeatures::learn(
        images.view(),
        (8, 8, 3),
        &cfg,
        (vec!["random".into()], 5),
        &mut rng,
        &mut bidirnet::training::train::Silent,
    )
    .unwrap();
    let feats = d.join("feats");
    features.save(&feats).unwrap();
    let sha = sha256_hex(&std::fs::read(feats.join(FEATURES_FILE)).unwrap());
    let config = d.join("borrowed.toml");
    let head = "[borrowed_network]\nhidden_sizes = []\nsparsity_target = 0.1\n\
                sparsity_weight = 1.0\nweight_decay = 0.001\ndecoder = \"purelin\"\n\
                softmax_weight_decay = 1e-3\nfinetune_encoder_weight_decay = 0.0\n\
                [borrowed_network.pretrain]\nkind = \"lbfgs\"\nmax_iterations = 1\n\
                [borrowed_network.softmax]\nkind = \"lbfgs\"\nmax_iterations = 30\n\
                [borrowed_network.finetune]\nkind = \"lbfgs\"\nmax_iterations = 0\n\
                [calibration]\nphotos = 0.34\nl2 = 0.01\nmax_iterations = 20\n";
    // 16-pixel blocks: 7 patch positions a side (8 would leave some blocks of the pyramid's
    // coarsest reading fewer than 2×2).
    let text = tiny_detector_with("", head).replace("input_side = 8", "input_side = 16");
    std::fs::write(&config, text).unwrap();
    let out = d.join("det");
    let r = run_detector(
        &config,
        &data,
        &out,
        &["--features-from".as_ref(), feats.as_os_str()],
    );
    // One of the 3 photos held out for the calibration, which is fitted on its blocks.
    assert_eq!(r["train_photos"], 2);
    assert_eq!(r["calibration_photos"], 1);
    let c = &r["calibration"];
    assert_eq!(c["scale"].as_array().unwrap().len(), 2, "{c}");
    assert!(c["nll_after"].as_f64().unwrap() <= c["nll_before"].as_f64().unwrap() + 1e-9);
    assert_eq!(r["features_from"]["sha256"], sha.as_str());
    // The model reads the borrowed RGB, sum-pooled features and records where they came
    // from; the validation photos were searched through its feature pyramid.
    let model = Model::<f32>::load(&out.join("model")).unwrap();
    let f = model.features.as_ref().unwrap();
    assert_eq!(f.geometry.channels, 3);
    assert_eq!(f.geometry.pooling, bidirnet::network::conv::Pooling::Sum);
    assert_eq!(f.parts.weights, features.weights);
    assert_eq!(model.network.layer_sizes(), vec![6 * 2 * 4, 2]);
    assert_eq!(model.training["features_from"]["sha256"], sha.as_str());
    assert!(model.training["calibration"]["scale"].is_array());
    let val: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("val_0.json")).unwrap()).unwrap();
    assert_eq!(val["images"], 3);
    // The same run again gives the same model bytes (every draw from the seed).
    let again = d.join("again");
    run_detector(
        &config,
        &data,
        &again,
        &["--features-from".as_ref(), feats.as_os_str()],
    );
    assert_eq!(
        std::fs::read(out.join("model/model.safetensors")).unwrap(),
        std::fs::read(again.join("model/model.safetensors")).unwrap()
    );
}

/// The photos of [`write_data_sets`] as a Pascal VOC set is shipped: `Annotations/`,
/// `JPEGImages/` and the split lists of `ImageSets/Main/` (`val.txt` in the per-class form,
/// an id and a flag a line).
fn write_voc_set(data: &Path) -> std::path::PathBuf {
    let set = data.join("vocset");
    for sub in ["Annotations", "JPEGImages", "ImageSets/Main"] {
        std::fs::create_dir_all(set.join(sub)).unwrap();
    }
    for id in ["a", "b", "c"] {
        let xml = std::fs::read_to_string(data.join(format!("voc/{id}.xml"))).unwrap();
        // Odd whitespace around the class name, as published sets have.
        let xml = xml.replace("<name>light</name>", "<name>\n\t light </name>");
        std::fs::write(set.join(format!("Annotations/{id}.xml")), xml).unwrap();
        let png = format!("{id}.png");
        std::fs::copy(
            data.join("images/val").join(&png),
            set.join("JPEGImages").join(&png),
        )
        .unwrap();
    }
    let lists = [
        ("train", "a\nb\n"),
        ("val", "b  1\nc -1\n"),
        ("test", "a\n"),
    ];
    for (split, ids) in lists {
        std::fs::write(set.join(format!("ImageSets/Main/{split}.txt")), ids).unwrap();
    }
    set
}

#[test]
fn voc_split_lists_pick_their_photos_and_border_boxes_are_clipped() {
    use bidirnet::data::annotations::read_voc_split;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_data_sets(&data);
    let set = write_voc_set(&data);
    let names = |a: &Annotations| a.images.iter().map(|i| i.name.clone()).collect::<Vec<_>>();
    // The set's root stands for its Annotations/ folder; a split keeps its list's order.
    let val = read_voc_split(&set, None, Some("val")).unwrap();
    assert_eq!(names(&val), ["b.png", "c.png"]);
    assert_eq!(val.images[0].boxes[0].class, "light");
    assert_eq!(names(&read_voc_split(&set, None, None).unwrap()).len(), 3);
    std::fs::write(set.join("ImageSets/Main/bad.txt"), "a\nzz9\n").unwrap();
    let e = read_voc_split(&set, None, Some("bad"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.txt") && e.contains("line 2") && e.contains("zz9"),
        "{e}"
    );
    let e = read_voc_split(&set, None, Some("../x"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no split name"), "{e}");
    // a.png is 160 wide: a box reaching x = 200 is clipped to the image, not refused.
    let a = set.join("Annotations/a.xml");
    let xml = std::fs::read_to_string(&a).unwrap();
    std::fs::write(&a, xml.replace("<xmax>138</xmax>", "<xmax>200</xmax>")).unwrap();
    let train = read_voc_split(&set, None, Some("train")).unwrap();
    let b = &train.images[0].boxes[0];
    assert_eq!((b.x, b.x + b.w), (90.0, 160.0), "{b:?}");
}

#[test]
fn detector_trains_on_voc_splits_and_scores_the_test_photos() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    let set = write_voc_set(&data);
    let config = d.join("voc.toml");
    let text = TINY_DETECTOR
        .replace(
            "annotations = \"coco.json\"\nimages = \"images/val\"",
            "annotations = \"vocset\"\nsplit = \"train\"",
        )
        .replace(
            "annotations = \"data.yaml\"",
            "annotations = \"vocset/Annotations\"\nsplit = \"val\"",
        );
    std::fs::write(&config, text).unwrap();
    let out = d.join("det");
    let r = run_detector(&config, &data, &out, &["--test".as_ref(), set.as_os_str()]);
    assert_eq!(r["train_photos"], 2, "{r}");
    let test = &r["test"];
    // The test split alone (a.png, one box), scored at the chosen threshold.
    assert_eq!(test["images"], 1, "{r}");
    assert!(test["map"].is_number(), "{r}");
    assert!(test["ap"]["light"].is_number(), "{r}");
    assert!(out.join("test.json").is_file() && out.join("test_pr.png").is_file());
    let whole: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("test.json")).unwrap()).unwrap();
    assert_eq!(whole["mean_ap50"], test["map"]);
    // A run without --test leaves no earlier test scores beside its model.
    let r = run_detector(&config, &data, &out, &[]);
    assert!(
        r.get("test").is_none() && !out.join("test.json").exists(),
        "{r}"
    );

    // A set with a training split only: half of it (one photo) chooses the threshold.
    let text = std::fs::read_to_string(&config).unwrap();
    let held = text.replace(
        "[[data.val]]\nannotations = \"vocset/Annotations\"\nsplit = \"val\"\n",
        "",
    );
    let held = held.replace("[data]\n", "[data]\nval_share = 0.5\n");
    assert_ne!(held, text);
    std::fs::write(&config, &held).unwrap();
    let r = run_detector(&config, &data, &d.join("held"), &[]);
    assert_eq!(r["train_photos"], 1, "{r}");
    let val: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("held/val_0.json")).unwrap()).unwrap();
    assert_eq!(val["images"], 1, "{val}");
    // Both, or neither, is refused before any work.
    for (text, says) in [
        (
            held.replace("val_share = 0.5", "val_share = 1.5"),
            "val_share must lie in (0, 1)",
        ),
        (
            held.replace("val_share = 0.5\n", ""),
            "val_share of the training ones",
        ),
    ] {
        let e = refused_detector(d, &data, &text);
        assert!(e.contains(says), "{e}");
    }
}

#[test]
fn a_grid_detector_records_its_class_shapes_and_localize_bench_searches_its_grid() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    let config = d.join("grid.toml");
    let grid = "[grid]\nsizes = 2\naspects = 1\nstride = 0.5\nnms_iou = 0.3\n";
    std::fs::write(&config, tiny_detector_with("", grid)).unwrap();
    let out = d.join("det");
    let r = run_detector(&config, &data, &out, &[]);
    // One class ("light") and the background: 2 sizes × 1 aspect for "light", none for it.
    let shapes = r["grid"]["shapes"].as_array().unwrap();
    assert_eq!(shapes.len(), 2, "{r}");
    assert!(!shapes[0].as_array().unwrap().is_empty(), "{r}");
    assert!(shapes[1].as_array().unwrap().is_empty(), "{r}");
    assert_eq!(r["grid"]["stride"], 0.5);
    let model = Model::<f32>::load(&out.join("model")).unwrap();
    assert_eq!(model.training["grid"], r["grid"]);
    // The AP pass searched the grid: every photo's blocks are the grid's, not max_blocks.
    let val: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("val_0.json")).unwrap()).unwrap();
    assert_eq!(val["config"]["grid"], r["grid"], "{val}");
    assert_eq!(val["ap"]["all"]["nms_iou"], 0.3, "{val}");
    // localize-bench on the model's grid at another stride; a model without a grid refused.
    let json = d.join("bench.json");
    let bench = |model: &Path| {
        command()
            .args([
                "localize-bench",
                "--quiet",
                "--grid-stride",
                "0.25",
                "--model",
            ])
            .arg(model)
            .arg("--annotations")
            .arg(data.join("data.yaml"))
            .arg("--json")
            .arg(&json)
            .output()
            .unwrap()
    };
    let o = bench(&out.join("model"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(b["config"]["grid"]["stride"], 0.25);
    assert_eq!(b["config"]["grid"]["shapes"], r["grid"]["shapes"]);
    assert_eq!(b["ap"]["all"]["nms_iou"], 0.3, "{b}");
    // Without the flags: the model's grid at its own stride and its AP pass' suppression,
    // recorded beside the grid; a flag given replaces the record's value alone.
    assert_eq!(model.training["suppression"]["nms_iou"], 0.3);
    let defaults = command()
        .args([
            "localize-bench",
            "--quiet",
            "--max-detections",
            "7",
            "--model",
        ])
        .arg(out.join("model"))
        .arg("--annotations")
        .arg(data.join("data.yaml"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        defaults.status.success(),
        "{}",
        String::from_utf8_lossy(&defaults.stderr)
    );
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(b["config"]["grid"], r["grid"], "{b}");
    assert_eq!(b["ap"]["all"]["nms_iou"], 0.3, "{b}");
    assert_eq!(b["ap"]["all"]["max_detections"], 7, "{b}");
    assert_eq!(b["ap"]["all"]["suppression"], "greedy", "{b}");
    let plain = d.join("plain.toml");
    std::fs::write(&plain, TINY_DETECTOR).unwrap();
    run_detector(&plain, &data, &d.join("plain"), &[]);
    let o = bench(&d.join("plain/model"));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("no grid"), "{e}");
    // Out-of-range keys are refused before any work, naming the table.
    for bad in [
        "sizes = 0",
        "sizes = 9",
        "stride = 0.0",
        "stride = 1.5",
        "nms_iou = 2.0",
    ] {
        let key = bad.split(' ').next().unwrap();
        let text = grid
            .lines()
            .map(|l| if l.starts_with(key) { bad } else { l })
            .collect::<Vec<_>>()
            .join("\n");
        let e = refused_detector(d, &data, &tiny_detector_with("", &text));
        assert!(e.contains("grid: sizes"), "{bad}: {e}");
    }
    // So are a voting IoU of 0 and an unknown suppression, in one line naming them.
    for (bad, says) in [
        ("vote_iou = 0.0", "vote_iou in (0, 1]"),
        ("suppression = \"soft\"", "suppression"),
    ] {
        let e = refused_detector(d, &data, &tiny_detector_with("", &format!("{grid}{bad}\n")));
        assert!(
            e.contains(says) && e.trim().lines().count() == 1,
            "{bad}: {e}"
        );
    }
}

#[test]
fn a_feature_pyramid_has_the_same_bits_on_one_thread_and_on_three() {
    use bidirnet::vision::conv_blocks::FeaturePyramid;
    use bidirnet::vision::localize::BlockBox;
    // Pseudo-random filters and scene (a fixed linear congruential sequence), 4×4 patches,
    // K = 6, a 2×2 grid; the levels are built in parallel, each from the scene alone.
    let mut next = lcg(12345);
    let f = gray_conv(24, 6, 1.0, 0.2, &mut next);
    let scene = GrayImage::from_fn(131, 97, |_, _| Luma([(next() * 255.0) as u8]));
    let blocks: Vec<BlockBox> = (0..40)
        .map(|i| BlockBox {
            x: 3 * i,
            y: (7 * i) % 50,
            w: 12 + i % 9,
            h: 14 + i % 7,
        })
        .collect();
    let features = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let p = FeaturePyramid::new(
                &f,
                bidirnet::vision::scene::Scene::Gray(&scene),
                &[2.0, 1.4, 1.0, 0.7, 0.5],
            )
            .unwrap();
            p.pooled(&blocks).unwrap()
        })
    };
    let bits = |a: Array2<f32>| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(features(1)), bits(features(3)));
}

#[test]
fn threshold_searches_sharing_a_photos_pyramid_give_the_benchs_answers() {
    use bidirnet::experiments::annotated::annotated_searches;

    // A conv model with pseudo-random filters and network: 16×16 input, 4×4 patches, K = 3.
    let mut draws = lcg(777);
    let features = gray_conv(16, 3, 4.0, 0.1, &mut draws);
    let mut next = move || draws() - 0.5;
    let inputs = features.output_len();
    let ae = SparseAutoencoder {
        w1: Array2::from_shape_fn((4, inputs), |_| 2.0 * next()),
        b1: Array1::zeros(4),
        w2: Array2::zeros((inputs, 4)),
        b2: Array1::zeros(inputs),
        decoder: Transfer::Logsig,
    };
    let head = Softmax {
        w: Array2::from_shape_fn((2, 4), |_| 6.0 * next()),
        b: Array1::zeros(2),
    };
    let model = Model {
        network: StackedNetwork::new(vec![ae], head).unwrap(),
        class_names: vec!["background".into(), "bright".into()],
        preprocessing: Preprocessing::image(16, 16, "catmull-rom"),
        training: serde_json::json!({}),
        features: Some(features),
    };
    let dir = tempfile::tempdir().unwrap();
    write_data_sets(dir.path());
    let images = dir.path().join("images/val");
    let mut ann = read_annotations(&dir.path().join("coco.json"), Some(&images)).unwrap();
    ann.rename_classes(&"light=bright".parse().unwrap());
    let base = LocalizerConfig {
        min_block: 0.3,
        max_block: 0.5,
        max_blocks: 60,
        ..LocalizerConfig::default()
    };
    let thresholds = [0.9, 0.5, 0.1, 0.01];
    let shared = annotated_searches(&model, &ann, &base, &thresholds, 5).unwrap();
    let answer = |s: &bidirnet::experiments::annotated::Search| {
        (
            s.image.clone(),
            s.found,
            s.block,
            s.correct,
            s.iou,
            s.blocks_tried,
        )
    };
    let mut found = vec![];
    for (t, runs) in thresholds.iter().zip(&shared) {
        let cfg = LocalizerConfig {
            threshold: *t,
            ..base.clone()
        };
        let bench = bench_annotations(&model, &ann, &cfg, &ApSettings::default(), 5, None).unwrap();
        let want: Vec<_> = bench.runs.iter().map(answer).collect();
        assert_eq!(
            runs.iter().map(answer).collect::<Vec<_>>(),
            want,
            "threshold {t}"
        );
        found.push(runs.iter().filter(|s| s.found).count());
    }
    // Not a degenerate model: the thresholds give different searches.
    assert_eq!(
        shared.iter().map(Vec::len).collect::<Vec<_>>(),
        vec![2, 2, 2, 2]
    );
    assert!(found.windows(2).any(|w| w[0] != w[1]), "{found:?}");
}

/// A fixed linear congruential sequence in [0, 1) from `seed`.
fn lcg(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as f32 / (1u64 << 31) as f32
    }
}

/// Gray conv features of a `side`×`side` input: 4×4 patches at stride 2, K = `k`, a 2×2
/// mean-pooled grid, ZCA = identity; filters `scale·(u − ½)` and biases `u − ½` of
/// `next()`'s draws `u`; every pooled feature of mean 0.5 and deviation `std`.
fn gray_conv(
    side: usize,
    k: usize,
    scale: f32,
    std: f32,
    next: &mut impl FnMut() -> f32,
) -> bidirnet::network::conv::ConvFeatures {
    use bidirnet::network::conv::{ConvFeatures, ConvGeometry, ConvParts};
    let (d, grid) = (16, 2);
    let geometry = ConvGeometry::mean_pooled((side, side, 1), 4, 2, grid);
    let parts = ConvParts {
        zca_mean: Array1::zeros(d),
        zca: Array2::eye(d),
        weights: Array2::from_shape_fn((k, d), |_| scale * (next() - 0.5)),
        bias: Array1::from_shape_fn(k, |_| next() - 0.5),
        feature_mean: Array1::from_elem(k * grid * grid, 0.5),
        feature_std: Array1::from_elem(k * grid * grid, std),
    };
    ConvFeatures::new(geometry, parts).unwrap()
}

/// The photos of [`write_data_sets`] in colour: red boxes on a green ground of about the same
/// luma (89.8 and 88.6), so that colour alone tells them apart.
fn recolour_photos(data: &Path) {
    for name in ["a.png", "b.png", "c.png"] {
        let path = data.join("images/val").join(name);
        let gray = image::open(&path).unwrap().to_luma8();
        let colour = image::RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
            match gray.get_pixel(x, y)[0] {
                255 => image::Rgb([200, 60, 60]),
                _ => image::Rgb([60, 100, 60]),
            }
        });
        colour.save(&path).unwrap();
    }
}

/// Convolutional features learned on the blocks (4×4 patches, stride 2, 2×2 mean pooling).
const TINY_CONV: &str = "[features]\nkind = \"conv\"\npatch_size = 4\nstride = 2\nfeatures = 8\n\
    grid = 2\npooling = \"mean\"\nzca_epsilon = 0.1\ncontrast_epsilon = 0.01\npatches = 2000\n\
    sparsity_target = 0.05\nsparsity_weight = 1.0\nweight_decay = 0.003\n\
    [features.optimizer]\nkind = \"lbfgs\"\nmax_iterations = 40\n";

#[test]
fn a_colour_detector_learns_colour_patches_and_searches_the_photos_in_colour() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    write_data_sets(&data);
    recolour_photos(&data);
    let grid = "[grid]\nsizes = 2\naspects = 1\nstride = 0.25\nnms_iou = 0.3\n\
                suppression = \"linear\"\nvote_iou = 0.5\n";
    let gray_text = tiny_detector_with("", &format!("{TINY_CONV}{grid}")).replace(
        "min_object_side = 8\n",
        "min_object_side = 8\ndecoder = \"purelin\"\n",
    );
    let colour_text = gray_text.replace("input_side = 8\n", "input_side = 8\ncolor = true\n");
    assert_ne!(gray_text, colour_text);
    let ap = |text: &str, out: &Path| {
        let config = d.join("c.toml");
        std::fs::write(&config, text).unwrap();
        run_detector(&config, &data, out, &[]);
        let val: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("val_0.json")).unwrap())
                .unwrap();
        assert_eq!(val["ap"]["all"]["suppression"], "linear", "{val}");
        assert_eq!(val["ap"]["all"]["vote_iou"], 0.5, "{val}");
        val["per_class"][0]["ap50"].as_f64().unwrap()
    };
    let colour = ap(&colour_text, &d.join("colour"));
    let gray = ap(&gray_text, &d.join("gray"));
    // The model learned 4×4×3 patches and says it reads colour scenes; the gray one neither.
    let model = Model::<f32>::load(&d.join("colour/model")).unwrap();
    assert_eq!(model.training["scene_color"], true);
    assert_eq!(model.features.as_ref().unwrap().geometry.channels, 3);
    assert_eq!(model.preprocessing.channels(), 3);
    let plain = Model::<f32>::load(&d.join("gray/model")).unwrap();
    assert!(plain.training.get("scene_color").is_none());
    assert_eq!(plain.features.as_ref().unwrap().geometry.channels, 1);
    // Colour finds the red boxes the gray photos hardly show.
    assert!(
        colour >= 0.6 && colour > gray + 0.2,
        "AP colour {colour}, gray {gray}"
    );
    // Colour on pixels (no conv features) is refused before any work, and so is colour
    // with the product photos, which are read gray.
    let dense =
        tiny_detector_with("", "").replace("input_side = 8\n", "input_side = 8\ncolor = true\n");
    let products = colour_text.replace("[data]\n", "[data]\nproducts = \"images\"\n");
    for (text, says) in [
        (dense, "color = true needs convolutional"),
        (products, "color = true reads the annotated photos only"),
    ] {
        let e = refused_detector(d, &data, &text);
        assert!(e.contains(says), "{e}");
    }
}
