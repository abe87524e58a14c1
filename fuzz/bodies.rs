//! The bodies of the fuzz targets and their seed inputs, shared by `fuzz/fuzz_targets/*.rs`
//! (libFuzzer) and `tests/fuzz_smoke.rs` (a quick seeded mutation run in `cargo test`).
//!
//! Each body feeds arbitrary bytes to one reader of bidirnet and may only return: an `Err`
//! is the expected answer to bad input, a panic (or a hang, or a huge allocation) is a bug.
//! A body returns whether the reader accepted the input (the seeds must be accepted).

// Each user (one fuzz target, the smoke test, the seed writer) takes what it needs.
#![allow(dead_code)]

use bidirnet::data::annotations::{
    check_images, parse_annotation_json, parse_voc, parse_yolo_labels, parse_yolo_yaml, Annotations,
};
use bidirnet::data::model_io::Model;
use bidirnet::experiments::config::parse;
use bidirnet::experiments::front_end::ConvExperiment;
use bidirnet::experiments::office::OfficeExperiment;
use bidirnet::experiments::poc::PocExperiment;
use bidirnet::experiments::rooms::RoomsExperiment;
use bidirnet::fusion::scores::{parse_training_labels, FusionInputs, LabelTable, ScoreTable};
use std::path::Path;

/// A target's body: feeds the bytes to a reader, returns whether it accepted them.
pub type Body = fn(&[u8]) -> bool;

/// The readers under test, by target name.
pub const TARGETS: [(&str, Body); 8] = [
    ("idx", idx),
    ("model", model),
    ("experiment", experiment),
    ("csv", csv),
    ("annotations", annotations),
    ("cifar", cifar),
    ("cifar_archive", cifar_archive),
    ("classes", classes),
];

/// `classes.json` (the labels of a model the Python package saved): an accepted record must
/// hold a dtype that `save` writes and labels of its kind.
pub fn classes(data: &[u8]) -> bool {
    use bidirnet::data::classes::{parse_classes, Labels, MAX_LABEL_CHARS};
    let Ok(r) = parse_classes(data, Path::new("classes.json")) else {
        return false;
    };
    assert!(r.dtype.len() >= 2 && r.labels.len() <= data.len());
    if let Labels::Text(t) = &r.labels {
        assert!(t.iter().all(|l| l.chars().count() <= MAX_LABEL_CHARS));
    }
    if let Labels::Float(f) = &r.labels {
        assert!(f.iter().all(|v| v.is_finite()));
    }
    true
}

/// A CIFAR-10 batch: byte 0 even, the rest is a binary batch; odd, a pickled one.
pub fn cifar(data: &[u8]) -> bool {
    let Some((&flags, rest)) = data.split_first() else {
        return false;
    };
    let origin = Path::new(if flags & 1 == 1 {
        "data_batch_1"
    } else {
        "data_batch_1.bin"
    });
    bidirnet::data::cifar::parse_batch(rest, flags & 1 == 1, origin).is_ok()
}

/// A CIFAR-10 archive (a tar, gzipped or not) after a flag byte: even reads its training
/// batches, odd its test batch (gray, 32 × 32).
pub fn cifar_archive(data: &[u8]) -> bool {
    let Some((&flags, rest)) = data.split_first() else {
        return false;
    };
    let split = if flags & 1 == 1 {
        bidirnet::data::cifar::Split::Test
    } else {
        bidirnet::data::cifar::Split::Train
    };
    let origin = Path::new("cifar-10-binary.tar.gz");
    bidirnet::data::cifar_archive::read_archive(rest, origin, split, 32, 1).is_ok()
}

/// IDX images (and labels): byte 0 chooses whether labels follow, bytes 1–2 (little-endian)
/// where the images end.
pub fn idx(data: &[u8]) -> bool {
    let Some((&flags, rest)) = data.split_first() else {
        return false;
    };
    let (images, labels) = split(rest);
    let labels = (flags & 1 == 1).then_some(labels);
    bidirnet::data::parse_idx::<f32>(images, labels).is_ok()
}

/// A model: byte 0 odd, the rest is a format-2 `model.safetensors`; even, a format-1 pair
/// (weights, `model.json`) split as in [`idx`].
pub fn model(data: &[u8]) -> bool {
    let Some((&flags, rest)) = data.split_first() else {
        return false;
    };
    let path = Path::new("model.safetensors");
    if flags & 1 == 1 {
        Model::<f32>::from_safetensors(rest, path).is_ok()
    } else {
        let (weights, json) = split(rest);
        let json = String::from_utf8_lossy(json);
        Model::<f32>::from_v1(weights, &json, path, Path::new("model.json")).is_ok()
    }
}

/// An experiment config (TOML), read as every experiment kind (poc, office, conv, rooms).
pub fn experiment(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let name = "fuzz.toml";
    let accepted = [
        parse::<PocExperiment>(text, name).is_ok(),
        parse::<OfficeExperiment>(text, name).is_ok(),
        parse::<ConvExperiment>(text, name).is_ok(),
        parse::<RoomsExperiment>(text, name).is_ok(),
    ];
    accepted.contains(&true)
}

/// The CSV readers of `bidirnet fuse`: scene scores, object scores and labels, split as in
/// [`idx`] twice; the labels are also read as training labels, and the three aligned.
pub fn csv(data: &[u8]) -> bool {
    let (scenes, rest) = split(data);
    let (objects, labels) = split(rest);
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    let (s, o, l) = (text(scenes), text(objects), text(labels));
    let p = Path::new("fuzz.csv");
    let (Ok(s), Ok(o)) = (ScoreTable::parse(&s, p), ScoreTable::parse(&o, p)) else {
        return false;
    };
    let _ = parse_training_labels(&l, p, &s.classes, &o.classes);
    let Ok(labels) = LabelTable::parse(&l, p) else {
        return false;
    };
    FusionInputs::align(&s, &o, &labels, p).is_ok()
}

/// The image folder the annotation readers are given: absent, so that an image whose size
/// the text does not give is an error (an I/O one), never a read of a real file.
const NO_IMAGES: &str = "/nonexistent-bidirnet-fuzz-images";

/// The width and height of the image a YOLO label file is read for (YOLO gives no size).
const YOLO_IMAGE: (u32, u32) = (640, 480);

/// The annotation readers: byte 0 chooses the format, the rest is its text. 0: a `.json`
/// (COCO, or the built-in `scenes.json` with a `scenes` list); 1: one Pascal VOC `.xml`;
/// 2: a YOLO `data.yaml` and a label file, split as in [`idx`], the labels read with the
/// yaml's names for a [`YOLO_IMAGE`] image. What a reader returns is then summarized as the
/// localizer does (class names, aspect-ratio quantiles) and checked as `read_annotations`
/// checks it (some image, none twice).
pub fn annotations(data: &[u8]) -> bool {
    let Some((&format, rest)) = data.split_first() else {
        return false;
    };
    let images = Path::new(NO_IMAGES);
    let read = match format % 3 {
        0 => parse_annotation_json(&text(rest), Path::new("fuzz.json"), Some(images)),
        1 => parse_voc(&text(rest), Path::new("fuzz.xml"), images).map(|image| Annotations {
            source: "fuzz.xml".into(),
            images: vec![image],
        }),
        _ => yolo(rest),
    };
    let Ok(read) = read else {
        return false;
    };
    let _ = (read.class_names(), read.aspect_quantiles(3));
    check_images(&read).is_ok()
}

/// A YOLO `data.yaml` and one label file (the half of [`annotations`]), as one image.
fn yolo(data: &[u8]) -> bidirnet::Result<Annotations> {
    let (yaml, labels) = split(data);
    let (yaml_path, labels_path) = (Path::new("data.yaml"), Path::new("labels/fuzz.txt"));
    let names = parse_yolo_yaml(&text(yaml), yaml_path)?.names;
    let boxes = parse_yolo_labels(&text(labels), labels_path, &names, YOLO_IMAGE)?;
    let image = bidirnet::data::annotations::AnnotatedImage {
        name: "fuzz.jpg".into(),
        file: Path::new(NO_IMAGES).join("fuzz.jpg"),
        width: YOLO_IMAGE.0,
        height: YOLO_IMAGE.1,
        boxes,
    };
    Ok(Annotations {
        source: yaml_path.into(),
        images: vec![image],
    })
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Splits at the little-endian u16 of the first two bytes (clamped to the length).
fn split(data: &[u8]) -> (&[u8], &[u8]) {
    let (head, rest) = data.split_at(data.len().min(2));
    let at = match head {
        [a, b] => usize::from(u16::from_le_bytes([*a, *b])),
        _ => 0,
    };
    rest.split_at(at.min(rest.len()))
}

/// `flags`, the little-endian u16 length of `a`, `a`, `b`: the input that [`split`] undoes.
fn join(flags: u8, a: &[u8], b: &[u8]) -> Vec<u8> {
    let len = u16::try_from(a.len()).expect("seed parts are small");
    let mut out = vec![flags];
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(a);
    out.extend_from_slice(b);
    out
}

/// An IDX file: zero, zero, type u8, dims count, big-endian dims, data.
fn idx_bytes(dims: &[u32], data: &[u8]) -> Vec<u8> {
    let mut out = vec![0, 0, 0x08, dims.len() as u8];
    for d in dims {
        out.extend_from_slice(&d.to_be_bytes());
    }
    out.extend_from_slice(data);
    out
}

/// A small model (6 inputs, hidden 4 and 3, 2 classes) with fixed weights.
fn tiny_model() -> Model<f32> {
    use bidirnet::network::activation::Transfer;
    use bidirnet::network::autoencoder::SparseAutoencoder;
    use bidirnet::network::softmax::Softmax;
    use bidirnet::network::stack::StackedNetwork;
    use ndarray::{Array1, Array2};
    let m = |r, c| Array2::from_shape_fn((r, c), |(i, j)| (i as f32 - j as f32) / 8.0);
    let v = |n| Array1::from_shape_fn(n, |i| i as f32 / 4.0);
    let ae = |vis, hid, decoder| SparseAutoencoder {
        w1: m(hid, vis),
        b1: v(hid),
        w2: m(vis, hid),
        b2: v(vis),
        decoder,
    };
    let aes = vec![ae(6, 4, Transfer::Logsig), ae(4, 3, Transfer::Purelin)];
    let softmax = Softmax {
        w: m(2, 3),
        b: v(2),
    };
    Model {
        network: StackedNetwork::new(aes, softmax).expect("consistent sizes"),
        class_names: vec!["a".into(), "b".into()],
        preprocessing: bidirnet::data::model_io::Preprocessing::image(3, 2, "catmull-rom"),
        training: serde_json::json!({"seed": 1}),
        features: None,
    }
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).expect("in memory");
    e.finish().expect("in memory")
}

/// The format-1 pair of a format-2 weights file: the tensors without description, and a
/// `model.json` with format 1 and the checksum of the whole weights file.
fn format1(weights: &[u8], json: &str) -> (Vec<u8>, String) {
    let t = safetensors::SafeTensors::deserialize(weights).expect("valid seed");
    let bare = safetensors::serialize(t.tensors(), &None).expect("valid seed");
    let mut meta: serde_json::Value = serde_json::from_str(json).expect("valid seed");
    meta["format_version"] = 1.into();
    // Format 1 predates the description checksum (its text is rewritten here).
    meta.as_object_mut()
        .expect("an object")
        .remove("description_checksum");
    meta["weights_checksum"] = format!("{:016x}", bidirnet::data::model_io::fnv1a64(&bare)).into();
    (bare, meta.to_string())
}

/// Valid inputs of every target, by target name: (file name, bytes).
/// Two records of a batch, binary or pickled, behind the format byte of [`cifar`].
/// An archive of a meta file and a test batch of two images (gzipped when `gz`), read as
/// its test split.
fn cifar_archive_seed(gz: bool) -> Vec<u8> {
    use bidirnet::data::cifar::{write, IMAGE_BYTES};
    let images: Vec<u8> = (0..2 * IMAGE_BYTES).map(|i| (i % 241) as u8).collect();
    let members = [
        ("batches.meta.txt", b"cat\ndog\n".to_vec()),
        ("test_batch.bin", write::binary(&[1, 0], &images)),
    ];
    let mut out = vec![1];
    out.extend(bidirnet::data::cifar_archive::write::archive(&members, gz));
    out
}

fn cifar_seed(pickle: bool) -> Vec<u8> {
    use bidirnet::data::cifar::{write, IMAGE_BYTES};
    let images: Vec<u8> = (0..2 * IMAGE_BYTES).map(|i| (i % 251) as u8).collect();
    let mut out = vec![u8::from(pickle)];
    if pickle {
        out.extend(write::pickle(&[3, 7], &images));
    } else {
        out.extend(write::binary(&[3, 7], &images));
    }
    out
}

/// A pickled batch of two images (as [`cifar_seed`]) with `extra` spliced in as further
/// dict entries (opcodes pushing a key and a value) before its closing SETITEMS.
fn pickle_seed_with(extra: &[u8]) -> Vec<u8> {
    use bidirnet::data::cifar::{write, IMAGE_BYTES};
    let images: Vec<u8> = (0..2 * IMAGE_BYTES).map(|i| (i % 251) as u8).collect();
    let mut p = write::pickle(&[3, 7], &images);
    let end = p.len() - 2; // before SETITEMS, STOP
    p.splice(end..end, extra.iter().copied());
    let mut out = vec![1];
    out.extend(p);
    out
}

/// Lists nested 48 deep (the reader refuses more than 64) under the key `deep`.
fn pickle_deep_seed() -> Vec<u8> {
    let depth = 48;
    let mut extra = b"U\x04deep".to_vec();
    extra.extend(std::iter::repeat_n(b']', depth));
    extra.extend(std::iter::repeat_n(b'a', depth - 1));
    pickle_seed_with(&extra)
}

/// A 4 KiB bytes object memoized once (BINPUT) and referenced 512 times (BINGET) in a
/// list under `filenames`: the memo shares it, never copies it.
fn pickle_memo_seed() -> Vec<u8> {
    let mut extra = b"U\x09filenames](B".to_vec();
    extra.extend(4096u32.to_le_bytes());
    extra.extend((0..4096u32).map(|i| (i % 253) as u8));
    extra.extend(b"q\x00");
    for _ in 0..511 {
        extra.extend(b"h\x00");
    }
    extra.push(b'e');
    pickle_seed_with(&extra)
}

/// The batch as Python 3 pickles it with `pickle.HIGHEST_PROTOCOL` (5): FRAME, MEMOIZE,
/// BYTEARRAY8 and numpy's `_frombuffer`.
fn pickle5_seed() -> Vec<u8> {
    use bidirnet::data::cifar::{write, IMAGE_BYTES};
    let images: Vec<u8> = (0..2 * IMAGE_BYTES).map(|i| (i % 239) as u8).collect();
    let mut out = vec![1];
    out.extend(write::pickle5(&[3, 7], &images, "u1"));
    out
}

pub fn seeds() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let images = idx_bytes(
        &[3, 2, 2],
        &[0, 51, 102, 153, 204, 255, 0, 51, 102, 153, 204, 255],
    );
    let labels = idx_bytes(&[3], &[2, 0, 1]);
    let m = tiny_model();
    let (weights, json) = m
        .to_bytes(Path::new("model.safetensors"))
        .expect("the tiny model serializes");
    let mut v2 = vec![1];
    v2.extend_from_slice(&weights);
    let (v1_weights, v1_json) = format1(&weights, &json);
    let poc = include_str!("../experiments/poc_test1.toml");
    let office = include_str!("../experiments/office.toml");
    let conv = include_str!("../experiments/conv.toml");
    let rooms = include_str!("../experiments/rooms.toml");
    vec![
        ("idx", "images_labels", join(1, &images, &labels)),
        ("idx", "images_only", join(0, &images, &[])),
        ("idx", "images_gzip", join(0, &gzip(&images), &[])),
        ("model", "format2", v2),
        (
            "model",
            "format1_pair",
            join(0, &v1_weights, v1_json.as_bytes()),
        ),
        ("experiment", "poc_test1.toml", poc.as_bytes().to_vec()),
        ("experiment", "office.toml", office.as_bytes().to_vec()),
        ("experiment", "conv.toml", conv.as_bytes().to_vec()),
        ("experiment", "rooms.toml", rooms.as_bytes().to_vec()),
        ("csv", "fuse_trio", csv_trio()),
        ("cifar", "binary", cifar_seed(false)),
        ("cifar", "pickle", cifar_seed(true)),
        ("cifar", "pickle_deep", pickle_deep_seed()),
        ("cifar", "pickle_memo", pickle_memo_seed()),
        ("cifar", "pickle5", pickle5_seed()),
        ("cifar_archive", "binary.tar.gz", cifar_archive_seed(true)),
        ("cifar_archive", "binary.tar", cifar_archive_seed(false)),
        ("classes", "int64.json", CLASSES_INT.as_bytes().to_vec()),
        (
            "classes",
            "uint8.json",
            br#"{"dtype": "|u1", "classes": [250, 255]}"#.to_vec(),
        ),
        (
            "classes",
            "float64.json",
            br#"{"dtype": "<f8", "classes": [1.0, 2.5, 8.0]}"#.to_vec(),
        ),
        (
            "classes",
            "bool.json",
            br#"{"dtype": "|b1", "classes": [false, true]}"#.to_vec(),
        ),
        ("classes", "text.json", CLASSES_TEXT.as_bytes().to_vec()),
        (
            "classes",
            "object.json",
            br#"{"dtype": "|O", "classes": ["a", "b"]}"#.to_vec(),
        ),
        ("annotations", "coco.json", tagged(0, COCO_SEED)),
        ("annotations", "scenes.json", tagged(0, SCENES_SEED)),
        ("annotations", "voc.xml", tagged(1, VOC_SEED)),
        (
            "annotations",
            "yolo_map",
            join(2, YOLO_MAP_SEED.as_bytes(), YOLO_LABELS_SEED.as_bytes()),
        ),
        (
            "annotations",
            "yolo_flow",
            join(
                2,
                YOLO_FLOW_SEED.as_bytes(),
                b"1 0.5 0.5 0.5 0.5\n0 0.1 0.1 0.2 0.2\n",
            ),
        ),
        (
            "annotations",
            "yolo_list",
            join(2, YOLO_LIST_SEED.as_bytes(), b"1 0.5 0.5 0.25 1\n"),
        ),
    ]
}

/// `classes.json` as `StackedAutoencoderClassifier.save` writes it (`json.dump`), integers.
const CLASSES_INT: &str = r#"{"dtype": "<i8", "classes": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}"#;

/// … and text labels, one not ASCII.
const CLASSES_TEXT: &str = r#"{"dtype": "<U4", "classes": ["cat", "dog", "\u00e9t\u00e9", "fox"]}"#;

/// A valid (scene scores, object scores, labels) trio for [`csv`].
fn csv_trio() -> Vec<u8> {
    let scenes = b"id,kitchen,office\na,0.9,0.1\nb,0.2,0.8\n".to_vec();
    let objects = b"id,sink,monitor\na,1,0\nb,0,1\n";
    let labels = b"id,scene\na,kitchen\nb,office\n";
    let mut tail = join(0, objects, labels);
    tail.remove(0);
    let mut out = join(0, &scenes, &tail);
    out.remove(0);
    out
}

/// `format` then `text`: an input of [`annotations`].
fn tagged(format: u8, text: &str) -> Vec<u8> {
    let mut out = vec![format];
    out.extend_from_slice(text.as_bytes());
    out
}

/// A COCO file: two images (sizes given), a box each, one of them a crowd region, and an
/// image without boxes.
const COCO_SEED: &str = r#"{"images": [
  {"id": 5802, "file_name": "000000005802.jpg", "width": 640, "height": 480},
  {"id": 12448, "file_name": "000000012448.jpg", "width": 500, "height": 375},
  {"id": 7, "file_name": "empty.jpg", "width": 32, "height": 32}],
 "annotations": [
  {"id": 1, "image_id": 5802, "category_id": 62, "bbox": [10.5, 20.25, 100.0, 150.75], "iscrowd": 0},
  {"id": 2, "image_id": 12448, "category_id": 63, "bbox": [0, 0, 500, 375.01], "iscrowd": 1}],
 "categories": [{"id": 62, "name": "chair"}, {"id": 63, "name": "couch"}]}
"#;

/// A built-in `scenes.json` (`bidirnet synth --what scenes`): square boxes, labels
/// matching their classes.
const SCENES_SEED: &str = r#"{"width": 96, "height": 64, "scenes": [
  {"file": "scene_0000.png", "objects": [
    {"class": "chair", "label": 5, "x": 4, "y": 8, "w": 32, "h": 32},
    {"class": "monitor", "label": 7, "x": 50, "y": 10, "w": 40, "h": 40}]},
  {"file": "scene_0001.png", "objects": []}]}
"#;

/// A Pascal VOC file: its size, an object, a difficult object.
const VOC_SEED: &str = r#"<annotation>
  <folder>VOC2007</folder>
  <filename>000005.jpg</filename>
  <size><width>500</width><height>375</height><depth>3</depth></size>
  <object><name>chair</name><pose>Rear</pose><truncated>0</truncated><difficult>0</difficult>
    <bndbox><xmin>263</xmin><ymin>211</ymin><xmax>324</xmax><ymax>339</ymax></bndbox></object>
  <object><name>chair</name><difficult>1</difficult>
    <bndbox><xmin>1</xmin><ymin>1</ymin><xmax>500</xmax><ymax>375</ymax></bndbox></object>
</annotation>
"#;

/// A `data.yaml` with `names` as a map, comments and quotes.
const YOLO_MAP_SEED: &str = "# a COCO subset\npath: .\ntrain: images/train2017\n\
    val: images/val2017\nnames:\n  0: person\n  1: 'dining table'  # quoted\n  2: couch\n";

/// Label lines for [`YOLO_MAP_SEED`]'s classes.
const YOLO_LABELS_SEED: &str = "0 0.479492 0.688771 0.955609 0.5955\n\n2 0.5 0.5 1 1\n";

/// A `data.yaml` with `names` as an inline list.
const YOLO_LIST_SEED: &str = "nc: 2\nnames: [\"chair\", tv]\nval: images/val\n";

/// A `data.yaml` in YAML's flow style: `names` a map with a quoted comma, `val` a list, an
/// anchor and its alias, a block scalar (Ultralytics' `download:` scripts).
const YOLO_FLOW_SEED: &str = "path: .\nval: [images/a, images/b]\n\
    names: {0: \"dining, table\", 1: chair}\nnc: 2\nsplits: &s [a, b]\nagain: *s\n\
    download: |\n  echo one\n  echo two\n";
