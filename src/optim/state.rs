//! The state an optimizer carries from one iteration to the next, as a value that can be
//! exported between two iterations and imported into a fresh run, so that a run stopped after
//! iteration k and continued gives the same θ, bit for bit, as one that was never stopped.
//!
//! - L-BFGS ([`super::lbfgs`]): J and ∇J at θ, the curvature pairs (sᵢ, yᵢ, ρᵢ) oldest first,
//!   γ, and the report so far (iterations, evaluations, J(θ₀), loss history);
//! - SCG ([`super::scg`]): J and ∇J at w, the direction p, λ, λ̄, δ, the success flag, the
//!   count of non-finite trials in a row, and the report so far;
//! - Adam ([`super::adam`]): the moments m, v and step count t, the permutation of the
//!   examples (each epoch shuffles the previous one), the last θ whose evaluation was finite,
//!   the previous epoch mean, and the report so far. The shuffling RNG is the caller's: its
//!   state travels beside this one (see [`crate::checkpoint`]).
//!
//! θ itself is not part of the state: the optimizers update the caller's slice in place, and a
//! [`Snapshot`] hands both out. Scratch buffers (trial points, line-search work) are rebuilt.
//!
//! For files, a state splits into [`StateParts`]: named arrays of `F` (the large vectors) and
//! JSON scalars (counters and f64 values; serde_json's `float_roundtrip` makes the f64s exact).

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::adam::AdamState;
use super::lbfgs::LbfgsState;
use super::scg::ScgState;
use super::{OptimReport, OptimizerKind};
use crate::error::{Error, Result};
use crate::real::Real;

/// The state of one of the three optimizers, owned (what a resumed run starts from).
#[derive(Clone, Debug, PartialEq)]
pub enum OptimState<F> {
    Lbfgs(LbfgsState<F>),
    Scg(ScgState<F>),
    Adam(AdamState<F>),
}

/// A borrowed view of an optimizer's state between two iterations.
#[derive(Clone, Copy, Debug)]
pub enum StateRef<'a, F> {
    Lbfgs(&'a LbfgsState<F>),
    Scg(&'a ScgState<F>),
    Adam(&'a AdamState<F>),
}

/// What an optimizer hands to its snapshot hook after an iteration that does not stop it.
#[derive(Clone, Copy, Debug)]
pub struct Snapshot<'a, F> {
    /// θ after the iteration.
    pub theta: &'a [F],
    /// Everything else needed to continue.
    pub state: StateRef<'a, F>,
}

/// A state as stored in a file: the big vectors by name, the rest as JSON.
#[derive(Debug)]
pub struct StateParts<'a, F> {
    pub kind: OptimizerKind,
    pub scalars: serde_json::Value,
    pub arrays: Vec<(String, &'a [F])>,
}

impl<F> OptimState<F> {
    /// The borrowed view of this state.
    pub fn as_ref(&self) -> StateRef<'_, F> {
        match self {
            OptimState::Lbfgs(s) => StateRef::Lbfgs(s),
            OptimState::Scg(s) => StateRef::Scg(s),
            OptimState::Adam(s) => StateRef::Adam(s),
        }
    }
}

impl<'a, F: Real> StateRef<'a, F> {
    /// An owned copy (what a resumed run starts from).
    pub fn to_state(&self) -> OptimState<F> {
        match self {
            StateRef::Lbfgs(s) => OptimState::Lbfgs((*s).clone()),
            StateRef::Scg(s) => OptimState::Scg((*s).clone()),
            StateRef::Adam(s) => OptimState::Adam((*s).clone()),
        }
    }
    /// The optimizer this state belongs to.
    pub fn kind(&self) -> OptimizerKind {
        match self {
            StateRef::Lbfgs(_) => OptimizerKind::Lbfgs,
            StateRef::Scg(_) => OptimizerKind::Scg,
            StateRef::Adam(_) => OptimizerKind::Adam,
        }
    }
    /// The report so far (iterations done, evaluations, history).
    pub fn report(&self) -> &'a OptimReport {
        match self {
            StateRef::Lbfgs(s) => s.report(),
            StateRef::Scg(s) => s.report(),
            StateRef::Adam(s) => s.report(),
        }
    }
    /// Iterations (Adam: epochs) done.
    pub fn iteration(&self) -> usize {
        self.report().iterations
    }
    /// Splits the state into named arrays and JSON scalars.
    pub fn parts(&self) -> StateParts<'a, F> {
        let (scalars, arrays) = match self {
            StateRef::Lbfgs(s) => s.parts(),
            StateRef::Scg(s) => s.parts(),
            StateRef::Adam(s) => s.parts(),
        };
        StateParts {
            kind: self.kind(),
            scalars,
            arrays,
        }
    }
}

impl<F: Real> OptimState<F> {
    /// Rebuilds a state from [`StateRef::parts`]' output: `array(name)` returns the array of
    /// that name (or an error naming it). `path` names the file in errors.
    pub fn from_parts(
        path: &Path,
        kind: OptimizerKind,
        scalars: serde_json::Value,
        array: &mut dyn FnMut(&str) -> Result<Vec<F>>,
    ) -> Result<Self> {
        Ok(match kind {
            OptimizerKind::Lbfgs => OptimState::Lbfgs(LbfgsState::from_parts(
                scalars_of(path, "lbfgs", scalars)?,
                array,
            )?),
            OptimizerKind::Scg => OptimState::Scg(ScgState::from_parts(
                scalars_of(path, "scg", scalars)?,
                array,
            )?),
            OptimizerKind::Adam => OptimState::Adam(AdamState::from_parts(
                scalars_of(path, "adam", scalars)?,
                array,
            )?),
        })
    }
}

/// Parses the JSON scalars of one optimizer's state.
fn scalars_of<T: for<'de> Deserialize<'de>>(
    path: &Path,
    kind: &str,
    v: serde_json::Value,
) -> Result<T> {
    serde_json::from_value(v)
        .map_err(|e| Error::format(path, format!("invalid {kind} optimizer state: {e}")))
}

/// Serializes a value the optimizers' scalars derive from (a helper for the three states).
pub(crate) fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    // Plain structs of numbers, vectors and enums: serialization cannot fail.
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// Fails unless a resumed state fits the run it is imported into.
pub(crate) fn check_resume(
    what: &str,
    n: usize,
    lengths: &[(&str, usize)],
    iterations: usize,
    max_iterations: usize,
) -> Result<()> {
    for (name, len) in lengths {
        if *len != n {
            return Err(Error::Shape(format!(
                "{what} state: {name} has {len} entries but θ has {n}"
            )));
        }
    }
    if iterations > max_iterations {
        return Err(Error::InvalidParameter(format!(
            "{what} state is at iteration {iterations}, beyond max_iterations = {max_iterations}"
        )));
    }
    Ok(())
}

/// The error of a resumed state of the wrong optimizer.
pub(crate) fn wrong_kind(expected: OptimizerKind, found: OptimizerKind) -> Error {
    Error::InvalidParameter(format!(
        "cannot resume {expected} from a {found} optimizer state"
    ))
}

#[cfg(test)]
mod tests {
    //! Straight run vs. stopped at k, exported, imported into a fresh optimizer and continued:
    //! the final θ and report must be bit-identical.

    use super::super::testfns::Rosenbrock;
    use super::super::{minimize, minimize_resumable, OptimizerConfig, OptimizerKind};
    use super::*;
    use crate::objective::{BatchObjective, Objective};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::collections::HashMap;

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
}
