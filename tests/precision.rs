//! The costs' gradients in each GEMM precision (issue #17) against the exact gradient: the
//! f64 analytic gradient of the same θ, itself checked against finite differences by the
//! unit tests of `network::autoencoder` and `network::stack` (relative error < 1e-6).
//!
//! A finite-difference check of a bf16 cost is meaningless (rounding θ to bf16 makes J a step
//! function of θ), so the measure is ‖g_p − g₆₄‖ / ‖g₆₄‖ and |J_p − J₆₄| / |J₆₄|. Bounds, from
//! the unit roundoffs of the GEMM inputs (see `kernels::amx`): bf16 u = 2⁻⁸ ≈ 3.9e-3 per
//! operand, so a product is off by ≤ ~2u; bf16x3 ≈ 3·2⁻¹⁶ ≈ 4.6e-5; f32 2⁻²⁴ times the depth.
//! Each bound is ~5× the largest error measured here on AMX (printed with `--nocapture`), and
//! each reduced precision must also be measurably (1.5×) worse than f32: the test fails if the
//! bf16 path silently ran f32. Without AMX the reduced precisions run f32 (`gemm_at`), and the test says so.

use bidirnet::kernels::amx::amx_available;
use bidirnet::kernels::precision::Precision;
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::{SparseAeObjective, SparseAeParams, SparseAutoencoder};
use bidirnet::network::objective::Objective;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::{FinetuneDecay, FinetuneObjective, StackedNetwork};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const PRECISIONS: [Precision; 3] = [Precision::F32, Precision::Bf16, Precision::Bf16x3];

/// The largest relative gradient error allowed per precision (see the header).
fn bound(p: Precision) -> f64 {
    match p {
        Precision::F32 => 2e-6,    // measured ≤ 3.4e-7
        Precision::Bf16 => 3e-2,   // measured ≤ 6.4e-3 (fine-tuning), 5.4e-4 (auto-encoder)
        Precision::Bf16x3 => 2e-5, // measured ≤ 4.0e-6 (fine-tuning), 7.7e-7 (auto-encoder)
    }
}

fn relative(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let norm: f64 = b.iter().map(|y| y * y).sum();
    (diff / norm).sqrt()
}

/// (cost error, gradient error) of `f32_objective` in each precision against `exact`.
fn errors(
    exact: (f64, Vec<f64>),
    theta64: &[f64],
    mut cost_grad: impl FnMut(Precision, &[f32], &mut [f32]) -> f32,
) -> Vec<(Precision, f64, f64)> {
    let theta: Vec<f32> = theta64.iter().map(|&t| t as f32).collect();
    PRECISIONS
        .iter()
        .map(|&p| {
            let mut g = vec![0.0f32; theta.len()];
            let j = f64::from(cost_grad(p, &theta, &mut g));
            let g: Vec<f64> = g.iter().map(|&v| f64::from(v)).collect();
            (
                p,
                (j - exact.0).abs() / exact.0.abs(),
                relative(&g, &exact.1),
            )
        })
        .collect()
}

fn check(name: &str, errs: &[(Precision, f64, f64)]) {
    let f32_error = errs[0].2;
    for &(p, cost, grad) in errs {
        println!("{name} {p}: cost relative error {cost:.2e}, gradient relative error {grad:.2e}");
        assert!(
            grad < bound(p),
            "{name} {p}: gradient error {grad:.2e} ≥ {:.0e}",
            bound(p)
        );
        assert!(
            cost < bound(p),
            "{name} {p}: cost error {cost:.2e} ≥ {:.0e}",
            bound(p)
        );
        if p != Precision::F32 && amx_available() {
            assert!(
                grad > 1.5 * f32_error,
                "{name} {p}: no worse than f32: did it run f32?"
            );
        }
    }
    if !amx_available() {
        eprintln!("no AMX here: bf16 and bf16x3 ran as f32 (only the f32 bounds were tested)");
    }
}

fn uniform(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f64> {
    Array2::from_shape_simple_fn((rows, cols), || rng.random_range(0.0..1.0))
}

#[test]
fn autoencoder_gradient_per_precision() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (n, v, h) = (300, 96, 40);
    let x = uniform(n, v, &mut rng);
    let params = SparseAeParams {
        hidden_size: h,
        sparsity_target: 0.1,
        sparsity_weight: 3.0,
        weight_decay: 3e-3,
        decoder: Transfer::Logsig,
    };
    let mut theta = SparseAutoencoder::<f64>::init(v, h, Transfer::Logsig, &mut rng).to_theta();
    let len = theta.len();
    for t in &mut theta[len - v - h..] {
        *t = rng.random_range(-0.5..0.5); // non-zero biases
    }
    let mut g64 = vec![0.0; len];
    let j64 = SparseAeObjective::new(x.view(), &params)
        .unwrap()
        .cost_grad(&theta, &mut g64);
    let x32 = x.mapv(|v| v as f32);
    let errs = errors((j64, g64), &theta, |p, th, g| {
        let mut obj = SparseAeObjective::new(x32.view(), &params)
            .unwrap()
            .with_precision(p);
        obj.cost_grad(th, g)
    });
    check("autoencoder", &errs);
}

#[test]
fn finetune_gradient_per_precision() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let (n, sizes) = (300, [96usize, 40, 24, 5]);
    let x = uniform(n, sizes[0], &mut rng);
    let labels: Vec<usize> = (0..n).map(|_| rng.random_range(0..sizes[3])).collect();
    let aes = vec![
        SparseAutoencoder::<f64>::init(sizes[0], sizes[1], Transfer::Logsig, &mut rng),
        SparseAutoencoder::<f64>::init(sizes[1], sizes[2], Transfer::Logsig, &mut rng),
    ];
    let net = StackedNetwork::new(aes, Softmax::init(sizes[2], sizes[3], &mut rng)).unwrap();
    let theta = net.to_finetune_theta();
    let decay = FinetuneDecay {
        softmax: 1e-3,
        encoders: 3e-3,
    };
    let mut g64 = vec![0.0; theta.len()];
    let j64 = FinetuneObjective::new(x.view(), &labels, &sizes, decay)
        .unwrap()
        .cost_grad(&theta, &mut g64);
    let x32 = x.mapv(|v| v as f32);
    let errs = errors((j64, g64), &theta, |p, th, g| {
        let mut obj = FinetuneObjective::new(x32.view(), &labels, &sizes, decay)
            .unwrap()
            .with_precision(p);
        obj.cost_grad(th, g)
    });
    check("fine-tuning", &errs);
}

#[test]
fn f32_is_the_default_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let x = uniform(200, 50, &mut rng).mapv(|v| v as f32);
    let params = SparseAeParams {
        hidden_size: 12,
        ..SparseAeParams::default()
    };
    let theta = SparseAutoencoder::<f32>::init(50, 12, Transfer::Logsig, &mut rng).to_theta();
    let (mut g1, mut g2) = (vec![0.0; theta.len()], vec![0.0; theta.len()]);
    let j1 = SparseAeObjective::new(x.view(), &params)
        .unwrap()
        .cost_grad(&theta, &mut g1);
    let j2 = SparseAeObjective::new(x.view(), &params)
        .unwrap()
        .with_precision(Precision::F32)
        .cost_grad(&theta, &mut g2);
    assert_eq!(j1.to_bits(), j2.to_bits());
    assert!(g1.iter().zip(&g2).all(|(a, b)| a.to_bits() == b.to_bits()));
}
