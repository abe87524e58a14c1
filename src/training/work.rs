//! The work of each stage of a run, counted from its sizes, and its time set against the
//! machine's limits ([`crate::kernels::limits`]): the roofline bound (Williams, Waterman &
//! Patterson, CACM 2009)
//!
//! ```text
//! limit_seconds = max(flops / peak, bytes / bandwidth),   ratio = seconds / limit_seconds
//! ```
//!
//! with `bound` the term that gives the maximum. The counts are of what the code below does
//! (not of an ideal algorithm), each stated where it is counted, and they are lower bounds:
//! element-wise work is counted at one flop per operation (σ, whose `exp` takes more, too);
//! bytes are the passes over arrays that cannot stay in the cache, each counted once however
//! often a blocked kernel rereads it. f64 arithmetic counts twice ([`F64`]): its vectors hold
//! half the lanes, so the f32 FMA peak is twice its peak. A GEMM C ← A·B of (m, k)·(k, n) is
//! 2·m·n·k flops. `bidirnet train` holds its data in f32 ([`F32`] bytes a value).

use super::dictionary::Dictionary;
use super::features::FeaturesConfig;
use super::report::StageReport;
use super::train::HeadSolver;
use crate::kernels::limits::MachineLimits;
use crate::network::conv::ConvGeometry;
use crate::optim::StopReason;
use serde::Serialize;
use std::collections::BTreeMap;

/// f32-flops an f64 operation counts for (half the lanes of a vector).
pub const F64: f64 = 2.0;

/// Bytes of a value of the features, patches and images `train` works on.
pub const F32: f64 = 4.0;

/// Flops and bytes of memory traffic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Work {
    pub flops: f64,
    pub bytes: f64,
}

impl std::ops::Add for Work {
    type Output = Work;
    fn add(self, o: Work) -> Work {
        Work {
            flops: self.flops + o.flops,
            bytes: self.bytes + o.bytes,
        }
    }
}

impl std::ops::Mul<f64> for Work {
    type Output = Work;
    fn mul(self, n: f64) -> Work {
        Work {
            flops: self.flops * n,
            bytes: self.bytes * n,
        }
    }
}

/// Spherical k-means on P patches of D values into K atoms ([`super::dictionary`]), for
/// `iterations` assignments and `updates` updates. An assignment is the GEMM S = X·Dᵀ
/// (2·P·K·D) and the argmax of every row of S (P·K compares); S, written and read back in
/// blocks of 8192 × K, crosses the memory (8·P·K bytes; 52 MB blocks at K = 1600) and X is
/// read once (4·P·D). An update adds sᵢ·xᵢ into its atom in f64 (P·D FMAs) and reads X again;
/// the energy Σ‖xᵢ‖² before the first iteration is one more such pass.
pub fn kmeans(p: usize, k: usize, d: usize, iterations: usize, updates: usize) -> Work {
    let (p, k, d) = (p as f64, k as f64, d as f64);
    let assign = Work {
        flops: 2.0 * p * k * d + p * k,
        bytes: 2.0 * F32 * p * k + F32 * p * d,
    };
    let pass = Work {
        flops: 2.0 * F64 * p * d,
        bytes: F32 * p * d,
    };
    assign * iterations as f64 + pass * (updates + 1) as f64
}

/// The sparse auto-encoder's cost and gradient on N examples of v values with h hidden units
/// ([`crate::network::autoencoder`]), `evaluations` times. Each evaluation is five GEMMs of
/// 2·N·v·h: the encoder X·W1ᵀ, the decoder a2·W2ᵀ, ∂W2 = δ3ᵀ·a2, δ3·W2 and ∂W1 = δ2ᵀ·X (the
/// element-wise σ, KL and reconstruction terms, O(N·(v + h)), are not counted). Bytes: X read
/// by the encoder and once more block by block (2·N·v values); a2 (N, h) written by its GEMM,
/// read and written by σ, read by the column sums and once more block by block (5·N·h).
pub fn sparse_ae(n: usize, v: usize, h: usize, evaluations: usize) -> Work {
    let (n, v, h) = (n as f64, v as f64, h as f64);
    let one = Work {
        flops: 10.0 * n * v * h,
        bytes: F32 * (2.0 * n * v + 5.0 * n * h),
    };
    one * evaluations as f64
}

/// Encoding `photos` images with K filters on geometry `g` ([`crate::network::conv`]). Per
/// photo, with P positions, D = p²c and M maps (K, or 2K with the split): the GEMM of the
/// patches by the folded filters (2·P·K·D); each patch's Σx and Σx² in f64 (P·D adds and FMAs:
/// 3·P·D f64 flops); the rank-one correction and scaling (3·P·K); the encoder (3 a map:
/// bias, threshold or σ, max); the pooling's f64 sum (or max) of every map (P·M). The
/// patches (im2col) stay in the cache; the photo is read and its M·g² features written.
/// (The test set's standardization, 2 flops a feature, is not counted.)
pub fn encoding(photos: usize, g: &ConvGeometry, k: usize) -> Work {
    let (mh, mw) = g.map_size();
    let p = (mh * mw) as f64;
    let (d, k) = (g.patch_len() as f64, k as f64);
    let m = k * g.maps_per_filter() as f64;
    let per_photo = Work {
        flops: 2.0 * p * k * d + F64 * 3.0 * p * d + 3.0 * p * k + 3.0 * p * m + F64 * p * m,
        bytes: F32 * (g.input_len() as f64 + m * (g.grid * g.grid) as f64),
    };
    per_photo * photos as f64
}

/// One-vs-all L2-SVMs by dual coordinate descent on N examples of d features and `classes`
/// classes ([`crate::network::svm`]): `epochs` epochs, `class_epochs` = Σ_c (epochs class c
/// ran). Every epoch reads the features once at least (N·d values; each thread's block of
/// classes reads them once). Each class' step is the f64 dot product w̄·x̄ᵢ (d + 1 FMAs); its
/// update w̄ += Δα·x̄ᵢ, done only where the projected gradient is not zero, is not counted
/// (how many there were is not reported). Around the epochs: Q̄ᵢᵢ = ‖x̄ᵢ‖² (one f64 pass) and
/// the primal cost at the solution (two GEMMs of 2·N·d·classes, two passes).
pub fn dual_cd(n: usize, d: usize, classes: usize, epochs: usize, class_epochs: usize) -> Work {
    let (nf, df) = (n as f64, d as f64);
    let steps = Work {
        flops: F64 * 2.0 * nf * (df + 1.0) * class_epochs as f64,
        bytes: F32 * nf * df * epochs as f64,
    };
    let around = Work {
        flops: F64 * 2.0 * nf * df + 4.0 * nf * df * classes as f64,
        bytes: F32 * 3.0 * nf * df,
    };
    steps + around
}

/// The softmax (or squared-hinge) head by an optimizer on N examples of d features and
/// `classes` classes ([`crate::network::softmax`]), `evaluations` times: Z = A·Wᵀ and
/// ∂W = δᵀ·A, two GEMMs of 2·N·d·classes, each a pass over A (the element-wise loss on
/// N·classes and the optimizer's vector updates, O(d·classes), are not counted).
pub fn softmax(n: usize, d: usize, classes: usize, evaluations: usize) -> Work {
    let (n, d, c) = (n as f64, d as f64, classes as f64);
    let one = Work {
        flops: 4.0 * n * d * c,
        bytes: 2.0 * F32 * n * d,
    };
    one * evaluations as f64
}

/// The sizes of a run that decide its stages' work.
pub struct RunShape<'a> {
    pub train_examples: usize,
    pub test_examples: Option<usize>,
    /// The network's [v, h₁, …, h_L, classes] (v: the features' length with a front end).
    pub layer_sizes: Vec<usize>,
    /// The convolutional front end's geometry and filters K, if any.
    pub conv: Option<(&'a ConvGeometry, usize)>,
    pub features: &'a FeaturesConfig,
    pub head_solver: HeadSolver,
}

/// The work of every stage of `stages` that has a count here ("patch features",
/// "autoencoder i", "softmax"), and of "encoding train" and "encoding test" with a front end;
/// fine-tuning is not counted.
pub fn stage_work(shape: &RunShape<'_>, stages: &[StageReport]) -> BTreeMap<String, Work> {
    let mut out = BTreeMap::new();
    for st in stages {
        if let Some(w) = one_stage(shape, st) {
            out.insert(st.stage.clone(), w);
        }
    }
    if let Some((g, k)) = shape.conv {
        out.insert(
            "encoding train".into(),
            encoding(shape.train_examples, g, k),
        );
        if let Some(t) = shape.test_examples {
            out.insert("encoding test".into(), encoding(t, g, k));
        }
    }
    out
}

/// The work of one stage report, if it is one this module counts.
fn one_stage(shape: &RunShape<'_>, st: &StageReport) -> Option<Work> {
    let (n, sizes, o) = (shape.train_examples, &shape.layer_sizes, &st.optimization);
    let layers = sizes.len().checked_sub(2)?;
    if st.stage == "patch features" {
        let (g, k) = shape.conv?;
        let (p, d) = (shape.features.patches, g.patch_len());
        return match shape.features.dictionary {
            Dictionary::SparseAe => Some(sparse_ae(p, d, k, o.evaluations)),
            Dictionary::Kmeans => {
                let last_unchanged = usize::from(o.stop == StopReason::NoProgress);
                let updates = o.iterations.saturating_sub(last_unchanged);
                Some(kmeans(p, k, d, o.iterations, updates))
            }
            Dictionary::RandomPatches => None,
        };
    }
    if st.stage == "softmax" {
        let (d, c) = (sizes[layers], sizes[layers + 1]);
        return Some(match shape.head_solver {
            HeadSolver::DualCd => dual_cd(n, d, c, o.iterations, o.evaluations),
            HeadSolver::Optimizer => softmax(n, d, c, o.evaluations),
        });
    }
    let layer: usize = st.stage.strip_prefix("autoencoder ")?.parse().ok()?;
    (1..=layers)
        .contains(&layer)
        .then(|| sparse_ae(n, sizes[layer - 1], sizes[layer], o.evaluations))
}

/// Which limit bounds a stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Bound {
    Flops,
    Bytes,
}

/// A stage's time against the machine's limit (`report.json`'s `stage_limits`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageLimit {
    pub seconds: f64,
    /// The count of the bound: flops or bytes.
    pub work: f64,
    pub bound: Bound,
    /// max(flops / peak, bytes / bandwidth): the least time the machine allows.
    pub limit_seconds: f64,
    /// seconds / limit_seconds (1 is the limit; the target is at most 2).
    pub ratio: f64,
    pub flops: f64,
    pub bytes: f64,
    /// The CPU seconds of every thread of the process during the stage, where known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_seconds: Option<f64>,
    /// cpu_seconds / (threads · limit_seconds): the ratio with the run's cores to itself
    /// (time other work took from the run does not count; waiting threads that spin do).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_ratio: Option<f64>,
}

/// `work` done in `seconds` against `limits`; `None` for a stage with no work (or a machine
/// with no measured peak). Without a bandwidth, the flops alone bound it.
pub fn stage_limit(seconds: f64, work: Work, limits: &MachineLimits) -> Option<StageLimit> {
    let flops_s = work.flops / (limits.peak_gflops * 1e9);
    let bytes_s = limits.bandwidth_gbs.map_or(0.0, |b| work.bytes / (b * 1e9));
    let (bound, limit_seconds, count) = match bytes_s > flops_s {
        true => (Bound::Bytes, bytes_s, work.bytes),
        false => (Bound::Flops, flops_s, work.flops),
    };
    (limit_seconds.is_finite() && limit_seconds > 0.0).then(|| StageLimit {
        seconds,
        work: count,
        bound,
        limit_seconds,
        ratio: seconds / limit_seconds,
        flops: work.flops,
        bytes: work.bytes,
        cpu_seconds: None,
        cpu_ratio: None,
    })
}

impl StageLimit {
    /// With the stage's CPU seconds on `threads` threads.
    pub fn with_cpu_seconds(mut self, cpu_seconds: f64, threads: usize) -> StageLimit {
        self.cpu_seconds = Some(cpu_seconds);
        self.cpu_ratio = Some(cpu_seconds / (threads.max(1) as f64 * self.limit_seconds));
        self
    }
}

/// [`stage_limit`] of every stage of `work` that `seconds` times, with its CPU seconds where
/// `cpu_seconds` has them.
pub fn stage_limits(
    seconds: &BTreeMap<String, f64>,
    cpu_seconds: &BTreeMap<String, f64>,
    work: &BTreeMap<String, Work>,
    limits: &MachineLimits,
) -> BTreeMap<String, StageLimit> {
    work.iter()
        .filter_map(|(name, &w)| {
            let s = *seconds.get(name)?;
            let st = stage_limit(s, w, limits)?;
            let st = match cpu_seconds.get(name) {
                Some(&cpu) => st.with_cpu_seconds(cpu, limits.threads),
                None => st,
            };
            Some((name.clone(), st))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(peak_gflops: f64, bandwidth_gbs: Option<f64>) -> MachineLimits {
        MachineLimits {
            peak_gflops,
            bandwidth_gbs,
            peak_gflops_wall: peak_gflops,
            bandwidth_gbs_wall: bandwidth_gbs,
            threads: 1,
            path: "scalar",
            cpu: "test".into(),
        }
    }

    #[test]
    fn the_roofline_takes_the_slower_limit() {
        let w = Work {
            flops: 100e9,
            bytes: 10e9,
        };
        let flops_bound = stage_limit(4.0, w, &limits(100.0, Some(20.0))).unwrap();
        assert_eq!(flops_bound.bound, Bound::Flops);
        assert_eq!((flops_bound.work, flops_bound.limit_seconds), (100e9, 1.0));
        assert_eq!(flops_bound.ratio, 4.0);
        let bytes_bound = stage_limit(4.0, w, &limits(100.0, Some(5.0))).unwrap();
        assert_eq!(bytes_bound.bound, Bound::Bytes);
        assert_eq!((bytes_bound.work, bytes_bound.limit_seconds), (10e9, 2.0));
        let no_bandwidth = stage_limit(4.0, w, &limits(100.0, None)).unwrap();
        assert_eq!(no_bandwidth.bound, Bound::Flops);
        assert!(stage_limit(1.0, Work::default(), &limits(100.0, None)).is_none());
        // Two CPU-seconds on one thread against a 1-second limit: twice the limit.
        let cpu = flops_bound.with_cpu_seconds(2.0, 1);
        assert_eq!((cpu.cpu_seconds, cpu.cpu_ratio), (Some(2.0), Some(2.0)));
    }

    #[test]
    fn counts_follow_the_formulas() {
        // k-means: 2·P·K·D + P·K per assignment, 4·P·D per update and the energy pass.
        let km = kmeans(10, 3, 4, 2, 1);
        assert_eq!(km.flops, 2.0 * (2.0 * 120.0 + 30.0) + 2.0 * 4.0 * 40.0);
        assert_eq!(km.bytes, 2.0 * (4.0 * 60.0 + 4.0 * 40.0) + 2.0 * 4.0 * 40.0);
        // The auto-encoder: five GEMMs of 2·N·v·h an evaluation.
        assert_eq!(sparse_ae(10, 4, 3, 7).flops, 7.0 * 10.0 * 120.0);
        // The softmax: two GEMMs and two passes over A an evaluation.
        let s = softmax(10, 4, 3, 5);
        assert_eq!((s.flops, s.bytes), (5.0 * 480.0, 5.0 * 320.0));
        // Dual CD: one read of the features an epoch, f64 dots per class-epoch.
        let cd = dual_cd(10, 4, 3, 2, 5);
        assert_eq!(cd.bytes, 4.0 * 40.0 * (2.0 + 3.0));
        assert_eq!(cd.flops, 2.0 * 2.0 * 50.0 * 5.0 + 2.0 * 2.0 * 40.0 + 480.0);
    }
}
