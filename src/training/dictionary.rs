//! Dictionaries learned on whitened patches beside the sparse auto-encoder (Coates & Ng, "The
//! Importance of Encoding Versus Training with Sparse Coding and Vector Quantization", ICML
//! 2011, section 3): the K rows of D feed the same encoder as the auto-encoder's filters
//! ([`crate::network::conv`]: the soft threshold on unit-norm filters, or the sigmoid).
//!
//! - **OMP-1 / gain-shape vector quantization** (spherical k-means): D's rows at unit norm;
//!   each iteration gives every patch x its one atom and gain,
//!
//!   ```text
//!   S = X Dᵀ                  (N, K)   one GEMM
//!   kᵢ = argmaxₖ |Sᵢₖ|,  sᵢ = Sᵢ,kᵢ      (the projection on the best atom, with its sign)
//!   Dₖ ← Σ_{i: kᵢ = k} sᵢ xᵢ + Dₖ,   Dₖ ← Dₖ / ‖Dₖ‖
//!   ```
//!
//!   which lowers the distortion Σᵢ ‖xᵢ − sᵢ d_kᵢ‖² = Σᵢ ‖xᵢ‖² − sᵢ². D starts from unit-norm
//!   Gaussian rows (Coates & Ng's code), and an atom no patch chose is re-seeded with a
//!   random patch (normalized), drawn from the seeded RNG.
//! - **Random patches**: K whitened patches drawn without replacement, normalized.
//!
//! Determinism: S comes from the packed GEMM (the same bits for any thread count), the
//! argmax of each row is independent of the others (ties go to the first atom), and the
//! sums Σ sᵢ xᵢ are accumulated in f64 in the order of the patches, serially (N·d additions
//! per iteration against the GEMM's N·d·K), so D does not depend on the thread count.

use super::report::StageReport;
use super::train::TrainObserver;
use crate::error::{Error, Result};
use crate::kernels::linalg::gemm;
use crate::optim::{OptimReport, Progress, StopReason};
use ndarray::{Array2, ArrayView2, Axis};
use rand::Rng;
use rand_distr_free::standard_normal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Where the filters of the convolutional features come from (`[features] dictionary`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Dictionary {
    /// The encoder of a sparse auto-encoder with a linear decoder (the default).
    #[default]
    SparseAe,
    /// OMP-1 / gain-shape VQ: spherical k-means on the whitened patches.
    Kmeans,
    /// K whitened patches drawn at random, normalized.
    RandomPatches,
}

impl Dictionary {
    /// The default (for `skip_serializing_if`).
    pub fn is_sparse_ae(&self) -> bool {
        *self == Dictionary::SparseAe
    }
    /// The name in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Dictionary::SparseAe => "sparse_ae",
            Dictionary::Kmeans => "kmeans",
            Dictionary::RandomPatches => "random_patches",
        }
    }
}

/// Patches per block of S = X Dᵀ: bounds the block at `KMEANS_BLOCK` × K floats (52 MB for
/// K = 1600) instead of N × K (2.6 GB for 400 000 patches).
pub const KMEANS_BLOCK: usize = 8192;

/// Row norms below this are treated as zero when normalizing (Coates & Ng add 1e-20 to ‖d‖²).
const NORM_FLOOR: f64 = 1e-10;

/// Scales every row of `d` to unit norm (rows of norm below [`NORM_FLOOR`] are left as they
/// are).
pub fn normalize_rows(d: &mut Array2<f64>) {
    d.axis_iter_mut(Axis(0)).for_each(|mut row| {
        let norm = row.dot(&row).sqrt();
        if norm > NORM_FLOOR {
            row /= norm;
        }
    });
}

/// Row `i` of `x` in f64, normalized; (d)
fn unit_patch(x: ArrayView2<f32>, i: usize) -> ndarray::Array1<f64> {
    let mut r = x.row(i).mapv(f64::from);
    let norm = r.dot(&r).sqrt();
    if norm > NORM_FLOOR {
        r /= norm;
    }
    r
}

/// For each row of S (a block of patches × K), its atom argmaxₖ |Sᵢₖ| (the first on ties)
/// and its projection Sᵢ,kᵢ.
fn best_atoms(s: ArrayView2<f32>) -> Vec<(usize, f32)> {
    s.axis_iter(Axis(0))
        .into_par_iter()
        .map(|row| {
            let mut best = (0usize, row[0]);
            for (k, &v) in row.iter().enumerate().skip(1) {
                if v.abs() > best.1.abs() {
                    best = (k, v);
                }
            }
            best
        })
        .collect()
}

/// What one k-means iteration found: the atom and projection of every patch.
fn assign(x: ArrayView2<f32>, d: &Array2<f64>) -> Vec<(usize, f32)> {
    let d32 = d.mapv(|v| v as f32); // (K, dim)
    let mut s = Array2::<f32>::zeros((KMEANS_BLOCK.min(x.nrows()), d.nrows()));
    let mut out = Vec::with_capacity(x.nrows());
    for block in x.axis_chunks_iter(Axis(0), KMEANS_BLOCK) {
        let mut sv = s.slice_mut(ndarray::s![..block.nrows(), ..]);
        // S = X Dᵀ   (block, K)
        gemm(1.0f32, block, d32.t(), 0.0, &mut sv);
        out.extend(best_atoms(sv.view()));
    }
    out
}

/// Spherical k-means (OMP-1) on the rows of `x` ((N, dim), whitened patches): `k` unit-norm
/// atoms after at most `iterations` iterations (fewer when no assignment changes), with the
/// stage report ("patch features"; its costs are the mean distortion (1/N) Σ ‖xᵢ − sᵢ d_kᵢ‖²
/// before each update).  D: (k, dim)
pub fn spherical_kmeans(
    x: ArrayView2<f32>,
    k: usize,
    iterations: usize,
    rng: &mut impl Rng,
    observer: &mut dyn TrainObserver,
) -> Result<(Array2<f32>, StageReport)> {
    check_sizes(x, k)?;
    if iterations == 0 {
        return Err(Error::InvalidParameter(
            "features.dictionary_iterations must be at least 1".into(),
        ));
    }
    const STAGE: &str = "patch features";
    observer.stage_start(STAGE, iterations);
    let clock = std::time::Instant::now();
    let (n, dim) = x.dim();
    let total_energy: f64 = x
        .axis_iter(Axis(0))
        .map(|r| r.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>())
        .sum();
    let mut d = Array2::from_shape_simple_fn((k, dim), || standard_normal(rng));
    normalize_rows(&mut d);
    let (mut history, mut previous, mut stop) = (Vec::new(), Vec::new(), StopReason::MaxIterations);
    for it in 0..iterations {
        let labels = assign(x, &d);
        let gain: f64 = labels
            .iter()
            .map(|&(_, s)| f64::from(s) * f64::from(s))
            .sum();
        let distortion = (total_energy - gain) / n as f64;
        history.push(distortion);
        let report = Progress {
            iteration: it + 1,
            max_iterations: iterations,
            evaluations: it + 1,
            cost: distortion,
            grad_norm: 0.0,
        };
        observer.iteration(STAGE, &report);
        let atoms: Vec<usize> = labels.iter().map(|l| l.0).collect();
        if atoms == previous {
            stop = StopReason::NoProgress;
            break;
        }
        update(x, &labels, &mut d, rng);
        previous = atoms;
    }
    let optimization = OptimReport {
        iterations: history.len(),
        evaluations: history.len(),
        initial_cost: history[0],
        final_cost: *history.last().unwrap_or(&history[0]),
        stop,
        history,
    };
    let report = StageReport {
        stage: STAGE.into(),
        optimizer: "spherical k-means".into(),
        optimization,
        seconds: clock.elapsed().as_secs_f64(),
    };
    observer.stage_end(STAGE, &report);
    Ok((d.mapv(|v| v as f32), report))
}

/// D ← Σ sᵢ xᵢ (per atom, in f64, in the patches' order) + D, normalized; an atom no patch
/// chose becomes a random patch, normalized (drawn in the order of the atoms).
fn update(x: ArrayView2<f32>, labels: &[(usize, f32)], d: &mut Array2<f64>, rng: &mut impl Rng) {
    let mut counts = vec![0usize; d.nrows()];
    for (row, &(atom, s)) in x.axis_iter(Axis(0)).zip(labels) {
        let mut target = d.row_mut(atom);
        let s = f64::from(s);
        target
            .iter_mut()
            .zip(row)
            .for_each(|(t, &v)| *t += s * f64::from(v));
        counts[atom] += 1;
    }
    for (atom, &c) in counts.iter().enumerate() {
        if c == 0 {
            let i = rng.random_range(0..x.nrows());
            d.row_mut(atom).assign(&unit_patch(x, i));
        }
    }
    normalize_rows(d);
}

/// `k` rows of `x` drawn without replacement, each normalized.  (k, dim)
pub fn random_patches(x: ArrayView2<f32>, k: usize, rng: &mut impl Rng) -> Result<Array2<f32>> {
    check_sizes(x, k)?;
    let picked = rand::seq::index::sample(rng, x.nrows(), k);
    let mut d = Array2::zeros((k, x.ncols()));
    for (mut row, i) in d.axis_iter_mut(Axis(0)).zip(picked.iter()) {
        row.assign(&unit_patch(x, i));
    }
    Ok(d.mapv(|v: f64| v as f32))
}

/// At least as many patches as atoms, and at least one of each.
fn check_sizes(x: ArrayView2<f32>, k: usize) -> Result<()> {
    if k == 0 || x.nrows() < k || x.ncols() == 0 {
        return Err(Error::InvalidParameter(format!(
            "features: a dictionary of {k} atoms needs at least as many patches, got {}",
            x.nrows()
        )));
    }
    Ok(())
}

/// Standard normal draws by Box–Muller from the RNG passed in (no extra dependency).
mod rand_distr_free {
    use rand::Rng;
    pub fn standard_normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::train::Silent;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `per` noisy points around each of the first `clusters` basis vectors of R^dim, with
    /// random gains in [0.5, 2] and random signs (gain-shape clusters), rows shuffled.
    fn clusters(clusters: usize, dim: usize, per: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
        let mut x = Array2::zeros((clusters * per, dim));
        for (i, mut row) in x.axis_iter_mut(Axis(0)).enumerate() {
            let c = (i * 7919) % clusters; // interleaved, not in blocks
            let gain =
                rng.random_range(0.5f32..2.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
            for v in row.iter_mut() {
                *v = rng.random_range(-0.05f32..0.05) * gain;
            }
            row[c] += gain;
        }
        x
    }

    /// The plain reference of [`spherical_kmeans`]: the same steps with S = X Dᵀ in f64, row
    /// by row, no blocks, no threads.
    fn kmeans_reference(
        x: ArrayView2<f32>,
        k: usize,
        iterations: usize,
        rng: &mut ChaCha8Rng,
    ) -> Array2<f64> {
        let mut d = Array2::from_shape_simple_fn((k, x.ncols()), || standard_normal(rng));
        normalize_rows(&mut d);
        let mut previous: Vec<usize> = Vec::new();
        for _ in 0..iterations {
            let labels: Vec<(usize, f32)> = x
                .axis_iter(Axis(0))
                .map(|r| {
                    let s = d.dot(&r.mapv(f64::from));
                    let mut best = (0usize, s[0]);
                    for (j, &v) in s.iter().enumerate().skip(1) {
                        if v.abs() > best.1.abs() {
                            best = (j, v);
                        }
                    }
                    (best.0, best.1 as f32)
                })
                .collect();
            let atoms: Vec<usize> = labels.iter().map(|l| l.0).collect();
            if atoms == previous {
                break;
            }
            update(x, &labels, &mut d, rng);
            previous = atoms;
        }
        d
    }

    #[test]
    fn kmeans_finds_well_separated_gain_shape_clusters() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let x = clusters(6, 10, 300, &mut rng);
        let (d, report) = spherical_kmeans(x.view(), 6, 30, &mut rng, &mut Silent).unwrap();
        // Every atom is one cluster's direction, up to sign: |cos| > 0.99 with a basis
        // vector (the noise, ±0.05 on 9 other coordinates, tilts a mean by far less), and
        // the six atoms cover the six clusters.
        let mut found: Vec<usize> = d
            .axis_iter(Axis(0))
            .map(|row| {
                let (c, v) = row
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                    .unwrap();
                assert!(v.abs() > 0.99, "atom {row} is no cluster's direction");
                assert!((row.dot(&row) - 1.0).abs() < 1e-5, "atoms have unit norm");
                c
            })
            .collect();
        found.sort();
        assert_eq!(found, (0..6).collect::<Vec<_>>());
        // The distortion never rises (each step is a block-coordinate descent), and the
        // loop stopped because the assignments stopped changing.
        let h = &report.optimization.history;
        assert!(h.windows(2).all(|w| w[1] <= w[0] + 1e-9), "{h:?}");
        assert_eq!(report.optimization.stop, StopReason::NoProgress);
    }

    #[test]
    fn kmeans_agrees_with_its_serial_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let x = clusters(5, 12, 400, &mut rng);
        let seed_rng = ChaCha8Rng::seed_from_u64(99);
        let (d, _) = spherical_kmeans(x.view(), 8, 15, &mut seed_rng.clone(), &mut Silent).unwrap();
        let want = kmeans_reference(x.view(), 8, 15, &mut seed_rng.clone());
        let diff = d
            .iter()
            .zip(&want)
            .map(|(a, b)| (f64::from(*a) - b).abs())
            .fold(0.0, f64::max);
        assert!(
            diff < 1e-5,
            "the f32 GEMM path is {diff} from the reference"
        );
    }

    #[test]
    fn dictionaries_have_the_same_bits_at_any_thread_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        // More patches than one GEMM block, so that blocks and threads both vary.
        let x = Array2::from_shape_simple_fn((KMEANS_BLOCK + 1000, 27), || {
            rng.random_range(-1.0f32..1.0)
        });
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut r = ChaCha8Rng::seed_from_u64(5);
                let (d, _) = spherical_kmeans(x.view(), 40, 4, &mut r, &mut Silent).unwrap();
                (d, random_patches(x.view(), 40, &mut r).unwrap())
            })
        };
        let one = run(1);
        for t in [2, 3] {
            assert_eq!(run(t), one, "{t} threads");
        }
    }

    #[test]
    fn empty_atoms_are_reseeded_and_random_patches_are_unit_rows_of_x() {
        // Two clusters and five atoms: at least three atoms lose every patch and are
        // re-seeded with (normalized) patches; all stay at unit norm.
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let x = clusters(2, 6, 100, &mut rng);
        let (d, _) = spherical_kmeans(x.view(), 5, 3, &mut rng, &mut Silent).unwrap();
        for row in d.rows() {
            assert!((row.dot(&row) - 1.0).abs() < 1e-5);
        }
        let p = random_patches(x.view(), 4, &mut rng).unwrap();
        for row in p.rows() {
            let is_patch = x.rows().into_iter().any(|r| {
                let n = r.dot(&r).sqrt();
                r.iter().zip(row).all(|(a, b)| (a / n - b).abs() < 1e-6)
            });
            assert!(is_patch && (row.dot(&row) - 1.0).abs() < 1e-5);
        }
        let err = random_patches(x.view(), 201, &mut rng).unwrap_err();
        assert!(err.to_string().contains("at least as many patches"));
    }
}
