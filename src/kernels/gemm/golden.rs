//! Golden GEMM results shared by every machine: a few fixed products (edge tiles, k over
//! several `KC` blocks, transposed operands, α, β, and subnormal operands and products that
//! the flush-to-zero rule removes) computed on every path the CPU runs, and their sha256
//! compared with `tests/golden/gemm.sha256`, committed from x86-64 and checked on aarch64
//! under qemu (`benchmarks/aarch64.sh`).
//!
//! Regenerate (after a change meant to alter the bits):
//! `BIDIRNET_WRITE_GOLDEN=1 cargo test --release --lib kernels::gemm::golden`.

use super::sgemm_with;
use crate::kernels::dispatch::KernelPath;
use ndarray::Array2;
use sha2::{Digest, Sha256};

/// `<sha256>  <case>` per line, `#` comments.
const GOLDEN: &str = "tests/golden/gemm.sha256";

/// A fixed product: m, k, n, α, β, whether A is read through a transposed view.
struct Case {
    name: &'static str,
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    beta: f32,
    a_transposed: bool,
}

const CASES: [Case; 4] = [
    Case {
        name: "edges_13x1000x37",
        m: 13,
        k: 1000,
        n: 37,
        alpha: 1.0,
        beta: 0.0,
        a_transposed: false,
    },
    Case {
        name: "ab_70x385x300_beta",
        m: 70,
        k: 385,
        n: 300,
        alpha: 1.5,
        beta: 0.5,
        a_transposed: false,
    },
    Case {
        name: "at_b_41x777x19",
        m: 41,
        k: 777,
        n: 19,
        alpha: -0.75,
        beta: 1.0,
        a_transposed: true,
    },
    Case {
        name: "subnormal_9x400x33",
        m: 9,
        k: 400,
        n: 33,
        alpha: 1.0,
        beta: 1.0,
        a_transposed: false,
    },
];

/// Deterministic values in [−1, 1) from an integer hash (no float RNG, so every platform
/// builds the same operands), with a few tiny ones: subnormal operands (1e-39) and normal
/// ones whose products are subnormal (1e-20 · 1e-20).
fn operand(rows: usize, cols: usize, salt: u64, tiny: bool) -> Array2<f32> {
    Array2::from_shape_fn((rows, cols), |(i, j)| {
        let mut x = (i * cols + j) as u64 ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 31;
        let v = (x >> 40) as f32 / (1u64 << 23) as f32 - 1.0;
        match (tiny, x % 7) {
            (true, 0) => 1e-39 * v.signum(),
            (true, 1) => 1e-20 * v,
            _ => v,
        }
    })
}

/// C of one case on `path`, as little-endian bytes.
fn product(case: &Case, path: KernelPath) -> Vec<u8> {
    let tiny = case.name.starts_with("subnormal");
    let a = if case.a_transposed {
        operand(case.k, case.m, 1, tiny)
    } else {
        operand(case.m, case.k, 1, tiny)
    };
    let a = if case.a_transposed { a.t() } else { a.view() };
    let b = operand(case.k, case.n, 2, tiny);
    let mut c = operand(case.m, case.n, 3, tiny);
    sgemm_with(path, case.alpha, a, b.view(), case.beta, &mut c.view_mut());
    c.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `<sha256>  <case>` of every case, the same on every path the CPU runs.
fn hashes() -> Vec<(String, &'static str)> {
    let paths: Vec<KernelPath> = KernelPath::ALL
        .into_iter()
        .filter(|p| p.supported())
        .collect();
    CASES
        .iter()
        .map(|case| {
            let scalar = product(case, KernelPath::Scalar);
            for &p in &paths {
                assert!(
                    product(case, p) == scalar,
                    "{}: {} differs from scalar",
                    case.name,
                    p.name()
                );
            }
            (hex(&scalar), case.name)
        })
        .collect()
}

#[test]
fn fixed_products_have_the_committed_sha256_on_every_path() {
    let got: String = hashes()
        .iter()
        .map(|(h, name)| format!("{h}  {name}\n"))
        .collect();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(GOLDEN);
    if std::env::var_os("BIDIRNET_WRITE_GOLDEN").is_some() {
        let header = "# sha256 of fixed f32 GEMMs (src/kernels/gemm/golden.rs), the same on every path\n\
                      # and architecture. Regenerate: BIDIRNET_WRITE_GOLDEN=1 cargo test --release --lib kernels::gemm::golden\n";
        let arch = std::env::consts::ARCH;
        std::fs::write(&path, format!("{header}# made on: {arch}\n{got}")).unwrap();
        return;
    }
    let want: String = std::fs::read_to_string(&path)
        .unwrap_or_default()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        got,
        want,
        "fixed GEMMs differ from {GOLDEN} on {}",
        std::env::consts::ARCH
    );
}
