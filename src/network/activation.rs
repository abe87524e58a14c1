//! Transfer functions, named as in MATLAB's `trainAutoencoder`.
//!
//! - `logsig`: σ(z) = 1 / (1 + e^(−z)), σ'(z) = σ(z)(1 − σ(z));
//! - `purelin`: f(z) = z, f'(z) = 1.
//!
//! Derivatives are written in terms of the output a = f(z), which is what back-propagation
//! keeps in memory.

use crate::kernels::real::Real;
use ndarray::{ArrayView1, ArrayViewMut2, Axis, Zip};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A unit's transfer function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Transfer {
    /// The logistic sigmoid (MATLAB `logsig`).
    #[default]
    Logsig,
    /// The identity (MATLAB `purelin`).
    Purelin,
}

impl Transfer {
    /// f(z).
    #[inline]
    pub fn apply<F: Real>(self, z: F) -> F {
        match self {
            Transfer::Logsig => sigmoid(z),
            Transfer::Purelin => z,
        }
    }
    /// f'(z) expressed through a = f(z).
    #[inline]
    pub fn derivative_from_output<F: Real>(self, a: F) -> F {
        match self {
            Transfer::Logsig => a * (F::one() - a),
            Transfer::Purelin => F::one(),
        }
    }
    /// The MATLAB name.
    pub fn name(self) -> &'static str {
        match self {
            Transfer::Logsig => "logsig",
            Transfer::Purelin => "purelin",
        }
    }
}

impl std::str::FromStr for Transfer {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "logsig" => Ok(Transfer::Logsig),
            "purelin" => Ok(Transfer::Purelin),
            _ => Err(format!(
                "unknown transfer function '{s}' (expected logsig or purelin)"
            )),
        }
    }
}

/// σ(z) = 1 / (1 + e^(−z)).
#[inline]
pub fn sigmoid<F: Real>(z: F) -> F {
    z.sigmoid()
}

/// A ← f(A + 1·bᵀ): adds `bias` to every row, then applies `transfer`, in one sweep.
pub fn bias_transfer<F: Real>(mut a: ArrayViewMut2<F>, bias: ArrayView1<F>, transfer: Transfer) {
    a.axis_iter_mut(Axis(0))
        .into_par_iter()
        .for_each(
            |mut row| match (transfer, row.as_slice_mut(), bias.as_slice()) {
                (Transfer::Logsig, Some(r), Some(b)) if r.len() == b.len() => F::sigmoid_bias(r, b),
                _ => Zip::from(&mut row)
                    .and(&bias)
                    .for_each(|x, &b| *x = transfer.apply(*x + b)),
            },
        );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_values_and_derivative() {
        // σ(0) = 1/2; σ'(0) = 1/4.
        assert_eq!(sigmoid(0.0f64), 0.5);
        assert_eq!(Transfer::Logsig.derivative_from_output(0.5f64), 0.25);
        // Saturation stays finite: σ(−1000) underflows to 0, not NaN.
        assert_eq!(sigmoid(-1000.0f64), 0.0);
        assert_eq!(sigmoid(1000.0f32), 1.0);
        assert_eq!(Transfer::Purelin.apply(3.0f64), 3.0);
    }

    #[test]
    fn bias_transfer_adds_then_applies() {
        let mut a = ndarray::array![[0.0f64, 1.0], [2.0, 3.0]];
        bias_transfer(
            a.view_mut(),
            ndarray::array![1.0, -1.0].view(),
            Transfer::Purelin,
        );
        assert_eq!(a, ndarray::array![[1.0, 0.0], [3.0, 2.0]]);
    }
}
