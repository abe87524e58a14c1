//! GEMM speed against the machine's own peaks, measured in one run: a register-only f32 FMA
//! loop (zmm on the AVX-512 path, ymm on the AVX2 one) and a register-only AMX `tdpbf16ps`
//! loop, then `sgemm` (on the path `kernel_path()` names, `BIDIRNET_KERNELS` to force one) at
//! 2048³, at the five GEMMs of the 2500→300 auto-encoder on N = 2018 and at the CIFAR im2col
//! product (729×108)·(108×1600), once as one call and once as many independent calls from the
//! pool's workers at the same time (each then runs mostly on its own thread, the conv
//! front end's pattern), then the bf16 and bf16x3 GEMMs (`bidirnet::kernels::amx`) at 2048³
//! and on the workload shapes.
//!
//! `cargo run --release --example gemm_bench [threads] [reps]`
//!
//! The machine is shared and its speed drifts within seconds, so every rep is timed between
//! two short runs of the relevant peak loop and its ratio taken to the higher of the two.
//! Rates are also taken in CPU time (`CLOCK_PROCESS_CPUTIME_ID`: flops per CPU-second ×
//! threads), for peaks and GEMMs alike, because other processes preempt a 50 ms GEMM far
//! more than a 10 ms peak loop; the % of peak is on that basis. A line shows wall-clock and
//! on-CPU GFLOP/s (best / median over `reps`) and the per-rep % of peak (max / median /
//! min). Rayon workers that spin while waiting count as CPU time: that cost is the GEMM's. bf16x3 does three bf16 products per f32 product: its GFLOP/s count the f32
//! product's 2·m·n·k flops, its % is against a third of the AMX peak.
//!
//! `GEMM_BENCH_ONLY=<substring>` keeps only the lines whose name contains it;
//! `GEMM_BENCH_MM=1` also times ndarray's `general_mat_mul` (matrixmultiply), which sizes its
//! own thread pool once from `MATMUL_NUM_THREADS` (set here from `threads`).

use bidirnet::kernels::amx::{amx_available, gemm_bf16, gemm_bf16_packed, AmxPackedB};
use bidirnet::kernels::dispatch::{selected, KernelPath};
use bidirnet::kernels::gemm::{kernel_path, sgemm};
use bidirnet::kernels::precision::Precision;
use ndarray::{linalg::general_mat_mul, Array2, ArrayView2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
    Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.0f32..1.0))
}

/// (min, median, max) of a set of values.
fn spread(mut t: Vec<f64>) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[0], t[t.len() / 2], t[t.len() - 1])
}

/// A register-only FMA loop: 24 independent zmm accumulator chains (covering the 4-cycle
/// latency on the two 512-bit FMA ports), no memory traffic. Returns the flops done.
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

/// The AVX2 peak loop: 12 independent ymm accumulator chains (as `fma_avx2.c`: 2 FMA pipes ×
/// 4-cycle latency needs ≥ 8), no memory traffic. Returns the flops done.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2(iters: usize) -> f64 {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_setzero_ps(); 12];
    let x = _mm256_set1_ps(std::hint::black_box(0.999));
    let y = _mm256_set1_ps(std::hint::black_box(1e-3));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm256_fmadd_ps(*a, x, y);
        }
    }
    std::hint::black_box(acc);
    (iters * 12 * 16) as f64
}

/// The `ldtilecfg` operand: palette 1, eight tiles of 16 rows × 64 bytes.
#[repr(C, align(64))]
#[cfg(target_arch = "x86_64")]
struct TileConfig([u8; 64]);

/// A register-only `tdpbf16ps` loop: six independent 16×16 accumulator tiles fed by two
/// tiles that never change, loaded once with ordinary bf16 values (not left all zero, so
/// the peak is not a special case). Returns the flops done (16·16·32·2 per instruction).
///
/// # Safety
/// AMX must be available ([`amx_available`] requested the tile state).
#[cfg(target_arch = "x86_64")]
unsafe fn tdp_loop(iters: usize) -> f64 {
    let mut cfg = TileConfig([0; 64]);
    cfg.0[0] = 1;
    for t in 0..8 {
        cfg.0[16 + 2 * t] = 64;
        cfg.0[48 + t] = 16;
    }
    // bf16 pairs of values in [-0.6, 0.6) (0x3f80 is 1.0; the mantissa bits vary).
    let data: Vec<u32> = (0..256u32)
        .map(|i| {
            let h = (0x3e00 + (i * 37 % 256)) | ((i & 1) << 15);
            h | h << 16
        })
        .collect();
    // SAFETY: a valid palette-1 configuration; the two loads read 16 rows of 64 bytes from
    // `data` (1 KiB); the loop touches only tile registers.
    std::arch::asm!(
        "ldtilecfg [{cfg}]",
        "tileloadd tmm6, [{d} + {s}*1]",
        "tileloadd tmm7, [{d} + {s}*1]",
        "2:",
        "tdpbf16ps tmm0, tmm6, tmm7",
        "tdpbf16ps tmm1, tmm6, tmm7",
        "tdpbf16ps tmm2, tmm6, tmm7",
        "tdpbf16ps tmm3, tmm6, tmm7",
        "tdpbf16ps tmm4, tmm6, tmm7",
        "tdpbf16ps tmm5, tmm6, tmm7",
        "dec {n}",
        "jnz 2b",
        "tilerelease",
        cfg = in(reg) &cfg,
        d = in(reg) data.as_ptr(),
        s = in(reg) 64usize,
        n = inout(reg) iters => _,
        options(nostack)
    );
    (iters * 6 * 16 * 16 * 32 * 2) as f64
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn fma_loop(_: usize) -> f64 {
    f64::NAN
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn fma_loop_avx2(_: usize) -> f64 {
    f64::NAN
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn tdp_loop(_: usize) -> f64 {
    f64::NAN
}

/// CPU seconds used so far by the whole process (all threads): `clock_gettime(
/// CLOCK_PROCESS_CPUTIME_ID)`. On a machine shared with other work a long GEMM is preempted
/// more often than a short peak loop; its CPU time counts only the time it ran.
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn cpu_seconds() -> f64 {
    const SYS_CLOCK_GETTIME: isize = 228;
    const CLOCK_PROCESS_CPUTIME_ID: usize = 2;
    let mut ts = [0i64; 2]; // struct timespec { tv_sec, tv_nsec }
    let ret: isize;
    // SAFETY: the syscall writes one `timespec` (two i64) into `ts`; it clobbers rcx, r11.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_CLOCK_GETTIME => ret,
            in("rdi") CLOCK_PROCESS_CPUTIME_ID,
            in("rsi") ts.as_mut_ptr(),
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack)
        );
    }
    assert_eq!(ret, 0, "clock_gettime failed");
    ts[0] as f64 + ts[1] as f64 * 1e-9
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn cpu_seconds() -> f64 {
    f64::NAN
}

/// Wall and CPU seconds of one call of `f`.
fn timed<F: FnMut()>(mut f: F) -> (f64, f64) {
    let (t, c) = (Instant::now(), cpu_seconds());
    f();
    (t.elapsed().as_secs_f64(), cpu_seconds() - c)
}

/// A peak loop's rate on the current rayon pool (every worker runs it at once), in GFLOP per
/// CPU-second times the thread count: the pool's rate while it runs.
fn peak_of(kernel: fn() -> f64) -> f64 {
    let mut flops = 0.0;
    let (_, cpu) = timed(|| flops = rayon::broadcast(|_| kernel()).iter().sum());
    flops / cpu * rayon::current_num_threads() as f64 * 1e-9
}

fn fma_peak() -> f64 {
    // SAFETY: the loop of the selected path, which the CPU runs (checked in `main`).
    match selected() {
        KernelPath::Avx512 => peak_of(|| unsafe { fma_loop(4_000_000) }),
        _ => peak_of(|| unsafe { fma_loop_avx2(4_000_000) }),
    }
}

fn amx_peak() -> f64 {
    // SAFETY: only called when AMX is available (checked in `main`).
    peak_of(|| unsafe { tdp_loop(100_000) })
}

/// The best of ten peak runs (a peak is a ceiling: its best is its truest value).
fn best_of(peak: fn() -> f64) -> f64 {
    (0..10).map(|_| peak()).fold(0.0, f64::max)
}

/// Times `run` `reps` times, each between two runs of `peak` (scaled by `share`: the part of
/// the peak the product can use), and prints one line: wall-clock GFLOP/s (best / median),
/// the on-CPU rate (flops per CPU-second × threads, best / median) and its per-rep ratio to
/// the higher of the two neighbouring peaks (max / median / min).
fn report<F: FnMut()>(
    name: &str,
    gflop: f64,
    peak: fn() -> f64,
    share: f64,
    reps: usize,
    mut run: F,
) {
    let threads = rayon::current_num_threads() as f64;
    let (mut wall, mut oncpu, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps {
        let before = peak();
        let (w, c) = timed(&mut run);
        let after = peak();
        let rate = gflop / c * threads;
        ratios.push(rate / (share * before.max(after)));
        wall.push(gflop / w);
        oncpu.push(rate);
    }
    let ((_, w_med, w_best), (_, c_med, c_best)) = (spread(wall), spread(oncpu));
    let (lo, mid, hi) = spread(ratios);
    println!(
        "{name:36} wall {w_best:6.0} / {w_med:6.0}  on-CPU {c_best:6.0} / {c_med:6.0} GFLOP/s  \
         % of peak {:3.0} / {:3.0} / {:3.0}",
        100.0 * hi,
        100.0 * mid,
        100.0 * lo
    );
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
    let only = std::env::var("GEMM_BENCH_ONLY").unwrap_or_default();
    let keep = |name: &str| name.contains(only.as_str());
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
    let (col, wc) = (random(729, 108, &mut rng), random(108, 1600, &mut rng));
    let cases: Vec<(&str, ArrayView2<f32>, ArrayView2<f32>)> = vec![
        ("2048^3", s.view(), s2.view()),
        ("X.W1t  2018x2500.2500x300", x.view(), w1.t()),
        ("a2.W2t 2018x300.300x2500", a2.view(), w2.t()),
        ("d3t.a2 2500x2018.2018x300", d3.t(), a2.view()),
        ("d3.W2  2018x2500.2500x300", d3.view(), w2.view()),
        ("d2t.X  300x2018.2018x2500", d2.t(), x.view()),
        ("im2col 729x108.108x1600", col.view(), wc.view()),
    ];
    let gflop = |a: &ArrayView2<f32>, b: &ArrayView2<f32>| {
        2.0 * (a.nrows() * a.ncols() * b.ncols()) as f64 * 1e-9
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        println!(
            "threads {threads}; reps {reps}; GFLOP/s best / median; % of peak per rep max / median / min"
        );
        println!("f32 GEMM path: {}", kernel_path());
        if selected() == KernelPath::Scalar {
            println!("portable kernels: no register peak to compare with");
            return;
        }
        println!("{:36} {:7.1} GFLOP/s", "f32 FMA peak (registers)", best_of(fma_peak));
        for (name, a, b) in cases.iter().filter(|c| keep(&format!("f32 {}", c.0))) {
            let mut c = Array2::<f32>::zeros((a.nrows(), b.ncols()));
            report(&format!("f32 {name}"), gflop(a, b), fma_peak, 1.0, reps, || {
                sgemm(1.0, *a, *b, 0.0, &mut c.view_mut())
            });
            if with_mm {
                report(&format!("  matrixmultiply {name}"), gflop(a, b), fma_peak, 1.0, reps, || {
                    general_mat_mul(1.0, a, b, 0.0, &mut c.view_mut())
                });
            }
        }
        if keep("f32 im2col x many") {
            // 4 independent products per worker, all started at once from inside the pool.
            let calls = 4 * threads;
            let mut cs = vec![Array2::<f32>::zeros((729, 1600)); calls];
            let flops = calls as f64 * gflop(&col.view(), &wc.view());
            report(&format!("f32 im2col x {calls} concurrent"), flops, fma_peak, 1.0, reps, || {
                use rayon::prelude::*;
                cs.par_iter_mut()
                    .for_each(|c| sgemm(1.0, col.view(), wc.view(), 0.0, &mut c.view_mut()));
            });
        }
        if !amx_available() {
            println!("no AMX here (CPU or kernel): the bf16 GEMMs are not timed");
            return;
        }
        println!("{:36} {:7.1} GFLOP/s", "AMX bf16 peak (registers)", best_of(amx_peak));
        for p in [Precision::Bf16, Precision::Bf16x3] {
            let share = if p == Precision::Bf16 { 1.0 } else { 1.0 / 3.0 };
            for (name, a, b) in cases.iter().filter(|c| keep(&format!("{p} {}", c.0))) {
                let mut c = Array2::<f32>::zeros((a.nrows(), b.ncols()));
                report(&format!("{p} {name}"), gflop(a, b), amx_peak, share, reps, || {
                    gemm_bf16(p, 1.0, *a, *b, 0.0, &mut c.view_mut())
                });
                let packed = AmxPackedB::new(*b, p);
                report(&format!("{p} {name} (B packed)"), gflop(a, b), amx_peak, share, reps, || {
                    gemm_bf16_packed(1.0, *a, &packed, 0.0, &mut c.view_mut())
                });
            }
        }
        println!("{:36} {:7.1} GFLOP/s", "AMX bf16 peak (again)", best_of(amx_peak));
        println!("{:36} {:7.1} GFLOP/s", "f32 FMA peak (again)", best_of(fma_peak));
    });
}
