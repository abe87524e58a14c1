//! The portable path of [`super`]: packing and an `MR × NR` micro-kernel in plain Rust, with
//! the operation sequence of the vector kernels (acc ← fma(a, b, acc) over the block's k in
//! increasing order, then t = α·acc, c ← fma(β', c, t)).
//!
//! The vector paths get their flush-to-zero semantics from MXCSR (DAZ, FTZ). This path does
//! not touch MXCSR: it must also hold where there is none, and on x86-64 without the `fma`
//! target feature `f32::mul_add` is an indirect call to `fmaf` (Rust 1.95: compiler_builtins'
//! libm, which picks `vfmadd` when the CPU has FMA, which honours MXCSR, and otherwise a
//! correctly rounded software routine, which computes through f64 and does not flush f32
//! subnormals). So it computes every operation with IEEE gradual underflow (MXCSR as the
//! caller left it, normally without DAZ/FTZ) and flushes explicitly: operands when they are
//! packed (and α, β and C when read), each result after its operation ([`ftz`]).
//!
//! A correctly rounded operation followed by a flush of a subnormal result is what FTZ gives,
//! but for one boundary: x86 detects tininess after rounding, so an exact result in
//! [2⁻¹²⁶ − 2⁻¹⁵¹, 2⁻¹²⁶ − 2⁻¹⁵⁰) (it rounds to 2⁻¹²⁶ with an unbounded exponent, to the
//! largest subnormal in f32) is presumably not flushed by the hardware but is flushed here.
//! An element of C must land within 2⁻²⁵ (relative) of 2⁻¹²⁶ for that; it is not handled.

use super::micro::Micro;

/// The portable kernels (see the module header).
pub(super) struct Scalar;

const MR: usize = 4;
const NR: usize = 8;

/// x, or a zero of x's sign when x is subnormal (what DAZ does to an operand and FTZ to a
/// result).
#[inline(always)]
pub(super) fn ftz(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE {
        0.0f32.copysign(x)
    } else {
        x
    }
}

impl Micro for Scalar {
    const MR: usize = MR;
    const NR: usize = NR;
    const NC: usize = 512;
    const MB: usize = 3072;
    const SETS_MXCSR: bool = false;

    unsafe fn pack(
        dst: *mut f32,
        width: usize,
        src: *const f32,
        w: usize,
        st: isize,
        sp: isize,
        kc: usize,
    ) {
        if w < width {
            std::ptr::write_bytes(dst, 0, width * kc);
        }
        for p in 0..kc {
            for t in 0..w {
                *dst.add(p * width + t) = ftz(*src.offset(t as isize * st + p as isize * sp));
            }
        }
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
        let mut acc = [[0.0f32; NR]; MR];
        for p in 0..kc {
            let (ap, bp) = (a.add(p * MR), b.add(p * NR));
            for (i, row) in acc.iter_mut().enumerate() {
                let av = *ap.add(i);
                for (j, r) in row.iter_mut().enumerate() {
                    *r = ftz(av.mul_add(*bp.add(j), *r));
                }
            }
        }
        let (alpha, beta_flushed) = (ftz(alpha), ftz(beta));
        for (i, row) in acc.iter().enumerate().take(m_eff) {
            for (j, &v) in row.iter().enumerate().take(n_eff) {
                let t = ftz(alpha * v);
                let p = c.offset(i as isize * rs_c + j as isize * cs_c);
                *p = if beta == 0.0 {
                    t
                } else {
                    ftz(beta_flushed.mul_add(ftz(*p), t))
                };
            }
        }
    }
}
