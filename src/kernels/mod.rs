//! Layer 1, numerical kernels: the floating-point type and the dense building blocks every
//! cost is made of. Nothing here knows about networks.
//!
//! - [`real`]: the `Real` trait (f32 / f64) with its vectorized sigmoid and reductions;
//! - [`gemm`]: the packed f32 GEMM, C ← α·A·B + β·C (AVX-512, AVX2 or portable kernels);
//! - [`dispatch`]: which of those paths runs (the widest the CPU has, or `BIDIRNET_KERNELS`);
//! - [`amx`]: bf16 and bf16x3 GEMMs on AMX tiles (opt-in), with their scalar references;
//! - [`precision`]: [`precision::Precision`] (f32, bf16, bf16x3); [`linalg::gemm_in`] takes it;
//! - [`vmath`]: the vectorized f32 `exp` and σ(x) = 1 / (1 + e⁻ˣ);
//! - [`eigen`]: symmetric eigen-decomposition (cyclic Jacobi), for ZCA whitening;
//! - [`linalg`]: GEMM dispatch, shape checks, row gathers and deterministic column sums;
//! - [`limits`]: the machine's f32 FMA peak and triad bandwidth, measured in process.

pub mod amx;
pub mod dispatch;
pub mod eigen;
pub mod gemm;
pub mod limits;
pub mod linalg;
pub mod precision;
pub mod real;
pub mod vmath;
