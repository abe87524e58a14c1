//! Numerical gradient check (UFLDL's `computeNumericalGradient` / `checkNumericalGradient`).
//!
//! Central differences: ∂J/∂θᵢ ≈ (J(θ + εeᵢ) − J(θ − εeᵢ)) / 2ε, with truncation error O(ε²).
//! The agreement with the analytic gradient g is reported as UFLDL does,
//! ‖g_num − g‖ / ‖g_num + g‖, and as the largest element-wise difference.
//! Run it in f64 on small models: in f32 the rounding error of J swamps the difference.

use crate::network::objective::Objective;

/// The result of [`check_gradient`].
#[derive(Clone, Debug)]
pub struct GradCheck {
    /// The analytic gradient.
    pub analytic: Vec<f64>,
    /// The central-difference gradient.
    pub numerical: Vec<f64>,
    /// ‖g_num − g‖ / ‖g_num + g‖ (0 when both are 0).
    pub relative_error: f64,
    /// maxᵢ |g_num,i − gᵢ|.
    pub max_abs_error: f64,
}

/// Central-difference gradient of `f` at `theta` with step `epsilon`.
pub fn numerical_gradient(
    f: &mut dyn FnMut(&[f64]) -> f64,
    theta: &[f64],
    epsilon: f64,
) -> Vec<f64> {
    let mut point = theta.to_vec();
    (0..theta.len())
        .map(|i| {
            point[i] = theta[i] + epsilon;
            let plus = f(&point);
            point[i] = theta[i] - epsilon;
            let minus = f(&point);
            point[i] = theta[i];
            (plus - minus) / (2.0 * epsilon)
        })
        .collect()
}

/// Compares the analytic gradient of `objective` at `theta` with central differences.
pub fn check_gradient<O: Objective<f64> + ?Sized>(
    objective: &mut O,
    theta: &[f64],
    epsilon: f64,
) -> GradCheck {
    let mut analytic = vec![0.0; theta.len()];
    objective.cost_grad(theta, &mut analytic);
    let mut scratch = vec![0.0; theta.len()];
    let numerical = numerical_gradient(
        &mut |t| objective.cost_grad(t, &mut scratch),
        theta,
        epsilon,
    );
    compare(analytic, numerical)
}

fn compare(analytic: Vec<f64>, numerical: Vec<f64>) -> GradCheck {
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let diff = norm(&mut analytic.iter().zip(&numerical).map(|(a, n)| n - a));
    let sum = norm(&mut analytic.iter().zip(&numerical).map(|(a, n)| n + a));
    let max_abs_error = analytic
        .iter()
        .zip(&numerical)
        .map(|(a, n)| (a - n).abs())
        .fold(0.0, f64::max);
    GradCheck {
        relative_error: if sum == 0.0 { diff } else { diff / sum },
        max_abs_error,
        analytic,
        numerical,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// UFLDL's `simpleQuadraticFunction`: h(x) = x₁² + 3x₁x₂, ∇h = (2x₁ + 3x₂, 3x₁).
    struct SimpleQuadratic;
    impl Objective<f64> for SimpleQuadratic {
        fn num_params(&self) -> usize {
            2
        }
        fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
            g[0] = 2.0 * x[0] + 3.0 * x[1];
            g[1] = 3.0 * x[0];
            x[0] * x[0] + 3.0 * x[0] * x[1]
        }
    }

    #[test]
    fn checker_agrees_on_a_known_derivative() {
        // At (4, 10): ∇h = (2·4 + 3·10, 3·4) = (38, 12), as in UFLDL's checkNumericalGradient.
        let c = check_gradient(&mut SimpleQuadratic, &[4.0, 10.0], 1e-4);
        assert_eq!(c.analytic, vec![38.0, 12.0]);
        assert!((c.numerical[0] - 38.0).abs() < 1e-8 && (c.numerical[1] - 12.0).abs() < 1e-8);
        assert!(c.relative_error < 1e-9, "{}", c.relative_error);
    }

    /// The checker must also *fail*: a wrong gradient gives a large relative error.
    struct WrongGradient;
    impl Objective<f64> for WrongGradient {
        fn num_params(&self) -> usize {
            1
        }
        fn cost_grad(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
            g[0] = x[0]; // d(x²)/dx is 2x, not x
            x[0] * x[0]
        }
    }

    #[test]
    fn checker_detects_a_wrong_gradient() {
        // ‖2 − 1‖ / ‖2 + 1‖ = 1/3 at x = 1.
        let c = check_gradient(&mut WrongGradient, &[1.0], 1e-5);
        assert!((c.relative_error - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn numerical_gradient_of_sine() {
        // d sin(x)/dx = cos(x).
        let g = numerical_gradient(&mut |t| t[0].sin(), &[0.7], 1e-5);
        assert!((g[0] - 0.7f64.cos()).abs() < 1e-9);
    }
}
