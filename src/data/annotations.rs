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
//! inside the image folder, and every file a reader lists (images, YOLO labels, VOC `.xml`)
//! through [`crate::io::resolves_inside`]: a symbolic link out of the data set's folder is
//! refused, and an error quotes at most [`crate::error::EXCERPT_CHARS`] characters of a line,
//! so a downloaded data set cannot have another file read or printed. An image whose size the
//! annotation does not give is measured from its header (no pixel decoded). A box reaching
//! with no part inside the image (one crossing the border is clipped to it, as published
//! VOC sets need), a box of zero or negative size, an
//! annotation of an unknown image, an unknown class id, an empty class name (dropping it
//! would shift every later id) and an image annotated twice are one-line errors naming the
//! file and the entry. A `data.yaml` is YAML 1.2 ([`yaml_rust2`]), its size checked before it
//! is loaded (nesting, aliases).
//!
//! Each file reader reads its text and hands it to a text parser ([`parse_annotation_json`],
//! [`parse_coco`], [`parse_scenes`], [`parse_voc`], [`parse_yolo_yaml`],
//! [`parse_yolo_labels`]): the fuzz target `annotations` feeds those.

use crate::error::{excerpt, Error, Result};
use crate::io::{inside, read_text, resolves_inside};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use yaml_rust2::{Yaml, YamlLoader};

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

/// A JSON object whose keys are entries (`room_scenes.json`: photo file → labels), in file
/// order, each key once: serde_json keeps the last of two equal keys, which would drop an
/// entry without a word.
#[derive(Clone, Debug, PartialEq)]
pub struct UniqueEntries<V>(pub Vec<(String, V)>);

impl<'de, V: serde::Deserialize<'de>> serde::Deserialize<'de> for UniqueEntries<V> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Entries<V>(std::marker::PhantomData<V>);
        impl<'de, V: serde::Deserialize<'de>> serde::de::Visitor<'de> for Entries<V> {
            type Value = UniqueEntries<V>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Self::Value, A::Error> {
                let mut seen = std::collections::HashSet::new();
                let mut out = Vec::new();
                while let Some((key, value)) = map.next_entry::<String, V>()? {
                    if !seen.insert(key.clone()) {
                        return Err(serde::de::Error::custom(format!(
                            "{} is listed twice",
                            excerpt(&key)
                        )));
                    }
                    out.push((key, value));
                }
                Ok(UniqueEntries(out))
            }
        }
        d.deserialize_map(Entries(std::marker::PhantomData))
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

    /// The names the map renames to that are none of `classes` (spaces and underscores
    /// alike): their boxes would be left out as a class the model does not have.
    pub fn targets_outside<'a>(&'a self, classes: &[String]) -> Vec<&'a str> {
        let norm = |s: &str| s.replace(' ', "_");
        let known: Vec<String> = classes.iter().map(|c| norm(c)).collect();
        let mut out: Vec<&str> = (self.0.values())
            .filter(|to| !known.contains(&norm(to)))
            .map(String::as_str)
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}

impl std::str::FromStr for ClassMap {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let mut map = BTreeMap::new();
        for pair in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (from, to) = pair
                .split_once('=')
                .filter(|(_, to)| !to.contains('='))
                .ok_or_else(|| {
                    format!("class map entry {} is not NAME=NAME", excerpt(pair.trim()))
                })?;
            let (from, to) = (from.trim(), to.trim());
            if from.is_empty() || to.is_empty() {
                return Err(format!(
                    "class map entry {} has an empty name",
                    excerpt(pair.trim())
                ));
            }
            if map.insert(from.to_string(), to.to_string()).is_some() {
                return Err(format!("class map names {} twice", excerpt(from)));
            }
        }
        Ok(ClassMap(map))
    }
}

/// Reads annotations by their kind: a folder is Pascal VOC (or holds a `scenes.json`), a
/// `.yaml`/`.yml` file is YOLO, a `.json` file is the built-in `scenes.json` when it has a
/// `scenes` list and COCO otherwise. `images` is the image folder; by default the folder of
/// the annotation file (COCO, `scenes.json`), `JPEGImages/` beside a VOC folder (else the
/// folder itself), and the `val:` split of a `data.yaml`. Annotations of no image are refused,
/// and so is an image annotated twice (it would be searched and scored twice).
pub fn read_annotations(path: &Path, images: Option<&Path>) -> Result<Annotations> {
    let ann = read_by_kind(path, images)?;
    check_images(&ann)?;
    Ok(ann)
}

/// Refuses annotations of no image, and an image annotated twice (naming `ann.source`).
pub fn check_images(ann: &Annotations) -> Result<()> {
    let path = &ann.source;
    if ann.images.is_empty() {
        return Err(Error::format(
            path,
            "the annotations list no image (nothing to search or score)",
        ));
    }
    let mut seen: HashMap<&Path, usize> = HashMap::with_capacity(ann.images.len());
    for (k, img) in ann.images.iter().enumerate() {
        if let Some(first) = seen.insert(&img.file, k) {
            return Err(Error::format(
                path,
                format!(
                    "the image {} is annotated twice (images {first} and {k} of the list)",
                    img.file.display()
                ),
            ));
        }
    }
    Ok(())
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

/// A short token of the data (a JSON value, a class id) as written, a long one cut as
/// [`excerpt`] cuts it.
fn shown(text: &str) -> String {
    if text.chars().count() <= crate::error::EXCERPT_CHARS {
        text.to_string()
    } else {
        excerpt(text)
    }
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

/// Checks a box against its image: positive size, some part inside (beyond [`EDGE_TOLERANCE`]); the box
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
    // A box crossing the border (as published data sets have) is clipped to the image; one
    // with no part inside it is refused.
    let t = EDGE_TOLERANCE;
    if b.x + b.w <= t || b.y + b.h <= t || b.x >= iw - t || b.y >= ih - t {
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
        // Dropping an empty name would leave the category's boxes without a class.
        if name.trim().is_empty() {
            return Err(Error::format(path, format!("{entry}: an empty class name")));
        }
        if categories.insert(id, name.to_string()).is_some() {
            return Err(Error::format(
                path,
                format!("{entry}: category id {id} given twice"),
            ));
        }
        if let Some(first) = ids_by_name.insert(name.to_string(), id) {
            return Err(Error::format(
                path,
                format!(
                    "{entry}: class name {} given twice (ids {first} and {id})",
                    excerpt(name)
                ),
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
    let mut box_ids = HashMap::new();
    for (i, a) in list("annotations")?.iter().enumerate() {
        let entry = format!("annotations[{i}]");
        // A box listed twice would count as two objects.
        if let Some(id) = a.get("id").and_then(Value::as_i64) {
            if let Some(first) = box_ids.insert(id, i) {
                return Err(Error::format(
                    path,
                    format!("{entry}: annotation id {id} given twice (annotations[{first}])"),
                ));
            }
        }
        let image_id = a.get("image_id").and_then(Value::as_i64);
        let Some(&k) = image_id.and_then(|id| by_id.get(&id)) else {
            return Err(Error::format(
                path,
                format!(
                    "{entry}: unknown image id {}",
                    shown(&a.get("image_id").unwrap_or(&Value::Null).to_string())
                ),
            ));
        };
        let cat = a.get("category_id").and_then(Value::as_i64);
        let Some(class) = cat.and_then(|c| categories.get(&c)) else {
            return Err(Error::format(
                path,
                format!(
                    "{entry}: unknown category id {}",
                    shown(&a.get("category_id").unwrap_or(&Value::Null).to_string())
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

/// The keys of a YOLO `data.yaml` that matter here: `path`, `val` (a folder or a list of
/// folders) and `names` (a list, or a map `0: a` of every index from 0). `nc`, when given,
/// must count the names; the other keys (`train`, `download`, ...) are not read.
#[derive(Debug, Default, PartialEq)]
pub struct YoloData {
    pub path: Option<String>,
    pub val: Vec<String>,
    pub names: Vec<String>,
}

/// The deepest nesting of lists and maps a `data.yaml` may have (its own is 2).
const MAX_YAML_DEPTH: usize = 64;

/// How many times its own length a `data.yaml` may grow by its aliases (`*a` repeats the
/// node anchored `&a`): a few hundred bytes of nested aliases would otherwise expand to
/// gigabytes ("billion laughs"). No text without aliases comes near: its nodes cost at most
/// [`YAML_NODE_BYTES`] per two bytes.
const MAX_YAML_GROWTH: u64 = 64;

/// The bytes a node costs once loaded, besides its text.
const YAML_NODE_BYTES: u64 = 64;

fn yaml_error(origin: &Path, e: &yaml_rust2::ScanError) -> Error {
    let m = e.marker();
    // The parser's own words, except the one message that quotes the data (the key).
    let info = if e.info().ends_with("duplicated key in mapping") {
        "a key given twice in one map"
    } else {
        e.info()
    };
    Error::format(
        origin,
        format!(
            "not valid YAML: {info} at line {}, column {}",
            m.line(),
            m.col() + 1
        ),
    )
}

/// Walks the YAML events of `text` before it is loaded, refusing a nesting deeper than
/// [`MAX_YAML_DEPTH`] and aliases that would grow it more than [`MAX_YAML_GROWTH`]-fold
/// (each node counted at its full size, aliases expanded).
fn check_yaml_size(text: &str, origin: &Path) -> Result<()> {
    use yaml_rust2::parser::{Event, Parser};
    let limit = MAX_YAML_GROWTH.saturating_mul(text.len() as u64) + (1 << 20);
    let mut parser = Parser::new_from_str(text);
    // Each open list or map: its anchor id (0: none) and its loaded bytes so far.
    let mut open: Vec<(usize, u64)> = Vec::new();
    let mut anchored: HashMap<usize, u64> = HashMap::new();
    let mut total = 0u64;
    loop {
        let (event, mark) = parser.next_token().map_err(|e| yaml_error(origin, &e))?;
        let (anchor, bytes) = match event {
            Event::StreamEnd => break,
            Event::SequenceStart(anchor, _) | Event::MappingStart(anchor, _) => {
                if open.len() >= MAX_YAML_DEPTH {
                    return Err(Error::format(
                        origin,
                        format!(
                            "line {}: lists and maps nested deeper than {MAX_YAML_DEPTH}",
                            mark.line()
                        ),
                    ));
                }
                open.push((anchor, YAML_NODE_BYTES));
                continue;
            }
            Event::SequenceEnd | Event::MappingEnd => open.pop().unwrap_or_default(),
            Event::Scalar(s, _, anchor, _) => (anchor, YAML_NODE_BYTES + s.len() as u64),
            Event::Alias(id) => (0, anchored.get(&id).copied().unwrap_or(YAML_NODE_BYTES)),
            _ => continue,
        };
        if anchor > 0 {
            anchored.insert(anchor, bytes);
        }
        let whole = match open.last_mut() {
            Some((_, b)) => b,
            None => &mut total,
        };
        *whole = whole.saturating_add(bytes);
        if *whole > limit {
            return Err(Error::format(
                origin,
                format!(
                    "line {}: its aliases expand the file more than {MAX_YAML_GROWTH}-fold",
                    mark.line()
                ),
            ));
        }
    }
    crate::io::check_memory(&format!("{}: the YAML", origin.display()), total)
}

/// The text of a scalar (a name may be written as a number, `1: 7`); `None` for a list, a
/// map, or an empty value.
fn yaml_text(v: &Yaml) -> Option<String> {
    match v {
        Yaml::String(s) | Yaml::Real(s) => Some(s.clone()),
        Yaml::Integer(i) => Some(i.to_string()),
        Yaml::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}

/// The class names of `names:`: a list, or a map whose keys are every index from 0 once.
fn yolo_names(names: &Yaml, origin: &Path) -> Result<Vec<String>> {
    let bad = |m: String| Error::format(origin, format!("names: {m}"));
    let entries: Vec<(usize, &Yaml)> = match names {
        Yaml::Array(list) => list.iter().enumerate().collect(),
        Yaml::Hash(map) => {
            let mut v = Vec::with_capacity(map.len());
            for (k, name) in map {
                let index = k.as_i64().and_then(|i| usize::try_from(i).ok());
                let Some(index) = index else {
                    let key = yaml_text(k).unwrap_or_default();
                    return Err(bad(format!("key {} is not a class index", excerpt(&key))));
                };
                v.push((index, name));
            }
            v.sort_by_key(|&(i, _)| i);
            if let Some(k) = (0..v.len()).find(|&k| v[k].0 != k) {
                return Err(bad(format!(
                    "class {k} is missing (the map jumps to {})",
                    v[k].0
                )));
            }
            v
        }
        _ => return Err(bad("must be a list or a map of class names".into())),
    };
    let mut out: Vec<String> = Vec::with_capacity(entries.len());
    for (k, name) in entries {
        // Dropping an empty name would shift every later class id.
        let Some(name) = yaml_text(name).filter(|n| !n.trim().is_empty()) else {
            return Err(bad(format!(
                "class {k} has no name (an empty name or a list)"
            )));
        };
        if let Some(first) = out.iter().position(|n| *n == name) {
            return Err(bad(format!(
                "class name {} given twice (classes {first} and {k})",
                excerpt(&name)
            )));
        }
        out.push(name);
    }
    Ok(out)
}

/// Reads a `data.yaml` (YAML 1.2, [`yaml_rust2`]); see [`YoloData`].
pub fn parse_yolo_yaml(text: &str, origin: &Path) -> Result<YoloData> {
    check_yaml_size(text, origin)?;
    let docs = YamlLoader::load_from_str(text).map_err(|e| yaml_error(origin, &e))?;
    let top = match docs.as_slice() {
        [Yaml::Hash(top)] => top,
        [_] | [] => {
            return Err(Error::format(
                origin,
                "not a map of keys (`path`, `val`, `names`)",
            ))
        }
        more => {
            return Err(Error::format(
                origin,
                format!("{} YAML documents; a data.yaml is one", more.len()),
            ))
        }
    };
    let key = |k: &str| top.get(&Yaml::String(k.into())).filter(|v| !v.is_null());
    let folder = |v: &Yaml, k: &str| {
        yaml_text(v).ok_or_else(|| Error::format(origin, format!("`{k}` must be a folder name")))
    };
    let path = key("path").map(|v| folder(v, "path")).transpose()?;
    let val = match key("val") {
        None => Vec::new(),
        Some(Yaml::Array(list)) => list
            .iter()
            .map(|v| folder(v, "val"))
            .collect::<Result<_>>()?,
        Some(v) => vec![folder(v, "val")?],
    };
    let names = key("names")
        .ok_or_else(|| Error::format(origin, "no class names (a `names:` list or map)"))?;
    let names = yolo_names(names, origin)?;
    if names.is_empty() {
        return Err(Error::format(origin, "names: no class names"));
    }
    if let Some(nc) = key("nc") {
        if nc.as_i64() != i64::try_from(names.len()).ok() {
            return Err(Error::format(
                origin,
                format!(
                    "nc is {}, but names lists {} classes",
                    excerpt(&yaml_text(nc).unwrap_or_default()),
                    names.len()
                ),
            ));
        }
    }
    Ok(YoloData { path, val, names })
}

/// A YOLO data set: `data.yaml` with its `labels/` text files. `images` is the split's image
/// folder (default: `path`/`val` of the yaml, each folder of a `val` list in turn); its
/// labels are in the folder of the same path with the last `images` component replaced by
/// `labels`. An image without a label file is a negative, but a data set without any label
/// file is refused (its labels are elsewhere). Images and labels that lead out of the data
/// set's folder through a symbolic link are refused ([`resolves_inside`]).
pub fn read_yolo(yaml: &Path, images: Option<&Path>) -> Result<Annotations> {
    let data = parse_yolo_yaml(&read_text(yaml)?, yaml)?;
    let dirs = match images {
        Some(d) => vec![d.to_path_buf()],
        None if data.val.is_empty() => {
            return Err(Error::format(
                yaml,
                "no `val:` image folder; give the images with --images",
            ))
        }
        None => {
            let root = folder_inside(&parent(yaml), data.path.as_deref().unwrap_or("."), yaml)?;
            (data.val.iter())
                .map(|val| folder_inside(&root, val, yaml))
                .collect::<Result<_>>()?
        }
    };
    let mut out = Vec::new();
    let mut labelled = 0;
    for dir in &dirs {
        let (labels, root) = labels_dir(dir).ok_or_else(|| {
            Error::format(
                dir,
                "the image folder has no `images` component to swap for `labels`",
            )
        })?;
        for file in image_files(dir)? {
            resolves_inside(dir, &file)?;
            let mut name = file.file_name().unwrap_or_default().to_os_string();
            let (width, height) = image_size(&file)?;
            let mut label = file.file_stem().unwrap_or_default().to_os_string();
            label.push(".txt");
            let label = labels.join(label);
            // Anything under the label's name is read (a FIFO or a device is refused there);
            // only a missing label makes a negative.
            let boxes = if label.symlink_metadata().is_ok() {
                resolves_inside(&root, &label)?;
                labelled += 1;
                read_yolo_labels(&label, &data.names, (width, height))?
            } else {
                Vec::new()
            };
            if dirs.len() > 1 {
                name = dir.join(name).into_os_string();
            }
            out.push(AnnotatedImage {
                name: name.to_string_lossy().into_owned(),
                file,
                width,
                height,
                boxes,
            });
        }
    }
    if labelled == 0 && !out.is_empty() {
        let (labels, _) = labels_dir(&dirs[0]).unwrap_or_default();
        return Err(Error::format(
            &labels,
            format!(
                "no label file for any of the {} images (`<image name>.txt`); a data set \
                 without labels would score nothing",
                out.len()
            ),
        ));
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

/// `…/images/<split>` → `…/labels/<split>` (the last `images` component), and the folder
/// above that component (the data set's, which the labels stay inside).
fn labels_dir(images: &Path) -> Option<(PathBuf, PathBuf)> {
    let parts: Vec<_> = images.components().collect();
    let k = parts.iter().rposition(|c| c.as_os_str() == "images")?;
    let root: PathBuf = parts[..k].iter().collect();
    let mut labels = root.join("labels");
    labels.extend(&parts[k + 1..]);
    let root = if root.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        root
    };
    Some((labels, root))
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
                format!(
                    "{entry}: expected `class cx cy w h`, got {}",
                    excerpt(line.trim())
                ),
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
                        shown(f[0]),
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
    read_voc_split(dir, images, None)
}

/// [`read_voc`] of the images a split lists (`ImageSets/Main/<split>.txt` beside the folder,
/// one image id a line, as VOC and the sets made like it ship them), or of every `.xml`.
/// A VOC set's root (holding `Annotations/`) stands for its `Annotations/` folder.
pub fn read_voc_split(
    dir: &Path,
    images: Option<&Path>,
    split: Option<&str>,
) -> Result<Annotations> {
    let dir = match dir.join("Annotations") {
        a if a.is_dir() => a,
        _ => dir.to_path_buf(),
    };
    let dir = dir.as_path();
    let beside = parent(dir).join("JPEGImages");
    let image_dir = match images {
        Some(d) => d.to_path_buf(),
        None if beside.is_dir() => beside,
        None => dir.to_path_buf(),
    };
    let xmls = match split {
        Some(name) => split_files(dir, name)?,
        None => voc_files(dir)?,
    };
    let images = xmls
        .iter()
        .map(|x| read_voc_file(x, &image_dir))
        .collect::<Result<_>>()?;
    let ann = Annotations {
        source: dir.to_path_buf(),
        images,
    };
    check_images(&ann)?;
    Ok(ann)
}

/// The `.xml` files of the image ids that `ImageSets/Main/<split>.txt` (beside `dir`) lists,
/// in its order; an id without its file is an error naming the list and the id.
fn split_files(dir: &Path, split: &str) -> Result<Vec<PathBuf>> {
    let bad_name = split.is_empty() || split.contains(['/', '\\']) || split.starts_with('.');
    if bad_name {
        return Err(Error::format(
            dir,
            format!("split {} is no split name", excerpt(split)),
        ));
    }
    let list = parent(dir)
        .join("ImageSets")
        .join("Main")
        .join(format!("{split}.txt"));
    let text = read_text(&list)?;
    let mut files = Vec::new();
    for (i, line) in text.lines().enumerate() {
        // VOC's per-class lists add a flag after the id (`000005 -1`): the id is the first word.
        let Some(id) = line.split_whitespace().next() else {
            continue;
        };
        let xml = inside(dir, &format!("{id}.xml"), &list)?;
        if !xml.exists() {
            return Err(Error::format(
                &list,
                format!(
                    "line {}: no annotation {} for image id {}",
                    i + 1,
                    xml.display(),
                    excerpt(id)
                ),
            ));
        }
        resolves_inside(dir, &xml)?;
        files.push(xml);
    }
    Ok(files)
}

/// Every `.xml` file of `dir`, sorted by name.
fn voc_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut xmls = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        // Not `is_file`: a FIFO or a device named `.xml` is refused when read, not skipped.
        if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) && !p.is_dir() {
            resolves_inside(dir, &p)?;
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
    Ok(xmls)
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
        assert_eq!(d.val, ["images/val"]);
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
    fn yaml_names_keep_commas_and_flow_maps_and_val_may_be_a_list() {
        let o = Path::new("data.yaml");
        let quoted = "names: ['dining, table', \"a: b\", chair]\n";
        assert_eq!(
            parse_yolo_yaml(quoted, o).unwrap().names,
            ["dining, table", "a: b", "chair"]
        );
        let flow = "names: {1: chair, 0: sofa}\nval: [images/a, images/b]\npath: d\n";
        let d = parse_yolo_yaml(flow, o).unwrap();
        assert_eq!(d.names, ["sofa", "chair"]);
        assert_eq!(d.val, ["images/a", "images/b"]);
        assert_eq!(d.path.as_deref(), Some("d"));
        // A name written as a number or a word YAML reads otherwise is its text.
        let odd = "names: [7, true, 1.5, null_sign]\n";
        assert_eq!(
            parse_yolo_yaml(odd, o).unwrap().names,
            ["7", "true", "1.5", "null_sign"]
        );
    }

    #[test]
    fn yaml_empty_names_a_wrong_nc_and_expanding_aliases_are_refused() {
        let o = Path::new("data.yaml");
        let err = |text: &str| parse_yolo_yaml(text, o).unwrap_err().to_string();
        for (text, says) in [
            ("names: [sofa, '', chair]\n", "class 1 has no name"),
            ("names: [sofa, , chair]\n", "not valid YAML: while parsing"),
            ("names:\n  - sofa\n  -\n  - chair\n", "class 1 has no name"),
            ("names: {0: sofa, 1: ' '}\n", "class 1 has no name"),
            ("names: [sofa, [a, b]]\n", "class 1 has no name"),
            ("names: {0: a, x: b}\n", "key \"x\" is not a class index"),
            ("names: {0: a, 0: b}\n", "a key given twice in one map"),
            ("nc: 3\nnames: [a, b]\n", "nc is \"3\", but names lists 2"),
            ("names: a\n", "must be a list or a map"),
            ("- a\n- b\n", "not a map of keys"),
            ("names: [a]\n---\nnames: [b]\n", "2 YAML documents"),
            ("names: [a\n", "not valid YAML"),
        ] {
            let e = err(text);
            assert!(e.contains(says), "{text:?}: {e}");
        }
        // Nine levels of ten aliases each: 10⁹ names from 200 bytes ("billion laughs").
        let mut laughs = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for k in 1..9 {
            let p = k - 1;
            laughs += &format!("a{k}: &a{k} [{}]\n", vec![format!("*a{p}"); 10].join(", "));
        }
        laughs += "names: *a8\n";
        assert!(
            err(&laughs).contains("aliases expand the file"),
            "{}",
            err(&laughs)
        );
        // A few aliases are fine.
        let few = "base: &n [sofa, chair]\nnames: *n\n";
        assert_eq!(parse_yolo_yaml(few, o).unwrap().names, ["sofa", "chair"]);
        let deep = format!("names: {}a{}\n", "[".repeat(200), "]".repeat(200));
        assert!(err(&deep).contains("nested deeper than"), "{}", err(&deep));
        let block = format!("names:\n{}a\n", "- ".repeat(5000));
        assert!(
            err(&block).contains("nested deeper than"),
            "{}",
            err(&block)
        );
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
        for malformed in ["a==b", "a=b=c", "a=", "couch=sofa,=x"] {
            assert!(malformed.parse::<ClassMap>().is_err(), "{malformed}");
        }
        let classes = ["dining_table".to_string(), "sofa".to_string()];
        let m: ClassMap = "couch=sofa,table=dining table,tv=monitor,x=monitor"
            .parse()
            .unwrap();
        assert_eq!(m.targets_outside(&classes), ["monitor"]);
    }

    #[test]
    fn an_object_of_entries_refuses_a_key_given_twice() {
        let ok: UniqueEntries<u32> = serde_json::from_str(r#"{"b": 1, "a": 2}"#).unwrap();
        assert_eq!(ok.0, [("b".to_string(), 1), ("a".to_string(), 2)]);
        let e = serde_json::from_str::<UniqueEntries<u32>>(r#"{"a": 1, "b": 2, "a": 3}"#);
        assert!(e.unwrap_err().to_string().contains("\"a\" is listed twice"));
    }

    #[test]
    fn labels_folder_swaps_the_last_images_component() {
        assert_eq!(
            labels_dir(Path::new("d/images/val")),
            Some((PathBuf::from("d/labels/val"), PathBuf::from("d")))
        );
        assert_eq!(
            labels_dir(Path::new("images/images/x")),
            Some((PathBuf::from("images/labels/x"), PathBuf::from("images")))
        );
        assert_eq!(
            labels_dir(Path::new("images")),
            Some((PathBuf::from("labels"), PathBuf::from(".")))
        );
        assert_eq!(labels_dir(Path::new("d/x")), None);
    }
}
