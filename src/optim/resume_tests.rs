//! Straight run vs. stopped at k, exported, imported into a fresh optimizer and continued:
//! the final θ and report must be bit-identical.

use super::state::*;
use super::testfns::Rosenbrock;
use super::{minimize, minimize_resumable, OptimizerConfig, OptimizerKind};
use crate::error::Error;
use crate::network::objective::{BatchObjective, Objective};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::path::Path;

/// Σᵢ (xᵢ − cᵢ)⁴/4 + Σᵢ (xᵢ − cᵢ)²/2 as a mean over 10 "examples" (one per cᵢ set), so
/// that Adam's mini-batches differ and the shuffling order matters.
struct Batches;
impl Objective<f32> for Batches {
    fn num_params(&self) -> usize {
        3
    }
    fn cost_grad(&mut self, x: &[f32], g: &mut [f32]) -> f32 {
        let all: Vec<usize> = (0..10).collect();
        self.cost_grad_batch(x, g, &all)
    }
}
impl BatchObjective<f32> for Batches {
    fn num_examples(&self) -> usize {
        10
    }
    fn cost_grad_batch(&mut self, x: &[f32], g: &mut [f32], rows: &[usize]) -> f32 {
        g.fill(0.0);
        let mut f = 0.0;
        for &r in rows {
            for (j, (xj, gj)) in x.iter().zip(g.iter_mut()).enumerate() {
                let d = xj - (r as f32 * 0.1 + j as f32);
                f += d.powi(4) / 4.0 + d * d / 2.0;
                *gj += d.powi(3) + d;
            }
        }
        let inv = 1.0 / rows.len() as f32;
        g.iter_mut().for_each(|v| *v *= inv);
        f * inv
    }
}

fn config(kind: OptimizerKind) -> OptimizerConfig {
    let mut c = OptimizerConfig {
        kind,
        max_iterations: 40,
        grad_tol: 0.0,
        rel_tol: 0.0,
        lbfgs_history: 3,
        ..OptimizerConfig::default()
    };
    c.adam.batch_size = 3;
    c.adam.learning_rate = 0.05;
    c
}

/// Exports the state at iteration `k` through [`StateParts`] (as a file would) and stops.
fn stopped_at<O: BatchObjective<f32>>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [f32],
    rng: &mut ChaCha8Rng,
    k: usize,
) -> (Vec<f32>, OptimState<f32>, ChaCha8Rng) {
    let mut saved = None;
    let _ = minimize_resumable(
        cfg,
        obj,
        theta,
        rng,
        None,
        &mut |_| {},
        &mut |s, r: &ChaCha8Rng| {
            if s.state.iteration() == k {
                saved = Some((s.theta.to_vec(), round_trip(&s.state), r.clone()));
                return Err(Error::InvalidParameter("stop here".into()));
            }
            Ok(())
        },
    );
    saved.expect("a snapshot at iteration k")
}

/// parts() → JSON text and copied arrays → from_parts().
fn round_trip(s: &StateRef<'_, f32>) -> OptimState<f32> {
    let p = s.parts();
    let text = serde_json::to_string(&p.scalars).unwrap();
    let mut arrays: HashMap<String, Vec<f32>> = p
        .arrays
        .iter()
        .map(|(n, a)| (n.clone(), a.to_vec()))
        .collect();
    OptimState::from_parts(
        Path::new("mem"),
        p.kind,
        serde_json::from_str(&text).unwrap(),
        &mut |n| arrays.remove(n).ok_or_else(|| Error::format("mem", n)),
    )
    .unwrap()
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}

fn check_resume_is_exact<O: BatchObjective<f32>>(
    kind: OptimizerKind,
    mut make: impl FnMut() -> O,
    x0: &[f32],
) {
    let cfg = config(kind);
    let mut straight = x0.to_vec();
    let full = minimize(
        &cfg,
        &mut make(),
        &mut straight,
        &mut ChaCha8Rng::seed_from_u64(9),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(full.iterations, 40, "{kind}: the run must reach k");
    for k in [1, 7, 39] {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut theta, state, mut rng) =
            stopped_at(&cfg, &mut make(), &mut x0.to_vec(), &mut rng, k);
        assert_eq!(state.as_ref().iteration(), k);
        let resumed = minimize_resumable(
            &cfg,
            &mut make(),
            &mut theta,
            &mut rng,
            Some(state),
            &mut |_| {},
            &mut |_, _| Ok(()),
        )
        .unwrap();
        assert_eq!(bits(&theta), bits(&straight), "{kind}, stopped at {k}");
        assert_eq!(resumed, full, "{kind}, stopped at {k}: the report too");
    }
}

#[test]
fn lbfgs_resumed_equals_straight() {
    check_resume_is_exact(OptimizerKind::Lbfgs, || Rosenbrock::new(6), &[-1.2; 6]);
}

#[test]
fn scg_resumed_equals_straight() {
    check_resume_is_exact(OptimizerKind::Scg, || Rosenbrock::new(6), &[-1.2; 6]);
}

#[test]
fn adam_resumed_equals_straight() {
    check_resume_is_exact(OptimizerKind::Adam, || Batches, &[3.0, -2.0, 0.5]);
}

#[test]
fn a_state_of_another_optimizer_or_size_is_refused() {
    let cfg = config(OptimizerKind::Lbfgs);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (_, state, _) = stopped_at(&cfg, &mut Rosenbrock::new(4), &mut [0.5; 4], &mut rng, 3);
    let scg = config(OptimizerKind::Scg);
    let err = minimize_resumable(
        &scg,
        &mut Rosenbrock::new(4),
        &mut [0.5f32; 4],
        &mut rng,
        Some(state.clone()),
        &mut |_| {},
        &mut |_, _| Ok(()),
    )
    .unwrap_err();
    assert!(err.to_string().contains("scg from a lbfgs"), "{err}");
    let err = minimize_resumable(
        &cfg,
        &mut Rosenbrock::new(5),
        &mut [0.5f32; 5],
        &mut rng,
        Some(state),
        &mut |_| {},
        &mut |_, _| Ok(()),
    )
    .unwrap_err();
    assert!(matches!(err, Error::Shape(_)), "{err}");
}
