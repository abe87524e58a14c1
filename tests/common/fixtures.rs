//! The files the CLI tests feed the binary, built in one place: encoded images and PNG
//! headers, image folders (one folder per class), IDX files, FIFOs, scene lists and the
//! annotated data sets (COCO, YOLO, the IKEA folders).

use image::{GrayImage, Luma};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

// ---------- images ----------

/// `img` encoded as a PNG file.
pub fn png(img: &GrayImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

/// `img` encoded as a JPEG file.
pub fn jpeg(img: &GrayImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut out),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    out
}

/// A PNG chunk: length, `kind`, `data` and the CRC of kind and data.
fn png_chunk(kind: &[u8], data: &[u8]) -> Vec<u8> {
    let mut crc = flate2::Crc::new();
    crc.update(kind);
    crc.update(data);
    let mut c = (data.len() as u32).to_be_bytes().to_vec();
    c.extend_from_slice(kind);
    c.extend_from_slice(data);
    c.extend_from_slice(&crc.sum().to_be_bytes());
    c
}

/// The signature and the IHDR chunk of a PNG of `w` × `h` 8-bit gray pixels.
fn png_start(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit gray
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(png_chunk(b"IHDR", &ihdr));
    png
}

/// A PNG header (signature, IHDR, IEND) claiming `w×h` 8-bit gray, with valid CRCs.
pub fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let mut png = png_start(w, h);
    png.extend(png_chunk(b"IEND", &[]));
    png
}

/// A gray PNG at `path` whose header announces `w` × `h` pixels, with almost no pixel data
/// (an empty IDAT chunk).
pub fn png_header(path: &Path, w: u32, h: u32) {
    let mut png = png_start(w, h);
    png.extend(png_chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00]));
    png.extend(png_chunk(b"IEND", &[]));
    fs::write(path, png).unwrap();
}

/// A 64×64 scene PNG at `path`.
pub fn scene_png(path: &Path) {
    let img = GrayImage::from_fn(64, 64, |x, y| Luma([((x * 3 + y * 5) % 256) as u8]));
    img.save(path).unwrap();
}

// ---------- image folders ----------

/// An image folder `dir/images` with classes a and b, one good 8×8 PNG each (`ok.png`),
/// plus `extra` files in b.
pub fn folder(dir: &Path, extra: &[(&str, &[u8])]) -> PathBuf {
    let root = dir.join("images");
    for c in ["a", "b"] {
        fs::create_dir_all(root.join(c)).unwrap();
        fs::write(root.join(c).join("ok.png"), png(&GrayImage::new(8, 8))).unwrap();
    }
    for (name, bytes) in extra {
        fs::write(root.join("b").join(name), bytes).unwrap();
    }
    root
}

/// An image folder `dir/images` with classes a and b, three 8×8 PNGs each (`0.png` …).
pub fn image_folder(dir: &Path) -> PathBuf {
    let root = dir.join("images");
    for (c, v) in [("a", 40u8), ("b", 200)] {
        fs::create_dir_all(root.join(c)).unwrap();
        for i in 0..3u8 {
            let img = GrayImage::from_fn(8, 8, |x, _| Luma([v.wrapping_add(i * 7 + x as u8)]));
            img.save(root.join(c).join(format!("{i}.png"))).unwrap();
        }
    }
    root
}

/// `root/<class>/<k>.png` for the classes `names`: dark images for the first class, bright
/// for the others (3 each, 8×8).
pub fn named_image_folder(root: &Path, names: &[&str]) {
    for (c, name) in names.iter().enumerate() {
        let dir = root.join(name);
        fs::create_dir_all(&dir).unwrap();
        for k in 0..3u8 {
            let v = if c == 0 {
                20 + k
            } else {
                200 + 20 * c as u8 + k
            };
            let img = GrayImage::from_pixel(8, 8, Luma([v]));
            img.save(dir.join(format!("{k}.png"))).unwrap();
        }
    }
}

/// Small image data of 3 office classes (24×24 gray), as an image folder, and as the library
/// reads it.
pub fn office_folder(dir: &Path, per_class: usize, seed: u64) -> bidirnet::data::Dataset<f32> {
    let cfg = synth::OfficeConfig {
        per_class,
        size: 24,
        ..Default::default()
    };
    let objects = synth::generate_office_seeded(&cfg, seed).unwrap();
    synth::write_office(dir, &cfg, Some(seed), &objects).unwrap();
    let classes: Vec<String> = ["sink", "stairs", "printer"].map(String::from).to_vec();
    for c in synth::OfficeClass::ALL.iter().map(|c| c.name()) {
        if !classes.iter().any(|k| k == c) {
            fs::remove_dir_all(dir.join(c)).unwrap();
        }
    }
    bidirnet::data::load_image_folder_classes(dir, &classes, 24).unwrap()
}

/// The office folder of [`office_folder`] recoloured: each class's gray images tinted with
/// its own colour (so that colour carries the class as well as shape), written as RGB PNGs.
pub fn colour_folder(dir: &Path, per_class: usize, seed: u64) {
    office_folder(dir, per_class, seed);
    let tints = [[1.0, 0.3, 0.2], [0.2, 0.9, 0.3], [0.3, 0.4, 1.0]];
    for (class, tint) in ["sink", "stairs", "printer"].iter().zip(tints) {
        for entry in fs::read_dir(dir.join(class)).unwrap() {
            let path = entry.unwrap().path();
            let gray = image::open(&path).unwrap().to_luma8();
            let rgb = image::RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
                let g = f32::from(gray.get_pixel(x, y)[0]);
                image::Rgb(tint.map(|t| (g * t).round() as u8))
            });
            rgb.save(&path).unwrap();
        }
    }
}

// ---------- other inputs ----------

/// An IDX file: zero, zero, the type code `ty` (8: u8), dims count, big-endian dims, data.
pub fn idx(ty: u8, dims: &[u32], data: &[u8]) -> Vec<u8> {
    let mut out = vec![0, 0, ty, dims.len() as u8];
    for d in dims {
        out.extend_from_slice(&d.to_be_bytes());
    }
    out.extend_from_slice(data);
    out
}

/// `bytes` gzip-compressed.
pub fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// A FIFO at `path`; false where `mkfifo` is missing or fails.
pub fn make_fifo(path: &Path) -> bool {
    Command::new("mkfifo")
        .arg(path)
        .status()
        .is_ok_and(|s| s.success())
}

// ---------- scene lists and annotated data sets ----------

/// A scene folder `dir/scenes` whose one entry is `file` with a sofa at (8, 8, 32 × 32).
pub fn scenes_dir(dir: &Path, file: &str) -> PathBuf {
    let scenes = dir.join("scenes");
    fs::create_dir_all(&scenes).unwrap();
    let index = serde_json::json!({
        "width": 64, "height": 64,
        "scenes": [{"file": file, "objects": [
            {"class": "sofa", "label": 4, "x": 8, "y": 8, "w": 32, "h": 32}]}]
    });
    fs::write(scenes.join("scenes.json"), index.to_string()).unwrap();
    scenes
}

/// A COCO file `dir/coco/c.json` with `categories` (JSON) and a chair box in its one image,
/// `a.png` beside it.
pub fn coco_dir(dir: &Path, categories: &str) -> PathBuf {
    let coco = dir.join("coco");
    fs::create_dir_all(&coco).unwrap();
    scene_png(&coco.join("a.png"));
    let json = format!(
        r#"{{"images": [{{"id": 1, "file_name": "a.png", "width": 64, "height": 64}}],
            "annotations": [{{"image_id": 1, "category_id": 1, "bbox": [8, 8, 32, 32]}}],
            "categories": {categories}}}"#
    );
    fs::write(coco.join("c.json"), json).unwrap();
    coco.join("c.json")
}

/// A YOLO data set `dir/yolo` with `data.yaml` = `yaml` and, for each split folder of
/// `splits`, an image `x.png` whose label file holds `label` (none when `None`).
pub fn yolo_dir(dir: &Path, yaml: &str, splits: &[&str], label: Option<&str>) -> PathBuf {
    let yolo = dir.join("yolo");
    for split in splits {
        fs::create_dir_all(yolo.join("images").join(split)).unwrap();
        fs::create_dir_all(yolo.join("labels").join(split)).unwrap();
        scene_png(&yolo.join("images").join(split).join("x.png"));
        if let Some(l) = label {
            fs::write(yolo.join("labels").join(split).join("x.txt"), l).unwrap();
        }
    }
    fs::write(yolo.join("data.yaml"), yaml).unwrap();
    yolo.join("data.yaml")
}

/// The folders of the IKEA data (`rooms --data`), empty; `room_scenes.json` is the test's.
pub fn ikea_dir(dir: &Path) -> PathBuf {
    let data = dir.join("ikea");
    for d in ["room_scenes", "chair", "couch", "dining_table"] {
        fs::create_dir_all(data.join(d)).unwrap();
    }
    data
}
