//! The thesis' workloads timed (`bidirnet bench`), for comparison with
//! the PyTorch / numpy peers (`../shared/peers/`). Shapes and FLOP counts follow the peers'
//! `common.py`: v = 2500, h = 300, N = 2018, k = 8, X uniform in [0, 1].
//!
//! A [`Precision`] other than f32 runs the matrix products of `gemm_2048`, `ae_loss_grad`,
//! `finetune_loss_grad`, `lbfgs_200` and `office` in it (AMX; f32 where the machine lacks
//! it, said once); the softmax, inference, block extraction and conv workloads stay f32.

use crate::kernels::linalg::{gemm_in, runs_in};
use crate::kernels::precision::Precision;
use crate::network::activation::Transfer;
use crate::network::autoencoder::{SparseAeObjective, SparseAeParams, SparseAutoencoder};
use crate::network::conv::{ConvFeatures, ConvGeometry, ConvParts};
use crate::network::inference::PackedNetwork;
use crate::network::objective::Objective;
use crate::network::softmax::{Softmax, SoftmaxObjective};
use crate::network::stack::{FinetuneDecay, FinetuneObjective, StackedNetwork};
use crate::optim::{lbfgs, OptimizerConfig, OptimizerKind};
use crate::training::report::StageReport;
use crate::training::train::{finetune, pretrain, Silent, TrainConfig};
use crate::vision::localize::{extract_blocks, random_blocks, LocalizerConfig, Resample};
use anyhow::{bail, Result};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

const V: usize = 2500;
const H: usize = 300;
const N: usize = 2018;
const K: usize = 8;

/// One workload's timing.
#[derive(Serialize, Debug)]
pub struct Timing {
    pub median_ms: f64,
    pub min_ms: f64,
    pub runs: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflops: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_loss: Option<f64>,
    /// Objective evaluations of one run (the optimizer workloads).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evaluations: Option<usize>,
    /// The last run's stages (the `office` workload): name, seconds, evaluations.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<(String, f64, usize)>,
}

fn time<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut out = f(); // warm-up
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        out = f();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(|a, b| a.total_cmp(b));
    (ms[ms.len() / 2], ms[0], out)
}

fn uniform(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
    Array2::from_shape_simple_fn((rows, cols), || rng.random_range(0.0..1.0))
}

fn thesis_ae() -> SparseAeParams {
    SparseAeParams {
        hidden_size: H,
        ..SparseAeParams::default()
    }
}

fn timing(
    median_ms: f64,
    min_ms: f64,
    runs: usize,
    flops: Option<f64>,
    final_loss: Option<f64>,
) -> Timing {
    Timing {
        median_ms,
        min_ms,
        runs,
        gflops: flops.map(|f| f / median_ms / 1e6),
        final_loss,
        evaluations: None,
        stages: Vec::new(),
    }
}

fn ae_loss_grad(runs: usize, rng: &mut ChaCha8Rng, precision: Precision) -> Result<Timing> {
    let x = uniform(N, V, rng);
    let theta = SparseAutoencoder::<f32>::init(V, H, Transfer::Logsig, rng).to_theta();
    let mut grad = vec![0.0; theta.len()];
    let mut obj = SparseAeObjective::new(x.view(), &thesis_ae())?.with_precision(precision);
    let (med, min, j) = time(runs, || obj.cost_grad(&theta, &mut grad));
    // The peers' FLOP model: five GEMMs of 2·N·v·h each.
    Ok(timing(
        med,
        min,
        runs,
        Some(10.0 * (N * V * H) as f64),
        Some(j as f64),
    ))
}

fn softmax_loss_grad(runs: usize, rng: &mut ChaCha8Rng, _: Precision) -> Result<Timing> {
    let f = uniform(N, H, rng);
    let labels: Vec<usize> = (0..N).map(|_| rng.random_range(0..K)).collect();
    let theta = Softmax::<f32>::init(H, K, rng).to_theta();
    let mut grad = vec![0.0; theta.len()];
    let mut obj = SoftmaxObjective::new(f.view(), &labels, K, 1e-4)?;
    let (med, min, j) = time(runs, || obj.cost_grad(&theta, &mut grad));
    Ok(timing(
        med,
        min,
        runs,
        Some(4.0 * (N * H * K) as f64),
        Some(j as f64),
    ))
}

fn thesis_stack(rng: &mut ChaCha8Rng) -> Result<StackedNetwork<f32>> {
    let aes = vec![
        SparseAutoencoder::init(V, H, Transfer::Logsig, rng),
        SparseAutoencoder::init(H, H, Transfer::Logsig, rng),
    ];
    Ok(StackedNetwork::new(aes, Softmax::init(H, K, rng))?)
}

fn finetune_loss_grad(runs: usize, rng: &mut ChaCha8Rng, precision: Precision) -> Result<Timing> {
    let x = uniform(N, V, rng);
    let labels: Vec<usize> = (0..N).map(|_| rng.random_range(0..K)).collect();
    let net = thesis_stack(rng)?;
    let theta = net.to_finetune_theta();
    let mut grad = vec![0.0; theta.len()];
    let decay = FinetuneDecay {
        softmax: 1e-4,
        encoders: 0.0,
    };
    let mut obj = FinetuneObjective::new(x.view(), &labels, &net.layer_sizes(), decay)?
        .with_precision(precision);
    let (med, min, j) = time(runs, || obj.cost_grad(&theta, &mut grad));
    // Forward 2N(vh + hh + hk); backward: weight gradients of every layer, input deltas of
    // all but the first.
    let n = N as f64;
    let (vh, hh, hk) = ((V * H) as f64, (H * H) as f64, (H * K) as f64);
    let flops = 2.0 * n * (vh + hh + hk) * 3.0 - 2.0 * n * vh;
    Ok(timing(med, min, runs, Some(flops), Some(j as f64)))
}

fn infer_1000_blocks(runs: usize, rng: &mut ChaCha8Rng, _: Precision) -> Result<Timing> {
    let x = uniform(1000, V, rng);
    let net = thesis_stack(rng)?;
    // Repeated inference packs the weights once (as the localizer can), outside the timing.
    let packed = PackedNetwork::new(&net);
    let (med, min, _) = time(runs, || packed.predict_proba(x.view()));
    Ok(timing(
        med,
        min,
        runs,
        Some(2.0 * 1000.0 * (V * H + H * H + H * K) as f64),
        None,
    ))
}

fn gemm_2048(runs: usize, rng: &mut ChaCha8Rng, precision: Precision) -> Result<Timing> {
    let (a, b) = (uniform(2048, 2048, rng), uniform(2048, 2048, rng));
    let mut c = Array2::<f32>::zeros((2048, 2048));
    let (med, min, _) = time(runs, || {
        gemm_in(
            runs_in(precision),
            1.0,
            a.view(),
            b.view(),
            0.0,
            &mut c.view_mut(),
        )
    });
    Ok(timing(med, min, runs, Some(2.0 * 2048f64.powi(3)), None))
}

/// Images of the `conv_features` workload (64×64 RGB) and its features (K = 400 of 8×8×3
/// patches at stride 1, 2×2 mean pooling): issue #13's benchmark shape.
const CONV_IMAGES: usize = 32;

fn conv_features(runs: usize, rng: &mut ChaCha8Rng, _: Precision) -> Result<Timing> {
    let g = ConvGeometry::mean_pooled((64, 64, 3), 8, 1, 2);
    let (d, k) = (g.patch_len(), 400);
    let parts = ConvParts {
        zca_mean: uniform(1, d, rng).row(0).to_owned(),
        zca: uniform(d, d, rng),
        weights: uniform(k, d, rng).mapv(|v| v - 0.5),
        bias: uniform(1, k, rng).row(0).to_owned(),
        feature_mean: ndarray::Array1::zeros(k * 4),
        feature_std: ndarray::Array1::ones(k * 4),
    };
    let conv = ConvFeatures::new(g.clone(), parts).map_err(anyhow::Error::msg)?;
    let images = uniform(CONV_IMAGES, g.input_len(), rng);
    let (med, min, _) = time(runs, || conv.transform(images.view()));
    let (mh, mw) = g.map_size();
    let flops = 2.0 * (CONV_IMAGES * mh * mw * d * k) as f64;
    Ok(timing(med, min, runs, Some(flops), None))
}

/// L-BFGS with m = 10 that runs exactly `iterations` iterations (tolerances 0), as the peers.
fn fixed_lbfgs(iterations: usize) -> OptimizerConfig {
    OptimizerConfig {
        kind: OptimizerKind::Lbfgs,
        max_iterations: iterations,
        grad_tol: 0.0,
        rel_tol: 0.0,
        lbfgs_history: 10,
        ..OptimizerConfig::default()
    }
}

fn lbfgs_200(runs: usize, rng: &mut ChaCha8Rng, precision: Precision) -> Result<Timing> {
    let x = uniform(N, V, rng);
    let init = SparseAutoencoder::<f32>::init(V, H, Transfer::Logsig, rng).to_theta();
    let cfg = fixed_lbfgs(200);
    let mut obj = SparseAeObjective::new(x.view(), &thesis_ae())?.with_precision(precision);
    let (med, min, report) = time(runs, || {
        let mut theta = init.clone();
        lbfgs(&cfg, &mut obj, &mut theta, &mut |_| {})
    });
    let report = report?;
    Ok(Timing {
        evaluations: Some(report.evaluations),
        ..timing(med, min, runs, None, Some(report.final_cost))
    })
}

/// Cutting 1000 random square blocks (the localizer's draw: 0.2–0.9 of the shorter side) out
/// of a 640×480 scene and resizing each to 50×50 with the box filter.
fn extract_1000_blocks(runs: usize, rng: &mut ChaCha8Rng, _: Precision) -> Result<Timing> {
    let scene = image::GrayImage::from_fn(640, 480, |_, _| image::Luma([rng.random::<u8>()]));
    let cfg = LocalizerConfig::default();
    let blocks = random_blocks(640, 480, &cfg, 1000, rng)?;
    let (med, min, out) = time(runs, || {
        extract_blocks::<f32>(&scene, &blocks, 50, Resample::Area)
    });
    out?;
    Ok(timing(med, min, runs, None, None))
}

/// L-BFGS iterations per stage of the `office` workload (the peers' `--part stack --iters`).
pub const OFFICE_ITERATIONS: usize = 50;

/// The whole thesis stack on the benchmark data: both auto-encoders, the softmax head and
/// fine-tuning, [`OFFICE_ITERATIONS`] L-BFGS iterations (m = 10) each, λ = 0.003 for the
/// auto-encoders and the head, no decay on the encoders while fine-tuning (as the peers'
/// `sae_torch.py --part stack`). The loss is fine-tuning's last.
fn office(runs: usize, rng: &mut ChaCha8Rng, precision: Precision) -> Result<Timing> {
    let x = uniform(N, V, rng);
    let labels: Vec<usize> = (0..N).map(|_| rng.random_range(0..K)).collect();
    let opt = fixed_lbfgs(OFFICE_ITERATIONS);
    let cfg = TrainConfig {
        softmax_weight_decay: 0.003,
        pretrain: opt.clone(),
        softmax: opt.clone(),
        finetune: opt,
        precision,
        ..TrainConfig::default()
    };
    let seed: u64 = rng.random();
    let (med, min, stages) = time(runs, || -> Result<Vec<StageReport>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut net, mut stages) = pretrain(x.view(), &labels, K, &cfg, &mut rng, &mut Silent)?;
        stages.push(finetune(
            &mut net,
            x.view(),
            &labels,
            &cfg,
            &mut rng,
            &mut Silent,
        )?);
        Ok(stages)
    });
    let stages = stages?;
    let loss = stages.last().map(|s| s.optimization.final_cost);
    Ok(Timing {
        evaluations: Some(stages.iter().map(|s| s.optimization.evaluations).sum()),
        stages: stages
            .iter()
            .map(|s| (s.stage.clone(), s.seconds, s.optimization.evaluations))
            .collect(),
        ..timing(med, min, runs, None, loss)
    })
}

type Workload = fn(usize, &mut ChaCha8Rng, Precision) -> Result<Timing>;

const WORKLOADS: [(&str, Workload, usize); 9] = [
    ("gemm_2048", gemm_2048, 0),
    ("ae_loss_grad", ae_loss_grad, 0),
    ("softmax_loss_grad", softmax_loss_grad, 0),
    ("finetune_loss_grad", finetune_loss_grad, 0),
    ("infer_1000_blocks", infer_1000_blocks, 0),
    ("extract_1000_blocks", extract_1000_blocks, 0),
    ("lbfgs_200", lbfgs_200, 1), // one timed run after the warm-up: it takes seconds
    ("office", office, 1),
    ("conv_features", conv_features, 0),
];

/// The names of the workloads, in the order [`run`] times them.
pub fn workload_names() -> Vec<&'static str> {
    WORKLOADS.iter().map(|w| w.0).collect()
}

/// Times the workloads named in `only` (all when empty), each with `runs` timed repetitions
/// after a warm-up (the optimizer workloads: one) from an RNG seeded with `seed`, in
/// `precision` (see the module header), and hands each result to `on_result` as soon as it
/// is measured.
pub fn run(
    only: &[String],
    runs: usize,
    seed: u64,
    precision: Precision,
    on_result: &mut dyn FnMut(&str, &Timing),
) -> Result<BTreeMap<String, Timing>> {
    if runs == 0 {
        bail!("--runs must be at least 1 (a median of no run is undefined)");
    }
    for name in only {
        if !WORKLOADS.iter().any(|(n, _, _)| n == name) {
            bail!(
                "unknown workload '{name}'; known: {}",
                WORKLOADS.map(|w| w.0).join(", ")
            );
        }
    }
    let mut results = BTreeMap::new();
    for (name, f, fixed_runs) in WORKLOADS {
        if !only.is_empty() && !only.iter().any(|n| n == name) {
            continue;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let t = f(
            if fixed_runs > 0 { fixed_runs } else { runs },
            &mut rng,
            precision,
        )?;
        on_result(name, &t);
        results.insert(name.to_string(), t);
    }
    Ok(results)
}
