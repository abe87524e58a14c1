//! The dictionaries compared on CIFAR-10 (Coates & Ng, ICML 2011, Figure 3's question on a
//! subset): for each dictionary (the sparse auto-encoder, spherical k-means, random patches)
//! and K, features learned on the training photos through `experiments/cifar10.toml`'s
//! pipeline (6×6×3 patches, soft threshold α = 0.25 with the polarity split, 2×2 sum pooling),
//! one-vs-all L2-SVM heads by dual coordinate descent for each λ of a grid, λ chosen on the
//! choosing photos, and the chosen head scored once on the reporting photos.
//!
//! `cargo run --release --example cifar_dictionaries -- TRAIN CHOOSE REPORT OUT.json
//!  [--ks 100,400,1600] [--dictionaries sparse_ae,kmeans,random_patches]
//!  [--lambdas 3e-3,1e-2,3e-2,1e-1] [--flips]`
//!
//! `--flips` trains on each training photo and its mirror image (`[data] flips`).
//!
//! TRAIN, CHOOSE and REPORT are image folders (one sub-folder per class) with no photo in
//! common. The sparse auto-encoder learns from `cifar10.toml`'s 50 000 patches (200 L-BFGS
//! iterations); k-means (10 iterations) and random patches draw from 400 000.

use anyhow::{bail, Context, Result};
use bidirnet::data::Dataset;
use bidirnet::experiments::trained::TrainExperiment;
use bidirnet::experiments::{load_dataset, Observer};
use bidirnet::network::softmax::HeadLoss;
use bidirnet::training::dictionary::Dictionary;
use bidirnet::training::features::{learn_conv_features, transform_with_progress};
use bidirnet::training::train::{evaluate, pretrain, HeadSolver, StageReport, TrainObserver};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// The heads' default λ grid (the softmax weight decay; C = 1/(λN)).
const LAMBDAS: [f64; 4] = [3e-3, 1e-2, 3e-2, 1e-1];

/// Stage lines on stderr.
struct Lines;
impl TrainObserver for Lines {
    fn stage_end(&mut self, stage: &str, r: &StageReport) {
        eprintln!(
            "  {stage} ({}): {} iterations, {:.1} s",
            r.optimizer, r.optimization.iterations, r.seconds
        );
    }
}
impl Observer for Lines {}

fn list<T>(
    args: &[String],
    key: &str,
    default: Vec<T>,
    parse: impl Fn(&str) -> Result<T>,
) -> Result<Vec<T>> {
    match args.iter().position(|a| a == key) {
        Some(i) => args
            .get(i + 1)
            .context(format!("{key} needs a value"))?
            .split(',')
            .map(parse)
            .collect(),
        None => Ok(default),
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [train, choose, report, out] = match args.get(..4) {
        Some([a, b, c, d]) => [a, b, c, d].map(PathBuf::from),
        _ => bail!("usage: cifar_dictionaries TRAIN CHOOSE REPORT OUT.json [--ks K,..] [--dictionaries D,..]"),
    };
    let ks = list(&args, "--ks", vec![100, 400, 1600], |s| Ok(s.parse()?))?;
    let dictionaries = list(
        &args,
        "--dictionaries",
        vec![
            Dictionary::Kmeans,
            Dictionary::RandomPatches,
            Dictionary::SparseAe,
        ],
        |s| Ok(serde_json::from_value(json!(s))?),
    )?;
    let epochs = list(&args, "--epochs", vec![100], |s| Ok(s.parse()?))?[0];
    let rel_tol = list(&args, "--rel-tol", vec![1e-3], |s| Ok(s.parse()?))?[0];
    let lambdas = list(&args, "--lambdas", LAMBDAS.to_vec(), |s| Ok(s.parse()?))?;
    let flips = args.iter().any(|a| a == "--flips");
    let exp = TrainExperiment::cifar10()?;
    let (size, channels) = (exp.data.size, exp.data.channels());
    let clock = Instant::now();
    let read = |p: &PathBuf| load_dataset(p, None, size, channels);
    let (mut t, v, r) = (read(&train)?, read(&choose)?, read(&report)?);
    if flips {
        t = t.with_mirror_images()?;
    }
    eprintln!(
        "read {} / {} / {} photos in {:.1} s",
        t.len(),
        v.len(),
        r.len(),
        clock.elapsed().as_secs_f64()
    );
    let mut cells = Vec::new();
    // The file is rewritten after every cell, so that a long run leaves what it measured.
    let provenance = |cells: &Vec<serde_json::Value>, done: bool| {
        json!({
            "provenance": {
                "command": format!("cargo run --release --example cifar_dictionaries -- {}", args.join(" ")),
                "bidirnet_version": env!("CARGO_PKG_VERSION"),
                "seed": exp.seed,
                "train_photos": t.len(),
                "choosing_photos": v.len(),
                "reporting_photos": r.len(),
                "lambdas": lambdas,
                "flips": flips,
                "head": format!("one-vs-all L2-SVMs, dual coordinate descent, at most {epochs} epochs, grad_tol 0.1, rel_tol {rel_tol}"),
                "finished": done,
                "seconds": clock.elapsed().as_secs_f64(),
                "peak_memory_bytes": bidirnet::io::peak_resident_bytes(),
            },
            "cells": cells,
        })
    };
    for &dictionary in &dictionaries {
        for &k in &ks {
            eprintln!("{} K = {k}", dictionary.name());
            let mut cfg = exp.features.clone();
            cfg.features = k;
            cfg.dictionary = dictionary;
            if dictionary != Dictionary::SparseAe {
                cfg.patches = 400_000;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(exp.seed);
            rng.set_stream(0xF3A7); // the features' stream of `train`
            let started = Instant::now();
            let learned = learn_conv_features(
                t.inputs.view(),
                (size, size, channels),
                &cfg,
                &mut rng,
                &mut Lines,
            )?;
            let filters = learned.report.as_ref().map_or(0.0, |s| s.seconds);
            let encode = |d: &Dataset<f32>, what: &str| -> Result<Dataset<f32>> {
                let f =
                    transform_with_progress(&learned.features, d.inputs.view(), what, &mut Lines)?;
                Ok(Dataset {
                    inputs: f,
                    labels: d.labels.clone(),
                    class_names: d.class_names.clone(),
                    image_size: None,
                })
            };
            let clock = Instant::now();
            let (fv, fr) = (encode(&v, "choosing")?, encode(&r, "reporting")?);
            let encoding = learned.encoding_seconds + clock.elapsed().as_secs_f64();
            let ft = Dataset {
                inputs: learned.train_features,
                labels: t.labels.clone(),
                class_names: t.class_names.clone(),
                image_size: None,
            };
            let mut heads = Vec::new();
            let mut best: Option<(f64, f64, bidirnet::network::stack::StackedNetwork<f32>)> = None;
            for &lambda in &lambdas {
                let mut net_cfg = exp.network.clone();
                net_cfg.head_loss = HeadLoss::SquaredHinge;
                net_cfg.head_solver = HeadSolver::DualCd;
                net_cfg.softmax_weight_decay = lambda;
                net_cfg.softmax.max_iterations = epochs;
                net_cfg.softmax.grad_tol = 0.1;
                net_cfg.softmax.rel_tol = rel_tol;
                let mut head_rng = ChaCha8Rng::seed_from_u64(exp.seed);
                let (net, stages) = pretrain(
                    ft.inputs.view(),
                    &ft.labels,
                    ft.n_classes(),
                    &net_cfg,
                    &mut head_rng,
                    &mut Lines,
                )?;
                let accuracy = evaluate(&net, &fv)?.accuracy();
                let train_accuracy = evaluate(&net, &ft)?.accuracy();
                let st = &stages[0];
                eprintln!(
                    "    λ = {lambda:e}: choosing {:.2}% (train {:.2}%)",
                    100.0 * accuracy,
                    100.0 * train_accuracy
                );
                heads.push(json!({
                    "lambda": lambda,
                    "accuracy_choosing": accuracy,
                    "accuracy_train": train_accuracy,
                    "epochs": st.optimization.iterations,
                    "seconds": st.seconds,
                }));
                if best.as_ref().is_none_or(|b| accuracy > b.0) {
                    best = Some((accuracy, lambda, net));
                }
            }
            let (chosen_accuracy, lambda, net) = best.context("no λ")?;
            let reported = evaluate(&net, &fr)?.accuracy();
            eprintln!(
                "  chosen λ = {lambda:e}: reporting {:.2}%",
                100.0 * reported
            );
            cells.push(json!({
                "dictionary": dictionary.name(),
                "features": k,
                "patches": cfg.patches,
                "lambda": lambda,
                "accuracy_choosing": chosen_accuracy,
                "accuracy": reported,
                "heads": heads,
                "seconds": {
                    "filters": filters,
                    "encoding": encoding,
                    "total": started.elapsed().as_secs_f64(),
                },
            }));
            bidirnet::io::write_json(&out, &provenance(&cells, false))?;
        }
    }
    bidirnet::io::write_json(&out, &provenance(&cells, true))?;
    Ok(())
}
