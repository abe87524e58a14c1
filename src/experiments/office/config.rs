//! The office experiment's file (`experiments/office.toml`): the built-in objects or the
//! user's photos, the classifier's front end and network, and the localizer's detector
//! (`[detector]`, with its conv front end `[detector.conv]`).

use crate::error::{Error, Result};
use crate::experiments::config::{
    at_least_one, check_quick_sizes, in_range, parse, synth_ok, Experiment,
};
use crate::experiments::detector::{yes, MiningConfig};
use crate::experiments::front_end::FrontEnd;
use crate::training::features::{FeatureKind, FeaturesConfig};
use crate::training::train::TrainConfig;
use crate::vision::localize::{LocalizerConfig, Stop};
use serde::{Deserialize, Serialize};

const OFFICE: &str = include_str!("../../../experiments/office.toml");

/// `experiments/office.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OfficeExperiment {
    pub name: String,
    pub reproduces: String,
    pub expects: String,
    pub seed: u64,
    pub test_per_class: usize,
    pub data: OfficeData,
    pub network: TrainConfig,
    /// The front end between the images and the network (`[features]`; dense by default,
    /// and then not written to the resolved config).
    #[serde(default, skip_serializing_if = "FeaturesConfig::is_dense")]
    pub features: FeaturesConfig,
    pub detector: DetectorConfig,
    pub quick: OfficeQuick,
}

/// The `[data]` table of an office experiment: the built-in generator's settings
/// ([`synth::OfficeConfig`], its keys at the table's top level) and `color`, whether image
/// folders given with `--data` are read as RGB (channels last) instead of gray. The
/// generated objects are gray, so `color = true` needs `--data`.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "toml::Table", into = "toml::Table")]
pub struct OfficeData {
    pub generator: synth::OfficeConfig,
    pub color: bool,
    /// Each training image also as its mirror image (`flips = true`; the test images stay
    /// as they are): twice the training set of a small photo folder.
    pub flips: bool,
}

impl OfficeData {
    /// 3 when the images are read in colour, else 1.
    pub fn channels(&self) -> usize {
        if self.color {
            3
        } else {
            1
        }
    }
}

impl TryFrom<toml::Table> for OfficeData {
    type Error = String;
    fn try_from(mut table: toml::Table) -> std::result::Result<Self, String> {
        let mut flag = |key: &str| match table.remove(key) {
            None => Ok(false),
            Some(toml::Value::Boolean(b)) => Ok(b),
            Some(v) => Err(format!("data.{key} must be true or false, not {v}")),
        };
        let (color, flips) = (flag("color")?, flag("flips")?);
        let generator = synth::OfficeConfig::deserialize(toml::Value::Table(table))
            .map_err(|e| format!("data: {}", e.message()))?;
        Ok(Self {
            generator,
            color,
            flips,
        })
    }
}

impl From<OfficeData> for toml::Table {
    fn from(d: OfficeData) -> Self {
        let mut table = match toml::Value::try_from(&d.generator) {
            Ok(toml::Value::Table(t)) => t,
            _ => toml::Table::new(),
        };
        // Written only when set, so that a gray run's resolved config is as before.
        for (key, set) in [("color", d.color), ("flips", d.flips)] {
            if set {
                table.insert(key.into(), toml::Value::Boolean(true));
            }
        }
        table
    }
}

/// The localizer's classifier: the office network with a 9th class, "background", trained on
/// the object images plus blocks cut from training scenes the way the localizer cuts them.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// Scenes the training blocks are cut from (none of them is a test scene).
    pub train_scenes: usize,
    /// Background blocks per training scene: random localizer blocks whose IoU with every
    /// object stays below `max_background_iou` (loose or partial views of objects included).
    pub background_per_scene: usize,
    pub max_background_iou: f64,
    /// Near misses per object: blocks around it (shifted by up to `near_miss_offset` of its
    /// side, sized `near_miss_scale` times it) whose IoU with it stays below
    /// `max_background_iou`, labelled background, so that only tight blocks score high.
    pub near_misses_per_object: usize,
    pub near_miss_offset: f64,
    pub near_miss_scale: (f64, f64),
    /// Tight crops of every object in the training scenes, jittered by ± `crop_jitter` of
    /// the side in position and size.
    pub crops_per_object: usize,
    pub crop_jitter: f64,
    /// Scenes of the timing experiment.
    pub test_scenes: usize,
    /// The scenes (size, objects per scene, clutter).
    pub scenes: synth::SceneConfig,
    /// The localizer's settings.
    pub localizer: LocalizerConfig,
    /// Iterations of each pre-training stage (auto-encoders, softmax) of the detector.
    pub max_iterations: usize,
    /// Iterations of the detector's fine-tuning; absent: `max_iterations`.
    #[serde(default)]
    pub finetune_iterations: Option<usize>,
    /// The side of the detector's input (blocks and object images are resized to it);
    /// absent: the office images' side.
    #[serde(default)]
    pub input_side: Option<usize>,
    /// The detector's hidden layers; absent: `[network]`'s.
    #[serde(default)]
    pub hidden_sizes: Option<Vec<usize>>,
    /// Whether the office images (whole objects on their own backgrounds) join the scene
    /// blocks in the detector's training set.
    #[serde(default = "yes")]
    pub object_images: bool,
    /// Hard-example mining after the first training; absent: none.
    #[serde(default)]
    pub mining: Option<MiningConfig>,
    /// The detector's front end: `"pixels"` (the thesis', the default) or `"conv"`
    /// (`[detector.conv]`'s features, searched through integral images of the scene's maps).
    #[serde(default, skip_serializing_if = "DetectorFeatures::is_pixels")]
    pub features: DetectorFeatures,
    /// The convolutional front end of a `features = "conv"` detector.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conv: Option<DetectorConv>,
}

/// What the localizer's detector reads from a block (`[detector] features`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectorFeatures {
    /// The block's pixels, resized to the input side (the thesis; `"dense"` says the same,
    /// as `--detector-features dense`).
    #[default]
    #[serde(alias = "dense")]
    Pixels,
    /// The block's pooled convolutional features ([`crate::vision::conv_blocks`]).
    Conv,
}

impl From<FeatureKind> for DetectorFeatures {
    /// The front end of the same name (`--detector-features dense|conv`).
    fn from(kind: FeatureKind) -> Self {
        match kind {
            FeatureKind::Dense => Self::Pixels,
            FeatureKind::Conv => Self::Conv,
        }
    }
}

impl DetectorFeatures {
    /// For `skip_serializing_if`: the thesis' detector writes no `features` key.
    pub fn is_pixels(&self) -> bool {
        *self == Self::Pixels
    }
}

/// `[detector.conv]`: the convolutional front end of the detector and the decoder of the
/// auto-encoders on top of it (as `experiments/conv.toml` for the classifier; the detector's
/// search reads every block's features, so it is sized for speed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorConv {
    pub decoder: crate::network::activation::Transfer,
    /// The search's local refinement for this detector ([`LocalizerConfig::refine`]).
    #[serde(default)]
    pub refine: usize,
    /// Box voting in the refinement ([`LocalizerConfig::refine_vote`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub refine_vote: bool,
    /// The search's stopping rule for this detector ([`LocalizerConfig::stop`]).
    #[serde(default, skip_serializing_if = "Stop::is_first")]
    pub stop: Stop,
    /// This detector's training scenes; absent: `[detector] train_scenes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_scenes: Option<usize>,
    /// This detector's localizer threshold; absent: `[detector.localizer] threshold`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold: Option<f64>,
    /// This detector's `max_background_iou`; absent: `[detector]`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_background_iou: Option<f64>,
    pub features: FeaturesConfig,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OfficeQuick {
    pub per_class: usize,
    pub test_per_class: usize,
    pub train_scenes: usize,
    pub test_scenes: usize,
    pub hidden_sizes: Vec<usize>,
    pub max_iterations: usize,
}

impl OfficeExperiment {
    /// The built-in `experiments/office.toml`.
    pub fn builtin() -> Result<Self> {
        parse(OFFICE, "experiments/office.toml")
    }

    /// The classifier's front end set by `front_end` (after [`Self::quick`] when `quick`:
    /// features it puts in place are shrunk the same way); borrowed features decide the
    /// images' channels.
    pub fn apply_front_end(&mut self, front_end: &FrontEnd, quick: bool) -> Result<()> {
        let applied = front_end.apply_to_network(&mut self.network, &mut self.features)?;
        if let Some(c) = applied.channels {
            self.data.color = c == 3;
        }
        if quick {
            self.features = self.features.clone().quick();
        }
        Ok(())
    }
    /// Applies the `[quick]` overrides.
    pub fn quick(mut self) -> Self {
        self.data.generator.per_class = self.quick.per_class;
        self.test_per_class = self.quick.test_per_class;
        self.detector.train_scenes = self.quick.train_scenes;
        self.detector.test_scenes = self.quick.test_scenes;
        self.network.hidden_sizes = self.quick.hidden_sizes.clone();
        if self.detector.hidden_sizes.is_some() {
            self.detector.hidden_sizes = Some(self.quick.hidden_sizes.clone());
        }
        self.detector.max_iterations = self.quick.max_iterations;
        self.detector.finetune_iterations = None;
        for o in self.network.stages_mut() {
            o.max_iterations = self.quick.max_iterations;
        }
        self.features = self.features.quick();
        if let Some(c) = &mut self.detector.conv {
            c.features = c.features.clone().quick();
            c.train_scenes = c.train_scenes.map(|_| self.quick.train_scenes);
        }
        self
    }
}

impl DetectorConfig {
    /// Checks every range (the scenes and the localizer included).
    pub fn validate(&self) -> Result<()> {
        at_least_one("detector.train_scenes", self.train_scenes)?;
        at_least_one("detector.max_iterations", self.max_iterations)?;
        at_least_one("detector.test_scenes", self.test_scenes)?;
        in_range(
            "detector.max_background_iou",
            self.max_background_iou,
            0.0,
            1.0,
        )?;
        in_range(
            "detector.near_miss_offset",
            self.near_miss_offset,
            0.0,
            10.0,
        )?;
        in_range("detector.crop_jitter", self.crop_jitter, 0.0, 0.9)?;
        let (lo, hi) = self.near_miss_scale;
        in_range("detector.near_miss_scale (low)", lo, 0.01, 10.0)?;
        in_range("detector.near_miss_scale (high)", hi, lo, 10.0)?;
        if let Some(side) = self.input_side {
            at_least_one("detector.input_side", side)?;
        }
        if let Some(hidden) = &self.hidden_sizes {
            if hidden.is_empty() {
                return Err(Error::InvalidParameter(
                    "detector.hidden_sizes must name at least one layer".into(),
                ));
            }
            for &h in hidden {
                at_least_one("detector.hidden_sizes", h)?;
            }
        }
        if let Some(m) = &self.mining {
            m.validate()?;
        }
        self.conv_front_end()?;
        if let Some(c) = &self.conv {
            c.validate()?;
        }
        synth_ok(self.scenes.validate())?;
        scenes_readable(&self.scenes)?;
        self.localizer.validate()
    }
}

impl DetectorConfig {
    /// Refuses, before any work, a localizer's detector whose blocks would exceed the memory
    /// limit, naming the table that asks for the most: the `[detector]` crops and near misses
    /// of every object (`objects_max` a scene) and the background blocks of every training
    /// scene, the `object_images` office images, the blocks the `[detector.mining]` rounds
    /// add (a missed positive and a false positive per `per_scene`, at most `blocks_per_scene`
    /// each), each `input_side²` f32 held twice (the rows and the network's inputs), with the
    /// `blocks_per_scene` blocks of one scene classified at a time (their boxes, rows, inputs
    /// and probabilities); the scenes' pixels besides. `self` is the resolved table
    /// ([`Self::resolved`]); `name` prefixes the message (`"quick: "`).
    pub fn check_memory(&self, object_images: usize, object_side: usize, name: &str) -> Result<()> {
        let n = |v: usize| v as u64;
        let scenes = n(self.train_scenes);
        let objects = scenes.saturating_mul(n(self.scenes.objects_max));
        let mined_per_scene = match &self.mining {
            Some(m) => n(m.per_scene.min(m.blocks_per_scene)).saturating_mul(2),
            None => 0,
        };
        let parts = [
            (
                "[detector] crops_per_object and near_misses_per_object",
                objects.saturating_mul(
                    n(self.crops_per_object).saturating_add(n(self.near_misses_per_object)),
                ),
            ),
            (
                "[detector] background_per_scene",
                scenes.saturating_mul(n(self.background_per_scene)),
            ),
            (
                "[detector] object_images",
                if self.object_images {
                    n(object_images)
                } else {
                    0
                },
            ),
            (
                "[detector.mining] rounds and per_scene",
                self.mining.as_ref().map_or(0, |m| {
                    n(m.rounds)
                        .saturating_mul(scenes)
                        .saturating_mul(mined_per_scene)
                }),
            ),
        ];
        let classified = self.mining.as_ref().map_or(0, |m| n(m.blocks_per_scene));
        let rows = parts.iter().fold(0u64, |a, (_, r)| a.saturating_add(*r));
        let side = n(self.input_side.unwrap_or(object_side));
        let row_bytes = side.saturating_mul(side).saturating_mul(4);
        // A classified block: its box (4 × f32) and probabilities besides its row and inputs.
        let class_bytes = row_bytes.saturating_mul(2).saturating_add(64);
        let pixels = u64::from(self.scenes.width) * u64::from(self.scenes.height);
        let bytes = rows
            .saturating_mul(row_bytes)
            .saturating_mul(2)
            .saturating_add(classified.saturating_mul(class_bytes))
            .saturating_add((scenes.saturating_add(n(self.test_scenes))).saturating_mul(pixels));
        let most = match parts.iter().max_by_key(|(_, r)| *r) {
            Some((table, r)) if *r >= classified => format!("the most from {table}"),
            _ => "the most from [detector.mining] blocks_per_scene".to_string(),
        };
        let classified = match classified {
            0 => String::new(),
            c => format!(" and {c} [detector.mining] blocks_per_scene classified at a time"),
        };
        crate::io::check_memory(
            &format!("{name}the localizer's detector: {rows} training blocks{classified} ({most})"),
            bytes,
        )
    }

    /// The settings the detector trains and searches with: for a conv front end,
    /// `[detector.conv]`'s `train_scenes`, `threshold`, `max_background_iou`, `refine`,
    /// `refine_vote` and `stop` replace `[detector]`'s; the thesis' pixels detector is `self`
    /// unchanged.
    pub fn resolved(&self) -> Result<DetectorConfig> {
        let mut d = self.clone();
        if let Some(c) = self.conv_front_end()? {
            d.train_scenes = c.train_scenes.unwrap_or(d.train_scenes);
            d.localizer.threshold = c.threshold.unwrap_or(d.localizer.threshold);
            d.max_background_iou = c.max_background_iou.unwrap_or(d.max_background_iou);
            d.localizer.refine = c.refine;
            d.localizer.refine_vote = c.refine_vote;
            d.localizer.stop = c.stop;
        }
        Ok(d)
    }

    /// The detector's front end and the decoder of its auto-encoders (`None`: `[network]`'s):
    /// dense for `features = "pixels"`, `[detector.conv]` (required, `kind = "conv"`,
    /// mean pooling, one channel) for `"conv"`.
    pub fn conv_front_end(&self) -> Result<Option<&DetectorConv>> {
        match (self.features, &self.conv) {
            (DetectorFeatures::Pixels, _) => Ok(None),
            (DetectorFeatures::Conv, None) => Err(Error::InvalidParameter(
                "detector.features = \"conv\" needs a [detector.conv] table".into(),
            )),
            (DetectorFeatures::Conv, Some(c)) => c.validate().map(|()| Some(c)),
        }
    }
}

impl DetectorConv {
    /// A conv front end with mean pooling (the search reads blocks from integral images).
    pub fn validate(&self) -> Result<()> {
        let f = &self.features;
        let bad = |what: &str| Error::InvalidParameter(format!("detector.conv.features: {what}"));
        if f.is_dense() {
            return Err(bad("kind must be \"conv\""));
        }
        if f.pooling != crate::network::conv::Pooling::Mean {
            return Err(bad(
                "pooling must be \"mean\" (the search reads blocks from integral images)",
            ));
        }
        if let Some(n) = self.train_scenes {
            at_least_one("detector.conv.train_scenes", n)?;
        }
        if let Some(t) = self.threshold {
            crate::vision::localize::check_threshold("detector.conv.threshold", t)?;
        }
        if let Some(v) = self.max_background_iou {
            in_range("detector.conv.max_background_iou", v, 0.0, 1.0)?;
        }
        if self.refine_vote && self.refine == 0 {
            return Err(Error::InvalidParameter(
                "detector.conv.refine_vote needs refine ≥ 1 (the blocks that vote)".into(),
            ));
        }
        f.validate().map_err(|e| match e {
            Error::InvalidParameter(m) => Error::InvalidParameter(format!("detector.conv.{m}")),
            e => e,
        })
    }
}

/// The scenes are written as PNG and read back by the localizer under the image-reader
/// limits: a size those limits would refuse is refused here, before any training.
fn scenes_readable(s: &synth::SceneConfig) -> Result<()> {
    use crate::data::{MAX_IMAGE_ALLOC, MAX_IMAGE_SIDE};
    let pixels = u64::from(s.width) * u64::from(s.height);
    if s.width > MAX_IMAGE_SIDE || s.height > MAX_IMAGE_SIDE || pixels > MAX_IMAGE_ALLOC {
        return Err(Error::InvalidParameter(format!(
            "detector.scenes: {} × {} exceeds the image limits ({MAX_IMAGE_SIDE} pixels a \
             side, {} MiB)",
            s.width,
            s.height,
            MAX_IMAGE_ALLOC >> 20
        )));
    }
    Ok(())
}

impl OfficeExperiment {
    /// [`DetectorConfig::check_memory`] of the resolved `[detector]`, with the built-in office
    /// images (the detector trains on them, beside its scene blocks).
    pub fn check_detector_memory(&self, name: &str) -> Result<()> {
        let images = self
            .data
            .generator
            .per_class
            .saturating_mul(synth::OfficeClass::ALL.len());
        let side = self.data.generator.size as usize;
        self.detector.resolved()?.check_memory(images, side, name)
    }

    /// An upper estimate of the bytes a run needs: the office images (f32, loaded and split)
    /// and the classifier's training, or the detector's blocks and training with the scenes,
    /// whichever is larger (they run one after the other).
    pub fn memory_bytes(&self) -> u64 {
        let classes = synth::OfficeClass::ALL.len();
        let side = self.data.generator.size as usize;
        let images = self.data.generator.per_class.saturating_mul(classes);
        let copies = 1 + self.data.flips as usize; // with their mirror images
        let train = self
            .data
            .generator
            .per_class
            .saturating_sub(self.test_per_class)
            .saturating_mul(classes * copies);
        let data = (images as u64)
            .saturating_mul(side.saturating_pow(2) as u64)
            .saturating_mul(2 * 4 * copies as u64);
        let net = self.network.memory_bytes(side * side, train, classes);
        let resolved = self.detector.resolved();
        let d = resolved.as_ref().unwrap_or(&self.detector);
        let per_scene = d.background_per_scene.saturating_add(
            d.scenes
                .objects_max
                .saturating_mul(d.near_misses_per_object.saturating_add(d.crops_per_object)),
        );
        let blocks = d
            .train_scenes
            .saturating_mul(per_scene)
            .saturating_add(images);
        let input = d.input_side.unwrap_or(side).saturating_pow(2);
        let det_cfg = TrainConfig {
            hidden_sizes: d
                .hidden_sizes
                .clone()
                .unwrap_or_else(|| self.network.hidden_sizes.clone()),
            ..self.network.clone()
        };
        let det_data = (blocks as u64)
            .saturating_mul(input as u64)
            .saturating_mul(2 * 4);
        let det_side = d.input_side.unwrap_or(side);
        let (det_input, det_conv) = match d.conv_front_end() {
            Ok(Some(c)) => match c.features.geometry(det_side, det_side, 1) {
                Ok(g) => (
                    c.features.features * g.grid * g.grid,
                    c.features.memory_bytes(blocks, &g),
                ),
                Err(_) => (input, 0),
            },
            _ => (input, 0),
        };
        let det_net = det_cfg
            .memory_bytes(det_input, blocks, classes + 1)
            .saturating_add(det_conv);
        let scenes = (d.train_scenes.saturating_add(d.test_scenes) as u64)
            .saturating_mul(u64::from(d.scenes.width) * u64::from(d.scenes.height));
        let conv = match self.features.geometry(side, side, 1) {
            Ok(g) if !self.features.is_dense() => self.features.memory_bytes(images, &g),
            _ => 0,
        };
        data.saturating_add(
            net.saturating_add(conv)
                .max(det_data.saturating_add(det_net).saturating_add(scenes)),
        )
    }
}

impl Experiment for OfficeExperiment {
    fn validate(&self) -> Result<()> {
        let q = &self.quick;
        check_quick_sizes(
            &[
                ("per_class", q.per_class),
                ("test_per_class", q.test_per_class),
                ("train_scenes", q.train_scenes),
                ("test_scenes", q.test_scenes),
                ("max_iterations", q.max_iterations),
            ],
            &q.hidden_sizes,
        )?;
        for (name, exp) in [("", self.clone()), ("quick: ", self.clone().quick())] {
            synth_ok(exp.data.generator.validate())?;
            if exp.data.generator.per_class <= exp.test_per_class {
                return Err(Error::InvalidParameter(format!(
                    "{name}data.per_class = {} leaves nothing to train on after \
                     test_per_class = {}",
                    exp.data.generator.per_class, exp.test_per_class
                )));
            }
            exp.network
                .validate()
                .map_err(|e| Error::InvalidParameter(format!("{name}network: {e}")))?;
            if !exp.features.is_dense() {
                exp.features
                    .validate()
                    .map_err(|e| Error::InvalidParameter(format!("{name}{e}")))?;
            }
            exp.detector.validate()?;
            exp.check_detector_memory(name)?;
            crate::io::check_memory(&format!("{name}the run"), exp.memory_bytes())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_experiments_are_valid() {
        OfficeExperiment::builtin().unwrap().validate().unwrap();
        // The full run fits in 1 GiB (it is tested under `ulimit -v` 1.5 GB).
        let office = OfficeExperiment::builtin().unwrap().memory_bytes();
        eprintln!("memory estimate: office {office} B");
        assert!(office < 1 << 30, "{office}");
        let conv = crate::experiments::front_end::ConvExperiment::builtin().unwrap();
        assert_eq!((conv.features.patch_size, conv.features.features), (8, 400));
    }

    #[test]
    fn a_conv_detector_needs_its_table_and_mean_pooling() {
        let exp =
            |edit: &dyn Fn(&str) -> String| parse::<OfficeExperiment>(&edit(OFFICE), "o.toml");
        let conv = exp(&|s| s.replace("features = \"pixels\"", "features = \"conv\"")).unwrap();
        assert_eq!(conv.detector.features, DetectorFeatures::Conv);
        assert_eq!(
            conv.detector
                .conv_front_end()
                .unwrap()
                .unwrap()
                .features
                .features,
            64
        );
        let quick = conv.clone().quick();
        assert!(quick.detector.conv.unwrap().features.features <= 32);
        for (edit, field) in [
            (
                &(|s: &str| {
                    s.replace(
                        "[detector.conv.features]",
                        "[detector.conv.features]\npooling = \"max\"",
                    )
                    .replace("pooling = \"mean\"\nzca", "zca")
                }) as &dyn Fn(&str) -> String,
                "pooling must be \"mean\"",
            ),
            (
                &|s: &str| s.replace("stride = 2\nfeatures = 64", "stride = 0\nfeatures = 64"),
                "detector.conv.features.patch_size",
            ),
            (
                &|s: &str| s.replace("features = \"pixels\"", "features = \"sift\""),
                "unknown variant",
            ),
        ] {
            let e = exp(edit).unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
        // conv without its table
        let mut no_table = conv.detector.clone();
        no_table.conv = None;
        let e = no_table.validate().unwrap_err().to_string();
        assert!(e.contains("[detector.conv]"), "{e}");
        // The thesis' detector writes neither key to the resolved config.
        let text = toml::to_string(&OfficeExperiment::builtin().unwrap()).unwrap();
        assert!(!text.contains("features = \"pixels\""), "{text}");
    }

    #[test]
    fn the_conv_detector_overrides_scenes_threshold_and_refinement_and_the_thesis_one_does_not() {
        let exp =
            |edit: &dyn Fn(&str) -> String| parse::<OfficeExperiment>(&edit(OFFICE), "o.toml");
        let to_conv = |s: &str| s.replace("features = \"pixels\"", "features = \"conv\"");
        let key = |d: &DetectorConfig| {
            let l = &d.localizer;
            (d.train_scenes, l.threshold, l.refine, l.refine_vote, l.stop)
        };
        let pixels = OfficeExperiment::builtin().unwrap().detector;
        assert_eq!(
            key(&pixels.resolved().unwrap()),
            (1200, 0.9, 0, false, Stop::First)
        );
        let text = |d: &DetectorConfig| toml::to_string(d).unwrap();
        assert_eq!(text(&pixels.resolved().unwrap()), text(&pixels));
        let conv = exp(&to_conv).unwrap();
        assert_eq!(
            key(&conv.detector.resolved().unwrap()),
            (2400, 0.95, 64, true, Stop::Best)
        );
        // --quick sizes the conv detector's own scenes too.
        let quick = conv.clone().quick();
        assert_eq!(quick.detector.resolved().unwrap().train_scenes, 10);
        // Its own max_background_iou replaces [detector]'s (0.3) for it alone.
        assert_eq!(conv.detector.resolved().unwrap().max_background_iou, 0.3);
        let own = |s: &str| {
            to_conv(s).replacen(
                "threshold = 0.95 ",
                "max_background_iou = 0.45\nthreshold = 0.95 ",
                1,
            )
        };
        let looser = exp(&own).unwrap();
        assert_eq!(looser.detector.resolved().unwrap().max_background_iou, 0.45);
        assert_eq!(looser.detector.max_background_iou, 0.3);
        for (from, to, says) in [
            (
                "train_scenes = 2400",
                "train_scenes = 0",
                "detector.conv.train_scenes",
            ),
            (
                "threshold = 0.95",
                "threshold = 1.5",
                "detector.conv.threshold",
            ),
            ("refine = 64 ", "refine = 0 ", "refine_vote needs refine"),
            ("stop = \"best\"", "stop = \"last\"", "`first` or `best`"),
            (
                "threshold = 0.95 ",
                "max_background_iou = 1.5\nthreshold = 0.95 ",
                "detector.conv.max_background_iou",
            ),
        ] {
            let e = exp(&|s| to_conv(s).replacen(from, to, 1))
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{from} -> {to}: {e}");
        }
    }

    #[test]
    fn a_features_table_is_read_and_bad_values_name_their_field() {
        let with = |table: &str| format!("{OFFICE}\n[features]\n{table}\n");
        let exp: OfficeExperiment =
            parse(&with("kind = \"conv\"\npatch_size = 6"), "office.toml").unwrap();
        assert_eq!(
            (exp.features.kind, exp.features.patch_size),
            (crate::training::features::FeatureKind::Conv, 6)
        );
        // A dense config writes no [features] table: the resolved config of the thesis' runs
        // stays as it was.
        let dense = OfficeExperiment::builtin().unwrap();
        assert!(!toml::to_string_pretty(&dense)
            .unwrap()
            .contains("[features]"));
        for (table, field) in [
            ("kind = \"conv\"\npatches = 1", "features.patches"),
            (
                "kind = \"conv\"\nzca_epsilon = -1.0",
                "features.zca_epsilon",
            ),
            (
                "kind = \"conv\"\nstride = 0",
                "features.patch_size, stride and grid",
            ),
            ("kind = \"sparse\"", "unknown variant"),
            ("kind = \"conv\"\npatch = 8", "unknown field"),
        ] {
            let err = parse::<OfficeExperiment>(&with(table), "office.toml").unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(field), "{table}: {msg}");
        }
    }

    #[test]
    fn errors_name_the_field() {
        // A near-miss scale the wrong way round would empty the sampling range.
        let bad = OFFICE.replace(
            "near_miss_scale = [0.6, 2.2]",
            "near_miss_scale = [2.2, 0.6]",
        );
        let msg = parse::<OfficeExperiment>(&bad, "o.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("near_miss_scale (high)"), "{msg}");
        let bad = OFFICE.replace("per_class = 30", "per_class = 8");
        let msg = parse::<OfficeExperiment>(&bad, "o.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("quick: data.per_class = 8"), "{msg}");
    }
}
