//! Scenes with ground truth for the thesis' randomized object localizer (section 4.2,
//! Figure 14): a room-like cluttered background with one or two office objects, drawn by the
//! same renderer as the training objects ([`draw_object`]), each in a square box that is
//! fully inside the image and overlaps no other box.
//!
//! A scene draws three seeds from the caller's RNG — background, objects, noise — so the
//! background does not depend on the objects placed on it. The objects' stream draws the
//! object count, then all boxes (side uniform in `[min_object_frac, max_object_frac]` of the
//! scene height, position uniform; a box that overlaps an earlier one is redrawn, up to 100
//! times, and the whole layout up to 50 times), then the class and drawing of each object.
//!
//! On disk ([`write_scenes`]):
//!
//! ```text
//! <out>/scene_0000.png ...
//! <out>/scenes.json   {"width", "height", "scenes": [{"file", "objects": [
//!                       {"class": "sofa", "label": 4, "x", "y", "w", "h"}]}]}
//! ```
//!
//! `label` is the class index of [`OfficeClass::ALL`]; boxes are in pixels, `(x, y)` the top
//! left corner, `w == h`.

use crate::canvas::{Canvas, Rect};
use crate::clutter::paint_room;
use crate::error::{Result, SynthError};
use crate::noise::NoiseConfig;
use crate::office::{draw_object, invalid, unit, OfficeClass, OfficeConfig};
use crate::write::{remove_if_present, write_json, write_png};
use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Everything that defines a set of scenes (apart from the seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    pub width: u32,
    pub height: u32,
    /// Fewest objects per scene (at least 1).
    pub objects_min: usize,
    /// Most objects per scene.
    pub objects_max: usize,
    /// Smallest box side, as a fraction of the scene height.
    pub min_object_frac: f64,
    /// Largest box side, as a fraction of the scene height.
    pub max_object_frac: f64,
    /// Strength in [0, 1] of the faint clutter over the room (wall fixtures and floor lines
    /// are always there).
    pub clutter: f64,
    /// Pixel noise over the whole scene, applied last.
    pub noise: NoiseConfig,
    /// The objects' variation strength, as [`OfficeConfig::variation`].
    pub variation: f64,
}

impl Default for SceneConfig {
    /// 320 × 240 (a small camera frame), 1–2 objects with sides of 25–50 % of the height,
    /// clutter 0.5 and the office images' noise and variation, so that a block cut out
    /// around an object resembles a training image.
    fn default() -> Self {
        let office = OfficeConfig::default();
        SceneConfig {
            width: 320,
            height: 240,
            objects_min: 1,
            objects_max: 2,
            min_object_frac: 0.25,
            max_object_frac: 0.5,
            clutter: office.clutter,
            noise: office.noise,
            variation: office.variation,
        }
    }
}

impl SceneConfig {
    /// The smallest and largest box sides in pixels.
    pub fn side_range(&self) -> (u32, u32) {
        let side = |f: f64| (f * f64::from(self.height)).round() as u32;
        (side(self.min_object_frac), side(self.max_object_frac))
    }

    /// Checks every field; the message names the one that is wrong.
    pub fn validate(&self) -> Result<()> {
        if self.width < 16 || self.height < 16 {
            return Err(invalid(format!(
                "width × height = {} × {} must be at least 16 × 16",
                self.width, self.height
            )));
        }
        if self.objects_min < 1 || self.objects_min > self.objects_max {
            return Err(invalid(format!(
                "objects_min = {}, objects_max = {}: need 1 <= objects_min <= objects_max",
                self.objects_min, self.objects_max
            )));
        }
        let (lo, hi) = (self.min_object_frac, self.max_object_frac);
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi && hi <= 1.0) {
            return Err(invalid(format!(
                "min_object_frac = {lo}, max_object_frac = {hi}: need 0 < min <= max <= 1"
            )));
        }
        self.validate_sides()?;
        unit("clutter", self.clutter)?;
        unit("variation", self.variation)?;
        self.noise.validate("noise")
    }

    /// Boxes must be drawable (16 px, as the office images) and the largest `objects_max` of
    /// them must fit side by side, so that random placement practically always succeeds.
    fn validate_sides(&self) -> Result<()> {
        let (lo, hi) = self.side_range();
        if lo < 16 {
            return Err(invalid(format!(
                "min_object_frac = {} gives {lo}-px boxes; need at least 16 px",
                self.min_object_frac
            )));
        }
        if (hi as usize).saturating_mul(self.objects_max) > self.width as usize || hi > self.width {
            return Err(invalid(format!(
                "objects_max = {} boxes of {hi} px (max_object_frac = {}) do not fit side by \
                 side in width {}",
                self.objects_max, self.max_object_frac, self.width
            )));
        }
        Ok(())
    }
}

/// One object of a scene: its class and its square box in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneObject {
    /// Serialized as the class name (`"sofa"`).
    pub class: OfficeClass,
    /// The class index ([`OfficeClass::index`]).
    pub label: usize,
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

impl SceneObject {
    /// The box as a [`Rect`].
    pub fn rect(&self) -> Rect {
        Rect::new(self.x, self.y, self.w, self.h)
    }
}

/// A scene image and its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub image: GrayImage,
    pub objects: Vec<SceneObject>,
}

/// One entry of `scenes.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneEntry {
    /// The PNG's name, relative to the folder of `scenes.json`.
    pub file: String,
    pub objects: Vec<SceneObject>,
}

/// The content of `scenes.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenesIndex {
    pub width: u32,
    pub height: u32,
    pub scenes: Vec<SceneEntry>,
}

/// The name of the index file of a scene folder.
pub const SCENES_FILE: &str = "scenes.json";

/// One scene whose objects are drawn from `classes` (uniformly, with repetition).
pub fn generate_scene(
    cfg: &SceneConfig,
    classes: &[OfficeClass],
    rng: &mut impl Rng,
) -> Result<Scene> {
    cfg.validate()?;
    if classes.is_empty() {
        return Err(invalid("no classes to draw scene objects from".into()));
    }
    let (bg_seed, obj_seed, noise_seed): (u64, u64, u64) =
        (rng.random(), rng.random(), rng.random());
    let mut canvas = background(cfg, bg_seed);
    let mut obj_rng = ChaCha8Rng::seed_from_u64(obj_seed);
    let boxes = layout(cfg, &mut obj_rng)?;
    let mut objects = Vec::with_capacity(boxes.len());
    for b in boxes {
        let class = classes[obj_rng.random_range(0..classes.len())];
        draw_object(&mut canvas, b, class, cfg.variation, &mut obj_rng);
        objects.push(SceneObject {
            class,
            label: class.index(),
            x: b.x,
            y: b.y,
            w: b.w,
            h: b.h,
        });
    }
    cfg.noise
        .apply(&mut canvas, &mut ChaCha8Rng::seed_from_u64(noise_seed));
    Ok(Scene {
        image: canvas.to_gray(),
        objects,
    })
}

/// `n` scenes with objects of all eight classes, each from its own seed drawn from `rng`.
pub fn generate_scenes(cfg: &SceneConfig, n: usize, rng: &mut impl Rng) -> Result<Vec<Scene>> {
    cfg.validate()?;
    (0..n)
        .map(|_| {
            let mut r = ChaCha8Rng::seed_from_u64(rng.random());
            generate_scene(cfg, &OfficeClass::ALL, &mut r)
        })
        .collect()
}

/// [`generate_scenes`] from a ChaCha8 RNG seeded with `seed`.
pub fn generate_scenes_seeded(cfg: &SceneConfig, n: usize, seed: u64) -> Result<Vec<Scene>> {
    generate_scenes(cfg, n, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// The empty room of a scene (before objects and noise).
fn background(cfg: &SceneConfig, seed: u64) -> Canvas {
    let mut canvas = Canvas::black(cfg.width, cfg.height);
    paint_room(
        &mut canvas,
        cfg.clutter,
        &mut ChaCha8Rng::seed_from_u64(seed),
    );
    canvas
}

/// The boxes of one scene: count, then non-overlapping squares (see the module header).
fn layout(cfg: &SceneConfig, rng: &mut impl Rng) -> Result<Vec<Rect>> {
    let count = rng.random_range(cfg.objects_min..=cfg.objects_max);
    let (lo, hi) = cfg.side_range();
    'layout: for _ in 0..50 {
        let mut boxes: Vec<Rect> = Vec::with_capacity(count);
        for _ in 0..count {
            let side = rng.random_range(lo..=hi);
            let fits = (0..100).find_map(|_| {
                let x = rng.random_range(0..=cfg.width - side);
                let y = rng.random_range(0..=cfg.height - side);
                let r = Rect::new(x, y, side, side);
                (!boxes.iter().any(|b| overlap(b, &r))).then_some(r)
            });
            match fits {
                Some(r) => boxes.push(r),
                None => continue 'layout,
            }
        }
        return Ok(boxes);
    }
    Err(invalid(format!(
        "could not place {count} non-overlapping boxes of {lo}-{hi} px in {} × {}",
        cfg.width, cfg.height
    )))
}

/// Whether two rectangles share a pixel.
pub fn overlap(a: &Rect, b: &Rect) -> bool {
    a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h
}

/// Writes `scenes` as `<out>/scene_<i:04>.png` and then `<out>/scenes.json` (removed first,
/// written last: its presence marks a complete folder). All scenes must have the same size;
/// an empty list is an error. Returns the number of PNGs written.
pub fn write_scenes(out: &Path, scenes: &[Scene]) -> Result<usize> {
    let first = scenes
        .first()
        .ok_or_else(|| invalid("no scenes to write".into()))?;
    let (width, height) = first.image.dimensions();
    if let Some(s) = scenes
        .iter()
        .find(|s| s.image.dimensions() != (width, height))
    {
        let (w, h) = s.image.dimensions();
        return Err(invalid(format!(
            "scenes differ in size: {width} × {height} and {w} × {h}"
        )));
    }
    let index_path = out.join(SCENES_FILE);
    remove_if_present(&index_path)?;
    let mut entries = Vec::with_capacity(scenes.len());
    for (i, s) in scenes.iter().enumerate() {
        let file = format!("scene_{i:04}.png");
        write_png(&out.join(&file), &s.image)?;
        entries.push(SceneEntry {
            file,
            objects: s.objects.clone(),
        });
    }
    let index = ScenesIndex {
        width,
        height,
        scenes: entries,
    };
    write_json(&index_path, &index)?;
    Ok(scenes.len())
}

/// The largest `scenes.json` read: 64 MiB (a million scenes' entries).
pub const MAX_SCENES_FILE: u64 = 64 << 20;

/// Reads the regular file `path` as UTF-8, at most [`MAX_SCENES_FILE`] bytes (a FIFO would
/// block, `/dev/zero` would never end).
fn read_index_text(path: &Path) -> Result<String> {
    use std::io::Read;
    let bad = |message: String| SynthError::BadIndex {
        path: path.to_path_buf(),
        message,
    };
    let meta = std::fs::metadata(path).map_err(|e| SynthError::io(path, e))?;
    if !meta.is_file() {
        return Err(bad("not a regular file".into()));
    }
    let file = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(MAX_SCENES_FILE + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| SynthError::io(path, e))?;
    if bytes.len() as u64 > MAX_SCENES_FILE {
        return Err(bad(format!(
            "larger than the limit of {} MiB",
            MAX_SCENES_FILE >> 20
        )));
    }
    String::from_utf8(bytes).map_err(|e| bad(format!("not UTF-8 text: {e}")))
}

/// Whether `name` is a plain relative path (normal components only): a scene's file name
/// must stay inside the folder of its `scenes.json`.
fn plain_name(name: &str) -> bool {
    !name.is_empty()
        && Path::new(name)
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// Reads a `scenes.json` back, checking that every label matches its class and every box is
/// square and inside the image. Every error names the file.
pub fn read_scenes_json(path: &Path) -> Result<ScenesIndex> {
    parse_scenes_json(&read_index_text(path)?, path)
}

/// Parses the text of a `scenes.json` read from `path` (which errors name), with the checks
/// of [`read_scenes_json`].
pub fn parse_scenes_json(text: &str, path: &Path) -> Result<ScenesIndex> {
    let index: ScenesIndex = serde_json::from_str(text).map_err(|source| SynthError::Parse {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |message: String| SynthError::BadIndex {
        path: path.to_path_buf(),
        message,
    };
    for entry in &index.scenes {
        if !plain_name(&entry.file) {
            return Err(bad(format!(
                "entry {:?}: a scene file must stay inside the folder of scenes.json \
                 (no absolute path, no `..`)",
                entry.file
            )));
        }
        for o in &entry.objects {
            if o.label != o.class.index() {
                return Err(bad(format!(
                    "{}: label {} does not match class {:?}",
                    entry.file,
                    o.label,
                    o.class.name()
                )));
            }
            let inside = u64::from(o.x) + u64::from(o.w) <= u64::from(index.width)
                && u64::from(o.y) + u64::from(o.h) <= u64::from(index.height);
            if !inside || o.w != o.h || o.w == 0 {
                return Err(bad(format!(
                    "{}: box ({}, {}, {} × {}) is not a non-empty square inside {} × {}",
                    entry.file, o.x, o.y, o.w, o.h, index.width, index.height
                )));
            }
        }
    }
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every object box differs visibly from the empty room under it: noise off, so any
    /// difference is the object. "Visibly": more than 0.1 (25 grey levels; the object's
    /// contrast is at least 0.25 against the box mean). At least 2 % of the box must change
    /// so: over seeds 0..60 the least changed box (a table: legs and top) had 3.9 %, an
    /// undrawn box has 0.
    #[test]
    fn boxes_differ_from_the_background() {
        let cfg = SceneConfig {
            noise: NoiseConfig::NONE,
            ..SceneConfig::default()
        };
        for seed in 0..8 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut probe = rng.clone();
            let scene = generate_scene(&cfg, &OfficeClass::ALL, &mut rng).unwrap();
            let room = background(&cfg, probe.random()).to_gray();
            for o in &scene.objects {
                let changed = changed_fraction(&scene.image, &room, o.rect());
                assert!(changed > 0.02, "seed {seed} {o:?}: {changed} changed");
            }
        }
    }

    /// The fraction of `r`'s pixels that differ by more than 0.1 between `a` and `b`.
    fn changed_fraction(a: &GrayImage, b: &GrayImage, r: Rect) -> f64 {
        let mut n = 0;
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                let d = f64::from(a.get_pixel(x, y)[0]) - f64::from(b.get_pixel(x, y)[0]);
                n += usize::from(d.abs() > 25.5);
            }
        }
        n as f64 / f64::from(r.w * r.h)
    }
}
