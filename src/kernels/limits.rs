//! The machine's limits, measured in process in a fraction of a second, so that a run can set
//! each stage's time against what the machine allows (the roofline of Williams, Waterman &
//! Patterson, "Roofline: an insightful visual performance model", CACM 2009):
//!
//! ```text
//! limit_seconds = max(flops / peak,  bytes / bandwidth)
//! ```
//!
//! - **peak** (GFLOP/s): f32 fused multiply-adds from registers only, on every thread of the
//!   pool at once: 12 independent accumulators (enough to cover the FMA latency of two FMA
//!   units), `acc ← acc·a + b`, each lane of each FMA counted as 2 flops. The vector width is
//!   that of the kernels' path ([`super::dispatch`]): zmm on AVX-512, ymm on AVX2 + FMA, and
//!   otherwise plain multiply and add on `[f32; 8]` rows (what the compiler vectorizes).
//!   The method of `fma_avx2.c` in `peers/limits`, in Rust.
//! - **bandwidth** (GB/s): the STREAM triad aᵢ = bᵢ + s·cᵢ (McCalpin, "Memory bandwidth and
//!   machine balance in current high performance computers", IEEE TCCA newsletter, 1995) over
//!   three f32 arrays of [`triad_len`] values each (together several times the last-level
//!   cache), one contiguous share per thread, counted as 12 bytes per element (two reads and
//!   one write; the write-allocate read is not counted, STREAM's convention).
//!
//! Each figure is the best of [`REPEATS`] timed runs after one warm-up, and is taken two
//! ways: per CPU-second of each thread (`CLOCK_THREAD_CPUTIME_ID`), summed over the threads,
//! which is the machine's limit with the run's cores to itself however loaded it is (the
//! limit the stages are held to); and per wall-clock second, what the run got at that moment
//! on a machine shared with other work. Nothing here changes any result of the run.

use super::dispatch::{selected, KernelPath};
use serde::Serialize;
use std::hint::black_box;
use std::time::Instant;

/// Timed runs of each measurement (after one warm-up); the best counts.
pub const REPEATS: usize = 3;

/// Independent accumulators of the FMA loop.
const ACCUMULATORS: usize = 12;

/// Iterations of the FMA loop per thread and run on the vector paths: 12 FMAs each, about
/// 20 ms at 2 FMAs per cycle and 3 GHz (the portable loop runs an eighth of them).
const FMA_ITERATIONS: usize = 10_000_000;

/// Iterations of the path's loop per thread and run.
fn iterations(path: KernelPath) -> usize {
    match path {
        KernelPath::Scalar => FMA_ITERATIONS / 8,
        KernelPath::Avx2 | KernelPath::Avx512 => FMA_ITERATIONS,
    }
}

/// What the machine allows, measured on the threads of the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MachineLimits {
    /// f32 FMA peak over `threads` threads, GFLOP/s (per CPU-second, summed over threads).
    pub peak_gflops: f64,
    /// Triad bandwidth over `threads` threads, GB/s (10⁹ bytes per second; per CPU-second,
    /// summed over threads); `None` when its buffers do not fit the memory limit.
    pub bandwidth_gbs: Option<f64>,
    /// The FMA peak per wall-clock second: below `peak_gflops` when other work holds cores.
    pub peak_gflops_wall: f64,
    /// The triad bandwidth per wall-clock second.
    pub bandwidth_gbs_wall: Option<f64>,
    /// The threads both ran on (the rayon pool's).
    pub threads: usize,
    /// The vector path of the FMA loop: `avx512`, `avx2` or `scalar`.
    pub path: &'static str,
    /// The CPU's `model name` in `/proc/cpuinfo` ("unknown" where there is none).
    pub cpu: String,
}

/// Measures the peak and the bandwidth on the current rayon pool (a few tenths of a second).
pub fn measure() -> MachineLimits {
    let path = selected();
    let peak = fma_peak_gflops(path);
    let bandwidth = triad_gbs(triad_len());
    MachineLimits {
        peak_gflops: peak.cpu,
        bandwidth_gbs: bandwidth.map(|b| b.cpu),
        peak_gflops_wall: peak.wall,
        bandwidth_gbs_wall: bandwidth.map(|b| b.wall),
        threads: rayon::current_num_threads(),
        path: path.name(),
        cpu: cpu_model(),
    }
}

/// The `model name` of the first CPU in `/proc/cpuinfo`, or "unknown".
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// A rate taken per CPU-second of each thread (summed) and per wall-clock second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rate {
    pub cpu: f64,
    pub wall: f64,
}

/// The CPU seconds the calling thread has run, where the system says.
fn thread_cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    return cpu_clock(libc::CLOCK_THREAD_CPUTIME_ID);
    #[cfg(not(unix))]
    None
}

/// The CPU seconds every thread of the process has run together, where the system says.
pub fn process_cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    return cpu_clock(libc::CLOCK_PROCESS_CPUTIME_ID);
    #[cfg(not(unix))]
    None
}

/// `clock_gettime(clock)` in seconds.
#[cfg(unix)]
fn cpu_clock(clock: libc::clockid_t) -> Option<f64> {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec for the call to fill.
    let ok = unsafe { libc::clock_gettime(clock, &mut t) } == 0;
    ok.then_some(t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9)
}

/// `run(i)` on every thread i of the pool at once, each doing `units(i)` of work: the best of
/// [`REPEATS`] runs (after a warm-up) of Σᵢ units(i) / (thread i's CPU seconds, or its own
/// wall-clock seconds where CPU time is not known) and of Σᵢ units(i) / wall seconds.
fn rate_on_every_thread(units: impl Fn(usize) -> f64 + Sync, run: impl Fn(usize) + Sync) -> Rate {
    let once = || {
        let clock = Instant::now();
        let per_thread: Vec<(f64, f64)> = rayon::broadcast(|ctx| {
            let (cpu0, wall0) = (thread_cpu_seconds(), Instant::now());
            run(ctx.index());
            let wall = wall0.elapsed().as_secs_f64();
            let seconds = match (cpu0, thread_cpu_seconds()) {
                (Some(a), Some(b)) if b > a => b - a,
                _ => wall,
            };
            (units(ctx.index()), seconds)
        });
        let wall = clock.elapsed().as_secs_f64();
        Rate {
            cpu: per_thread
                .iter()
                .filter(|&&(_, s)| s > 0.0)
                .map(|&(u, s)| u / s)
                .sum(),
            wall: per_thread.iter().map(|&(u, _)| u).sum::<f64>() / wall,
        }
    };
    once();
    (0..REPEATS).map(|_| once()).fold(
        Rate {
            cpu: 0.0,
            wall: 0.0,
        },
        |best, r| Rate {
            cpu: best.cpu.max(r.cpu),
            wall: best.wall.max(r.wall),
        },
    )
}

/// GFLOP/s of the FMA loop on every thread of the pool at once.
fn fma_peak_gflops(path: KernelPath) -> Rate {
    let n = iterations(path);
    let flops = (n * ACCUMULATORS * 2 * lanes(path)) as f64;
    let r = rate_on_every_thread(
        |_| flops,
        |_| {
            black_box(fma_loop(path, black_box(n)));
        },
    );
    Rate {
        cpu: r.cpu / 1e9,
        wall: r.wall / 1e9,
    }
}

/// f32 lanes of one FMA (or multiply-add) of the path's loop.
fn lanes(path: KernelPath) -> usize {
    match path {
        KernelPath::Avx512 => 16,
        KernelPath::Avx2 | KernelPath::Scalar => 8,
    }
}

/// `n` iterations of 12 independent multiply-adds on the path's vectors; returns a sum of
/// the accumulators (so that nothing is optimized away).
fn fma_loop(path: KernelPath, n: usize) -> f32 {
    #[cfg(target_arch = "x86_64")]
    match path {
        // SAFETY: `selected()` only returns a path the CPU supports.
        KernelPath::Avx512 => return unsafe { fma_loop_avx512(n) },
        KernelPath::Avx2 => return unsafe { fma_loop_avx2(n) },
        KernelPath::Scalar => {}
    }
    let _ = path;
    fma_loop_portable(n)
}

/// The coefficients of `acc ← acc·a + b`: the accumulators converge to b/(1 − a) = 1, never
/// subnormal or infinite; read through `black_box` so that the compiler cannot fold them.
fn coefficients() -> (f32, f32) {
    (black_box(0.5), black_box(0.5))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2(n: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = coefficients();
    let (va, vb) = (_mm256_set1_ps(a), _mm256_set1_ps(b));
    let mut acc = [_mm256_setzero_ps(); ACCUMULATORS];
    for _ in 0..n {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, va, vb);
        }
    }
    let mut out = [0.0f32; 8];
    let sum = acc
        .iter()
        .fold(_mm256_setzero_ps(), |s, &v| _mm256_add_ps(s, v));
    _mm256_storeu_ps(out.as_mut_ptr(), sum);
    out.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop_avx512(n: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = coefficients();
    let (va, vb) = (_mm512_set1_ps(a), _mm512_set1_ps(b));
    let mut acc = [_mm512_setzero_ps(); ACCUMULATORS];
    for _ in 0..n {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, va, vb);
        }
    }
    let sum = acc
        .iter()
        .fold(_mm512_setzero_ps(), |s, &v| _mm512_add_ps(s, v));
    _mm512_reduce_add_ps(sum)
}

/// The portable loop: multiply and add (no `mul_add`, which is a library call without FMA
/// hardware) on 12 rows of 8 lanes, as one flat array the compiler vectorizes.
fn fma_loop_portable(n: usize) -> f32 {
    let (a, b) = coefficients();
    let mut acc = [0.0f32; ACCUMULATORS * 8];
    for _ in 0..n {
        for v in acc.iter_mut() {
            *v = *v * a + b;
        }
    }
    acc.iter().sum()
}

/// Bytes of the last-level cache (`/sys/devices/system/cpu/cpu0/cache/index*/size`, the
/// largest), if the system says.
fn last_level_cache_bytes() -> Option<usize> {
    let dir = std::fs::read_dir("/sys/devices/system/cpu/cpu0/cache").ok()?;
    dir.filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("size")).ok())
        .filter_map(|s| parse_cache_size(s.trim()))
        .max()
}

/// "32768K", "1M" or "512" (bytes) as bytes.
fn parse_cache_size(s: &str) -> Option<usize> {
    let (digits, scale) = match s.chars().last()? {
        'K' => (&s[..s.len() - 1], 1 << 10),
        'M' => (&s[..s.len() - 1], 1 << 20),
        'G' => (&s[..s.len() - 1], 1 << 30),
        _ => (s, 1),
    };
    digits.parse::<usize>().ok()?.checked_mul(scale)
}

/// f32 values of each triad array: twice the last-level cache (32 MiB where it is not
/// known), at least 16 MiB and at most 256 MiB; the three arrays hold six times the cache.
pub fn triad_len() -> usize {
    let cache = last_level_cache_bytes().unwrap_or(32 << 20);
    (2 * cache).clamp(16 << 20, 256 << 20) / std::mem::size_of::<f32>()
}

/// GB/s of the triad over three arrays of `len` f32 on the pool's threads (thread i on the
/// i-th share), or `None` when they do not fit the memory limit or cannot be allocated.
pub fn triad_gbs(len: usize) -> Option<Rate> {
    let bytes = 3 * len * std::mem::size_of::<f32>();
    crate::io::check_memory("the bandwidth measurement", bytes as u64).ok()?;
    let threads = rayon::current_num_threads();
    let share = len.div_ceil(threads).max(1);
    let mut a = crate::io::try_zeroed::<f32>("the triad", len).ok()?;
    let mut b = crate::io::try_zeroed::<f32>("the triad", len).ok()?;
    let mut c = crate::io::try_zeroed::<f32>("the triad", len).ok()?;
    // Each thread's share behind a lock it alone takes; first touched by that thread.
    let shares: Vec<std::sync::Mutex<Share<'_>>> = a
        .chunks_mut(share)
        .zip(b.chunks_mut(share))
        .zip(c.chunks_mut(share))
        .map(|((a, b), c)| std::sync::Mutex::new((a, b, c)))
        .collect();
    let on_share = |i: usize, f: &dyn Fn(&mut Share<'_>)| {
        if let Some(m) = shares.get(i) {
            f(&mut m.lock().unwrap_or_else(|e| e.into_inner()));
        }
    };
    rayon::broadcast(|ctx| {
        on_share(ctx.index(), &|(a, b, c): &mut Share<'_>| {
            a.fill(0.0);
            b.fill(1.0);
            c.fill(2.0);
        })
    });
    // 12 bytes an element: two reads and a write.
    let share_bytes = |i: usize| (len.saturating_sub(i * share).min(share) * 12) as f64;
    let r = rate_on_every_thread(share_bytes, |i| {
        on_share(i, &|(a, b, c): &mut Share<'_>| {
            triad(a, b, c, black_box(3.0))
        });
    });
    drop(shares);
    black_box(a[len / 3]);
    Some(Rate {
        cpu: r.cpu / 1e9,
        wall: r.wall / 1e9,
    })
}

/// One thread's share of the triad's arrays a, b and c.
type Share<'a> = (&'a mut [f32], &'a mut [f32], &'a mut [f32]);

/// aᵢ = bᵢ + s·cᵢ.
fn triad(a: &mut [f32], b: &[f32], c: &[f32], s: f32) {
    for ((a, &b), &c) in a.iter_mut().zip(b).zip(c) {
        *a = b + s * c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_path_computes_the_same_accumulators() {
        // acc_{n+1} = acc_n/2 + 1/2 from 0: 1 − 2⁻ⁿ, summed over 12·lanes accumulators.
        let want = |lanes: usize| (ACCUMULATORS * lanes) as f32 * (1.0 - 0.5f32.powi(3));
        assert_eq!(fma_loop_portable(3), want(8));
        for path in KernelPath::ALL.into_iter().filter(|p| p.supported()) {
            assert_eq!(fma_loop(path, 3), want(lanes(path)), "{}", path.name());
        }
    }

    #[test]
    fn cache_sizes_parse() {
        assert_eq!(parse_cache_size("32768K"), Some(32 << 20));
        assert_eq!(parse_cache_size("1M"), Some(1 << 20));
        assert_eq!(parse_cache_size("512"), Some(512));
        assert_eq!(parse_cache_size("big"), None);
        assert!(triad_len() * 4 >= 16 << 20);
    }

    #[test]
    fn the_triad_writes_b_plus_s_c_and_a_small_one_measures() {
        let (mut a, b, c) = (vec![0.0; 5], vec![1.0; 5], vec![2.0; 5]);
        triad(&mut a, &b, &c, 3.0);
        assert_eq!(a, vec![7.0; 5]);
        let gbs = triad_gbs(1 << 16).expect("a small triad fits");
        assert!(
            gbs.cpu.is_finite() && gbs.cpu > 0.0 && gbs.wall > 0.0,
            "{gbs:?}"
        );
    }
}
