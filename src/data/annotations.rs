//! Object annotations of real photos: rectangular boxes with class names, read from the three
//! formats detection people use and from the built-in `scenes.json`.
//!
//! | format | what [`read_annotations`] is given | boxes |
//! |---|---|---|
//! | COCO JSON | a `.json` file with `images`, `annotations`, `categories` | `bbox = [x, y, w, h]`, pixels |
//! | YOLO | a `data.yaml` (`names:` a list or a map) | `labels/<split>/<stem>.txt`: `class cx cy w h`, fractions of the image |
//! | Pascal VOC | a folder of `.xml` files | `<bndbox>` `xmin ymin xmax ymax`, 1-based inclusive pixels |
//! | built-in | a `scenes.json` (`bidirnet synth --what scenes`) | `x, y, w, h`, pixels |
//!
//! Every box becomes `(x, y, w, h)` in pixels with `(0, 0)` the top-left corner of the
//! top-left pixel: a VOC box `xmin..=xmax` (1-based, inclusive, as the VOC devkit reads it)
//! is `x = xmin − 1`, `w = xmax − xmin + 1`. COCO's crowd regions (`iscrowd = 1`) and VOC's
//! `difficult` objects are kept with `ignore = true`: evaluators neither count them as
//! positives nor count a detection on them as a false positive ([`crate::eval::detection`]).
//!
//! Every file name coming from the data goes through [`crate::io::inside`], so it stays
//! inside the image folder. An image whose size the annotation does not give is measured from
//! its header (no pixel decoded). A box reaching more than [`EDGE_TOLERANCE`] pixels past the
//! image, a box of zero or negative size, an annotation of an unknown image and an unknown
//! class id are one-line errors naming the file and the entry.
//!
//! Each file reader reads its text and hands it to a text parser ([`parse_annotation_json`],
//! [`parse_coco`], [`parse_scenes`], [`parse_voc`], [`parse_yolo_yaml`],
//! [`parse_yolo_labels`]): the fuzz target `annotations` feeds those.

use crate::error::{Error, Result};
use crate::io::{inside, read_text};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// How far (pixels) a box may reach past the image border: COCO boxes are floats rounded
/// to two decimals, so a box touching the border may end a hundredth of a pixel beyond it.
pub const EDGE_TOLERANCE: f64 = 1.0;

/// One ground-truth object: its class name and rectangle in pixels.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LabeledBox {
    pub class: String,
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width (> 0).
    pub w: f64,
    /// Height (> 0).
    pub h: f64,
    /// A COCO crowd region or a VOC "difficult" object: neither a positive nor a false
    /// positive when scored.
    pub ignore: bool,
}

/// One photo and its objects (none: a negative).
#[derive(Clone, Debug, PartialEq)]
pub struct AnnotatedImage {
    /// The name as the annotation gives it (relative to the image folder).
    pub name: String,
    /// The image file.
    pub file: PathBuf,
    pub width: u32,
    pub height: u32,
    pub boxes: Vec<LabeledBox>,
}

/// The images of an annotation file, in the file's order.
#[derive(Clone, Debug, PartialEq)]
pub struct Annotations {
    /// The annotation file (or folder) read.
    pub source: PathBuf,
    pub images: Vec<AnnotatedImage>,
}

impl Annotations {
    /// Renames classes by `map` (`annotation name → model name`, e.g. `couch → sofa`).
    pub fn rename_classes(&mut self, map: &ClassMap) {
        for b in self.images.iter_mut().flat_map(|i| i.boxes.iter_mut()) {
            if let Some(to) = map.0.get(&b.class) {
                b.class = to.clone();
            }
        }
    }

    /// `n` width / height ratios spread like the (non-ignored) boxes': the quantiles
    /// `(k + ½)/n` of their ratios, for the localizer's `aspect_ratios`. Empty without boxes.
    pub fn aspect_quantiles(&self, n: usize) -> Vec<f64> {
        let mut r: Vec<f64> = (self.images.iter().flat_map(|i| &i.boxes))
            .filter(|b| !b.ignore)
            .map(|b| b.w / b.h)
            .collect();
        if r.is_empty() {
            return r;
        }
        r.sort_by(f64::total_cmp);
        let at = |q: f64| r[((q * r.len() as f64) as usize).min(r.len() - 1)];
        (0..n).map(|k| at((k as f64 + 0.5) / n as f64)).collect()
    }

    /// The folders of the images, each once, in order of first appearance: input data that
    /// an output folder must stay out of.
    pub fn image_folders(&self) -> Vec<PathBuf> {
        let mut out: Vec<PathBuf> = Vec::new();
        for dir in self.images.iter().filter_map(|i| i.file.parent()) {
            if !out.iter().any(|d| d == dir) {
                out.push(dir.to_path_buf());
            }
        }
        out
    }

    /// The class names present, sorted.
    pub fn class_names(&self) -> Vec<String> {
        let mut v: Vec<String> = (self.images.iter().flat_map(|i| &i.boxes))
            .map(|b| b.class.clone())
            .collect();
        v.sort();
        v.dedup();
        v
    }
}

/// Class synonyms, `annotation name → model name` (`--class-map couch=sofa,tv=monitor`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClassMap(pub BTreeMap<String, String>);

impl ClassMap {
    /// The names the map renames that are not among `classes` (a typo, or a map written for
    /// other data).
    pub fn unused<'a>(&'a self, classes: &[String]) -> Vec<&'a str> {
        (self.0.keys())
            .filter(|from| !classes.contains(from))
            .map(String::as_str)
            .collect()
    }
}

impl std::str::FromStr for ClassMap {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let mut map = BTreeMap::new();
        for pair in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (from, to) = pair
                .split_once('=')
                .ok_or_else(|| format!("class map entry {pair:?} is not NAME=NAME"))?;
            let (from, to) = (from.trim(), to.trim());
            if from.is_empty() || to.is_empty() {
                return Err(format!("class map entry {pair:?} has an empty name"));
            }
            if map.insert(from.to_string(), to.to_string()).is_some() {
                return Err(format!("class map names {from:?} twice"));
            }
        }
        Ok(ClassMap(map))
    }
}

/// Reads annotations by their kind: a folder is Pascal VOC (or holds a `scenes.json`), a
/// `.yaml`/`.yml` file is YOLO, a `.json` file is the built-in `scenes.json` when it has a
/// `scenes` list and COCO otherwise. `images` is the image folder; by default the folder of
/// the annotation file (COCO, `scenes.json`), `JPEGImages/` beside a VOC folder (else the
/// folder itself), and the `val:` split of a `data.yaml`. Annotations of no image are refused.
pub fn read_annotations(path: &Path, images: Option<&Path>) -> Result<Annotations> {
    let ann = read_by_kind(path, images)?;
    if ann.images.is_empty() {
        return Err(Error::format(
            path,
            "the annotations list no image (nothing to search or score)",
        ));
    }
    Ok(ann)
}

fn read_by_kind(path: &Path, images: Option<&Path>) -> Result<Annotations> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if path.is_dir() {
        let scenes = path.join(synth::SCENES_FILE);
        if scenes.is_file() {
            return read_scenes(&scenes, images);
        }
        return read_voc(path, images);
    }
    match ext.to_ascii_lowercase().as_str() {
        "yaml" | "yml" => read_yolo(path, images),
        "json" => parse_annotation_json(&read_text(path)?, path, images),
        _ => Err(Error::format(
            path,
            "unknown annotation format (expected a COCO .json, a YOLO data.yaml, a folder of \
             Pascal VOC .xml, or scenes.json)",
        )),
    }
}

fn parent(path: &Path) -> PathBuf {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The bytes a JSON tree ([`Value`]) holds per byte of its text: measured 11 (1.18 GB peak
/// for a COCO file of 107 MB, text included), rounded up.
const JSON_TREE_PER_TEXT_BYTE: u64 = 12;

/// The JSON tree of `text`, refused up front when it would exceed the memory limit.
fn parse_json(text: &str, path: &Path) -> Result<Value> {
    crate::io::check_memory(
        &format!(
            "{}: the JSON tree of {} MiB of text",
            path.display(),
            text.len().div_ceil(1 << 20)
        ),
        (text.len() as u64).saturating_mul(JSON_TREE_PER_TEXT_BYTE),
    )?;
    serde_json::from_str(text).map_err(|e| Error::format(path, format!("not valid JSON: {e}")))
}

/// The annotations of a `.json` file's text (read from `path`): the built-in `scenes.json`
/// when it has a `scenes` list, COCO otherwise; `images` as in [`read_annotations`].
pub fn parse_annotation_json(
    text: &str,
    path: &Path,
    images: Option<&Path>,
) -> Result<Annotations> {
    let json = parse_json(text, path)?;
    if json.get("scenes").is_some() {
        parse_scenes(text, path, images)
    } else {
        coco_from_json(path, &json, images)
    }
}

/// The width and height from the image's header.
pub fn image_size(file: &Path) -> Result<(u32, u32)> {
    let reader = image::ImageReader::new(std::io::BufReader::new(crate::io::open_regular(file)?))
        .with_guessed_format()
        .map_err(|e| Error::io(file, e))?;
    reader
        .into_dimensions()
        .map_err(|e| Error::format(file, format!("cannot read the image size: {e}")))
}

/// Checks a box against its image: positive size, inside up to [`EDGE_TOLERANCE`]; the box
/// is then clipped to the image.
fn checked_box(
    mut b: LabeledBox,
    img: (u32, u32),
    origin: &Path,
    entry: &str,
) -> Result<LabeledBox> {
    let (iw, ih) = (f64::from(img.0), f64::from(img.1));
    let finite = [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite());
    if !finite || b.w <= 0.0 || b.h <= 0.0 {
        return Err(Error::format(
            origin,
            format!("{entry}: box of size {} × {} (must be positive)", b.w, b.h),
        ));
    }
    let t = EDGE_TOLERANCE;
    if b.x < -t || b.y < -t || b.x + b.w > iw + t || b.y + b.h > ih + t {
        return Err(Error::format(
            origin,
            format!(
                "{entry}: box ({}, {}, {} × {}) lies outside the {}×{} image",
                b.x, b.y, b.w, b.h, img.0, img.1
            ),
        ));
    }
    let (x1, y1) = ((b.x + b.w).min(iw), (b.y + b.h).min(ih));
    b.x = b.x.max(0.0);
    b.y = b.y.max(0.0);
    b.w = x1 - b.x;
    b.h = y1 - b.y;
    Ok(b)
}

// ---------------------------------------------------------------------------------------------
// COCO
// ---------------------------------------------------------------------------------------------

/// A COCO JSON file (`instances_*.json`).
pub fn read_coco(path: &Path, images: Option<&Path>) -> Result<Annotations> {
    parse_coco(&read_text(path)?, path, images)
}

/// The text of a COCO JSON file read from `path` (images default to its folder).
pub fn parse_coco(text: &str, path: &Path, images: Option<&Path>) -> Result<Annotations> {
    coco_from_json(path, &parse_json(text, path)?, images)
}

fn coco_from_json(path: &Path, json: &Value, images: Option<&Path>) -> Result<Annotations> {
    let dir = images.map_or_else(|| parent(path), Path::to_path_buf);
    let list = |key: &str| -> Result<&Vec<Value>> {
        json.get(key)
            .and_then(Value::as_array)
            .ok_or_else(|| Error::format(path, format!("no \"{key}\" list (not a COCO file)")))
    };
    let mut categories = HashMap::new();
    let mut ids_by_name = HashMap::new();
    for (i, c) in list("categories")?.iter().enumerate() {
        let entry = format!("categories[{i}]");
        let id = c.get("id").and_then(Value::as_i64);
        let name = c.get("name").and_then(Value::as_str);
        let (Some(id), Some(name)) = (id, name) else {
            return Err(Error::format(
                path,
                format!("{entry}: needs an integer id and a name"),
            ));
        };
        if categories.insert(id, name.to_string()).is_some() {
            return Err(Error::format(
                path,
                format!("{entry}: category id {id} given twice"),
            ));
        }
        if let Some(first) = ids_by_name.insert(name.to_string(), id) {
            return Err(Error::format(
                path,
                format!("{entry}: class name {name:?} given twice (ids {first} and {id})"),
            ));
        }
    }
    let mut out = Vec::new();
    let mut by_id = HashMap::new();
    for (i, im) in list("images")?.iter().enumerate() {
        let entry = format!("images[{i}]");
        let id = im.get("id").and_then(Value::as_i64);
        let name = im.get("file_name").and_then(Value::as_str);
        let (Some(id), Some(name)) = (id, name) else {
            return Err(Error::format(
                path,
                format!("{entry}: needs an integer id and a file_name"),
            ));
        };
        let file = inside(&dir, name, path)?;
        let dim = |k: &str| {
            im.get(k)
                .and_then(Value::as_u64)
                .and_then(|v| u32::try_from(v).ok())
        };
        let (width, height) = match (dim("width"), dim("height")) {
            (Some(w), Some(h)) if w > 0 && h > 0 => (w, h),
            _ => image_size(&file)?,
        };
        if by_id.insert(id, out.len()).is_some() {
            return Err(Error::format(
                path,
                format!("{entry}: image id {id} given twice"),
            ));
        }
        out.push(AnnotatedImage {
            name: name.to_string(),
            file,
            width,
            height,
            boxes: Vec::new(),
        });
    }
    for (i, a) in list("annotations")?.iter().enumerate() {
        let entry = format!("annotations[{i}]");
        let image_id = a.get("image_id").and_then(Value::as_i64);
        let Some(&k) = image_id.and_then(|id| by_id.get(&id)) else {
            return Err(Error::format(
                path,
                format!(
                    "{entry}: unknown image id {}",
                    a.get("image_id").unwrap_or(&Value::Null)
                ),
            ));
        };
        let cat = a.get("category_id").and_then(Value::as_i64);
        let Some(class) = cat.and_then(|c| categories.get(&c)) else {
            return Err(Error::format(
                path,
                format!(
                    "{entry}: unknown category id {}",
                    a.get("category_id").unwrap_or(&Value::Null)
                ),
            ));
        };
        let bbox: Option<Vec<f64>> = a
            .get("bbox")
            .and_then(Value::as_array)
            .and_then(|v| v.iter().map(Value::as_f64).collect());
        let Some([x, y, w, h]) = bbox.as_deref().and_then(|b| <[f64; 4]>::try_from(b).ok()) else {
            return Err(Error::format(
                path,
                format!("{entry}: bbox must be [x, y, w, h]"),
            ));
        };
        let crowd = a.get("iscrowd").and_then(Value::as_i64).unwrap_or(0) != 0;
        let img = &mut out[k];
        let b = LabeledBox {
            class: class.clone(),
            x,
            y,
            w,
            h,
            ignore: crowd,
        };
        let entry = format!("{entry} (image {})", img.name);
        img.boxes
            .push(checked_box(b, (img.width, img.height), path, &entry)?);
    }
    Ok(Annotations {
        source: path.to_path_buf(),
        images: out,
    })
}

// ---------------------------------------------------------------------------------------------
// YOLO
// ---------------------------------------------------------------------------------------------

/// The few keys of a YOLO `data.yaml` that matter here: `path`, `val` and `names` (a list,
/// inline `[a, b]` or block `- a`, or a map `0: a`).
#[derive(Debug, Default, PartialEq)]
pub struct YoloData {
    pub path: Option<String>,
    pub val: Option<String>,
    pub names: Vec<String>,
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    let quoted = s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')));
    if quoted {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

/// Drops a `# comment` that is not inside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if i == 0 || line[..i].ends_with(char::is_whitespace) => return &line[..i],
            _ => {}
        }
    }
    line
}

/// Parses the subset of YAML a `data.yaml` uses (see [`YoloData`]).
pub fn parse_yolo_yaml(text: &str, origin: &Path) -> Result<YoloData> {
    let mut data = YoloData::default();
    let mut in_names = false;
    let mut mapped: BTreeMap<usize, String> = BTreeMap::new();
    for (n, raw) in text.lines().enumerate() {
        let line = strip_comment(raw).trim_end();
        if line.trim().is_empty() {
            continue;
        }
        let indented = line.starts_with(char::is_whitespace);
        let item = line.trim();
        if in_names && (indented || item.starts_with("- ")) {
            if let Some(rest) = item.strip_prefix("- ") {
                data.names.push(unquote(rest));
            } else if let Some((k, v)) = item.split_once(':') {
                let k: usize = k.trim().parse().map_err(|_| {
                    Error::format(
                        origin,
                        format!("line {}: names key {k:?} is not a class index", n + 1),
                    )
                })?;
                mapped.insert(k, unquote(v));
            } else {
                return Err(Error::format(
                    origin,
                    format!("line {}: cannot read {item:?} under names", n + 1),
                ));
            }
            continue;
        }
        in_names = false;
        let Some((key, value)) = item.split_once(':') else {
            continue;
        };
        let value = value.trim();
        match key.trim() {
            "path" => data.path = Some(unquote(value)),
            "val" => data.val = Some(unquote(value)),
            "names" if value.is_empty() => in_names = true,
            "names" => {
                let inner = value
                    .strip_prefix('[')
                    .and_then(|v| v.strip_suffix(']'))
                    .ok_or_else(|| {
                        Error::format(
                            origin,
                            format!("line {}: names must be a list or a map", n + 1),
                        )
                    })?;
                data.names = inner
                    .split(',')
                    .map(unquote)
                    .filter(|s| !s.is_empty())
                    .collect();
            }
            _ => {}
        }
    }
    if !mapped.is_empty() {
        for (i, (&k, v)) in mapped.iter().enumerate() {
            if k != i {
                return Err(Error::format(
                    origin,
                    format!("names: class {i} is missing (the map jumps to {k})"),
                ));
            }
            data.names.push(v.clone());
        }
    }
    if data.names.is_empty() {
        return Err(Error::format(
            origin,
            "no class names (a `names:` list or map)",
        ));
    }
    for (k, name) in data.names.iter().enumerate() {
        if let Some(first) = data.names[..k].iter().position(|n| n == name) {
            return Err(Error::format(
                origin,
                format!("names: class name {name:?} given twice (classes {first} and {k})"),
            ));
        }
    }
    Ok(data)
}

/// A YOLO data set: `data.yaml` with its `labels/` text files. `images` is the split's image
/// folder (default: `path`/`val` of the yaml); its labels are in the folder of the same path
/// with the last `images` component replaced by `labels`. An image without a label file is a
/// negative.
pub fn read_yolo(yaml: &Path, images: Option<&Path>) -> Result<Annotations> {
    let data = parse_yolo_yaml(&read_text(yaml)?, yaml)?;
    let dir = match images {
        Some(d) => d.to_path_buf(),
        None => {
            let val = data.val.as_deref().ok_or_else(|| {
                Error::format(
                    yaml,
                    "no `val:` image folder; give the images with --images",
                )
            })?;
            let root = folder_inside(&parent(yaml), data.path.as_deref().unwrap_or("."), yaml)?;
            folder_inside(&root, val, yaml)?
        }
    };
    let labels = labels_dir(&dir).ok_or_else(|| {
        Error::format(
            &dir,
            "the image folder has no `images` component to swap for `labels`",
        )
    })?;
    let mut out = Vec::new();
    for file in image_files(&dir)? {
        let name = file
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let (width, height) = image_size(&file)?;
        let stem = file
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let label = labels.join(format!("{stem}.txt"));
        // Anything under the label's name is read (a FIFO or a device is refused there); only
        // a missing label makes a negative.
        let boxes = if label.symlink_metadata().is_ok() {
            read_yolo_labels(&label, &data.names, (width, height))?
        } else {
            Vec::new()
        };
        out.push(AnnotatedImage {
            name,
            file,
            width,
            height,
            boxes,
        });
    }
    Ok(Annotations {
        source: yaml.to_path_buf(),
        images: out,
    })
}

/// A folder named in a `data.yaml`, inside `dir` ([`inside`]); `.` and a leading `./` are
/// `dir` itself.
fn folder_inside(dir: &Path, name: &str, origin: &Path) -> Result<PathBuf> {
    let mut rest = name.trim_end_matches('/');
    while let Some(r) = rest.strip_prefix("./") {
        rest = r;
    }
    if rest.is_empty() || rest == "." {
        return Ok(dir.to_path_buf());
    }
    inside(dir, rest, origin)
}

/// `…/images/<split>` → `…/labels/<split>` (the last `images` component).
fn labels_dir(images: &Path) -> Option<PathBuf> {
    let parts: Vec<_> = images.components().collect();
    let k = parts.iter().rposition(|c| c.as_os_str() == "images")?;
    let mut out = PathBuf::new();
    for (i, c) in parts.iter().enumerate() {
        out.push(if i == k {
            std::ffi::OsStr::new("labels")
        } else {
            c.as_os_str()
        });
    }
    Some(out)
}

/// The image files of a folder (by extension), sorted by name.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    const EXT: [&str; 8] = ["jpg", "jpeg", "png", "bmp", "gif", "tif", "tiff", "webp"];
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        // Not `is_file`: a FIFO or a device named like an image is refused when read.
        if !p.is_dir() && ext.is_some_and(|e| EXT.contains(&e.as_str())) {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

/// One YOLO label file: `class cx cy w h` per line, fractions of the image.
fn read_yolo_labels(path: &Path, names: &[String], img: (u32, u32)) -> Result<Vec<LabeledBox>> {
    parse_yolo_labels(&read_text(path)?, path, names, img)
}

/// The text of a YOLO label file read from `path`: `class cx cy w h` per line, fractions of
/// the `img` (width, height) image, class ids indexing `names`.
pub fn parse_yolo_labels(
    text: &str,
    path: &Path,
    names: &[String],
    img: (u32, u32),
) -> Result<Vec<LabeledBox>> {
    let (iw, ih) = (f64::from(img.0), f64::from(img.1));
    let mut boxes = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let entry = format!("line {}", n + 1);
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() {
            continue;
        }
        let nums: Option<Vec<f64>> = f
            .get(1..5)
            .and_then(|v| v.iter().map(|s| s.parse().ok()).collect());
        let (Some(nums), 5) = (nums, f.len()) else {
            return Err(Error::format(
                path,
                format!("{entry}: expected `class cx cy w h`, got {line:?}"),
            ));
        };
        let class = f[0]
            .parse::<usize>()
            .ok()
            .and_then(|c| names.get(c))
            .ok_or_else(|| {
                Error::format(
                    path,
                    format!(
                        "{entry}: unknown class id {} (data.yaml names {})",
                        f[0],
                        names.len()
                    ),
                )
            })?;
        let (w, h) = (nums[2] * iw, nums[3] * ih);
        let b = LabeledBox {
            class: class.clone(),
            x: nums[0] * iw - w / 2.0,
            y: nums[1] * ih - h / 2.0,
            w,
            h,
            ignore: false,
        };
        boxes.push(checked_box(b, img, path, &entry)?);
    }
    Ok(boxes)
}

// ---------------------------------------------------------------------------------------------
// Pascal VOC
// ---------------------------------------------------------------------------------------------

/// A folder of Pascal VOC `.xml` files (one per image, sorted by name). `images`: the image
/// folder (default `JPEGImages/` beside the folder when it exists, else the folder itself).
pub fn read_voc(dir: &Path, images: Option<&Path>) -> Result<Annotations> {
    let beside = parent(dir).join("JPEGImages");
    let image_dir = match images {
        Some(d) => d.to_path_buf(),
        None if beside.is_dir() => beside,
        None => dir.to_path_buf(),
    };
    let mut xmls = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        // Not `is_file`: a FIFO or a device named `.xml` is refused when read, not skipped.
        if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) && !p.is_dir() {
            xmls.push(p);
        }
    }
    if xmls.is_empty() {
        return Err(Error::format(
            dir,
            "no .xml file (not a Pascal VOC annotation folder)",
        ));
    }
    xmls.sort();
    let images = xmls
        .iter()
        .map(|x| read_voc_file(x, &image_dir))
        .collect::<Result<_>>()?;
    Ok(Annotations {
        source: dir.to_path_buf(),
        images,
    })
}

fn child<'a>(node: roxmltree::Node<'a, 'a>, tag: &str) -> Option<roxmltree::Node<'a, 'a>> {
    node.children().find(|c| c.has_tag_name(tag))
}

fn child_text<'a>(node: roxmltree::Node<'a, 'a>, tag: &str) -> Option<&'a str> {
    child(node, tag).and_then(|c| c.text()).map(str::trim)
}

/// One VOC file: `<filename>`, `<size>`, and an `<object>` per box.
pub fn read_voc_file(path: &Path, image_dir: &Path) -> Result<AnnotatedImage> {
    parse_voc(&read_text(path)?, path, image_dir)
}

/// The text of one VOC file read from `path`, its image in `image_dir`.
pub fn parse_voc(text: &str, path: &Path, image_dir: &Path) -> Result<AnnotatedImage> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| Error::format(path, format!("not valid XML: {e}")))?;
    let root = doc.root_element();
    let name = child_text(root, "filename")
        .ok_or_else(|| Error::format(path, "no <filename>"))?
        .to_string();
    let file = inside(image_dir, &name, path)?;
    let size = child(root, "size").map(|s| {
        let n = |t| {
            child_text(s, t)
                .and_then(|v| v.parse::<u32>().ok())
                .filter(|&v| v > 0)
        };
        (n("width"), n("height"))
    });
    let (width, height) = match size {
        Some((Some(w), Some(h))) => (w, h),
        _ => image_size(&file)?,
    };
    let mut boxes = Vec::new();
    for (i, obj) in root
        .children()
        .filter(|c| c.has_tag_name("object"))
        .enumerate()
    {
        let entry = format!("object {}", i + 1);
        let class = child_text(obj, "name")
            .filter(|s| !s.is_empty())
            .ok_or_else(|| Error::format(path, format!("{entry}: no <name>")))?;
        let bb = child(obj, "bndbox")
            .ok_or_else(|| Error::format(path, format!("{entry}: no <bndbox>")))?;
        let coord = |t: &str| {
            child_text(bb, t)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| {
                    Error::format(path, format!("{entry}: <bndbox> needs a number in <{t}>"))
                })
        };
        let (x0, y0, x1, y1) = (
            coord("xmin")?,
            coord("ymin")?,
            coord("xmax")?,
            coord("ymax")?,
        );
        let difficult = child_text(obj, "difficult").is_some_and(|d| d == "1");
        let b = LabeledBox {
            class: class.to_string(),
            x: x0 - 1.0,
            y: y0 - 1.0,
            w: x1 - x0 + 1.0,
            h: y1 - y0 + 1.0,
            ignore: difficult,
        };
        boxes.push(checked_box(b, (width, height), path, &entry)?);
    }
    Ok(AnnotatedImage {
        name,
        file,
        width,
        height,
        boxes,
    })
}

// ---------------------------------------------------------------------------------------------
// The built-in scenes
// ---------------------------------------------------------------------------------------------

/// The built-in `scenes.json` (`bidirnet synth --what scenes`); images beside it by default.
pub fn read_scenes(path: &Path, images: Option<&Path>) -> Result<Annotations> {
    let index = synth::read_scenes_json(path).map_err(|e| Error::format(path, e.to_string()))?;
    scenes_annotations(&index, path, images)
}

/// The text of a `scenes.json` read from `path`; images beside it by default.
pub fn parse_scenes(text: &str, path: &Path, images: Option<&Path>) -> Result<Annotations> {
    let index =
        synth::parse_scenes_json(text, path).map_err(|e| Error::format(path, e.to_string()))?;
    scenes_annotations(&index, path, images)
}

fn scenes_annotations(
    index: &synth::ScenesIndex,
    path: &Path,
    images: Option<&Path>,
) -> Result<Annotations> {
    let dir = images.map_or_else(|| parent(path), Path::to_path_buf);
    let mut out = Vec::new();
    for entry in &index.scenes {
        let file = inside(&dir, &entry.file, path)?;
        let (width, height) = (index.width, index.height);
        let boxes = entry
            .objects
            .iter()
            .map(|o| LabeledBox {
                class: o.class.name().to_string(),
                x: o.x.into(),
                y: o.y.into(),
                w: o.w.into(),
                h: o.h.into(),
                ignore: false,
            })
            .enumerate()
            .map(|(k, b)| {
                checked_box(
                    b,
                    (width, height),
                    path,
                    &format!("scene {} object {k}", entry.file),
                )
            })
            .collect::<Result<_>>()?;
        out.push(AnnotatedImage {
            name: entry.file.clone(),
            file,
            width,
            height,
            boxes,
        });
    }
    Ok(Annotations {
        source: path.to_path_buf(),
        images: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_names_as_a_map_a_block_list_or_an_inline_list() {
        let o = Path::new("data.yaml");
        let map = "path: .  # root\nval: images/val\nnames:\n  0: person\n  1: 'dining table'\n";
        let d = parse_yolo_yaml(map, o).unwrap();
        assert_eq!(d.names, ["person", "dining table"]);
        assert_eq!(d.val.as_deref(), Some("images/val"));
        let block = "names:\n- chair\n- \"couch # not a comment\"\nnc: 2\n";
        assert_eq!(
            parse_yolo_yaml(block, o).unwrap().names,
            ["chair", "couch # not a comment"]
        );
        let inline = "nc: 2\nnames: ['chair', tv]\n";
        assert_eq!(parse_yolo_yaml(inline, o).unwrap().names, ["chair", "tv"]);
        assert!(parse_yolo_yaml("names:\n  0: a\n  2: c\n", o).is_err());
        assert!(parse_yolo_yaml("val: x\n", o).is_err());
    }

    #[test]
    fn class_map_parses_pairs_and_refuses_nonsense() {
        let m: ClassMap = "couch=sofa, dining table=dining_table".parse().unwrap();
        assert_eq!(m.0.get("couch").map(String::as_str), Some("sofa"));
        assert_eq!(
            m.0.get("dining table").map(String::as_str),
            Some("dining_table")
        );
        assert!("couch".parse::<ClassMap>().is_err());
        assert!("a=b,a=c".parse::<ClassMap>().is_err());
        assert!("=b".parse::<ClassMap>().is_err());
    }

    #[test]
    fn labels_folder_swaps_the_last_images_component() {
        assert_eq!(
            labels_dir(Path::new("d/images/val")),
            Some(PathBuf::from("d/labels/val"))
        );
        assert_eq!(labels_dir(Path::new("d/x")), None);
    }
}
