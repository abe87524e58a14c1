//! The AVX2 + FMA path of [`super`]: packing and a 6 × 16 micro-kernel for CPUs without
//! AVX-512, in the shape of BLIS's Haswell/Zen `sgemm` kernel
//! (`kernels/haswell/3/bli_gemm_haswell_asm_d6x8.c`, `bli_sgemm_haswell_asm_6x16`).
//!
//! `NR = 16` columns are two ymm registers and `MR = 6` rows are broadcast one scalar at a
//! time: 12 ymm accumulators + 2 B vectors + 1 broadcast of the 16 ymm registers. A k step is
//! 12 FMAs (6 cycles on Zen 3's two 256-bit FMA pipes) against 2 vector loads and 6
//! broadcasts, and 12 independent chains cover the 4-cycle FMA latency (≥ 8 needed).
//!
//! Blocking (AMD EPYC Zen 3: L1d 32 KiB, L2 512 KiB per core, L3 32 MiB shared): the A
//! micro-panel (`KC × MR` = 384·6·4 B = 9 KiB) stays in L1; the B micro-panel it meets
//! (`KC × NR` = 24 KiB) streams from L2, where the packed B block (`KC × NC`, 480 KiB at
//! `NC = 320`) lives; at 64 B of B per 6 cycles that is far below L2 bandwidth. `NC = 320`
//! rather than 256 so that the workload's n = 300 is one jc block, whose A panels are packed
//! inside their work items (the driver's "fused" case: measured ≈ 5% faster than a separate
//! A pass); jc blocks are evened out and widened for k < KC ([`Avx2::block_width`]).
//!
//! Packing: k-contiguous operands (a row-major A, a transposed B) are transposed 8 × 8 in
//! registers (`vgatherdps` costs ~4 cycles per element on Zen 3), runs are copied without
//! masked stores, and both prefetch the source ahead: A rows of one micro-panel are short
//! runs (1.5 KiB) in memory that the hardware prefetchers pick up late, and for n = 300 an A
//! element meets only 600 flops, so its packing is ~10% of the product if it waits on DRAM.
//!
//! Measured (`examples/gemm_bench.rs`, AMD EPYC, 2 vCPUs shared with other work, load ≈ 6):
//! the micro-kernel alone on L1/L2-resident panels ≈ 92–96 GFLOP/s per core against ≈ 103
//! for a register-only FMA loop (≈ 93%); the whole GEMM 80–87% of the FMA peak on 2048³ and
//! 72–86% on the auto-encoder's shapes (the median of a run; quieter moments give more).
//!
//! The per-element operations are those of the AVX-512 kernel (the module header's
//! "Determinism"): the same FMA chain, the same `α·acc` and `fma(β', c, t)`, under the same
//! MXCSR DAZ/FTZ, so the two give the same bits.

use super::micro::{pack_vec, Micro, KC};
use std::arch::x86_64::*;

/// The AVX2 + FMA kernels (see the module header).
pub(super) struct Avx2;

const MR: usize = 6;
const NR: usize = 16;
/// How many k steps ahead the kernel prefetches its B micro-panel (one line per step).
const PF_B: usize = 12;

impl Micro for Avx2 {
    const MR: usize = MR;
    const NR: usize = NR;
    const NC: usize = 320;
    const MB: usize = 3072;
    const SETS_MXCSR: bool = true;

    /// `NC` when k ≥ KC, wider for a shallower k (the same B block bytes, for the small
    /// im2col products), then evened out so that no block is a thin remainder: n = 300 is
    /// two blocks of 160 and 144, not 256 and 44.
    fn block_width(n: usize, kc: usize) -> usize {
        let cap = (Self::NC * KC / kc.max(1)) / NR * NR;
        let blocks = n.div_ceil(cap).max(1);
        n.div_ceil(blocks).div_ceil(NR) * NR
    }

    unsafe fn pack(
        dst: *mut f32,
        width: usize,
        src: *const f32,
        w: usize,
        st: isize,
        sp: isize,
        kc: usize,
    ) {
        pack_vec(dst, width, src, w, st, sp, kc, pack_contig, pack_gather)
    }

    unsafe fn tile(
        kc: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        rs_c: isize,
        cs_c: isize,
        m_eff: usize,
        n_eff: usize,
        alpha: f32,
        beta: f32,
    ) {
        // An edge panel at most 8 wide (n = 300 = 18·16 + 12 has none; 2500 = 156·16 + 4 has)
        // runs the half-width kernel.
        if n_eff <= NR / 2 {
            kernel::<1>(kc, a, b, c, rs_c, cs_c, m_eff, n_eff, alpha, beta)
        } else {
            kernel::<2>(kc, a, b, c, rs_c, cs_c, m_eff, n_eff, alpha, beta)
        }
    }
}

/// `dst[0..cnt] = src[0..cnt]` in 8-, 4- and 1-lane moves (no masked stores: AMD runs
/// `vmaskmovps` to memory as a slow micro-coded sequence).
#[inline(always)]
unsafe fn copy_run(dst: *mut f32, src: *const f32, cnt: usize) {
    let mut t = 0;
    while t + 8 <= cnt {
        _mm256_storeu_ps(dst.add(t), _mm256_loadu_ps(src.add(t)));
        t += 8;
    }
    if t + 4 <= cnt {
        _mm_storeu_ps(dst.add(t), _mm_loadu_ps(src.add(t)));
        t += 4;
    }
    while t < cnt {
        *dst.add(t) = *src.add(t);
        t += 1;
    }
}

/// The `st = 1` case of [`pack_vec`]: `dst[p·W + t] = src[t + p·sp]`, t < w.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_contig(
    dst: *mut f32,
    width: usize,
    src: *const f32,
    w: usize,
    sp: isize,
    kc: usize,
) {
    const AHEAD: usize = 8;
    for p in 0..kc {
        if p + AHEAD < kc {
            // A run of w floats may span two lines: fetch its first and last.
            let ahead = src.offset((p + AHEAD) as isize * sp);
            _mm_prefetch::<_MM_HINT_T0>(ahead as *const i8);
            _mm_prefetch::<_MM_HINT_T0>(ahead.add(w - 1) as *const i8);
        }
        copy_run(dst.add(p * width), src.offset(p as isize * sp), w);
    }
}

/// The `sp = 1` case of [`pack_vec`]: `dst[p·W + t] = src[t·st + p]`, t < w, by 8 × 8
/// register transposes of 8-wide row loads (3.5× faster than 8-lane gathers on Zen 3, whose
/// `vgatherdps` costs ~4 cycles per element); the p tail (kc mod 8) is scalar. The caller
/// zero-filled the padding.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_gather(
    dst: *mut f32,
    width: usize,
    src: *const f32,
    w: usize,
    st: isize,
    kc: usize,
) {
    let body = kc / 8 * 8;
    for g in (0..w).step_by(8) {
        let cnt = (w - g).min(8);
        let rows = src.offset(g as isize * st);
        for p in (0..body).step_by(8) {
            let mut r = [_mm256_setzero_ps(); 8];
            for (t, v) in r.iter_mut().enumerate().take(cnt) {
                let row = rows.offset(t as isize * st);
                if p % 16 == 0 && p + 80 < kc {
                    _mm_prefetch::<_MM_HINT_T0>(row.add(p + 80) as *const i8);
                }
                *v = _mm256_loadu_ps(row.add(p));
            }
            for (j, v) in transpose8(r).into_iter().enumerate() {
                store_run(dst.add((p + j) * width + g), v, cnt);
            }
        }
        for p in body..kc {
            for t in 0..cnt {
                *dst.add(p * width + g + t) = *rows.offset(t as isize * st).add(p);
            }
        }
    }
}

/// Rows ↔ columns of an 8 × 8 block held in 8 vectors (unpack, shuffle, 128-bit permute).
#[inline(always)]
unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

/// Stores the first `cnt` (≤ 8) lanes of `v` at `d`.
#[inline(always)]
unsafe fn store_run(d: *mut f32, v: __m256, cnt: usize) {
    match cnt {
        8 => _mm256_storeu_ps(d, v),
        6 => {
            _mm_storeu_ps(d, _mm256_castps256_ps128(v));
            let hi = _mm_castps_si128(_mm256_extractf128_ps::<1>(v));
            _mm_storel_epi64(d.add(4) as *mut __m128i, hi);
        }
        _ => {
            let mut tmp = [0.0f32; 8];
            _mm256_storeu_ps(tmp.as_mut_ptr(), v);
            copy_run(d, tmp.as_ptr(), cnt);
        }
    }
}

/// The MR × (8·NV) micro-kernel: C[0..m_eff, 0..n_eff] ← α·Ã·B̃ + β·C, with Ã the packed
/// kc × MR A micro-panel and B̃ the packed kc × NR B micro-panel (both 32-byte aligned; with
/// NV = 1 only the first 8 columns of B̃ are read). β = 0 does not read C.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel<const NV: usize>(
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    rs_c: isize,
    cs_c: isize,
    m_eff: usize,
    n_eff: usize,
    alpha: f32,
    beta: f32,
) {
    let mut acc = [[_mm256_setzero_ps(); NV]; MR];
    if cs_c == 1 {
        for i in 0..m_eff {
            let cp = c.offset(i as isize * rs_c) as *const i8;
            _mm_prefetch::<_MM_HINT_T0>(cp);
            _mm_prefetch::<_MM_HINT_T0>(cp.add(4 * 8 * NV - 1));
        }
    }
    let mut ap = a;
    let mut bp = b;
    macro_rules! step {
        ($p:expr) => {{
            let bq = bp.add($p * NR);
            _mm_prefetch::<_MM_HINT_T0>(bq.add(PF_B * NR) as *const i8);
            let mut bv = [_mm256_setzero_ps(); NV];
            for (h, v) in bv.iter_mut().enumerate() {
                *v = _mm256_load_ps(bq.add(8 * h));
            }
            let aq = ap.add($p * MR);
            for (i, row) in acc.iter_mut().enumerate() {
                let av = _mm256_broadcast_ss(&*aq.add(i));
                for (r, &v) in row.iter_mut().zip(&bv) {
                    *r = _mm256_fmadd_ps(av, v, *r);
                }
            }
        }};
    }
    for _ in 0..kc / 4 {
        step!(0);
        step!(1);
        step!(2);
        step!(3);
        ap = ap.add(4 * MR);
        bp = bp.add(4 * NR);
    }
    for _ in 0..kc % 4 {
        step!(0);
        ap = ap.add(MR);
        bp = bp.add(NR);
    }
    let va = _mm256_set1_ps(alpha);
    if m_eff == MR && n_eff == 8 * NV && cs_c == 1 {
        let vb = _mm256_set1_ps(beta);
        for (i, row) in acc.iter().enumerate() {
            let cp = c.offset(i as isize * rs_c);
            for (h, &v) in row.iter().enumerate() {
                let t = _mm256_mul_ps(va, v);
                let r = if beta == 0.0 {
                    t
                } else {
                    _mm256_fmadd_ps(vb, _mm256_loadu_ps(cp.add(8 * h)), t)
                };
                _mm256_storeu_ps(cp.add(8 * h), r);
            }
        }
    } else {
        // Edge tile or strided C: the same two roundings (α·acc, then fma with β·c), scalar.
        let mut tile = [[0.0f32; NR]; MR];
        for (i, row) in acc.iter().enumerate() {
            for (h, &v) in row.iter().enumerate() {
                _mm256_storeu_ps(tile[i].as_mut_ptr().add(8 * h), _mm256_mul_ps(va, v));
            }
        }
        for (i, trow) in tile.iter().enumerate().take(m_eff) {
            for (j, &t) in trow.iter().enumerate().take(n_eff) {
                let p = c.offset(i as isize * rs_c + j as isize * cs_c);
                *p = if beta == 0.0 { t } else { beta.mul_add(*p, t) };
            }
        }
    }
}
