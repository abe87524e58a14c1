//! GFLOP/s of `bidirnet::kernels::gemm::sgemm` at 2048³ and at the five GEMMs of the 2500→300
//! auto-encoder on N = 2018, each as a share of a register-only FMA peak measured in the same
//! run (the machine is shared and drifts, so only ratios of one run are honest).
//!
//! `cargo run --release --example gemm_bench [threads] [reps]`
//!
//! Each case runs `reps` times; the best (min time) and the median are reported.
//! `GEMM_BENCH_ONLY=<substring>` keeps only the shapes whose name contains it;
//! `GEMM_BENCH_MM=1` also times ndarray's `general_mat_mul` (matrixmultiply), alternating
//! with ours. matrixmultiply sizes its own thread pool once, from `MATMUL_NUM_THREADS`, which
//! this program sets from `threads` before its first GEMM.

use bidirnet::kernels::gemm::sgemm;
use ndarray::{linalg::general_mat_mul, Array2, ArrayView2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
    Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.0f32..1.0))
}

fn time<F: FnMut()>(mut f: F) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// (min, median) of a set of times.
fn min_median(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[0], t[t.len() / 2])
}

/// A register-only FMA loop: 24 independent zmm accumulator chains (covering the 4-cycle
/// latency on the two 512-bit FMA ports), no memory traffic. Returns flops done.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop(iters: usize) -> f64 {
    use std::arch::x86_64::*;
    let mut acc = [_mm512_setzero_ps(); 24];
    let x = _mm512_set1_ps(std::hint::black_box(0.999));
    let y = _mm512_set1_ps(std::hint::black_box(1e-3));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, x, y);
        }
    }
    std::hint::black_box(acc);
    (iters * 24 * 32) as f64
}

/// f32 FMA peak in GFLOP/s of the current rayon pool: every worker runs the loop at once.
fn fma_peak() -> f64 {
    if !bidirnet::kernels::gemm::avx512_available() {
        return f64::NAN;
    }
    let iters = 20_000_000;
    let t = Instant::now();
    // SAFETY: AVX-512F is available (checked above).
    let flops: f64 = rayon::broadcast(|_| unsafe { fma_loop(iters) })
        .iter()
        .sum();
    flops / t.elapsed().as_secs_f64() * 1e-9
}

/// The best of a few FMA peak runs (the peak is a ceiling: its best is its truest value).
fn best_fma_peak() -> f64 {
    (0..3).map(|_| fma_peak()).fold(0.0, f64::max)
}

fn main() {
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let (threads, reps) = (arg(1, 2), arg(2, 5));
    std::env::set_var("MATMUL_NUM_THREADS", threads.to_string());
    let with_mm = std::env::var("GEMM_BENCH_MM").is_ok_and(|v| v == "1");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (nn, v, h) = (2018, 2500, 300);
    let s = random(2048, 2048, &mut rng);
    let s2 = random(2048, 2048, &mut rng);
    let x = random(nn, v, &mut rng);
    let w1 = random(h, v, &mut rng);
    let w2 = random(v, h, &mut rng);
    let a2 = random(nn, h, &mut rng);
    let d3 = random(nn, v, &mut rng);
    let d2 = random(nn, h, &mut rng);
    let cases: Vec<(&str, ArrayView2<f32>, ArrayView2<f32>)> = vec![
        ("2048^3", s.view(), s2.view()),
        ("X.W1t   2018x2500.2500x300", x.view(), w1.t()),
        ("a2.W2t  2018x300.300x2500", a2.view(), w2.t()),
        ("d3t.a2  2500x2018.2018x300", d3.t(), a2.view()),
        ("d3.W2   2018x2500.2500x300", d3.view(), w2.view()),
        ("d2t.X   300x2018.2018x2500", d2.t(), x.view()),
    ];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let peak = best_fma_peak();
        println!(
            "threads {threads}; reps {reps}; avx512 path: {}; GFLOP/s best / median",
            bidirnet::kernels::gemm::avx512_available()
        );
        println!("threads {threads}  {:28} {peak:6.1}  (100%)", "f32 FMA peak (registers)");
        let (mut tot_ours, mut tot_mm) = (0.0, 0.0);
        let only = std::env::var("GEMM_BENCH_ONLY").unwrap_or_default();
        for (name, a, b) in cases.iter().filter(|c| c.0.contains(only.as_str())) {
            let mut c = Array2::<f32>::zeros((a.nrows(), b.ncols()));
            let flops = 2.0 * (a.nrows() * a.ncols() * b.ncols()) as f64 * 1e-9;
            let (mut t_ours, mut t_mm) = (Vec::new(), Vec::new());
            for _ in 0..reps {
                t_ours.push(time(|| sgemm(1.0, *a, *b, 0.0, &mut c.view_mut())));
                if with_mm {
                    t_mm.push(time(|| {
                        general_mat_mul(1.0, a, b, 0.0, &mut c.view_mut())
                    }));
                }
            }
            let (best, med) = min_median(t_ours);
            if *name != "2048^3" {
                tot_ours += best;
            }
            print!(
                "threads {threads}  {name:28} {:6.1} / {:6.1}  ({:.0}% / {:.0}% of peak)",
                flops / best,
                flops / med,
                100.0 * flops / best / peak,
                100.0 * flops / med / peak
            );
            if with_mm {
                let (best_mm, _) = min_median(t_mm);
                if *name != "2048^3" {
                    tot_mm += best_mm;
                }
                print!("  matrixmultiply {:6.1}", flops / best_mm);
            }
            println!();
        }
        if tot_ours > 0.0 && only.is_empty() {
            let f5 = 2.0 * (nn * v * h) as f64 * 5.0 * 1e-9;
            print!(
                "threads {threads}  {:28} {:6.1}           ({:.0}% of peak)",
                "five workload GEMMs (sum)",
                f5 / tot_ours,
                100.0 * f5 / tot_ours / peak
            );
            if with_mm {
                print!("  matrixmultiply {:6.1}", f5 / tot_mm);
            }
            println!();
        }
        println!(
            "threads {threads}  {:28} {:6.1}  (again, after the GEMMs)",
            "f32 FMA peak (registers)",
            best_fma_peak()
        );
    });
}
