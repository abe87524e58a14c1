//! Optimizers behind the [`Objective`] contract: L-BFGS, scaled conjugate gradient and Adam.
//!
//! All three minimize a cost J(θ) over a flat parameter vector θ, updated in place:
//!
//! - [`lbfgs()`]: limited-memory BFGS with a strong-Wolfe line search, as UFLDL's `minFunc`
//!   (Schmidt 2005; Nocedal & Wright, *Numerical Optimization*, 2nd ed., 2006, Alg. 7.4/7.5);
//! - [`scg()`]: Møller's scaled conjugate gradient (Neural Networks 6, 1993), as MATLAB's
//!   `trainscg`;
//! - [`adam()`]: Adam on shuffled mini-batches (Kingma & Ba, ICLR 2015).
//!
//! Stopping rules shared by L-BFGS and SCG, checked after every (successful) iteration:
//! ‖∇J‖∞ ≤ `grad_tol` (minFunc's `optTol`) gives [`StopReason::GradientTolerance`];
//! |J_k − J_{k−1}| ≤ `rel_tol`·max(1, |J_k|) (a relative form of minFunc's `progTol`) gives
//! [`StopReason::NoProgress`]. Adam checks the same two rules on its epoch means.
//!
//! [`minimize_resumable`] is the same run with its state exposed: a hook sees a [`Snapshot`]
//! (θ and the optimizer's [`OptimState`]) after every iteration that does not stop it, and a
//! run can start from such a state; [`state`] has the details and `resume_tests.rs` the exactness tests.
//!
//! When the cost or the gradient becomes NaN/±∞ at a point the optimizer would have to accept,
//! θ is restored to the last finite point and [`Error::NonFinite`] is returned (with an empty
//! `stage`, which the caller names with [`Error::in_stage`]).

pub mod adam;
mod common;
pub mod config;
pub mod lbfgs;
#[cfg(test)]
mod resume_tests;
pub mod scg;
pub mod state;
#[cfg(test)]
pub(crate) mod testfns;

pub use adam::{adam, adam_resumable, AdamState};
pub use config::{AdamConfig, OptimReport, OptimizerConfig, OptimizerKind, Progress, StopReason};
pub use lbfgs::{
    lbfgs, lbfgs_resumable, wolfe_line_search, LbfgsState, LineSearch, LineSearchWork, WolfeParams,
};
pub use scg::{scg, scg_resumable, ScgState};
pub use state::{OptimState, Snapshot, StateParts, StateRef};

use crate::error::Result;
use crate::kernels::real::Real;
use crate::network::objective::BatchObjective;

/// Runs the optimizer `cfg.kind` on `obj` from `theta` (updated in place).
///
/// `rng` is used by Adam only (mini-batch shuffling); `monitor` is called once per iteration.
pub fn minimize<F, O, R>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    rng: &mut R,
    monitor: &mut dyn FnMut(&Progress),
) -> Result<OptimReport>
where
    F: Real,
    O: BatchObjective<F> + ?Sized,
    R: rand::Rng + ?Sized,
{
    match cfg.kind {
        OptimizerKind::Lbfgs => lbfgs(cfg, obj, theta, monitor),
        OptimizerKind::Scg => scg(cfg, obj, theta, monitor),
        OptimizerKind::Adam => adam(cfg, obj, theta, rng, monitor),
    }
}

/// [`minimize`] that continues from `resume` (a state exported by an earlier run's
/// `snapshot`, with `theta` and `rng` restored to what they were then) when given, and calls
/// `snapshot` with θ, the optimizer's state and the RNG after every iteration that does not
/// stop the run. An error returned by `snapshot` ends the run with that error.
///
/// With `resume = None` and a `snapshot` that returns `Ok`, the result is [`minimize`]'s, bit
/// for bit; a run resumed from the state after iteration k ends where the uninterrupted run
/// ends, bit for bit.
pub fn minimize_resumable<F, O, R>(
    cfg: &OptimizerConfig,
    obj: &mut O,
    theta: &mut [F],
    rng: &mut R,
    resume: Option<OptimState<F>>,
    monitor: &mut dyn FnMut(&Progress),
    snapshot: &mut dyn FnMut(Snapshot<'_, F>, &R) -> Result<()>,
) -> Result<OptimReport>
where
    F: Real,
    O: BatchObjective<F> + ?Sized,
    R: rand::Rng + ?Sized,
{
    use state::wrong_kind;
    let found = resume.as_ref().map(|s| s.as_ref().kind());
    match (cfg.kind, resume) {
        (OptimizerKind::Lbfgs, None) => {
            lbfgs_resumable(cfg, obj, theta, None, monitor, &mut |theta, st| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Lbfgs(st),
                    },
                    rng,
                )
            })
        }
        (OptimizerKind::Lbfgs, Some(OptimState::Lbfgs(st))) => {
            lbfgs_resumable(cfg, obj, theta, Some(st), monitor, &mut |theta, st| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Lbfgs(st),
                    },
                    rng,
                )
            })
        }
        (OptimizerKind::Scg, None) => {
            scg_resumable(cfg, obj, theta, None, monitor, &mut |theta, st| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Scg(st),
                    },
                    rng,
                )
            })
        }
        (OptimizerKind::Scg, Some(OptimState::Scg(st))) => {
            scg_resumable(cfg, obj, theta, Some(st), monitor, &mut |theta, st| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Scg(st),
                    },
                    rng,
                )
            })
        }
        (OptimizerKind::Adam, None) => adam_resumable(
            cfg,
            obj,
            theta,
            rng,
            None,
            monitor,
            &mut |theta, st, rng| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Adam(st),
                    },
                    rng,
                )
            },
        ),
        (OptimizerKind::Adam, Some(OptimState::Adam(st))) => adam_resumable(
            cfg,
            obj,
            theta,
            rng,
            Some(st),
            monitor,
            &mut |theta, st, rng| {
                snapshot(
                    Snapshot {
                        theta,
                        state: StateRef::Adam(st),
                    },
                    rng,
                )
            },
        ),
        (kind, Some(_)) => Err(wrong_kind(kind, found.unwrap_or(kind))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn kind_names_round_trip() {
        for k in [
            OptimizerKind::Lbfgs,
            OptimizerKind::Scg,
            OptimizerKind::Adam,
        ] {
            assert_eq!(k.to_string().parse::<OptimizerKind>().unwrap(), k);
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{k}\""));
        }
        assert!("sgd".parse::<OptimizerKind>().is_err());
        assert_eq!(
            serde_json::to_string(&StopReason::LineSearchFailed).unwrap(),
            "\"line_search_failed\""
        );
    }

    #[test]
    fn config_defaults_serde_and_validation() {
        let cfg = OptimizerConfig::default();
        cfg.validate().unwrap();
        let back: OptimizerConfig =
            serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
        let partial: OptimizerConfig =
            serde_json::from_str(r#"{"kind":"adam","adam":{"batch_size":8}}"#).unwrap();
        assert_eq!(partial.kind, OptimizerKind::Adam);
        assert_eq!(partial.adam.batch_size, 8);
        assert_eq!(partial.adam.beta2, 0.999);
        assert!(serde_json::from_str::<OptimizerConfig>(r#"{"bogus":1}"#).is_err());
        let mut bad = cfg.clone();
        bad.lbfgs_history = 0;
        assert!(matches!(bad.validate(), Err(Error::InvalidParameter(_))));
        let mut bad = cfg.clone();
        bad.adam.beta1 = 1.0;
        assert!(bad.validate().is_err());
        let mut bad = cfg;
        bad.grad_tol = f64::NAN;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn minimize_dispatches_and_checks_shape() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut obj = testfns::Quadratic::new(5, 10.0);
        let mut theta = vec![0.0f64; 4];
        let cfg = OptimizerConfig::default();
        let err = minimize(&cfg, &mut obj, &mut theta, &mut rng, &mut |_| {});
        assert!(matches!(err, Err(Error::Shape(_))));
        for kind in [OptimizerKind::Lbfgs, OptimizerKind::Scg] {
            let cfg = OptimizerConfig {
                kind,
                ..OptimizerConfig::default()
            };
            let mut theta = vec![0.0f64; 5];
            let mut calls = 0;
            let rep = minimize(&cfg, &mut obj, &mut theta, &mut rng, &mut |_| calls += 1).unwrap();
            assert_eq!(calls, rep.iterations);
            assert_eq!(rep.history.len(), rep.iterations);
            assert!(rep.final_cost < rep.initial_cost);
        }
    }
}

#[cfg(test)]
mod svm_tests;
