//! Hostile input (issue #15, rounds one to three, and issue #26), one test per case, in one
//! test binary (`cargo test --test hostile`) with a module per surface it attacks. Each case
//! must be a one-line `error: ...` and exit status 1 before any work — or, for legal but odd
//! input, one warning — and never a panic, a hang or a huge allocation.
//!
//! - [`outputs`]: output files and folders, checked before any work, never replaced when
//!   they are FIFOs or devices;
//! - [`memory`]: sizes the input decides, refused above the memory limit before allocation;
//! - [`models`]: model folders that disagree with themselves or with the task;
//! - [`annotations`]: scene lists and annotated data sets (COCO, YOLO, Pascal VOC, IKEA);
//! - [`images`]: training data (image folders, IDX files, `synth`);
//! - [`folders`]: results on a full standard output, output folders replaced whole, never
//!   over a folder of another kind or an input, and saved only when they load;
//! - [`configs`]: experiment configs and command-line options refused at validation;
//! - [`readers`]: text inputs that would hang or read forever;
//! - [`threads`]: thread counts from the environment, capped.
//! - [`saves`]: a model the load would refuse is not saved (through the library);
//! - [`results`]: results folders (`poc`, `office`, `detector`, `rooms`, `reproduce`,
//!   `fuse`, `synth`) replaced whole or not at all.
//!
//! The binary under test is this build's, or `BIDIRNET_BIN` (to check that a test fails on
//! an older build, [`common::bin`]); the fixtures are `tests/common`'s. Below: the helpers
//! several modules share.

#[path = "../common/mod.rs"]
mod common;

mod annotations;
mod configs;
mod folders;
mod images;
mod memory;
mod models;
mod outputs;
mod readers;
mod results;
mod saves;
mod threads;

use crate::common::models::save_model;
use crate::common::{run, s};
use std::path::Path;
use std::process::Output;

/// `localize-bench` of a random 16×16 sofa/chair model over `scenes`, with `extra` options.
fn bench(dir: &Path, scenes: &Path, extra: &[&str]) -> Output {
    let model = save_model(dir, "model", 16, &["sofa", "chair", "background"]);
    let mut args = vec![
        "localize-bench",
        "--model",
        s(&model),
        "--scenes",
        s(scenes),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// `train` on `data` into `out`: tiny and quick.
fn train_args<'a>(data: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--data",
        data,
        "--out",
        out,
        "--size",
        "8",
        "--hidden",
        "4",
        "--max-epochs",
        "2",
        "--finetune-epochs",
        "2",
        "--quiet",
    ]
}

const POC: &str = include_str!("../../experiments/poc_test1.toml");

const OFFICE: &str = include_str!("../../experiments/office.toml");

const ROOMS: &str = include_str!("../../experiments/rooms.toml");

/// `localize-bench` of a random 16×16 chair model over `--annotations annotations`.
fn annotations_bench(dir: &Path, annotations: &Path, extra: &[&str]) -> Output {
    let model = save_model(dir, "model", 16, &["chair", "background"]);
    let mut args = vec![
        "localize-bench",
        "--model",
        s(&model),
        "--annotations",
        s(annotations),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// The arguments of `localize` of `model` on `scene`, four blocks, with `extra`.
fn localize_args<'a>(model: &'a Path, scene: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "localize",
        "--model",
        s(model),
        "--image",
        s(scene),
        "--max-blocks",
        "4",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    args
}

/// A detector experiment on the data folder `dir`: one COCO photo (`coco/c.json`, a chair)
/// and one room without chairs (`rooms/`), with `background`, `rooms` and `mining` as its
/// `[sampling] background_per_scene`, `[data.rooms] blocks_per_room` and `[mining]
/// blocks_per_scene`.
fn tiny_detector(dir: &Path, background: &str, rooms: &str, mining: &str) -> String {
    use std::fs;
    crate::common::fixtures::coco_dir(dir, r#"[{"id": 1, "name": "chair"}]"#);
    fs::create_dir_all(dir.join("rooms")).unwrap();
    crate::common::fixtures::scene_png(&dir.join("rooms/r.png"));
    fs::write(
        dir.join("rooms/room_scenes.json"),
        r#"{"r.png": {"items": ["bed"]}}"#,
    )
    .unwrap();
    format!(
        r#"name = "tiny"
reproduces = "test"
seed = 3
classes = ["chair"]
input_side = 8
aspect_ratios = 0
min_object_side = 8
[data]
[[data.train]]
annotations = "coco/c.json"
[[data.val]]
annotations = "coco/c.json"
[data.rooms]
index = "rooms/room_scenes.json"
folder = "rooms"
exclude = ["chair"]
blocks_per_room = {rooms}
mine = true
[sampling]
crops_per_object = 2
crop_jitter = 0.05
near_misses_per_object = 1
near_miss_offset = 0.7
near_miss_scale = [0.6, 2.0]
background_per_scene = {background}
max_background_iou = 0.3
[network]
hidden_sizes = [4]
sparsity_target = 0.1
sparsity_weight = 1.0
weight_decay = 0.001
decoder = "logsig"
softmax_weight_decay = 1e-3
finetune_encoder_weight_decay = 0.0
[network.pretrain]
kind = "lbfgs"
max_iterations = 2
[network.softmax]
kind = "lbfgs"
max_iterations = 2
[network.finetune]
kind = "lbfgs"
max_iterations = 2
[localizer]
threshold = 0.9
max_blocks = 20
min_block = 0.35
max_block = 0.45
batch = 64
resample = "area"
[mining]
rounds = 1
blocks_per_scene = {mining}
threshold = 0.9
max_negative_iou = 0.3
min_positive_iou = 0.6
per_scene = 2
iterations = 2
[choose]
thresholds = [0.9]
[quick]
max_images = 2
hidden_sizes = [4]
max_iterations = 2
"#
    )
}
