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
//! - [`saves`]: a model the load would refuse is not saved (through the library).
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
mod saves;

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
