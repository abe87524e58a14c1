//! A packed, cache-blocked f32 GEMM with AVX-512, AVX2 and portable micro-kernels:
//! C ← α·A·B + β·C, with the same bits on every path.
//!
//! # Algorithm
//!
//! The structure is Goto & van de Geijn's (K. Goto, R. A. van de Geijn, *Anatomy of
//! high-performance matrix multiplication*, ACM TOMS 34(3), 2008) as refactored by BLIS
//! (F. G. Van Zee, R. A. van de Geijn, *BLIS: A framework for rapidly instantiating BLAS
//! functionality*, ACM TOMS 41(3), 2015): operands are copied ("packed") into contiguous,
//! 64-byte aligned buffers laid out in the exact order the micro-kernel reads them, and a
//! register-blocked micro-kernel computes an `MR × NR` tile of C as a sum of `kc` rank-1
//! updates held entirely in registers.
//!
//! ```text
//! for ic in 0..m step MB                       (only for very tall A: bounds the A buffer)
//!   for pc in 0..k step KC                     (k blocks, always in increasing order)
//!     if n ≤ NC (one jc block):
//!       pack B[pc.., 0..n] -> NR-col micro-panels, each kc × NR  (parallel over panels)
//!       parallel for (A micro-panel ir, chunk of B micro-panels):
//!         pack A micro-panel ir into a local kc × MR buffer (L1)
//!         for jr in chunk:  micro-kernel  C[ir, jr] ← α·Ã(ir)·B̃(jr) + β'·C[ir, jr]
//!     else:
//!       pack A[ic.., pc..] -> MR-row micro-panels, each kc × MR  (parallel)
//!       parallel for jc in 0..n step w  (w ≤ NC; a multiple of the thread count of blocks)
//!         pack B[pc.., jc..jc+w] -> the worker's own buffer (L2)
//!         for ir, for jr:  micro-kernel  C[ir, jr] ← α·Ã(ir)·B̃(jr) + β'·C[ir, jr]
//! ```
//!
//! with β' = β for the first k block and 1 afterwards.
//!
//! The micro-kernel vectorizes along n (C is row-major in every caller): `NR = 32` columns
//! are two zmm registers, `MR = 12` rows are broadcast one scalar at a time, so the tile is
//! 24 zmm accumulators + 2 B vectors + 1 broadcast = 27 of the 32 zmm registers; each k step
//! is 24 FMAs (12 cycles on the two 512-bit FMA ports) against 2 vector loads and 12
//! broadcasts, and 24 independent accumulator chains cover the 4-cycle FMA latency.
//!
//! Blocking, for this CPU (`lscpu`: Sapphire Rapids, L1d 48 KiB and L2 2 MiB per core,
//! L3 shared): the A micro-panel (`KC × MR` = 384·12·4 B = 18 KiB) stays in L1 while the
//! kernel sweeps the B block; the packed B block (`KC × NC` = 384·512·4 B = 768 KiB) stays in
//! each core's L2 and is streamed from there (≈ 11 B/cycle, far below L2 bandwidth); the
//! packed A block (`MB × KC`, ≤ 4.5 MiB) and C live in L3. A is packed once per k block (not
//! once per `jc`, as in the textbook loop order, because the workload's n = 2500 would
//! otherwise repack A five times), and B once in total for m ≤ `MB`. When n ≤ `NC` (the
//! workload's n = 300, where A is the 20 MB operand and each A element meets only 600 flops)
//! every A micro-panel is used by one work item only, so it is packed there, into an L1
//! buffer, instead of in a separate pass through a 3 MiB buffer that spills out of L2.
//!
//! Packing reads the operands through their strides, so transposed views (`.t()`) cost
//! nothing beyond a different packing loop: runs contiguous along the panel width (a
//! transposed A, a row-major B) are masked vector copies; runs contiguous along k (a
//! row-major A, a transposed B) are masked 16-lane gathers, one per k index (a scalar
//! transposing loop cost ~2 cycles per element and ~25% of the n = 300 GEMMs; the AVX2 path
//! transposes 8 × 8 blocks in registers instead, see `gemm/avx2.rs`). Edge tiles are
//! zero-padded in the packed buffers; the kernel then writes only the valid part of its tile,
//! and an edge panel ≤ 16 columns wide (n = 300 = 9·32 + 12) runs a half-width MR × 16
//! kernel.
//!
//! Measured on this machine (1 core, `examples/gemm_bench.rs`): the micro-kernel alone, on
//! L1-resident panels, runs at ≈ 170–180 GFLOP/s against ≈ 205 for a bare FMA loop (≈ 85%);
//! the whole GEMM at ≈ 130–140 GFLOP/s, ≈ 1.1–1.5× matrixmultiply in the same run.
//!
//! # Determinism
//!
//! Every element of C is the sum over the k blocks, in increasing order, of an FMA chain over
//! the block's k indices in increasing order, followed by `t = α·acc; c = fma(β', c, t)`.
//! Nothing of this depends on how the (ir, jr) tiles are distributed over threads, nor on
//! whether a tile is a full one (vector store) or an edge one (scalar store, same two
//! operations with `f32::mul_add`), so the result is bit-identical for any thread count.
//! The k sum is never split across threads. For the same reason a product whose k range is
//! cut at multiples of `KC` into consecutive calls, β = 1 after the first, has the bits of one
//! call (the sparse auto-encoder's row blocks rely on this), and [`sgemm_packed`] with a
//! [`PackedB`] has the bits of [`sgemm`]: the kernel reads the same packed panels.
//!
//! Inside the kernel, subnormal operands count as zero and subnormal results are flushed to
//! zero (MXCSR's DAZ and FTZ, set for each work item and restored after it): a term or an
//! element of C below 2⁻¹²⁶ ≈ 1.2·10⁻³⁸ is 0. This avoids the ~100-cycle micro-code assist of
//! every FMA that meets a subnormal, which made the fine-tuning gradient δᵀa⁽¹⁾ on trained
//! logistic units (whole columns of σ(z) < 2⁻¹²⁶) ~200× slower (see `FlushSubnormals`).
//!
//! # Rust version
//!
//! The AVX-512 intrinsics used here are stable since Rust 1.89, above the workspace's declared
//! `rust-version` (1.85); `lib.rs` tells clippy so (`#[clippy::msrv = "1.89"]`), and the
//! workspace MSRV should be raised to 1.89 to match.
//!
//! # Paths
//!
//! The blocked driver above is generic over a `Micro`: its micro-kernel, its packing and its
//! blocking (`MR`, `NR`, `NC`, `MB`; `KC` is common, it decides the bits). Three exist:
//!
//! - AVX-512 (this file): 12 × 32, as described above;
//! - AVX2 + FMA (`gemm/avx2.rs`): 6 × 16 on 12 ymm accumulators, `NC = 320` for a 512 KiB
//!   L2, register transposes instead of gathers;
//! - portable (`gemm/scalar.rs`): 4 × 8 with `f32::mul_add`, flushing subnormals explicitly
//!   instead of through MXCSR (see its header for the one boundary case where that differs).
//!
//! Each runs the per-element sequence of "Determinism", so all three give the same bits for
//! every shape, stride, α, β and thread count (tests below, on the paths the CPU runs).
//! [`sgemm`] runs the path of [`crate::kernels::dispatch::selected`] (the widest the CPU has,
//! or `BIDIRNET_KERNELS`); [`sgemm_with`] runs a given one; [`kernel_path`] names the one in
//! use. Degenerate cases (m or n = 0; k = 0 or α = 0, where C ← β·C) are handled directly,
//! identically on every path. `crate::kernels::linalg::gemm` routes `f32` here and `f64` to
//! ndarray's `general_mat_mul`.

use super::dispatch::{selected, KernelPath};
use ndarray::{ArrayView2, ArrayViewMut2};
use rayon::prelude::*;
use std::cell::RefCell;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(test)]
mod golden;
mod micro;
mod scalar;

#[cfg(target_arch = "x86_64")]
use micro::pack_vec;
use micro::Micro;
pub use micro::KC;

/// The largest `MR` of any path (sizes the work items' local A panel).
const MR_MAX: usize = 12;

/// The AVX-512 path (this file's micro-kernel and packing).
#[cfg(target_arch = "x86_64")]
struct Avx512;

#[cfg(target_arch = "x86_64")]
impl Micro for Avx512 {
    const MR: usize = MR;
    const NR: usize = NR;
    const NC: usize = NC;
    const MB: usize = MB;
    const SETS_MXCSR: bool = true;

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
        // A last panel at most 16 wide (n = 300 = 9·32 + 12) runs the half-width kernel
        // instead of wasting half of its FMAs on padding.
        if n_eff <= NR / 2 {
            kernel_avx512::<1>(kc, a, b, c, rs_c, cs_c, m_eff, n_eff, alpha, beta)
        } else {
            kernel_avx512::<2>(kc, a, b, c, rs_c, cs_c, m_eff, n_eff, alpha, beta)
        }
    }
}

/// Rows of an AVX-512 micro-tile (broadcast dimension).
pub const MR: usize = 12;
/// Columns of an AVX-512 micro-tile (vector dimension: two 16-lane zmm registers).
pub const NR: usize = 32;
/// Width of an AVX-512 packed B block: KC × NC f32 = 768 KiB, resident in L2 (2 MiB).
pub const NC: usize = 512;
/// How many k steps ahead the kernel prefetches its B micro-panel.
#[cfg(target_arch = "x86_64")]
const PF_B: usize = 16;
/// Rows of a packed A block: bounds its buffer to MB × KC f32 = 4.5 MiB.
pub const MB: usize = 3072;

/// A strided matrix seen through a raw pointer: element (i, j) is at `ptr + i·rs + j·cs`
/// (shared with the AMX kernels).
#[derive(Clone, Copy)]
pub(super) struct Mat {
    pub(super) ptr: *mut f32,
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) rs: isize,
    pub(super) cs: isize,
}

// SAFETY: `Mat` is only shared between the threads of one GEMM call (`sgemm` or an AMX one);
// operands are only read, and each thread writes a disjoint set of C tiles.
unsafe impl Send for Mat {}
unsafe impl Sync for Mat {}

impl Mat {
    /// The matrix of an ndarray view: its pointer, shape `(rows, cols)` and strides.
    pub(super) fn of(ptr: *const f32, (rows, cols): (usize, usize), strides: &[isize]) -> Mat {
        Mat {
            ptr: ptr as *mut f32,
            rows,
            cols,
            rs: strides[0],
            cs: strides[1],
        }
    }
    fn t(self) -> Mat {
        Mat {
            ptr: self.ptr,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
    /// The pointer, through a method so closures capture the whole (`Sync`) `Mat`.
    #[inline(always)]
    fn base(&self) -> *mut f32 {
        self.ptr
    }
    #[inline(always)]
    pub(super) unsafe fn at(&self, i: usize, j: usize) -> *mut f32 {
        self.ptr.offset(i as isize * self.rs + j as isize * self.cs)
    }
}

/// 64-byte aligned storage unit for the packing buffers.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Align64([f32; 16]);

thread_local! {
    // Reused packing buffers of the calling thread. They are taken out (and put back) rather
    // than borrowed, so a nested call on the same thread (a rayon worker running another
    // task while it waits) just allocates its own.
    static PACK_A: RefCell<Vec<Align64>> = const { RefCell::new(Vec::new()) };
    static PACK_B: RefCell<Vec<Align64>> = const { RefCell::new(Vec::new()) };
}

fn take_buf(
    key: &'static std::thread::LocalKey<RefCell<Vec<Align64>>>,
    len: usize,
) -> Vec<Align64> {
    let mut v = key.with(|b| std::mem::take(&mut *b.borrow_mut()));
    let units = len.div_ceil(16);
    if v.len() < units {
        v = vec![Align64([0.0; 16]); units];
    }
    v
}

fn put_buf(key: &'static std::thread::LocalKey<RefCell<Vec<Align64>>>, v: Vec<Align64>) {
    key.with(|b| *b.borrow_mut() = v);
}

/// C ← α·A·B + β·C for f32 views of any strides. A: (m, k), B: (k, n), C: (m, n).
///
/// Panics unless A (m, k) · B (k, n) fits C (m, n).
fn check_shapes((m, k): (usize, usize), (k2, n): (usize, usize), c: (usize, usize)) {
    assert_eq!(k, k2, "gemm: inner dimensions differ");
    assert_eq!(c, (m, n), "gemm: output shape mismatch");
}

/// β = 0 does not read C (it may hold NaN). Panics on mismatched shapes. Runs on the path
/// [`kernel_path`] names.
pub fn sgemm(
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    sgemm_with(selected(), alpha, a, b, beta, c)
}

/// [`sgemm`] on a given path (the bits are the same on every path). Panics if the CPU does
/// not run `path` ([`KernelPath::supported`]) or on mismatched shapes.
pub fn sgemm_with(
    path: KernelPath,
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    check_shapes(a.dim(), b.dim(), c.dim());
    assert!(
        path.supported(),
        "gemm: this CPU cannot run the {} path",
        path.name()
    );
    let am = Mat::of(a.as_ptr(), a.dim(), a.strides());
    let bm = Mat::of(b.as_ptr(), b.dim(), b.strides());
    let cm = Mat::of(c.as_mut_ptr(), c.dim(), c.strides());
    // SAFETY: the three `Mat`s describe live views with their own shapes and strides; `c` is
    // borrowed mutably for the whole call.
    unsafe { sgemm_raw(path, alpha, am, bm, beta, cm) }
}

/// The name of the path [`sgemm`] runs on: `"avx512"`, `"avx2"` or `"scalar"`.
pub fn kernel_path() -> &'static str {
    selected().name()
}

/// Whether the f32 kernels run the AVX-512 path in this process.
pub fn avx512_available() -> bool {
    selected() == KernelPath::Avx512
}

/// C ← β·C, with β = 0 writing zeros without reading C.
unsafe fn scale(c: Mat, beta: f32) {
    for i in 0..c.rows {
        for j in 0..c.cols {
            let p = c.at(i, j);
            *p = if beta == 0.0 { 0.0 } else { beta * *p };
        }
    }
}

unsafe fn sgemm_raw(path: KernelPath, alpha: f32, a: Mat, b: Mat, beta: f32, c: Mat) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 || alpha == 0.0 {
        scale(c, beta);
        return;
    }
    // The kernel's fast store wants C's rows contiguous; a column-major C is handled as
    // Cᵀ ← α·Bᵀ·Aᵀ + β·Cᵀ.
    let (a, b, c) = if c.cs != 1 && c.rs == 1 {
        (b.t(), a.t(), c.t())
    } else {
        (a, b, c)
    };
    blocked_on(path, alpha, a, BSource::Strided(b), b.cols, beta, c)
}

/// [`blocked_from`] on the micro-kernel of `path`.
unsafe fn blocked_on(
    path: KernelPath,
    alpha: f32,
    a: Mat,
    b_src: BSource,
    n: usize,
    beta: f32,
    c: Mat,
) {
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 => blocked_from::<Avx512>(alpha, a, b_src, n, beta, c),
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 => blocked_from::<avx2::Avx2>(alpha, a, b_src, n, beta, c),
        _ => blocked_from::<scalar::Scalar>(alpha, a, b_src, n, beta, c),
    }
}

/// While alive, the calling thread's vector unit treats subnormal operands as zero (MXCSR.DAZ)
/// and flushes subnormal results to zero (MXCSR.FTZ); the previous mode comes back on drop.
///
/// Why: an FMA that reads or produces a subnormal takes a micro-code assist of ~100 cycles
/// instead of 1/2. Trained logistic units give subnormals: σ(z) < 2⁻¹²⁶ for z < −87, and a
/// hidden unit that is off for every example makes whole columns of a⁽ˡ⁾ subnormal. The
/// fine-tuning gradient δᵀa⁽¹⁾ (300 × 2018 × 300) then ran at ~0.7 GFLOP/s instead of ~150,
/// and fine-tuning took 2× the time of the first auto-encoder (`bench --only office`). What
/// changes: a term below 2⁻¹²⁶ ≈ 1.2·10⁻³⁸ counts as zero, an element of C below it is 0.
/// Each tile is computed under the same mode on every thread, so the result stays
/// bit-identical across thread counts.
struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    const DAZ_FTZ: u32 = (1 << 6) | (1 << 15);

    fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let mut saved = 0u32;
            let flushed;
            // SAFETY: stmxcsr/ldmxcsr read and write one u32 and the control register; the
            // new value only sets DAZ and FTZ (no exception is unmasked).
            unsafe {
                std::arch::asm!("stmxcsr [{}]", in(reg) &mut saved, options(nostack, preserves_flags));
                flushed = saved | Self::DAZ_FTZ;
                std::arch::asm!("ldmxcsr [{}]", in(reg) &flushed, options(nostack, preserves_flags, readonly));
            }
            FlushSubnormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushSubnormals {}
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        // SAFETY: restores the value read in `new`.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &self.saved, options(nostack, preserves_flags, readonly));
        }
    }
}

/// Where `blocked` finds B's packed blocks: packed from a strided B at each call, or
/// already packed once ([`PackedB`]).
#[derive(Clone, Copy)]
enum BSource<'a> {
    Strided(Mat),
    Packed(&'a PackedB),
}

unsafe fn blocked_from<K: Micro>(alpha: f32, a: Mat, b_src: BSource, n: usize, beta: f32, c: Mat) {
    const { assert!(K::MR <= MR_MAX && K::NR % 8 == 0 && K::NC % K::NR == 0) };
    let (mr, nr) = (K::MR, K::NR);
    let (m, k) = (a.rows, a.cols);
    let threads = rayon::current_num_threads().max(1);
    let mb = m.min(K::MB);
    let kc_max = k.min(KC);
    let nc_blk = K::block_width(n, kc_max);
    let nc_max = n.min(nc_blk);
    // With a single jc block (n ≤ NC, e.g. the workload's n = 300 on AVX-512, where A is the
    // large operand), each A micro-panel is used once: pack it inside its work item, into L1,
    // instead of in a separate pass through a buffer that spills to L3.
    let fused = n <= nc_blk;
    // Packed A block: ⌈mb/MR⌉ micro-panels, each kc × MR (row p of panel holds A[i0..i0+MR, p]).
    let a_len = if fused {
        0
    } else {
        mb.div_ceil(mr) * mr * kc_max
    };
    let mut abuf = take_buf(&PACK_A, a_len);
    // Packed B block: ⌈nc/NR⌉ micro-panels, each kc × NR (row p holds B[p, j0..j0+NR]).
    let b_len = match b_src {
        BSource::Strided(_) => nc_max.div_ceil(nr) * nr * kc_max,
        BSource::Packed(_) => 0,
    };
    let mut bbuf = take_buf(&PACK_B, b_len);
    let abase = Mat::of(abuf.as_mut_ptr() as *const f32, (0, 0), &[0, 0]);
    let bbase = Mat::of(bbuf.as_mut_ptr() as *const f32, (0, 0), &[0, 0]);

    for ic in (0..m).step_by(K::MB) {
        let mcur = (m - ic).min(K::MB);
        let a_panels = mcur.div_ceil(mr);
        for pc in (0..k).step_by(KC) {
            let kc = (k - pc).min(KC);
            let beta_eff = if pc == 0 { beta } else { 1.0 };
            if !fused {
                (0..a_panels).into_par_iter().for_each(|ir| {
                    let rows = (mcur - ir * mr).min(mr);
                    let dst = abase.base().add(ir * mr * kc);
                    K::pack(dst, mr, a.at(ic + ir * mr, pc), rows, a.rs, a.cs, kc);
                });
                let panel = PackedPanelA {
                    base: abase,
                    panels: a_panels,
                    rows: mcur,
                    kc,
                };
                let width = balanced_width(n, nc_blk, threads, nr);
                let cblock = Mat {
                    ptr: c.at(ic, 0),
                    ..c
                };
                column_blocks::<K>(alpha, panel, b_src, pc, n, width, beta_eff, cblock);
                continue;
            }
            for jc in (0..n).step_by(nc_blk) {
                let ncur = (n - jc).min(nc_blk);
                let b_panels = ncur.div_ceil(nr);
                let bblock = match b_src {
                    BSource::Strided(b) => {
                        pack_b_block::<K>(bbase.base(), b, pc, kc, jc, ncur);
                        bbase
                    }
                    BSource::Packed(p) => Mat {
                        ptr: p.block(pc, jc) as *mut f32,
                        ..bbase
                    },
                };
                // Work items: (A micro-panel, chunk of B micro-panels). Split the n range
                // only when there are too few A panels to keep every thread busy.
                let want = 8 * threads;
                let nsplit = want.div_ceil(a_panels).clamp(1, b_panels);
                let chunk = b_panels.div_ceil(nsplit);
                let nchunks = b_panels.div_ceil(chunk);
                (0..a_panels * nchunks).into_par_iter().for_each(|item| {
                    let _flush = K::SETS_MXCSR.then(FlushSubnormals::new);
                    let (ir, ch) = (item / nchunks, item % nchunks);
                    let rows = (mcur - ir * mr).min(mr);
                    // Local A micro-panel for the fused case: kc × MR, at most 18 KiB, left
                    // uninitialized (`pack` writes all of it, padding included).
                    let mut local = std::mem::MaybeUninit::<[Align64; KC * MR_MAX / 16]>::uninit();
                    let ap = if fused {
                        let dst = local.as_mut_ptr() as *mut f32;
                        K::pack(dst, mr, a.at(ic + ir * mr, pc), rows, a.rs, a.cs, kc);
                        dst as *const f32
                    } else {
                        abase.base().add(ir * mr * kc) as *const f32
                    };
                    let tiles = ch * chunk..((ch + 1) * chunk).min(b_panels);
                    let ahead = NextPanel::new(
                        fused && ir + 1 < a_panels,
                        a,
                        ic + (ir + 1) * mr,
                        pc,
                        kc,
                        mr,
                        tiles.len(),
                    );
                    for (q, jr) in tiles.enumerate() {
                        ahead.prefetch_part(q);
                        let cols = (ncur - jr * nr).min(nr);
                        let bp = bblock.base().add(jr * nr * kc);
                        let cp = c.at(ic + ir * mr, jc + jr * nr);
                        K::tile(kc, ap, bp, cp, c.rs, c.cs, rows, cols, alpha, beta_eff);
                    }
                });
            }
        }
    }
    put_buf(&PACK_A, abuf);
    put_buf(&PACK_B, bbuf);
}

/// A packed A block: `panels` micro-panels of kc × MR for `rows` rows of A.
#[derive(Clone, Copy)]
struct PackedPanelA {
    base: Mat,
    panels: usize,
    rows: usize,
    kc: usize,
}

/// The width of the jc blocks that [`column_blocks`] shares among `threads`: at most `cap`,
/// a multiple of `nr`, and as many blocks as a multiple of the thread count, so that every
/// thread gets the same number (n = 2048 on 2 threads: 8 blocks of 256, not 7 of 304).
fn balanced_width(n: usize, cap: usize, threads: usize, nr: usize) -> usize {
    let blocks = n.div_ceil(cap).div_ceil(threads) * threads;
    n.div_ceil(blocks).div_ceil(nr) * nr
}

/// One k block of the n > block case: the jc blocks of C (columns jc..jc+width) in parallel,
/// each packing its own B block into its worker's buffer (L2) and sweeping every micro-panel
/// of the packed A block against it. One fork-join per k block, against two per (k block, jc
/// block) when the threads share each B block, and B is read by one core only. The bits are
/// those of the shared-block loop: each tile's k order does not depend on the n blocking.
#[allow(clippy::too_many_arguments)]
unsafe fn column_blocks<K: Micro>(
    alpha: f32,
    a: PackedPanelA,
    b_src: BSource,
    pc: usize,
    n: usize,
    width: usize,
    beta: f32,
    c: Mat,
) {
    let (mr, nr, kc) = (K::MR, K::NR, a.kc);
    (0..n.div_ceil(width)).into_par_iter().for_each(|jb| {
        let _flush = K::SETS_MXCSR.then(FlushSubnormals::new);
        let jc = jb * width;
        let ncur = (n - jc).min(width);
        let b_panels = ncur.div_ceil(nr);
        let mut own = Vec::new();
        let bblock = match b_src {
            BSource::Strided(b) => {
                own = take_buf(&PACK_B, b_panels * nr * kc);
                let dst = own.as_mut_ptr() as *mut f32;
                for jr in 0..b_panels {
                    let cols = (ncur - jr * nr).min(nr);
                    K::pack(
                        dst.add(jr * nr * kc),
                        nr,
                        b.at(pc, jc + jr * nr),
                        cols,
                        b.cs,
                        b.rs,
                        kc,
                    );
                }
                dst as *const f32
            }
            BSource::Packed(p) => p.block(pc, jc),
        };
        for ir in 0..a.panels {
            let rows = (a.rows - ir * mr).min(mr);
            let ap = a.base.base().add(ir * mr * kc) as *const f32;
            for jr in 0..b_panels {
                let cols = (ncur - jr * nr).min(nr);
                let bp = bblock.add(jr * nr * kc);
                let cp = c.at(ir * mr, jc + jr * nr);
                K::tile(kc, ap, bp, cp, c.rs, c.cs, rows, cols, alpha, beta);
            }
        }
        if matches!(b_src, BSource::Strided(_)) {
            put_buf(&PACK_B, own);
        }
    });
}

/// The source of the A micro-panel a fused work item packs next (rows i0.., columns pc..pc+kc
/// of a row-major A), prefetched a part per tile while this item computes: the rows are short
/// runs in memory (kc·4 B each) that the hardware prefetchers pick up too late.
struct NextPanel {
    row0: *const f32,
    rs: isize,
    rows: usize,
    lines_per_row: usize,
    per_tile: usize,
}

impl NextPanel {
    /// Nothing to prefetch unless `wanted` and A is row-major.
    unsafe fn new(
        wanted: bool,
        a: Mat,
        i0: usize,
        pc: usize,
        kc: usize,
        mr: usize,
        tiles: usize,
    ) -> Self {
        let on = wanted && a.cs == 1 && i0 < a.rows;
        let rows = if on { (a.rows - i0).min(mr) } else { 0 };
        let lines_per_row = (kc * 4).div_ceil(64) + 1;
        NextPanel {
            row0: if on { a.at(i0, pc) } else { std::ptr::null() },
            rs: a.rs,
            rows,
            lines_per_row,
            per_tile: (rows * lines_per_row).div_ceil(tiles.max(1)),
        }
    }

    /// Prefetches the `q`-th share of the panel's cache lines (a no-op off x86_64).
    #[inline(always)]
    unsafe fn prefetch_part(&self, q: usize) {
        for line in q * self.per_tile..((q + 1) * self.per_tile).min(self.rows * self.lines_per_row)
        {
            let (t, l) = (line / self.lines_per_row, line % self.lines_per_row);
            // Wrapping: the last line may lie past the end of A (a prefetch never faults).
            let p = (self.row0 as *const i8)
                .wrapping_offset(t as isize * self.rs * 4)
                .wrapping_add(64 * l);
            prefetch_t0(p);
        }
    }
}

/// A hint to bring the cache line at `p` into L1 (`prefetcht0`); nothing off x86_64.
#[inline(always)]
unsafe fn prefetch_t0(p: *const i8) {
    #[cfg(target_arch = "x86_64")]
    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p);
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Packs B[pc..pc+kc, jc..jc+ncur] into ⌈ncur/NR⌉ micro-panels at `dst`, each kc × NR
/// (parallel over panels).
unsafe fn pack_b_block<K: Micro>(
    dst: *mut f32,
    b: Mat,
    pc: usize,
    kc: usize,
    jc: usize,
    ncur: usize,
) {
    let base = Mat { ptr: dst, ..b };
    let nr = K::NR;
    (0..ncur.div_ceil(nr)).into_par_iter().for_each(|jr| {
        let cols = (ncur - jr * nr).min(nr);
        let dst = base.base().add(jr * nr * kc);
        // B micro-panel: t indexes columns (stride cs), p rows (stride rs).
        K::pack(dst, nr, b.at(pc, jc + jr * nr), cols, b.cs, b.rs, kc);
    });
}

/// A (k, n) right-hand operand packed once, in the micro-panel layout of every (k block,
/// n block) that [`sgemm`] packs at each call, for repeated products with the same B (the
/// weights of a network at inference). [`sgemm_packed`] with it gives the bits of [`sgemm`]
/// with the strided B: the kernel reads the same packed panels. The layout is that of the
/// path [`sgemm`] runs on when the operand is packed, and [`sgemm_packed`] runs that path.
pub struct PackedB {
    k: usize,
    n: usize,
    path: KernelPath,
    /// The (pc, jc) blocks in loop order, each ⌈nc/NR⌉ micro-panels of kc × NR.
    panels: Vec<Align64>,
}

impl PackedB {
    /// Packs `b` (k, n), any strides.
    pub fn new(b: ArrayView2<f32>) -> Self {
        Self::with_path(selected(), b)
    }

    /// Packs `b` for `path` (which the CPU must run).
    fn with_path(path: KernelPath, b: ArrayView2<f32>) -> Self {
        assert!(
            path.supported(),
            "gemm: this CPU cannot run the {} path",
            path.name()
        );
        let (k, n) = b.dim();
        let (nr, nc) = path_blocking(path);
        let panels = vec![Align64([0.0; 16]); k * n.div_ceil(nr) * nr / 16 + 1];
        let bm = Mat::of(b.as_ptr(), (k, n), b.strides());
        let mut packed = PackedB { k, n, path, panels };
        let base = packed.panels.as_mut_ptr() as *mut f32;
        for pc in (0..k).step_by(KC) {
            let kc = (k - pc).min(KC);
            for jc in (0..n).step_by(nc) {
                let ncur = (n - jc).min(nc);
                // SAFETY: `bm` describes the live view `b`; the block lies inside `panels`
                // (k · ⌈n/NR⌉ · NR floats in all).
                unsafe {
                    let dst = base.add(packed.offset(pc, jc));
                    match path {
                        #[cfg(target_arch = "x86_64")]
                        KernelPath::Avx512 => pack_b_block::<Avx512>(dst, bm, pc, kc, jc, ncur),
                        #[cfg(target_arch = "x86_64")]
                        KernelPath::Avx2 => pack_b_block::<avx2::Avx2>(dst, bm, pc, kc, jc, ncur),
                        _ => pack_b_block::<scalar::Scalar>(dst, bm, pc, kc, jc, ncur),
                    }
                }
            }
        }
        packed
    }

    /// (k, n).
    pub fn dim(&self) -> (usize, usize) {
        (self.k, self.n)
    }

    /// Offset (in floats) of block (pc, jc): the blocks before it in loop order. Every k block
    /// holds all ⌈n/NR⌉ panels; block jc within it starts after ⌈jc/NR⌉ of them.
    fn offset(&self, pc: usize, jc: usize) -> usize {
        let nr = path_blocking(self.path).0;
        let panel_width = self.n.div_ceil(nr) * nr;
        pc * panel_width + jc * (self.k - pc).min(KC)
    }

    fn block(&self, pc: usize, jc: usize) -> *const f32 {
        // SAFETY: the offset of a block inside the buffer `new` allocated.
        unsafe { (self.panels.as_ptr() as *const f32).add(self.offset(pc, jc)) }
    }
}

/// (NR, NC) of a path.
fn path_blocking(path: KernelPath) -> (usize, usize) {
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 => (Avx512::NR, Avx512::NC),
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 => (avx2::Avx2::NR, avx2::Avx2::NC),
        _ => (scalar::Scalar::NR, scalar::Scalar::NC),
    }
}

/// C ← α·A·B + β·C with B packed beforehand; the bits of [`sgemm`] on the same B.
pub fn sgemm_packed(
    alpha: f32,
    a: ArrayView2<f32>,
    b: &PackedB,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    check_shapes(a.dim(), b.dim(), c.dim());
    let ((m, k), n) = (a.dim(), b.dim().1);
    let am = Mat::of(a.as_ptr(), (m, k), a.strides());
    let cm = Mat::of(c.as_mut_ptr(), (m, n), c.strides());
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: `am` and `cm` describe live views (c borrowed mutably for the call); `b` holds
    // every packed block of a (k, n) operand.
    unsafe {
        if k == 0 || alpha == 0.0 {
            return scale(cm, beta);
        }
        blocked_on(b.path, alpha, am, BSource::Packed(b), n, beta, cm)
    }
}

/// [`pack_vec`]'s `sp = 1` case with AVX-512 gathers: `dst[p·W + t] = src[t·st + p]`, t < w.
/// The caller has zero-filled the padding when w < W.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pack_gather(
    dst: *mut f32,
    width: usize,
    src: *const f32,
    w: usize,
    st: isize,
    kc: usize,
) {
    use std::arch::x86_64::*;
    let lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    for g in (0..w).step_by(16) {
        let cnt = (w - g).min(16);
        let mask: __mmask16 = if cnt == 16 { 0xffff } else { (1u16 << cnt) - 1 };
        let idx = _mm512_mullo_epi32(lanes, _mm512_set1_epi32(st as i32));
        let base = src.offset(g as isize * st);
        for p in 0..kc {
            let v = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), mask, idx, base.add(p));
            _mm512_mask_storeu_ps(dst.add(p * width + g), mask, v);
        }
    }
}

/// [`pack_vec`]'s `st = 1` case: `dst[p·W + t] = src[t + p·sp]`, t < w, by masked vector copies.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pack_contig(
    dst: *mut f32,
    width: usize,
    src: *const f32,
    w: usize,
    sp: isize,
    kc: usize,
) {
    use std::arch::x86_64::*;
    for g in (0..w).step_by(16) {
        let cnt = (w - g).min(16);
        let mask: __mmask16 = if cnt == 16 { 0xffff } else { (1u16 << cnt) - 1 };
        for p in 0..kc {
            let v = _mm512_maskz_loadu_ps(mask, src.offset(p as isize * sp).add(g));
            _mm512_mask_storeu_ps(dst.add(p * width + g), mask, v);
        }
    }
}

/// The MR × (16·NV) micro-kernel: C[0..m_eff, 0..n_eff] ← α·Ã·B̃ + β·C, with Ã the packed
/// kc × MR A micro-panel and B̃ the packed kc × NR B micro-panel (both 64-byte aligned; with
/// NV = 1 only the first 16 columns of B̃ are read). β = 0 does not read C.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel_avx512<const NV: usize>(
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
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_setzero_ps(); NV]; MR];
    // Bring the C tile towards L1 while the k loop runs (it is written once at the end).
    if cs_c == 1 {
        for i in 0..m_eff {
            let cp = c.offset(i as isize * rs_c) as *const i8;
            for h in 0..NV {
                _mm_prefetch::<_MM_HINT_T0>(cp.add(64 * h));
            }
        }
    }
    let mut ap = a;
    let mut bp = b;
    // One k step: 2 vector loads of B̃, 12 broadcasts of Ã, 24 FMAs. B̃ streams from L2, so
    // it is prefetched `PF_B` steps ahead (the hardware streamer alone lags at this rate).
    macro_rules! step {
        ($p:expr) => {{
            let bq = bp.add($p * NR);
            let mut bv = [_mm512_setzero_ps(); NV];
            for (h, v) in bv.iter_mut().enumerate() {
                _mm_prefetch::<_MM_HINT_T0>(bq.add(PF_B * NR + 16 * h) as *const i8);
                *v = _mm512_load_ps(bq.add(16 * h));
            }
            let aq = ap.add($p * MR);
            for (i, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*aq.add(i));
                for (r, &v) in row.iter_mut().zip(&bv) {
                    *r = _mm512_fmadd_ps(av, v, *r);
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
    let va = _mm512_set1_ps(alpha);
    if m_eff == MR && n_eff == 16 * NV && cs_c == 1 {
        let vb = _mm512_set1_ps(beta);
        for (i, row) in acc.iter().enumerate() {
            let cp = c.offset(i as isize * rs_c);
            for (h, &v) in row.iter().enumerate() {
                let t = _mm512_mul_ps(va, v);
                let r = if beta == 0.0 {
                    t
                } else {
                    _mm512_fmadd_ps(vb, _mm512_loadu_ps(cp.add(16 * h)), t)
                };
                _mm512_storeu_ps(cp.add(16 * h), r);
            }
        }
    } else {
        // Edge tile or strided C: the same two roundings (α·acc, then fma with β·c), scalar.
        let mut tile = [Align64([0.0; 16]); 2 * MR]; // MR × NR, row-major
        for (i, row) in acc.iter().enumerate() {
            for (h, &v) in row.iter().enumerate() {
                _mm512_store_ps(tile[2 * i + h].0.as_mut_ptr(), _mm512_mul_ps(va, v));
            }
        }
        for i in 0..m_eff {
            for j in 0..n_eff {
                let t = tile[2 * i + j / 16].0[j % 16];
                let p = c.offset(i as isize * rs_c + j as isize * cs_c);
                *p = if beta == 0.0 { t } else { beta.mul_add(*p, t) };
            }
        }
    }
}

/// The plain reference: C ← α·A·B + β·C by a triple loop accumulated in f64 (β = 0 does not
/// read C). For tests.
pub fn gemm_reference(
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    c: &mut ArrayViewMut2<f32>,
) {
    let (m, k) = a.dim();
    let n = b.ncols();
    assert_eq!(b.nrows(), k);
    assert_eq!(c.dim(), (m, n));
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0f64;
            for p in 0..k {
                s += a[[i, p]] as f64 * b[[p, j]] as f64;
            }
            let t = alpha as f64 * s;
            c[[i, j]] = if beta == 0.0 {
                t as f32
            } else {
                (t + beta as f64 * c[[i, j]] as f64) as f32
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
        Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.0f32..1.0))
    }

    /// Checks `got` against the f64 reference element by element. The tolerance is the
    /// classical forward error bound of a length-k dot product in floating point,
    /// |fl(Σ aᵢbᵢ) − Σ aᵢbᵢ| ≤ γₖ Σ |aᵢ||bᵢ| with γₖ = k·u/(1 − k·u), u = ε/2, plus the
    /// two roundings of α·acc and of the β update: we allow (k + 2)·ε·(|α|·Σ|a||b| + |β||c₀|)
    /// (ε = 2u gives a 2× margin) plus a tiny absolute term for exact zeros.
    fn check(
        alpha: f32,
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        beta: f32,
        c0: &Array2<f32>,
        got: &Array2<f32>,
    ) {
        let (m, k) = a.dim();
        let n = b.ncols();
        let mut want = c0.clone();
        gemm_reference(alpha, a, b, beta, &mut want.view_mut());
        let eps = f32::EPSILON as f64;
        for i in 0..m {
            for j in 0..n {
                let mag: f64 = (0..k)
                    .map(|p| (a[[i, p]] as f64 * b[[p, j]] as f64).abs())
                    .sum();
                let c0v = if beta == 0.0 {
                    0.0
                } else {
                    (beta as f64 * c0[[i, j]] as f64).abs()
                };
                let tol = (k as f64 + 2.0) * eps * (alpha.abs() as f64 * mag + c0v) + 1e-30;
                let (g, w) = (got[[i, j]] as f64, want[[i, j]] as f64);
                assert!(
                    (g - w).abs() <= tol,
                    "({m},{k},{n}) α={alpha} β={beta} at ({i},{j}): got {g}, want {w}, tol {tol}"
                );
            }
        }
    }

    /// Runs one case with every combination of transposed storage for A and B.
    fn case(m: usize, k: usize, n: usize, alpha: f32, beta: f32, rng: &mut ChaCha8Rng) {
        let a = random(m, k, rng);
        let at = random(k, m, rng); // stored transposed: at.t() is (m, k)
        let b = random(k, n, rng);
        let bt = random(n, k, rng);
        for (av, bv) in [
            (a.view(), b.view()),
            (at.t(), b.view()),
            (a.view(), bt.t()),
            (at.t(), bt.t()),
        ] {
            let c0 = random(m, n, rng);
            let mut c = if beta == 0.0 {
                Array2::from_elem((m, n), f32::NAN)
            } else {
                c0.clone()
            };
            sgemm(alpha, av, bv, beta, &mut c.view_mut());
            check(alpha, av, bv, beta, &c0, &c);
        }
    }

    #[test]
    fn gemm_matches_reference_on_edge_shapes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dims = [1, 2, 11, 12, 13, 31, 32, 33, 47];
        for &m in &dims {
            for &n in &dims {
                for &k in &[1, 3, 17] {
                    case(m, k, n, 1.0, 0.0, &mut rng);
                }
            }
        }
    }

    #[test]
    fn gemm_matches_reference_across_blocks_alpha_beta() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // k > KC (several k blocks, β' = 1 after the first), n > NC (several jc blocks).
        for &(alpha, beta) in &[
            (1.0, 0.0),
            (1.0, 1.0),
            (-0.5, 0.25),
            (2.0, -1.0),
            (0.0, 0.5),
            (0.0, 0.0),
        ] {
            case(29, KC + 7, NC + 45, alpha, beta, &mut rng);
        }
        case(1, 1, 1, 3.0, 2.0, &mut rng);
        case(1, 800, 1, 1.0, 0.0, &mut rng);
        // Tall / skinny.
        case(700, 5, 3, 1.0, 0.0, &mut rng);
        case(3, 5, 700, 1.0, 0.5, &mut rng);
        case(2, 1000, 2, 1.0, 0.0, &mut rng);
    }

    #[test]
    fn gemm_matches_reference_on_scaled_workload_shapes() {
        // The five GEMMs of the 2500→300 auto-encoder on N = 2018, scaled down by ~8.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (nn, v, h) = (253, 313, 38);
        let x = random(nn, v, &mut rng);
        let w1 = random(h, v, &mut rng);
        let w2 = random(v, h, &mut rng);
        let a2 = random(nn, h, &mut rng);
        let d3 = random(nn, v, &mut rng);
        let d2 = random(nn, h, &mut rng);
        let cases: [(ArrayView2<f32>, ArrayView2<f32>, f32); 5] = [
            (x.view(), w1.t(), 0.0),     // X·W1ᵀ
            (a2.view(), w2.t(), 0.0),    // a2·W2ᵀ
            (d3.t(), a2.view(), 0.1),    // δ3ᵀ·a2 + λ·C
            (d3.view(), w2.view(), 0.0), // δ3·W2
            (d2.t(), x.view(), 0.1),     // δ2ᵀ·X + λ·C
        ];
        for (a, b, beta) in cases {
            let c0 = random(a.nrows(), b.ncols(), &mut rng);
            let mut c = if beta == 0.0 {
                Array2::from_elem(c0.dim(), f32::NAN)
            } else {
                c0.clone()
            };
            sgemm(1.0, a, b, beta, &mut c.view_mut());
            check(1.0, a, b, beta, &c0, &c);
        }
    }

    #[test]
    fn gemm_writes_strided_and_column_major_outputs() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (m, k, n) = (37, 50, 45);
        let a = random(m, k, &mut rng);
        let b = random(k, n, &mut rng);
        // Column-major C (a transposed view) and a C with a column stride of 2.
        let c0 = random(m, n, &mut rng);
        let mut ct = c0.t().to_owned(); // (n, m); ct.t() is C in column-major order
        sgemm(
            0.5,
            a.view(),
            b.view(),
            2.0,
            &mut ct.view_mut().reversed_axes(),
        );
        check(0.5, a.view(), b.view(), 2.0, &c0, &ct.t().to_owned());
        let mut wide = Array2::<f32>::from_elem((m, 2 * n), f32::NAN);
        let mut cs = wide.slice_mut(ndarray::s![.., ..;2]);
        sgemm(1.0, a.view(), b.view(), 0.0, &mut cs);
        check(1.0, a.view(), b.view(), 0.0, &c0, &cs.to_owned());
        assert!(wide
            .slice(ndarray::s![.., 1..;2])
            .iter()
            .all(|x| x.is_nan()));
    }

    #[test]
    fn gemm_is_bit_identical_across_thread_counts() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for &(m, k, n) in &[(301, KC * 2 + 5, 77), (25, 403, 2 * NC + 3), (130, 97, 650)] {
            let a = random(m, k, &mut rng);
            let b = random(n, k, &mut rng);
            let c0 = random(m, n, &mut rng);
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                pool.install(|| {
                    let mut c = c0.clone();
                    sgemm(1.0, a.view(), b.t(), 0.5, &mut c.view_mut());
                    c
                })
            };
            let one = run(1);
            for threads in [2, 3, 4] {
                let other = run(threads);
                assert!(
                    one.iter()
                        .zip(other.iter())
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "({m},{k},{n}): {threads} threads differ from 1"
                );
            }
        }
    }

    #[test]
    fn subnormals_count_as_zero_and_the_callers_mode_is_restored() {
        for path in supported_paths() {
            subnormals_on(path);
        }
    }

    fn subnormals_on(path: KernelPath) {
        let sgemm =
            |alpha, a, b, beta, c: &mut ArrayViewMut2<f32>| sgemm_with(path, alpha, a, b, beta, c);
        use ndarray::array;
        // a·b with a = 1e-39 (subnormal, read as 0 under DAZ), and 2⁻⁷⁰·2⁻⁷⁰ = 2⁻¹⁴⁰ (a
        // subnormal result, flushed to 0 under FTZ); 1·1 = 1 is unaffected.
        let tiny = f32::from_bits(0x000a_e398); // ≈ 1.0e-39
        let small = 2f32.powi(-70);
        let a = array![[tiny, 0.0], [small, 0.0], [1.0, 0.0]];
        let b = array![[1.0f32], [0.0]];
        let mut c = Array2::<f32>::from_elem((3, 1), f32::NAN);
        let bs = array![[small], [0.0]];
        sgemm(1.0, a.view(), b.view(), 0.0, &mut c.view_mut());
        assert_eq!(
            c[[0, 0]],
            0.0,
            "{path:?}: a subnormal operand counts as zero"
        );
        assert_eq!(c[[2, 0]], 1.0);
        sgemm(1.0, a.view(), bs.view(), 0.0, &mut c.view_mut());
        assert_eq!(
            c[[1, 0]],
            0.0,
            "{path:?}: a subnormal result is flushed to zero"
        );
        // Outside the GEMM the thread computes with subnormals again.
        assert!(std::hint::black_box(small) * std::hint::black_box(small) > 0.0);
        assert!(std::hint::black_box(tiny) * std::hint::black_box(1.0f32) > 0.0);
    }

    /// The paths this CPU runs, narrowest (the portable reference) first.
    fn supported_paths() -> Vec<KernelPath> {
        KernelPath::ALL
            .into_iter()
            .filter(|p| p.supported())
            .collect()
    }

    /// C ← α·A·B + β·C on `path` in a rayon pool of `threads`, from `c0` (NaN where β = 0),
    /// into a C stored row-major or column-major.
    #[allow(clippy::too_many_arguments)]
    fn run_on(
        path: KernelPath,
        threads: usize,
        alpha: f32,
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        beta: f32,
        c0: &Array2<f32>,
        column_major: bool,
    ) -> Array2<f32> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let start = if beta == 0.0 {
            Array2::from_elem(c0.dim(), f32::NAN)
        } else {
            c0.clone()
        };
        let mut ct = start.t().to_owned();
        let mut c = start;
        let mut cv = if column_major {
            ct.view_mut().reversed_axes()
        } else {
            c.view_mut()
        };
        pool.install(|| sgemm_with(path, alpha, a, b, beta, &mut cv));
        cv.to_owned()
    }

    fn same_bits(x: &Array2<f32>, y: &Array2<f32>) -> bool {
        x.dim() == y.dim() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
    }

    /// One (A, B) pair in one of six storages: plain, transposed, or a strided slice of a
    /// twice wider array (`variant` picks A's and B's).
    fn operand(rows: usize, cols: usize, variant: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
        match variant % 3 {
            0 => random(rows, cols, rng),
            1 => random(cols, rows, rng).reversed_axes(),
            _ => random(rows, 2 * cols, rng),
        }
    }

    fn view_of(x: &Array2<f32>, variant: usize, cols: usize) -> ArrayView2<'_, f32> {
        match variant % 3 {
            2 => x.slice(ndarray::s![.., ..2 * cols;2]),
            _ => x.view(),
        }
    }

    #[test]
    fn every_path_gives_the_same_bits_on_odd_shapes() {
        let paths = supported_paths();
        let dims = [1, 5, 13, 31, 385, 777];
        let coefs = [0.0f32, 1.0, 0.5];
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut case = 0usize;
        for &m in &dims {
            for &n in &dims {
                for &k in &dims {
                    if m * n * k > 385 * 385 * 777 {
                        continue; // the largest (up to 777³) come in their own test
                    }
                    case += 1;
                    let (alpha, beta) = (coefs[case % 3], coefs[(case / 3) % 3]);
                    let (va, vb) = (case % 3, (case / 3 + 1) % 3);
                    let a = operand(m, k, va, &mut rng);
                    let b = operand(k, n, vb, &mut rng);
                    let (av, bv) = (view_of(&a, va, k), view_of(&b, vb, n));
                    let c0 = random(m, n, &mut rng);
                    let column_major = case % 4 == 3;
                    let want = run_on(paths[0], 1, alpha, av, bv, beta, &c0, column_major);
                    for &path in &paths {
                        for threads in [1, 2] {
                            let got = run_on(path, threads, alpha, av, bv, beta, &c0, column_major);
                            assert!(
                                same_bits(&want, &got),
                                "({m},{k},{n}) α={alpha} β={beta} views {va},{vb} \
                                 col-major {column_major}: {path:?} on {threads} threads"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn every_path_gives_the_same_bits_on_large_odd_shapes() {
        let paths = supported_paths();
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        for &(m, k, n, alpha, beta) in &[
            (777, 777, 777, 0.5, 1.0),
            (385, 777, 777, 1.0, 0.5),
            (777, 385, 31, 1.0, 0.0),
            (13, 2 * KC + 1, 1100, 0.5, 0.5),
        ] {
            let a = random(k, m, &mut rng);
            let b = random(k, n, &mut rng);
            let c0 = random(m, n, &mut rng);
            let want = run_on(paths[0], 2, alpha, a.t(), b.view(), beta, &c0, false);
            for &path in &paths[1..] {
                for threads in [1, 2] {
                    let got = run_on(path, threads, alpha, a.t(), b.view(), beta, &c0, false);
                    assert!(
                        same_bits(&want, &got),
                        "({m},{k},{n}): {path:?}, {threads} threads"
                    );
                }
            }
        }
    }

    #[test]
    fn every_path_flushes_the_same_subnormals() {
        // Operands around 2⁻⁶³ (products near 2⁻¹²⁶, many of them subnormal before the sum),
        // a sprinkling of subnormal operands and C entries, signed zeros: the flushes of DAZ
        // and FTZ decide most elements, and every path must make the same decisions.
        let paths = supported_paths();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let tiny = |rows, cols, rng: &mut ChaCha8Rng| {
            Array2::from_shape_fn((rows, cols), |_| match rng.random_range(0..8) {
                0 => f32::from_bits(rng.random_range(1..0x0080_0000)), // subnormal
                1 => -0.0,
                _ => rng.random_range(-1.0f32..1.0) * 2f32.powi(-63),
            })
        };
        let (mut zeros, mut nonzeros) = (0, 0);
        for &(m, k, n) in &[(13, 31, 37), (7, KC + 9, 20), (40, 5, 9)] {
            let a = tiny(m, k, &mut rng);
            let b = tiny(k, n, &mut rng);
            let c0 = tiny(m, n, &mut rng);
            for (alpha, beta) in [
                (1.0, 0.0),
                (0.5, 1.0),
                (3.0, 0.5),
                (f32::MIN_POSITIVE / 4.0, 1.0),
            ] {
                let want = run_on(paths[0], 1, alpha, a.view(), b.view(), beta, &c0, false);
                zeros += want.iter().filter(|&&x| x == 0.0).count();
                nonzeros += want.iter().filter(|&&x| x != 0.0).count();
                for &path in &paths[1..] {
                    let got = run_on(path, 2, alpha, a.view(), b.view(), beta, &c0, false);
                    assert!(
                        same_bits(&want, &got),
                        "({m},{k},{n}) α={alpha} β={beta}: {path:?}"
                    );
                }
            }
        }
        assert!(
            zeros > 0 && nonzeros > 0,
            "{zeros} zeros, {nonzeros} others"
        );
    }

    #[test]
    fn scalar_path_matches_the_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        for &(m, k, n, alpha, beta) in &[
            (31, 385, 13, 1.0, 0.0),
            (5, 777, 31, 0.5, 1.0),
            (13, 13, 385, 1.0, 0.5),
            (1, 1, 1, 0.5, 0.5),
            (40, 2 * KC + 3, 9, -2.0, 0.25),
        ] {
            let a = random(m, k, &mut rng);
            let bt = random(n, k, &mut rng);
            let c0 = random(m, n, &mut rng);
            for column_major in [false, true] {
                let got = run_on(
                    KernelPath::Scalar,
                    2,
                    alpha,
                    a.view(),
                    bt.t(),
                    beta,
                    &c0,
                    column_major,
                );
                check(alpha, a.view(), bt.t(), beta, &c0, &got);
            }
        }
    }

    #[test]
    fn prepacked_b_gives_the_bits_of_every_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        let (m, k, n) = (29, KC + 40, 300);
        let a = random(m, k, &mut rng);
        let bt = random(n, k, &mut rng);
        let c0 = random(m, n, &mut rng);
        let want = run_on(
            KernelPath::Scalar,
            1,
            1.5,
            a.view(),
            bt.t(),
            0.5,
            &c0,
            false,
        );
        for path in supported_paths() {
            let packed = PackedB::with_path(path, bt.t());
            let mut c = c0.clone();
            sgemm_packed(1.5, a.view(), &packed, 0.5, &mut c.view_mut());
            assert!(same_bits(&want, &c), "{path:?}");
        }
    }

    #[test]
    fn prepacked_b_gives_the_bits_of_sgemm() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Several k blocks and n blocks with edge panels; B stored transposed (as Wᵀ at
        // inference) and row-major; C row-major and column-major.
        for &(m, k, n) in &[
            (37, 2 * KC + 5, NC + 45),
            (1, 3, 1),
            (130, 300, 300),
            (5, 17, 12),
        ] {
            let a = random(m, k, &mut rng);
            let bt = random(n, k, &mut rng);
            let b = random(k, n, &mut rng);
            for bv in [bt.t(), b.view()] {
                let c0 = random(m, n, &mut rng);
                let packed = PackedB::new(bv);
                let on = |threads: usize, prepacked: bool, column_major: bool| {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap();
                    let mut ct = c0.t().to_owned();
                    let mut c = c0.clone();
                    let mut cv = if column_major {
                        ct.view_mut().reversed_axes()
                    } else {
                        c.view_mut()
                    };
                    pool.install(|| match prepacked {
                        true => sgemm_packed(1.5, a.view(), &packed, 0.5, &mut cv),
                        false => sgemm(1.5, a.view(), bv, 0.5, &mut cv),
                    });
                    cv.to_owned()
                };
                let want = on(1, false, false);
                for (threads, column_major) in [(1, false), (2, false), (3, true)] {
                    let got = on(threads, true, column_major);
                    assert!(
                        want.iter()
                            .zip(&got)
                            .all(|(x, y)| x.to_bits() == y.to_bits()),
                        "({m},{k},{n}) {threads} threads, column-major C {column_major}"
                    );
                }
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod kbench {
    use super::*;
    #[test]
    #[ignore]
    fn kernel_peak() {
        for &(kc, npanels) in &[
            (64usize, 1usize),
            (128, 1),
            (384, 1),
            (384, 4),
            (384, 16),
            (384, 32),
        ] {
            let a = vec![Align64([0.5; 16]); kc * MR / 16 + 1];
            let b = vec![Align64([0.25; 16]); kc * NR * npanels / 16 + 1];
            let mut c = vec![0f32; MR * NR * npanels];
            let reps = 200_000_000 / (kc * npanels);
            let t = std::time::Instant::now();
            for _ in 0..reps {
                for j in 0..npanels {
                    unsafe {
                        kernel_avx512::<2>(
                            kc,
                            a.as_ptr() as *const f32,
                            (b.as_ptr() as *const f32).add(j * kc * NR),
                            c.as_mut_ptr().add(j * NR),
                            (NR * npanels) as isize,
                            1,
                            MR,
                            NR,
                            1.0,
                            1.0,
                        );
                    }
                }
            }
            let dt = t.elapsed().as_secs_f64();
            println!(
                "kc {kc} panels {npanels}: {:.1} GFLOP/s",
                (2 * MR * NR * kc * npanels * reps) as f64 / dt * 1e-9
            );
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    #[ignore]
    fn kernel_peak_avx2() {
        type K = avx2::Avx2;
        if !KernelPath::Avx2.supported() {
            return;
        }
        let (mr, nr) = (K::MR, K::NR);
        for &(kc, npanels) in &[(128usize, 1usize), (384, 1), (384, 4), (384, 16), (384, 64)] {
            let a = vec![Align64([0.5; 16]); kc * mr / 16 + 1];
            let b = vec![Align64([0.25; 16]); kc * nr * npanels / 16 + 1];
            let mut c = vec![0f32; mr * nr * npanels];
            let reps = 200_000_000 / (kc * npanels);
            let t = std::time::Instant::now();
            for _ in 0..reps {
                for j in 0..npanels {
                    unsafe {
                        K::tile(
                            kc,
                            a.as_ptr() as *const f32,
                            (b.as_ptr() as *const f32).add(j * kc * nr),
                            c.as_mut_ptr().add(j * nr),
                            (nr * npanels) as isize,
                            1,
                            mr,
                            nr,
                            1.0,
                            1.0,
                        );
                    }
                }
            }
            let dt = t.elapsed().as_secs_f64();
            println!(
                "avx2 kc {kc} panels {npanels}: {:.1} GFLOP/s",
                (2 * mr * nr * kc * npanels * reps) as f64 / dt * 1e-9
            );
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    #[ignore]
    fn pack_speed_avx2() {
        type K = avx2::Avx2;
        let (m, k) = (2018usize, 2500usize);
        let src = vec![1.0f32; m * k];
        let mut dst = vec![Align64([0.0; 16]); KC * 16 / 16 + 1];
        for (name, w, st, sp) in [
            ("A row-major (gather)", K::MR, k as isize, 1isize),
            ("A col-major (contig)", K::MR, 1, m as isize),
            ("B row-major (contig)", K::NR, 1, m as isize),
            ("B transposed (gather)", K::NR, k as isize, 1),
        ] {
            let t = std::time::Instant::now();
            let mut elems = 0usize;
            for rep in 0..20 {
                for ir in 0..300 {
                    let off = if st == 1 {
                        ir * w + rep
                    } else {
                        ir * w * k + rep * 16
                    };
                    unsafe {
                        K::pack(
                            dst.as_mut_ptr() as *mut f32,
                            w,
                            src.as_ptr().add(off % (m * k / 2)),
                            w,
                            st,
                            sp,
                            KC,
                        )
                    };
                    elems += w * KC;
                }
            }
            let ns = t.elapsed().as_secs_f64() * 1e9 / elems as f64;
            println!("{name}: {ns:.2} ns/element");
        }
    }
}
