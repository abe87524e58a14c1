//! The tests of [`crate::network::svm`]: its primal's gradient check term by term, the known
//! two-point answer, and the dual solution against a direct primal solve by this layer's
//! L-BFGS (here, one layer above the solver, so that the network layer imports no optimizer).

use crate::network::gradcheck::check_gradient;
use crate::network::objective::Objective;
use crate::network::softmax::{HeadLoss, SoftmaxObjective};
use crate::network::svm::*;
use crate::optim::{minimize, OptimizerConfig};
use ndarray::array;
use ndarray::{Array2, ArrayView2};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Three overlapping classes in 5 dimensions (so that no SVM separates its class).
fn problem(n: usize, rng: &mut ChaCha8Rng) -> (Array2<f64>, Vec<usize>) {
    let labels: Vec<usize> = (0..n).map(|i| (i * 7) % 3).collect();
    let x = Array2::from_shape_fn((n, 5), |(i, j)| {
        let centre = if j == labels[i] { 1.0 } else { 0.0 };
        centre + rng.random_range(-1.0..1.0)
    });
    (x, labels)
}

fn targets(labels: &[usize], class: usize) -> Vec<f64> {
    labels
        .iter()
        .map(|&y| if y == class { 1.0 } else { -1.0 })
        .collect()
}

fn solve(x: ArrayView2<f64>, labels: &[usize], lambda: f64, tol: f64) -> DualCdSolution {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    dual_cd(
        x,
        labels,
        3,
        lambda,
        DualCdStop {
            max_epochs: 10_000,
            grad_tol: tol,
            rel_tol: 0.0,
        },
        &mut rng,
        &mut |_, _, _| true,
    )
    .unwrap()
}

#[test]
fn primal_gradient_check_term_by_term() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (x, labels) = problem(15, &mut rng);
    let t = targets(&labels, 1);
    // Weights large enough that some margins are met (ξ = 0) and others not.
    let theta: Vec<f64> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
    for (lambda, with_loss) in [(0.0, true), (0.3, false), (0.3, true)] {
        let mut p = SvmPrimal {
            features: x.view(),
            targets: &t,
            weight_decay: lambda,
            with_loss,
        };
        let e = check_gradient(&mut p, &theta, 1e-5).relative_error;
        assert!(e < 1e-6, "λ = {lambda}, loss {with_loss}: {e}");
    }
}

#[test]
fn the_primal_summed_over_classes_is_the_heads_squared_hinge_cost() {
    // Σ_c J_c = the head's cost (1/N) Σᵢ Σ_c ξᵢc² + (λ/2)‖W‖², plus (λ/2)‖b‖².
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let (x, labels) = problem(12, &mut rng);
    let (w, b) = (
        Array2::from_shape_simple_fn((3, 5), || rng.random_range(-1.0..1.0)),
        array![0.3, -0.2, 0.1],
    );
    let lambda = 0.05;
    let sum: f64 = (0..3)
        .map(|c| {
            let t = targets(&labels, c);
            let mut theta = w.row(c).to_vec();
            theta.push(b[c]);
            let mut p = SvmPrimal {
                features: x.view(),
                targets: &t,
                weight_decay: lambda,
                with_loss: true,
            };
            p.cost_grad(&theta, &mut [0.0; 6])
        })
        .sum();
    let theta: Vec<f64> = w.iter().chain(b.iter()).copied().collect();
    let mut head = SoftmaxObjective::new(x.view(), &labels, 3, lambda)
        .unwrap()
        .with_loss(HeadLoss::SquaredHinge);
    let j = head.cost_grad(&theta, &mut vec![0.0; theta.len()]);
    assert!((sum - (j + 0.5 * lambda * b.dot(&b))).abs() < 1e-12);
}

#[test]
fn known_answer_of_two_symmetric_points() {
    // x̄ = [1, 1] (t = +1) and [−1, 1] (t = −1), one class against the other: by symmetry
    // b = 0, and P = ½w² + 2C(1 − w)² is least at w = 4C/(1 + 4C). With λ = 1, N = 2:
    // C = 1/2, w = 2/3.
    let x = array![[1.0f64], [-1.0]];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = dual_cd(
        x.view(),
        &[0, 1],
        2,
        1.0,
        DualCdStop {
            max_epochs: 1000,
            grad_tol: 1e-12,
            rel_tol: 0.0,
        },
        &mut rng,
        &mut |_, _, _| true,
    )
    .unwrap();
    assert!(
        (s.w[[0, 0]] - 2.0 / 3.0).abs() < 1e-10 && s.w[[0, 1]].abs() < 1e-10,
        "{}",
        s.w
    );
    assert!((s.w[[1, 0]] + 2.0 / 3.0).abs() < 1e-10, "{}", s.w);
}

#[test]
fn dual_solution_closes_the_gap_and_agrees_with_a_primal_solve() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (x, labels) = problem(60, &mut rng);
    let lambda = 0.02;
    let s = solve(x.view(), &labels, lambda, 1e-10);
    let c = 1.0 / (lambda * 60.0);
    let lbfgs = OptimizerConfig {
        max_iterations: 2000,
        grad_tol: 1e-12,
        rel_tol: 0.0,
        ..OptimizerConfig::default()
    };
    for k in 0..3 {
        let t = targets(&labels, k);
        let mut p = SvmPrimal {
            features: x.view(),
            targets: &t,
            weight_decay: lambda,
            with_loss: true,
        };
        let w = s.w.row(k).to_vec();
        // The primal at w̄(α) equals λ·(−D(α)) at the optimum: the duality gap closes.
        let primal = p.cost_grad(&w, &mut [0.0; 6]);
        let dual = -lambda * dual_objective(&w, &s.alpha.row(k).to_vec(), c);
        assert!(
            (primal - dual).abs() < 1e-9 * primal,
            "class {k}: P = {primal}, −D = {dual}"
        );
        // w̄ = Σ αᵢ tᵢ x̄ᵢ holds (the solver's w̄ is the dual's).
        let mut from_alpha = [0.0; 6];
        for (i, &ti) in t.iter().enumerate() {
            let a = s.alpha[[k, i]] * ti;
            x.row(i)
                .iter()
                .enumerate()
                .for_each(|(j, v)| from_alpha[j] += a * v);
            from_alpha[5] += a;
        }
        assert!(from_alpha
            .iter()
            .zip(&w)
            .all(|(a, b)| (a - b).abs() < 1e-10));
        // A direct primal solve (L-BFGS, f64) finds the same w̄.
        let mut direct = vec![0.0; 6];
        let mut seed = ChaCha8Rng::seed_from_u64(0);
        minimize(&lbfgs, &mut p, &mut direct, &mut seed, &mut |_| {}).unwrap();
        let diff = direct
            .iter()
            .zip(&w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-6, "class {k}: {direct:?} vs {w:?}");
    }
    // The dual bound rises epoch by epoch (each step minimizes D along one coordinate).
    assert!(s.dual_bound.windows(2).all(|w| w[1] >= w[0] - 1e-12));
}

#[test]
fn the_same_bits_at_any_thread_count_and_stopping_by_tolerance() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let (x, labels) = problem(200, &mut rng);
    let x32 = x.mapv(|v| v as f32);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut r = ChaCha8Rng::seed_from_u64(4);
            dual_cd(
                x32.view(),
                &labels,
                3,
                1e-2,
                DualCdStop {
                    max_epochs: 50,
                    grad_tol: 0.05,
                    rel_tol: 0.0,
                },
                &mut r,
                &mut |_, _, _| true,
            )
            .unwrap()
        })
    };
    let one = run(1);
    for t in [2, 3] {
        assert_eq!(run(t), one, "{t} threads");
    }
    // The tolerance stopped every class before the 50 epochs, each at its own epoch.
    assert!(one.epochs.iter().all(|&e| e < 50), "{:?}", one.epochs);
    assert!(*one.max_projected_gradient.last().unwrap() <= 0.05);
    let err = dual_cd(
        x32.view(),
        &labels,
        3,
        0.0,
        DualCdStop {
            max_epochs: 5,
            grad_tol: 0.1,
            rel_tol: 0.0,
        },
        &mut rng,
        &mut |_, _, _| true,
    );
    assert!(err.unwrap_err().to_string().contains("λ > 0"));
}
