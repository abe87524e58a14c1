//! bf16 and "bf16x3" GEMMs on Intel AMX (Advanced Matrix Extensions): C ← α·A·B + β·C for
//! f32 matrices, with the products computed by `tdpbf16ps` on bf16 tiles.
//!
//! # Arithmetic
//!
//! bf16 is f32 with the mantissa cut to 7 stored bits (8 significant, unit roundoff
//! u = 2⁻⁸); rounding to nearest even is `h = (bits + 0x7fff + ((bits >> 16) & 1)) >> 16` (NaNs kept quiet). A bf16·bf16
//! product is exact in f32, and `tdpbf16ps` adds pairs of them into f32 accumulators.
//!
//! - `bf16`: C = α·Σₚ bf16(aᵢₚ)·bf16(bₚⱼ) + β·C. Input rounding alone costs up to
//!   |Δ| ≤ (2⁻⁷ + 2⁻¹⁶)·Σ|a||b|; the f32 sums add the usual ≤ k·2⁻²⁴·Σ|a||b|.
//! - `bf16x3`: x = hi + lo + r with hi = bf16(x), lo = bf16(x − hi) (x − hi is exact),
//!   |lo| ≤ 2⁻⁸|x|, |r| ≤ 2⁻¹⁶|x|, and a·b ≈ hi_a·hi_b + hi_a·lo_b + lo_a·hi_b (dropping
//!   lo_a·lo_b ≤ 2⁻¹⁶|a·b|): ≈ 16 significant bits, |Δ| ≤ ≈3·2⁻¹⁶·Σ|a||b| (tested against
//!   2⁻¹⁴) + the f32 sums' error. It is the bf16 GEMM on
//!   operands three times as deep: A′ = [A_hi A_hi A_lo], B′ = [B_hi; B_lo; B_hi], interleaved
//!   per 32-deep chunk (Henry, Tang, Heinecke, *Leveraging the bfloat16 artificial
//!   intelligence datatype for higher-precision computations*, ARITH 2019).
//!
//! # Kernel and layout
//!
//! A tile register holds 16 rows of 64 bytes. `tdpbf16ps C, A, B` does C (16×16 f32) +=
//! A (16×32 bf16) · B (32×16 bf16), with B in "VNNI" layout: tile row r holds the pairs
//! (B[2r, j], B[2r+1, j]) for j = 0..16. Both operands are packed once into 1 KiB tiles,
//! A as [16-row block][32-deep chunk] and B as [16-column block][chunk], so each tile load
//! is one contiguous 1 KiB read; packing B once serves every product with it
//! ([`AmxPackedB`], the weights' case). The micro-kernel keeps a 32×32 block of C in four
//! tile registers (2 A tiles × 2 B tiles: 4 loads per 4 `tdpbf16ps`) and runs a range of
//! chunks; C blocks of a work unit (≤ `MU × NU`) live in an f32 scratch, reloaded for each
//! `KB`-chunk slice of k so that the unit's A and B slices stay in L2 and the two A tiles of
//! a slice in L1. Packing is vectorized (AVX-512 rounding, a 16 × 16 register transpose where
//! the source runs across the tile's rows) and goes along the source's contiguous lines; the
//! packed A, and B when it is not packed beforehand, live in per-thread buffers reused from
//! call to call.
//!
//! Measured on this machine (2 cores, a throw-away loop-order experiment, 2026-12-15): the
//! kernel reaches ≈ 2.5 TFLOP/s per core when its tiles are in L1 but ≈ 1.1–1.3 with one
//! operand streamed from L2, whatever the loop order (C kept in tiles over the whole k, or
//! over 8- or 16-chunk slices), with or without software prefetches: `tileloadd` from L2 is
//! the limit.
//!
//! # Determinism
//!
//! Every C element is one accumulator fed the same chunks in increasing order, whatever the
//! blocking or the thread running it (storing and reloading an f32 tile is exact), then
//! `t = α·acc; c = fma(β, c, t)`. Work is split over C only, never over k, so the bits do
//! not depend on the thread count. The result does depend on the machine: without AMX the
//! same rounded operands go through the f32 GEMM (same error bounds, other bits).
//!
//! # Availability
//!
//! AMX needs CPUID.(7,0).EDX bits 22 (AMX-BF16) and 24 (AMX-TILE), and on Linux the
//! process must ask for the tile state with `arch_prctl(ARCH_REQ_XCOMP_PERM,
//! XFEATURE_XTILEDATA)` (Documentation/arch/x86/xstate.rst). [`amx_available`] does both once;
//! if the kernel refuses it says so once on stderr and everything falls back.

use super::gemm::{sgemm, Mat};
use super::precision::Precision;
use ndarray::{Array2, ArrayView2, ArrayViewMut2};
use rayon::prelude::*;
use std::cell::RefCell;
use std::sync::OnceLock;

/// bf16 values per tile row (64 bytes), i.e. the k depth of one chunk.
const CHUNK: usize = 32;
/// Rows (of A and C) or columns (of B and C) per tile.
const TILE: usize = 16;
/// Rows and columns of the micro-kernel's C block (2 × 2 tiles).
const BLOCK: usize = 32;
/// Rows of a work unit (a multiple of BLOCK): its A slice is MU × KB·32 bf16 = 128 KiB.
const MU: usize = 256;
/// Columns of a work unit (a multiple of BLOCK): its f32 scratch is MU × NU × 4 = 256 KiB.
const NU: usize = 256;
/// Packed chunks per k slice of a work unit: a 2-tile A slice is 16 KiB, so it stays in
/// L1 (48 KiB) while the B slices stream past it from L2.
const KB: usize = 8;

/// One packed tile: 16 rows of 32 bf16 (or 16 pairs), 1 KiB, aligned for `tileloadd`.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub(crate) struct Tile([u32; 256]);

const ZERO_TILE: Tile = Tile([0; 256]);

// ---------------------------------------------------------------------------------------
// bf16 rounding (the scalar definitions; the packers' vector code computes the same bits)
// ---------------------------------------------------------------------------------------

/// The bf16 nearest to `x` (ties to even), as its 16 bits; NaN stays a (quiet) NaN.
pub fn bf16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    if x.is_nan() {
        return ((b >> 16) | 0x40) as u16;
    }
    (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// The f32 value of bf16 bits.
pub fn bf16_value(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// x ≈ hi + lo: hi = bf16(x), lo = bf16(x − hi) (the subtraction is exact in f32).
pub fn bf16_split(x: f32) -> (u16, u16) {
    let hi = bf16_bits(x);
    (hi, bf16_bits(x - bf16_value(hi)))
}

/// Which half of the split a packed chunk holds.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Part {
    Hi,
    Lo,
}

/// The chunk sequence of each operand: for every 32-deep chunk of k, the parts in order.
/// bf16x3 pairs them up as hi·hi, hi·lo, lo·hi.
fn parts(precision: Precision) -> (&'static [Part], &'static [Part]) {
    match precision {
        Precision::Bf16 => (&[Part::Hi], &[Part::Hi]),
        Precision::Bf16x3 => (
            &[Part::Hi, Part::Hi, Part::Lo],
            &[Part::Hi, Part::Lo, Part::Hi],
        ),
        Precision::F32 => panic!("amx: f32 is not a bf16 precision"),
    }
}

fn part_value(x: f32, part: Part) -> f32 {
    let (hi, lo) = bf16_split(x);
    bf16_value(if part == Part::Hi { hi } else { lo })
}

// ---------------------------------------------------------------------------------------
// Detection and permission
// ---------------------------------------------------------------------------------------

/// Whether the AMX kernels run here: the CPU has AMX-TILE and AMX-BF16 and the OS granted
/// this process the tile state. Decided once; a refusal is reported once on stderr.
pub fn amx_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        if !cpu_has_amx() {
            return false;
        }
        match request_tile_permission() {
            Ok(()) => true,
            Err(code) => {
                eprintln!(
                    "bidirnet: the CPU has AMX but the kernel refused the tile state \
                     (arch_prctl(ARCH_REQ_XCOMP_PERM) = {code}); bf16 GEMMs use the f32 path"
                );
                false
            }
        }
    })
}

fn cpu_has_amx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{__cpuid_count, __get_cpuid_max};
        // CPUID exists on every x86_64 CPU (safe since Rust 1.87); leaf 7 is read only if
        // the CPU has it.
        if __get_cpuid_max(0).0 < 7 {
            return false;
        }
        let edx = __cpuid_count(7, 0).edx;
        let (amx_bf16, amx_tile) = (edx >> 22 & 1 == 1, edx >> 24 & 1 == 1);
        amx_bf16 && amx_tile && is_x86_feature_detected!("avx512bw")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`: Ok, or the negative errno.
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request_tile_permission() -> Result<(), isize> {
    const SYS_ARCH_PRCTL: isize = 158;
    const ARCH_REQ_XCOMP_PERM: usize = 0x1023;
    const XFEATURE_XTILEDATA: usize = 18;
    let ret: isize;
    // SAFETY: a plain Linux syscall with two integer arguments; `syscall` clobbers rcx and
    // r11 and touches no memory of ours.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack)
        );
    }
    if ret == 0 {
        Ok(())
    } else {
        Err(ret)
    }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn request_tile_permission() -> Result<(), isize> {
    Err(-1)
}

// ---------------------------------------------------------------------------------------
// Packing
// ---------------------------------------------------------------------------------------

/// The strided matrix of an ndarray view (the GEMM's [`Mat`]): element (x, p) at
/// `ptr + x·rs + p·cs`, p along k.
fn strided(v: &ArrayView2<f32>) -> Mat {
    Mat::of(v.as_ptr(), v.dim(), v.strides())
}

/// The element (x, p) of `m`, or 0 outside it (the tiles' zero padding).
fn padded(m: &Mat, x: usize, p: usize) -> f32 {
    if x < m.rows && p < m.cols {
        // SAFETY: (x, p) lies inside the matrix.
        unsafe { *m.at(x, p) }
    } else {
        0.0
    }
}

/// Operands packed into tiles: `blocks` 16-wide blocks (a multiple of 2) × `chunks` chunks,
/// tile (blk, ch) at `blk · chunks + ch`.
struct Packed {
    tiles: Vec<Tile>,
    /// Read by the AMX work units only (x86_64).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    chunks: usize,
}

/// Packs M (x by k: A itself, or Bᵀ) into tiles. Tile (blk, c·P + r) holds part `parts[r]`
/// of the 16 × 32 block M[16·blk.., 32·c..] as pairs P[x][y] = (M[x, 2y], M[x, 2y + 1]):
/// row x of the tile is P[x] for A (`vnni = false`); for B (`vnni = true`) row y is the
/// column P[·][y], which is B[2y.., j] paired over k, the layout `tdpbf16ps` wants.
fn pack(m: Mat, parts: &[Part], vnni: bool) -> Packed {
    pack_into(m, parts, vnni, Vec::new())
}

/// [`pack`] into `tiles`' storage (grown if short; every tile is overwritten, so a reused
/// buffer needs no clearing and a packed operand per call costs no page faults after the
/// first). Where M is contiguous along x (a row-major B, a transposed A) the work goes one
/// 32-deep chunk at a time across all blocks, so each of M's lines is read from start to end
/// (few pages, sequential streams); otherwise one 16-row block at a time, its rows in order.
fn pack_into(m: Mat, parts: &[Part], vnni: bool, mut tiles: Vec<Tile>) -> Packed {
    let blocks = m.rows.div_ceil(BLOCK) * 2;
    let np = parts.len();
    let k_chunks = m.cols.div_ceil(CHUNK);
    let chunks = k_chunks * np;
    if tiles.len() < blocks * chunks {
        tiles = vec![ZERO_TILE; blocks * chunks];
    }
    let out = TilesPtr(tiles.as_mut_ptr());
    let tile = |blk: usize, c: usize| {
        for (r, &part) in parts.iter().enumerate() {
            // SAFETY: tile (blk, c·P + r) is inside `tiles` and written by this call only.
            let t = unsafe { &mut *out.at(blk * chunks + c * np + r) };
            pack_tile(t, m, TILE * blk, CHUNK * c, part, vnni);
        }
    };
    if m.rs == 1 && m.cs != 1 {
        (0..k_chunks)
            .into_par_iter()
            .for_each(|c| (0..blocks).for_each(|blk| tile(blk, c)));
    } else {
        (0..blocks)
            .into_par_iter()
            .for_each(|blk| (0..k_chunks).for_each(|c| tile(blk, c)));
    }
    Packed { tiles, chunks }
}

/// The tiles being packed, shared by the packing threads (each writes its own tiles).
#[derive(Clone, Copy)]
struct TilesPtr(*mut Tile);

// SAFETY: only used inside `pack_into`, where every tile is written by exactly one thread.
unsafe impl Send for TilesPtr {}
unsafe impl Sync for TilesPtr {}

impl TilesPtr {
    /// The i-th tile (a method, so closures capture the whole `Sync` wrapper).
    fn at(self, i: usize) -> *mut Tile {
        self.0.wrapping_add(i)
    }
}

/// One tile of [`pack`]: the vector path where M is contiguous along k or along x, the
/// scalar one otherwise (and off x86_64).
fn pack_tile(t: &mut Tile, m: Mat, x0: usize, p0: usize, part: Part, vnni: bool) {
    #[cfg(target_arch = "x86_64")]
    if (m.cs == 1 || m.rs == 1) && amx_available() {
        // SAFETY: AVX-512F/BW are present with AMX (checked in `cpu_has_amx`); the loads are
        // masked to the view's extent.
        return unsafe { pack_tile_avx512(t, m, x0, p0, part, vnni) };
    }
    for x in 0..TILE {
        for y in 0..CHUNK / 2 {
            let pair = |d: usize| bf16_bits(part_value(padded(&m, x0 + x, p0 + 2 * y + d), part));
            let v = pair(0) as u32 | (pair(1) as u32) << 16;
            t.0[if vnni { y * TILE + x } else { x * TILE + y }] = v;
        }
    }
}

/// Vector bf16 bits (in the low half of each 32-bit lane) of `part` of 16 f32s; the same
/// bits as [`bf16_bits`] / [`bf16_split`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn part_bits(v: std::arch::x86_64::__m512, part: Part) -> std::arch::x86_64::__m512i {
    use std::arch::x86_64::*;
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn rne(v: __m512) -> __m512i {
        let b = _mm512_castps_si512(v);
        let odd = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
        let r = _mm512_srli_epi32::<16>(_mm512_add_epi32(
            b,
            _mm512_add_epi32(odd, _mm512_set1_epi32(0x7fff)),
        ));
        let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(v, v);
        let quiet = _mm512_or_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(0x40));
        _mm512_mask_mov_epi32(r, nan, quiet)
    }
    let hi = rne(v);
    match part {
        Part::Hi => hi,
        Part::Lo => rne(_mm512_sub_ps(
            v,
            _mm512_castsi512_ps(_mm512_slli_epi32::<16>(hi)),
        )),
    }
}

/// [`pack_tile`] with AVX-512. M contiguous along k (`cs = 1`): line x of P (its row) is
/// two 16-lane loads, narrowed to 32 bf16 in k order = 16 pairs. M contiguous along x
/// (`rs = 1`): line y of P (its column) is two 16-lane loads (k = 2y, 2y + 1), interleaved as
/// lo | hi << 16. Lines that match the tile's row layout (x for A, y for B) are stored as
/// they are, the others after a 16 × 16 transpose in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn pack_tile_avx512(t: &mut Tile, m: Mat, x0: usize, p0: usize, part: Part, vnni: bool) {
    use std::arch::x86_64::*;
    let lanes = |from: usize, end: usize| -> __mmask16 {
        let n = end.saturating_sub(from).min(16);
        ((1u32 << n) - 1) as __mmask16
    };
    let mut lines = [_mm512_setzero_si512(); TILE];
    let lines_are_x = m.cs == 1;
    if lines_are_x {
        for (x, line) in lines.iter_mut().enumerate().take(m.rows.saturating_sub(x0)) {
            let row = m.ptr.offset((x0 + x) as isize * m.rs).add(p0);
            let lo = _mm512_maskz_loadu_ps(lanes(p0, m.cols), row);
            let hi = _mm512_maskz_loadu_ps(lanes(p0 + 16, m.cols), row.add(16));
            let (lo, hi) = (part_bits(lo, part), part_bits(hi, part));
            *line = _mm512_inserti64x4::<1>(
                _mm512_castsi256_si512(_mm512_cvtepi32_epi16(lo)),
                _mm512_cvtepi32_epi16(hi),
            );
        }
    } else {
        let xs = lanes(x0, m.rows);
        let col = |p: usize| {
            if p < m.cols {
                let src = m.ptr.offset(p as isize * m.cs).add(x0);
                part_bits(_mm512_maskz_loadu_ps(xs, src), part)
            } else {
                _mm512_setzero_si512()
            }
        };
        for (y, line) in lines.iter_mut().enumerate() {
            let (even, odd) = (col(p0 + 2 * y), col(p0 + 2 * y + 1));
            *line = _mm512_or_si512(even, _mm512_slli_epi32::<16>(odd));
        }
    }
    if lines_are_x == vnni {
        transpose_16x16(&mut lines);
    }
    let dst = t.0.as_mut_ptr();
    for (r, line) in lines.iter().enumerate() {
        _mm512_storeu_si512(dst.add(r * TILE) as *mut _, *line);
    }
}

/// Transposes 16 vectors of 16 32-bit lanes in place (row r lane j ↔ row j lane r): pairs of
/// rows interleaved by 32 bits, then 64 bits, then 128-bit lanes twice.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn transpose_16x16(r: &mut [std::arch::x86_64::__m512i; 16]) {
    use std::arch::x86_64::*;
    let mut t = [_mm512_setzero_si512(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
    }
    for i in 0..4 {
        let q = 4 * i;
        r[q] = _mm512_unpacklo_epi64(t[q], t[q + 2]);
        r[q + 1] = _mm512_unpackhi_epi64(t[q], t[q + 2]);
        r[q + 2] = _mm512_unpacklo_epi64(t[q + 1], t[q + 3]);
        r[q + 3] = _mm512_unpackhi_epi64(t[q + 1], t[q + 3]);
    }
    for h in [0, 8] {
        for i in 0..4 {
            t[h + i] = _mm512_shuffle_i32x4::<0x88>(r[h + i], r[h + i + 4]);
            t[h + i + 4] = _mm512_shuffle_i32x4::<0xdd>(r[h + i], r[h + i + 4]);
        }
    }
    for i in 0..8 {
        r[i] = _mm512_shuffle_i32x4::<0x88>(t[i], t[i + 8]);
        r[i + 8] = _mm512_shuffle_i32x4::<0xdd>(t[i], t[i + 8]);
    }
}

/// B (k, n) packed for the AMX kernels in one of the bf16 precisions, once, for repeated
/// products (a network's weights). [`gemm_bf16_packed`] with it gives the bits of
/// [`gemm_bf16`] with the strided B.
pub struct AmxPackedB {
    k: usize,
    n: usize,
    precision: Precision,
    /// The VNNI tiles (AMX path), or B′ in f32 (the fallback's operand).
    packed: Option<Packed>,
    plain: Option<Array2<f32>>,
}

impl AmxPackedB {
    /// Packs `b` (k, n), any strides. Panics for `Precision::F32` (use
    /// [`crate::kernels::gemm::PackedB`]).
    pub fn new(b: ArrayView2<f32>, precision: Precision) -> Self {
        let (k, n) = b.dim();
        let (_, b_parts) = parts(precision);
        if amx_available() {
            let packed = Some(pack(strided(&b.t()), b_parts, true));
            AmxPackedB {
                k,
                n,
                precision,
                packed,
                plain: None,
            }
        } else {
            let plain = Some(expand_b(b, b_parts));
            AmxPackedB {
                k,
                n,
                precision,
                packed: None,
                plain,
            }
        }
    }

    /// (k, n).
    pub fn dim(&self) -> (usize, usize) {
        (self.k, self.n)
    }

    /// The precision it was packed for.
    pub fn precision(&self) -> Precision {
        self.precision
    }
}

// ---------------------------------------------------------------------------------------
// GEMM
// ---------------------------------------------------------------------------------------

/// C ← α·A·B + β·C in `precision` (Bf16 or Bf16x3; see the module header). A: (m, k),
/// B: (k, n), any strides; β = 0 does not read C. Panics on mismatched shapes or F32.
/// B is packed into the calling thread's buffer, reused by its next call.
pub fn gemm_bf16(
    precision: Precision,
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    check_shapes(a.dim(), b.dim(), c.dim());
    if !amx_available() {
        return gemm_bf16_packed(alpha, a, &AmxPackedB::new(b, precision), beta, c);
    }
    let (a_parts, b_parts) = parts(precision);
    let reuse = PACKED_B.with(|p| std::mem::take(&mut *p.borrow_mut()));
    let pb = pack_into(strided(&b.t()), b_parts, true, reuse);
    gemm_tiles(alpha, a, a_parts, &pb, b.nrows(), beta, c);
    PACKED_B.with(|p| *p.borrow_mut() = pb.tiles);
}

/// C ← α·A·B + β·C with B packed beforehand, in the precision B was packed for.
pub fn gemm_bf16_packed(
    alpha: f32,
    a: ArrayView2<f32>,
    b: &AmxPackedB,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    check_shapes(a.dim(), b.dim(), c.dim());
    let (a_parts, _) = parts(b.precision);
    if let Some(plain) = &b.plain {
        return sgemm(alpha, expand_a(a, a_parts).view(), plain.view(), beta, c);
    }
    let pb = b.packed.as_ref().expect("AMX-packed B");
    gemm_tiles(alpha, a, a_parts, pb, b.k, beta, c);
}

/// The AMX GEMM on a packed B (k rows): packs A's `a_parts` into the calling thread's
/// buffer, then runs the work units over C in parallel.
fn gemm_tiles(
    alpha: f32,
    a: ArrayView2<f32>,
    a_parts: &[Part],
    pb: &Packed,
    k: usize,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    let (m, n) = c.dim();
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 || alpha == 0.0 {
        return c.map_inplace(|x| *x = if beta == 0.0 { 0.0 } else { beta * *x });
    }
    let reuse = PACKED_A.with(|p| std::mem::take(&mut *p.borrow_mut()));
    let pa = pack_into(strided(&a), a_parts, false, reuse);
    let cv = Mat::of(c.as_mut_ptr(), (m, n), c.strides());
    let (mu, nu) = unit_shape(m, n);
    let units_n = n.div_ceil(nu);
    (0..m.div_ceil(mu) * units_n).into_par_iter().for_each(|u| {
        let (i0, j0) = (u / units_n * mu, u % units_n * nu);
        let (rows, cols) = ((m - i0).min(mu), (n - j0).min(nu));
        // SAFETY: AMX is available (B was packed for it); units write disjoint parts of C.
        unsafe { unit(KB, &pa, pb, cv, i0, j0, rows, cols, alpha, beta) };
    });
    PACKED_A.with(|p| *p.borrow_mut() = pa.tiles);
}

fn check_shapes((m, k): (usize, usize), (k2, n): (usize, usize), c: (usize, usize)) {
    assert_eq!(k, k2, "gemm: inner dimensions differ");
    assert_eq!(c, (m, n), "gemm: output shape mismatch");
}

/// The work unit: MU × NU, cut down (in steps of BLOCK) until there are enough units to
/// keep every thread busy on small or skinny products.
fn unit_shape(m: usize, n: usize) -> (usize, usize) {
    let want = 4 * rayon::current_num_threads().max(1);
    let (mut mu, mut nu) = (MU, NU);
    while m.div_ceil(mu) * n.div_ceil(nu) < want && (mu > 2 * BLOCK || nu > 2 * BLOCK) {
        if mu >= nu && mu > 2 * BLOCK {
            mu /= 2;
        } else {
            nu /= 2;
        }
    }
    (mu, nu)
}

thread_local! {
    /// The calling thread's packed A of its last bf16 GEMM, reused by the next one.
    static PACKED_A: RefCell<Vec<Tile>> = const { RefCell::new(Vec::new()) };
    /// The calling thread's packed B of its last [`gemm_bf16`], reused likewise.
    static PACKED_B: RefCell<Vec<Tile>> = const { RefCell::new(Vec::new()) };
    /// The calling thread's f32 scratch for a unit's C blocks (taken out while in use).
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// The 64-byte `ldtilecfg` operand: palette 1, eight tiles of 16 rows × 64 bytes.
#[cfg(target_arch = "x86_64")]
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    colsb: [u16; 16],
    rows: [u8; 16],
}

#[cfg(target_arch = "x86_64")]
const TILE_CONFIG: TileConfig = {
    let mut cfg = TileConfig {
        palette: 1,
        start_row: 0,
        reserved: [0; 14],
        colsb: [0; 16],
        rows: [0; 16],
    };
    let mut t = 0;
    while t < 8 {
        cfg.colsb[t] = 64;
        cfg.rows[t] = 16;
        t += 1;
    }
    cfg
};

/// One work unit: C[i0.., j0..] (rows × cols) ← α·(A·B)[unit] + β·C, the unit's C blocks
/// accumulated in the scratch over k slices of `KB` chunks.
///
/// # Safety
/// AMX must be available; `pa`, `pb` are A and B packed with the same chunk sequence.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn unit(
    kb: usize,
    pa: &Packed,
    pb: &Packed,
    c: Mat,
    i0: usize,
    j0: usize,
    rows: usize,
    cols: usize,
    alpha: f32,
    beta: f32,
) {
    let (bi, bj) = (rows.div_ceil(BLOCK), cols.div_ceil(BLOCK));
    // One tile row (64 B) of padding, so a C tile's 16 rows do not all fall into the same
    // few L1 sets (a 1 KiB stride would).
    let ld = bj * BLOCK + TILE;
    let mut acc = SCRATCH.with(|s| std::mem::take(&mut *s.borrow_mut()));
    acc.resize(bi * BLOCK * ld, 0.0);
    let chunks = pa.chunks;
    // SAFETY: the configuration is a valid palette-1 layout (8 tiles of 16 × 64 B).
    std::arch::asm!("ldtilecfg [{}]", in(reg) &TILE_CONFIG, options(nostack, readonly));
    for k0 in (0..chunks).step_by(kb) {
        let nk = (chunks - k0).min(kb);
        for i in 0..bi {
            let ta = (i0 / TILE + 2 * i) * chunks + k0;
            let (a0, a1) = (&pa.tiles[ta], &pa.tiles[ta + chunks]);
            for j in 0..bj {
                let tb = (j0 / TILE + 2 * j) * chunks + k0;
                let (b0, b1) = (&pb.tiles[tb], &pb.tiles[tb + chunks]);
                let cp = acc.as_mut_ptr().add(i * BLOCK * ld + j * BLOCK);
                block_2x2(a0, a1, b0, b1, nk, cp, ld * 4, k0 == 0);
            }
        }
    }
    std::arch::asm!("tilerelease", options(nostack, nomem));
    store(c, &acc, ld, i0, j0, rows, cols, alpha, beta);
    SCRATCH.with(|s| *s.borrow_mut() = acc);
}

#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
unsafe fn unit(
    _: usize,
    _: &Packed,
    _: &Packed,
    _: Mat,
    _: usize,
    _: usize,
    _: usize,
    _: usize,
    _: f32,
    _: f32,
) {
    unreachable!("AMX is only detected on x86_64")
}

/// The micro-kernel: the 32 × 32 f32 block at `c` (row stride `ldc` bytes; zeroed first if
/// `zero`) += Σ over `nk` chunks of [a0; a1] · [b0 b1], each operand advancing one 1 KiB tile
/// per chunk.
///
/// # Safety
/// The tile configuration is loaded; a0, a1, b0, b1 each point at `nk` consecutive tiles;
/// `c` at a 32 × 32 block of row stride `ldc`.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn block_2x2(
    a0: *const Tile,
    a1: *const Tile,
    b0: *const Tile,
    b1: *const Tile,
    nk: usize,
    c: *mut f32,
    ldc: usize,
    zero: bool,
) {
    let c1 = c.add(TILE);
    let c2 = c.byte_add(TILE * ldc);
    let c3 = c2.add(TILE);
    // SAFETY: see the function's contract; tmm0–3 hold C, tmm4–5 A, tmm6–7 B.
    std::arch::asm!(
        "test {zero}, {zero}",
        "jz 3f",
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3",
        "jmp 4f",
        "3:",
        "tileloadd tmm0, [{c0} + {ldc}*1]",
        "tileloadd tmm1, [{c1} + {ldc}*1]",
        "tileloadd tmm2, [{c2} + {ldc}*1]",
        "tileloadd tmm3, [{c3} + {ldc}*1]",
        "4:",
        "tileloadd tmm4, [{a0} + {s}*1]",
        "tileloadd tmm6, [{b0} + {s}*1]",
        "tileloadd tmm5, [{a1} + {s}*1]",
        "tileloadd tmm7, [{b1} + {s}*1]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "add {a0}, 1024",
        "add {a1}, 1024",
        "add {b0}, 1024",
        "add {b1}, 1024",
        "dec {nk}",
        "jnz 4b",
        "tilestored [{c0} + {ldc}*1], tmm0",
        "tilestored [{c1} + {ldc}*1], tmm1",
        "tilestored [{c2} + {ldc}*1], tmm2",
        "tilestored [{c3} + {ldc}*1], tmm3",
        zero = in(reg) zero as usize,
        c0 = in(reg) c,
        c1 = in(reg) c1,
        c2 = in(reg) c2,
        c3 = in(reg) c3,
        ldc = in(reg) ldc,
        s = in(reg) 64usize,
        a0 = inout(reg) a0 => _,
        a1 = inout(reg) a1 => _,
        b0 = inout(reg) b0 => _,
        b1 = inout(reg) b1 => _,
        nk = inout(reg) nk => _,
        options(nostack)
    );
}

/// C[i0 + i, j0 + j] ← α·acc[i, j] + β·C (t = α·acc; c = fma(β, c, t); β = 0 does not read
/// C) for the unit's valid rows × cols.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn store(
    c: Mat,
    acc: &[f32],
    ld: usize,
    i0: usize,
    j0: usize,
    rows: usize,
    cols: usize,
    alpha: f32,
    beta: f32,
) {
    debug_assert!(i0 + rows <= c.rows && j0 + cols <= c.cols);
    for i in 0..rows {
        let src = &acc[i * ld..i * ld + cols];
        let dst = c.ptr.offset((i0 + i) as isize * c.rs + j0 as isize * c.cs);
        if c.cs == 1 {
            store_row(std::slice::from_raw_parts_mut(dst, cols), src, alpha, beta);
        } else {
            for (j, &s) in src.iter().enumerate() {
                let p = dst.offset(j as isize * c.cs);
                let t = alpha * s;
                *p = if beta == 0.0 { t } else { beta.mul_add(*p, t) };
            }
        }
    }
}

/// One contiguous row of [`store`] (the compiler vectorizes it; `mul_add` is a real FMA
/// with the `fma` feature, and is correctly rounded either way).
#[cfg(target_arch = "x86_64")]
fn store_row(dst: &mut [f32], src: &[f32], alpha: f32, beta: f32) {
    if beta == 0.0 {
        dst.iter_mut().zip(src).for_each(|(d, &s)| *d = alpha * s);
    } else {
        dst.iter_mut()
            .zip(src)
            .for_each(|(d, &s)| *d = beta.mul_add(*d, alpha * s));
    }
}

// ---------------------------------------------------------------------------------------
// Fallback and reference
// ---------------------------------------------------------------------------------------

/// A′ (m, P·k): for each k index the parts of A in order (the fallback's operand).
fn expand_a(a: ArrayView2<f32>, parts: &[Part]) -> Array2<f32> {
    let (m, k) = a.dim();
    let np = parts.len();
    Array2::from_shape_fn((m, np * k), |(i, q)| {
        part_value(a[[i, q / np]], parts[q % np])
    })
}

/// B′ (P·k, n): for each k index the parts of B in order, matching [`expand_a`].
fn expand_b(b: ArrayView2<f32>, parts: &[Part]) -> Array2<f32> {
    let (k, n) = b.dim();
    let np = parts.len();
    Array2::from_shape_fn((np * k, n), |(q, j)| {
        part_value(b[[q / np, j]], parts[q % np])
    })
}

/// The plain reference of `precision` (Bf16 or Bf16x3): the rounded or split products of
/// the module header, summed in f64 by a triple loop; β = 0 does not read C. For tests.
pub fn gemm_bf16_reference(
    precision: Precision,
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    check_shapes(a.dim(), b.dim(), c.dim());
    let (a_parts, b_parts) = parts(precision);
    let (m, k) = a.dim();
    for i in 0..m {
        for j in 0..b.ncols() {
            let mut s = 0.0f64;
            for p in 0..k {
                for (&pa, &pb) in a_parts.iter().zip(b_parts) {
                    s += part_value(a[[i, p]], pa) as f64 * part_value(b[[p, j]], pb) as f64;
                }
            }
            let t = alpha as f64 * s;
            let c0 = if beta == 0.0 {
                0.0
            } else {
                beta as f64 * c[[i, j]] as f64
            };
            c[[i, j]] = (t + c0) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
        Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.0f32..1.0))
    }

    /// Whether the AMX kernels can be tested here; says why not once per test.
    fn amx_or_skip(test: &str) -> bool {
        let ok = amx_available();
        if !ok {
            println!("{test}: skipped, no AMX on this CPU or kernel (the fallback is tested)");
        }
        ok
    }

    #[test]
    fn bf16_rounding_is_nearest_even() {
        // 1 + 2⁻⁸ is halfway between bf16 1 and 1 + 2⁻⁷: ties to the even (1); 1 + 3·2⁻⁸ is
        // halfway between 1 + 2⁻⁷ (odd) and 1 + 2⁻⁶: up.
        assert_eq!(bf16_value(bf16_bits(1.0 + 2f32.powi(-8))), 1.0);
        assert_eq!(
            bf16_value(bf16_bits(1.0 + 3.0 * 2f32.powi(-8))),
            1.0 + 2f32.powi(-6)
        );
        assert_eq!(
            bf16_value(bf16_bits(1.0 + 2f32.powi(-8) + 2f32.powi(-20))),
            1.0 + 2f32.powi(-7)
        );
        assert_eq!(bf16_value(bf16_bits(-2.5)), -2.5);
        assert!(bf16_value(bf16_bits(f32::NAN)).is_nan());
        assert_eq!(bf16_value(bf16_bits(f32::INFINITY)), f32::INFINITY);
        // The split keeps ≈ 16 bits: |x − hi − lo| ≤ u·|x − hi| ≤ u²·|x| = 2⁻¹⁶|x|.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..10_000 {
            let x: f32 = rng.random_range(-4.0..4.0);
            let (hi, lo) = bf16_split(x);
            let r = x as f64 - bf16_value(hi) as f64 - bf16_value(lo) as f64;
            assert!(
                r.abs() <= 2f64.powi(-16) * (x as f64).abs(),
                "{x}: residual {r}"
            );
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_packing_rounds_like_the_scalar_definition() {
        if !amx_or_skip("vector_packing_rounds_like_the_scalar_definition") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        // Values around rounding ties and NaN, in both storage orders and both layouts.
        let mut m = random(21, 45, &mut rng);
        m[[3, 4]] = 1.0 + 2f32.powi(-8);
        m[[5, 6]] = f32::NAN;
        let mt = m.t().to_owned();
        for view in [m.view(), mt.t()] {
            for part in [Part::Hi, Part::Lo] {
                for vnni in [false, true] {
                    let v = strided(&view);
                    let (mut fast, mut slow) = (ZERO_TILE, ZERO_TILE);
                    // SAFETY: AMX (hence AVX-512BW) is available.
                    unsafe { pack_tile_avx512(&mut fast, v, 16, 32, part, vnni) };
                    for x in 0..TILE {
                        for y in 0..CHUNK / 2 {
                            let h =
                                |d| bf16_bits(part_value(padded(&v, 16 + x, 32 + 2 * y + d), part));
                            let val = h(0) as u32 | (h(1) as u32) << 16;
                            slow.0[if vnni { y * TILE + x } else { x * TILE + y }] = val;
                        }
                    }
                    assert_eq!(fast.0, slow.0, "part {part:?} vnni {vnni}");
                }
            }
        }
    }

    /// Σ|a||b| per element of C, for the error bounds.
    fn magnitudes(a: ArrayView2<f32>, b: ArrayView2<f32>) -> Array2<f64> {
        let a = a.mapv(|x| x.abs() as f64);
        let b = b.mapv(|x| x.abs() as f64);
        a.dot(&b)
    }

    /// Checks `got` against the reference of `precision` (the same rounded operands summed
    /// in f64): the f32 sums of P·k products, then α·acc and the β update, err by at most
    /// (P·k + 2)·ε·(|α|·Σ|a||b| + |β·c₀|) (ε = 2u: a 2× margin over γₙ), and against the
    /// exact f64 product within the input-rounding bound of the module header on top of that.
    #[allow(clippy::too_many_arguments)]
    fn check(
        precision: Precision,
        alpha: f32,
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        beta: f32,
        c0: &Array2<f32>,
        got: &Array2<f32>,
    ) {
        let mut want = c0.clone();
        gemm_bf16_reference(precision, alpha, a, b, beta, &mut want.view_mut());
        let mut exact = c0.clone();
        super::super::gemm::gemm_reference(alpha, a, b, beta, &mut exact.view_mut());
        let mag = magnitudes(a, b);
        let np = parts(precision).0.len() as f64;
        let k = a.ncols() as f64;
        let rounding = match precision {
            Precision::Bf16 => 2f64.powi(-7) + 2f64.powi(-16),
            _ => 2f64.powi(-14),
        };
        let eps = f32::EPSILON as f64;
        for ((i, j), &g) in got.indexed_iter() {
            let c0v = if beta == 0.0 {
                0.0
            } else {
                (beta * c0[[i, j]]).abs() as f64
            };
            let scale = alpha.abs() as f64 * mag[[i, j]];
            let sums = (np * k + 2.0) * eps * (scale + c0v) + 1e-30;
            let (g, w, e) = (g as f64, want[[i, j]] as f64, exact[[i, j]] as f64);
            assert!(
                (g - w).abs() <= sums,
                "{precision} {:?} at ({i},{j}): got {g}, reference {w}, tol {sums}",
                (a.dim(), b.ncols())
            );
            let tol = rounding * scale + 2.0 * sums;
            assert!(
                (g - e).abs() <= tol,
                "{precision} at ({i},{j}): got {g}, exact {e}, tol {tol}"
            );
        }
    }

    /// Runs one shape through every storage order of A and B, with the given α, β.
    fn case(p: Precision, (m, k, n): (usize, usize, usize), alpha: f32, beta: f32, fallback: bool) {
        let mut rng = ChaCha8Rng::seed_from_u64((m * 1_000_003 + k * 1009 + n) as u64);
        let (a, at) = (random(m, k, &mut rng), random(k, m, &mut rng));
        let (b, bt) = (random(k, n, &mut rng), random(n, k, &mut rng));
        for (av, bv) in [
            (a.view(), b.view()),
            (at.t(), bt.t()),
            (a.view(), bt.t()),
            (at.t(), b.view()),
        ] {
            let c0 = random(m, n, &mut rng);
            let mut c = if beta == 0.0 {
                Array2::from_elem((m, n), f32::NAN)
            } else {
                c0.clone()
            };
            if fallback {
                let (pa, pb) = parts(p);
                let (ea, eb) = (expand_a(av, pa), expand_b(bv, pb));
                sgemm(alpha, ea.view(), eb.view(), beta, &mut c.view_mut());
            } else {
                gemm_bf16(p, alpha, av, bv, beta, &mut c.view_mut());
            }
            check(p, alpha, av, bv, beta, &c0, &c);
        }
    }

    const SHAPES: [(usize, usize, usize); 7] = [
        (1, 1, 1),
        (5, 3, 7),
        (17, 33, 15),
        (32, 64, 32),
        (45, 100, 70),
        (70, 530, 40),  // three k slices (KB chunks = 256 deep in bf16)
        (300, 65, 290), // several work units, edges in both
    ];

    #[test]
    fn amx_gemms_match_their_references() {
        if !amx_or_skip("amx_gemms_match_their_references") {
            return;
        }
        for p in [Precision::Bf16, Precision::Bf16x3] {
            for shape in SHAPES {
                case(p, shape, 1.0, 0.0, false);
            }
            case(p, (29, 47, 35), -0.5, 0.25, false);
            case(p, (29, 47, 35), 0.0, 0.5, false);
            case(p, (29, 47, 35), 2.0, 1.0, false);
        }
    }

    #[test]
    fn fallback_gemms_match_their_references() {
        for p in [Precision::Bf16, Precision::Bf16x3] {
            for shape in &SHAPES[..5] {
                case(p, *shape, 1.0, 0.0, true);
            }
            case(p, (29, 47, 35), -0.5, 0.25, true);
        }
    }

    #[test]
    fn amx_gemm_writes_column_major_and_strided_outputs() {
        if !amx_or_skip("amx_gemm_writes_column_major_and_strided_outputs") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (m, k, n) = (37, 50, 45);
        let (a, b, c0) = (
            random(m, k, &mut rng),
            random(k, n, &mut rng),
            random(m, n, &mut rng),
        );
        let mut ct = c0.t().to_owned();
        gemm_bf16(
            Precision::Bf16x3,
            0.5,
            a.view(),
            b.view(),
            2.0,
            &mut ct.view_mut().reversed_axes(),
        );
        check(
            Precision::Bf16x3,
            0.5,
            a.view(),
            b.view(),
            2.0,
            &c0,
            &ct.t().to_owned(),
        );
        let mut wide = Array2::<f32>::from_elem((m, 2 * n), f32::NAN);
        let mut cs = wide.slice_mut(ndarray::s![.., ..;2]);
        gemm_bf16(Precision::Bf16, 1.0, a.view(), b.view(), 0.0, &mut cs);
        check(
            Precision::Bf16,
            1.0,
            a.view(),
            b.view(),
            0.0,
            &c0,
            &cs.to_owned(),
        );
        assert!(wide
            .slice(ndarray::s![.., 1..;2])
            .iter()
            .all(|x| x.is_nan()));
    }

    #[test]
    fn amx_gemms_are_bit_identical_across_threads_and_prepacking() {
        if !amx_or_skip("amx_gemms_are_bit_identical_across_threads_and_prepacking") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        for p in [Precision::Bf16, Precision::Bf16x3] {
            for (m, k, n) in [(301, 700, 77), (130, 97, 650)] {
                let (a, bt, c0) = (
                    random(m, k, &mut rng),
                    random(n, k, &mut rng),
                    random(m, n, &mut rng),
                );
                let packed = AmxPackedB::new(bt.t(), p);
                let run = |threads: usize, prepacked: bool| {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap();
                    pool.install(|| {
                        let mut c = c0.clone();
                        match prepacked {
                            true => {
                                gemm_bf16_packed(1.0, a.view(), &packed, 0.5, &mut c.view_mut())
                            }
                            false => gemm_bf16(p, 1.0, a.view(), bt.t(), 0.5, &mut c.view_mut()),
                        }
                        c
                    })
                };
                let one = run(1, false);
                for (threads, prepacked) in [(2, false), (3, false), (4, true), (1, true)] {
                    let other = run(threads, prepacked);
                    assert!(
                        one.iter()
                            .zip(&other)
                            .all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{p} ({m},{k},{n}): {threads} threads (prepacked {prepacked}) differ"
                    );
                }
            }
        }
    }
}
