//! GFLOP/s of `bidirnet::kernels::gemm::sgemm` vs ndarray's `general_mat_mul` (matrixmultiply), at
//! 2048³ and at the five GEMMs of the 2500→300 auto-encoder on N = 2018, with 1 and 2
//! threads. The two are timed back to back, alternating, `REPS` times; the best of each is
//! reported (the machine is shared, so the best is the least noisy estimate).
//!
//! `cargo run --release --example gemm_bench [threads] [reps]`
//!
//! One thread count per process: matrixmultiply sizes its own thread pool once, from
//! `MATMUL_NUM_THREADS`, which this program sets from `threads` before its first GEMM.
//! `GEMM_BENCH_ONLY=<substring>` keeps only the shapes whose name contains it.

use bidirnet::kernels::gemm::sgemm;
use ndarray::{linalg::general_mat_mul, Array2, ArrayView2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
    Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.0f32..1.0))
}

fn best<F: FnMut()>(mut f: F) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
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
    println!(
        "avx512 path: {}; reps {reps}; best-of GFLOP/s",
        bidirnet::kernels::gemm::avx512_available()
    );
    {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (mut tot_ours, mut tot_mm) = (0.0, 0.0);
            let only = std::env::var("GEMM_BENCH_ONLY").unwrap_or_default();
            for (name, a, b) in cases.iter().filter(|c| c.0.contains(only.as_str())) {
                let mut c = Array2::<f32>::zeros((a.nrows(), b.ncols()));
                let flops = 2.0 * (a.nrows() * a.ncols() * b.ncols()) as f64;
                let (mut t_ours, mut t_mm) = (f64::INFINITY, f64::INFINITY);
                for _ in 0..reps {
                    t_ours = t_ours.min(best(|| sgemm(1.0, *a, *b, 0.0, &mut c.view_mut())));
                    t_mm = t_mm.min(best(|| general_mat_mul(1.0, a, b, 0.0, &mut c.view_mut())));
                }
                if *name != "2048^3" {
                    tot_ours += t_ours;
                    tot_mm += t_mm;
                }
                println!(
                    "threads {threads}  {name:28} ours {:6.1}  matrixmultiply {:6.1}  ratio {:.2}",
                    flops / t_ours * 1e-9,
                    flops / t_mm * 1e-9,
                    t_mm / t_ours
                );
            }
            let f5 = 2.0 * (nn * v * h) as f64 * 5.0;
            if tot_ours == 0.0 {
                return; // the filter kept none of the five workload shapes
            }
            println!(
                "threads {threads}  {:28} ours {:6.1}  matrixmultiply {:6.1}  ratio {:.2}",
                "five workload GEMMs (sum)",
                f5 / tot_ours * 1e-9,
                f5 / tot_mm * 1e-9,
                tot_mm / tot_ours
            );
        });
    }
}
