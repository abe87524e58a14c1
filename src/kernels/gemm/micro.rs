//! What the blocked driver of [`super`] needs from an instruction-set path — its blocking,
//! packing and micro-kernel ([`Micro`]) — and what the paths share: the k-block depth
//! [`KC`], which decides the summation order and so the bits, and [`pack_vec`]. A module of
//! its own so that the paths (`avx2`, `scalar`) and the driver import it without importing
//! one another.

/// Depth of a k block, the same on every path (it fixes each element's summation order): the
/// AVX-512 A micro-panel (KC × 12 f32 = 18 KiB) fits L1d (48 KiB).
pub const KC: usize = 384;

/// What the blocked driver needs from a path: its blocking, packing and micro-kernel.
pub(super) trait Micro {
    /// Rows of a micro-tile (broadcast dimension), at most `MR_MAX`.
    const MR: usize;
    /// Columns of a micro-tile (vector dimension), a multiple of 8.
    const NR: usize;
    /// Width of a packed B block (a multiple of `NR`).
    const NC: usize;
    /// Rows of a packed A block.
    const MB: usize;
    /// Width of the jc blocks of an (·, k) · (k, n) product (a multiple of `NR`): `NC` unless
    /// a path sizes them to the shape.
    fn block_width(_n: usize, _kc: usize) -> usize {
        Self::NC
    }
    /// Whether work items run under MXCSR's DAZ/FTZ ([`FlushSubnormals`]); a path that does
    /// not set them flushes explicitly.
    const SETS_MXCSR: bool;

    /// Packs a `kc`-deep micro-panel of width `W` (MR or NR): `dst[p·W + t] = src[t·st + p·sp]`
    /// for `t < w`, zero for `w ≤ t < W` (the edge padding the kernel relies on).
    unsafe fn pack(
        dst: *mut f32,
        width: usize,
        src: *const f32,
        w: usize,
        st: isize,
        sp: isize,
        kc: usize,
    );

    /// C[0..m_eff, 0..n_eff] ← α·Ã·B̃ + β·C for the packed kc × MR panel Ã and kc × NR panel
    /// B̃ (64-byte aligned), in the order of the module's "Determinism"; β = 0 does not read C.
    #[allow(clippy::too_many_arguments)]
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
    );
}

/// [`Micro::pack`] for the vector paths, with their `contig` (st = 1) and `gather` (sp = 1)
/// routines; other strides take scalar loops.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn pack_vec(
    dst: *mut f32,
    width: usize,
    src: *const f32,
    w: usize,
    st: isize,
    sp: isize,
    kc: usize,
    contig: unsafe fn(*mut f32, usize, *const f32, usize, isize, usize),
    gather: unsafe fn(*mut f32, usize, *const f32, usize, isize, usize),
) {
    if w < width {
        std::ptr::write_bytes(dst, 0, width * kc);
    }
    if st == 1 {
        // Contiguous along the panel width: one run of w per p, as vector copies (a
        // `memcpy` call per 48-byte run costs more than the copy).
        contig(dst, width, src, w, sp, kc);
    } else if sp == 1 && st > 0 && st.checked_mul(15).is_some_and(|x| x <= i32::MAX as isize) {
        // Contiguous along k (a row-major A, a transposed B): one masked gather per p and
        // group of panel columns; the scalar loop below costs ~2 cycles/element.
        gather(dst, width, src, w, st, kc);
    } else if sp == 1 {
        // Contiguous along k (a transposed operand): read runs along p, in blocks of 8 p so
        // the strided writes stay within a few cache lines.
        const PB: usize = 8;
        let mut p0 = 0;
        while p0 < kc {
            let pe = (p0 + PB).min(kc);
            for t in 0..w {
                let s = src.offset(t as isize * st);
                for p in p0..pe {
                    *dst.add(p * width + t) = *s.add(p);
                }
            }
            p0 = pe;
        }
    } else {
        for p in 0..kc {
            for t in 0..w {
                *dst.add(p * width + t) = *src.offset(t as isize * st + p as isize * sp);
            }
        }
    }
}
