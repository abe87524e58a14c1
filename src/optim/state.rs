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
//!   state travels beside this one (see [`crate::training::checkpoint`]).
//!
//! θ itself is not part of the state: the optimizers update the caller's slice in place, and a
//! [`Snapshot`] hands both out. Scratch buffers (trial points, line-search work) are rebuilt.
//!
//! For files, a state splits into [`StateParts`]: named arrays of `F` (the large vectors) and
//! JSON scalars (counters and f64 values; serde_json's `float_roundtrip` makes the f64s exact).

use serde::Deserialize;
use std::path::Path;

use super::adam::AdamState;
use super::config::{OptimReport, OptimizerKind};
use super::lbfgs::LbfgsState;
use super::scg::ScgState;
use crate::error::{Error, Result};
use crate::kernels::real::Real;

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

/// The error of a resumed state of the wrong optimizer.
pub(crate) fn wrong_kind(expected: OptimizerKind, found: OptimizerKind) -> Error {
    Error::InvalidParameter(format!(
        "cannot resume {expected} from a {found} optimizer state"
    ))
}
