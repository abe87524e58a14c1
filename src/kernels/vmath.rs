//! Vectorizable f32 `exp` and the logistic sigmoid over slices.
//!
//! e^x = 2ⁿ · e^r with n = ⌊x·log₂e + ½⌋ and r = x − n·ln 2 ∈ [−½ ln 2, ½ ln 2], ln 2 split
//! in two constants (Cody & Waite) so that r is exact to f32 rounding; e^r = 1 + r + r²·p(r)
//! with Cephes' degree-5 minimax polynomial p (S. L. Moshier, *Methods and Programs for
//! Mathematical Functions*, 1989; `expf.c`), and 2ⁿ built from the exponent bits. The input
//! is clamped to [−87, 88] so that 2ⁿ stays a normal number; σ(z) = 1 / (1 + e^(−z)) then
//! runs from 1.6·10⁻³⁸ to 1 instead of underflowing to 0 (a difference below 2·10⁻³⁸).
//!
//! The loops have no branches and no calls, so the compiler turns them into 16-lane AVX-512
//! code inside [`sigmoid_bias`]'s `avx512f` entry point and 8-lane code in its `avx2`
//! one (chosen at run time by [`crate::kernels::dispatch`]). Every step is the same IEEE operation in both (`mul_add` is a fused
//! multiply-add either way), so the two paths give bit-identical results. Relative error
//! against an f64 reference: below 3·10⁻⁷ for exp, below 4·10⁻⁷ for σ (tests).

#[cfg(target_arch = "x86_64")]
use crate::kernels::dispatch::KernelPath;

const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 = LN2_HI + LN2_LO, LN2_HI with few significant bits so that n·LN2_HI is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Cephes `expf` coefficients of p(r), highest degree first.
const P: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    0.5, // Cephes: 5.0000001201e-1, which rounds to 0.5 in f32
];

/// e^x for x in f32, clamped to [−87, 88] (see the module header).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = x.mul_add(LOG2E, 0.5).floor();
    let r = n.mul_add(-LN2_LO, n.mul_add(-LN2_HI, x));
    let p = P[1..].iter().fold(P[0], |acc, &c| acc.mul_add(r, c));
    let er = p.mul_add(r * r, r) + 1.0;
    // 2ⁿ: n ∈ [−126, 127] after the clamp, so n + 127 ∈ [1, 254] is a valid biased exponent.
    // Adding 1.5·2²³ puts the integer n + 127 in the low mantissa bits; the shift moves them
    // into the exponent field (and everything above out of the word). Unlike `n as i32`,
    // whose saturating semantics the compiler cannot vectorize, this is two vector integer
    // operations.
    let two_n = f32::from_bits((n + (127.0 + 12_582_912.0)).to_bits() << 23);
    er * two_n
}

/// σ(z) = 1 / (1 + e^(−z)) through [`exp_f32`], with −z at most 87 so that σ stays a normal
/// number (≥ 1.6·10⁻³⁸): a subnormal result costs the division a micro-code assist, some
/// hundred cycles, and saturated units give one at every position. NaN stays NaN.
#[inline(always)]
pub fn sigmoid_f32(z: f32) -> f32 {
    let minus_z = if -z > 87.0 { 87.0 } else { -z };
    1.0 / (1.0 + exp_f32(minus_z))
}

#[inline(always)]
fn sigmoid_bias_portable(row: &mut [f32], bias: &[f32]) {
    for (x, &b) in row.iter_mut().zip(bias) {
        *x = sigmoid_f32(*x + b);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn sigmoid_bias_avx512(row: &mut [f32], bias: &[f32]) {
    sigmoid_bias_portable(row, bias)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sigmoid_bias_avx2(row: &mut [f32], bias: &[f32]) {
    sigmoid_bias_portable(row, bias)
}

/// `row[i] ← σ(row[i] + bias[i])` for every `i < min(row.len(), bias.len())`.
pub fn sigmoid_bias(row: &mut [f32], bias: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    match crate::kernels::dispatch::selected() {
        // SAFETY: the selected path is one the CPU runs (AVX-512F and FMA, or AVX2 and FMA).
        KernelPath::Avx512 => return unsafe { sigmoid_bias_avx512(row, bias) },
        KernelPath::Avx2 => return unsafe { sigmoid_bias_avx2(row, bias) },
        KernelPath::Scalar => {}
    }
    sigmoid_bias_portable(row, bias)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> impl Iterator<Item = f32> {
        (-200_000..=200_000).map(|i| i as f32 * 4.5e-4)
    }

    #[test]
    fn exp_matches_f64_to_a_few_ulps() {
        let mut worst = 0.0f64;
        for x in grid() {
            let want = (x as f64).clamp(-87.0, 88.0).exp();
            let rel = ((exp_f32(x) as f64 - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "worst relative error {worst:e}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(f32::INFINITY).is_finite() && exp_f32(-1e30) > 0.0);
    }

    #[test]
    fn sigmoid_matches_f64_and_saturates() {
        let mut worst = 0.0f64;
        for z in grid() {
            let want = 1.0 / (1.0 + (-(z as f64).clamp(-87.0, 87.0)).exp());
            let rel = ((sigmoid_f32(z) as f64 - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 4e-7, "worst relative error {worst:e}");
        assert_eq!(sigmoid_f32(0.0), 0.5);
        assert_eq!(sigmoid_f32(100.0), 1.0);
        assert!(sigmoid_f32(-100.0) >= f32::MIN_POSITIVE && sigmoid_f32(-100.0) < 1e-37);
        assert!(sigmoid_f32(f32::NAN).is_nan());
    }

    #[test]
    fn dispatched_path_equals_portable_path_bit_for_bit() {
        let row: Vec<f32> = grid().step_by(7).collect();
        let bias: Vec<f32> = (0..row.len())
            .map(|i| (i % 13) as f32 * 0.1 - 0.6)
            .collect();
        let (mut fast, mut plain) = (row.clone(), row);
        sigmoid_bias(&mut fast, &bias);
        sigmoid_bias_portable(&mut plain, &bias);
        assert!(fast
            .iter()
            .zip(&plain)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}
