//! Which instruction set the f32 kernels run on: the widest the CPU has, or the one the
//! environment variable `BIDIRNET_KERNELS=scalar|avx2|avx512` asks for.
//!
//! | path | needs | f32 GEMM micro-kernel |
//! |---|---|---|
//! | `avx512` | AVX-512F (+ FMA) | 12 × 32, two zmm per row |
//! | `avx2` | AVX2 + FMA | 6 × 16, two ymm per row |
//! | `scalar` | nothing | 4 × 8, `f32::mul_add` with explicit flushes |
//!
//! Every path computes the same operations in the same order (see [`crate::kernels::gemm`]'s
//! "Determinism"), so the choice changes the speed, never the bits; forcing a path is for
//! tests and benchmarks. A forced path the CPU lacks (or an unknown name) is not an error:
//! the kernels say so once on stderr and run on the widest available path instead, which
//! gives the same results. The choice is made once per process, at the first kernel call.
//!
//! The AMX bf16 kernels ([`crate::kernels::amx`]) are outside this choice: they need AMX and
//! AVX-512BW and otherwise fall back to the f32 GEMM (on the path chosen here).

use std::sync::OnceLock;

/// The environment variable that forces a path.
pub const ENV: &str = "BIDIRNET_KERNELS";

/// An instruction-set path of the f32 kernels, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum KernelPath {
    /// Portable Rust, no SIMD intrinsics (and no MXCSR writes).
    Scalar,
    /// 256-bit AVX2 with FMA.
    Avx2,
    /// 512-bit AVX-512F.
    Avx512,
}

impl KernelPath {
    /// Every path, narrowest first.
    pub const ALL: [KernelPath; 3] = [KernelPath::Scalar, KernelPath::Avx2, KernelPath::Avx512];

    /// The name `BIDIRNET_KERNELS` takes.
    pub fn name(self) -> &'static str {
        match self {
            KernelPath::Scalar => "scalar",
            KernelPath::Avx2 => "avx2",
            KernelPath::Avx512 => "avx512",
        }
    }

    /// The path of a name, if it is one.
    pub fn parse(name: &str) -> Option<KernelPath> {
        KernelPath::ALL
            .into_iter()
            .find(|p| p.name() == name.trim().to_ascii_lowercase())
    }

    /// Whether this CPU can run the path.
    pub fn supported(self) -> bool {
        match self {
            KernelPath::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => {
                is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The widest path this CPU runs.
    pub fn widest() -> KernelPath {
        KernelPath::ALL
            .into_iter()
            .rev()
            .find(|p| p.supported())
            .unwrap_or(KernelPath::Scalar)
    }

    /// The path for a `BIDIRNET_KERNELS` value (`None`: unset): the requested one if the CPU
    /// runs it, else the widest, with the reason for not honouring the request.
    pub fn resolve(request: Option<&str>) -> (KernelPath, Option<String>) {
        let widest = KernelPath::widest();
        let Some(request) = request.filter(|r| !r.trim().is_empty()) else {
            return (widest, None);
        };
        match KernelPath::parse(request) {
            Some(p) if p.supported() => (p, None),
            Some(p) => (
                widest,
                Some(format!(
                    "{ENV}={request}: this CPU lacks {}; running the {} kernels (same results)",
                    p.name(),
                    widest.name()
                )),
            ),
            None => (
                widest,
                Some(format!(
                    "{ENV}={request} is not one of scalar, avx2, avx512; running the {} kernels",
                    widest.name()
                )),
            ),
        }
    }
}

/// The path the kernels run on in this process (decided at the first call).
pub fn selected() -> KernelPath {
    static PATH: OnceLock<KernelPath> = OnceLock::new();
    *PATH.get_or_init(|| {
        let request = std::env::var(ENV).ok();
        let (path, warning) = KernelPath::resolve(request.as_deref());
        if let Some(w) = warning {
            eprintln!("warning: {w}");
        }
        path
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_resolve_to_a_supported_path() {
        let widest = KernelPath::widest();
        assert!(widest.supported() && KernelPath::Scalar.supported());
        assert_eq!(KernelPath::resolve(None), (widest, None));
        assert_eq!(KernelPath::resolve(Some("")), (widest, None));
        assert_eq!(KernelPath::resolve(Some(" Scalar ")).0, KernelPath::Scalar);
        for p in KernelPath::ALL {
            let (got, warning) = KernelPath::resolve(Some(p.name()));
            assert_eq!(got, if p.supported() { p } else { widest });
            assert_eq!(warning.is_some(), !p.supported());
        }
        let (got, warning) = KernelPath::resolve(Some("neon"));
        assert_eq!(got, widest);
        assert!(warning.unwrap().contains("not one of"));
        assert!(selected().supported());
    }
}
