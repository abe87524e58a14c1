//! Test objectives shared by the optimizer tests (Rosenbrock, a quadratic).

use crate::kernels::real::Real;
use crate::network::objective::{BatchObjective, Objective};

/// Chained Rosenbrock: Σᵢ 100(x_{i+1} − xᵢ²)² + (1 − xᵢ)², minimum 0 at (1, …, 1)
/// (the "extended" form of Rosenbrock's 1960 function; n = 2 is the classic one).
pub struct Rosenbrock {
    pub n: usize,
    pub calls: usize,
}

impl Rosenbrock {
    pub fn new(n: usize) -> Self {
        Rosenbrock { n, calls: 0 }
    }
}

impl<F: Real> Objective<F> for Rosenbrock {
    fn num_params(&self) -> usize {
        self.n
    }
    fn cost_grad(&mut self, x: &[F], g: &mut [F]) -> F {
        self.calls += 1;
        let x: Vec<f64> = x.iter().map(|v| v.as_f64()).collect();
        let mut gd = vec![0.0; self.n];
        let mut f = 0.0;
        for i in 0..self.n - 1 {
            let a = x[i + 1] - x[i] * x[i];
            let b = 1.0 - x[i];
            f += 100.0 * a * a + b * b;
            gd[i] += -400.0 * x[i] * a - 2.0 * b;
            gd[i + 1] += 200.0 * a;
        }
        for (gi, v) in g.iter_mut().zip(gd) {
            *gi = F::lit(v);
        }
        F::lit(f)
    }
}

impl<F: Real> BatchObjective<F> for Rosenbrock {
    fn num_examples(&self) -> usize {
        1
    }
    fn cost_grad_batch(&mut self, x: &[F], g: &mut [F], _rows: &[usize]) -> F {
        self.cost_grad(x, g)
    }
}

/// ½θᵀAθ − bᵀθ with A = QDQᵀ SPD, eigenvalues spread geometrically over [1, cond];
/// Q is a product of Householder reflections from a fixed formula, so the solution A⁻¹b
/// is known exactly as Q D⁻¹ Qᵀ b.
pub struct Quadratic {
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub solution: Vec<f64>,
    pub n: usize,
}

impl Quadratic {
    pub fn new(n: usize, cond: f64) -> Self {
        let eig: Vec<f64> = (0..n)
            .map(|i| cond.powf(i as f64 / (n - 1) as f64))
            .collect();
        // Q = H1·H2 with Householder vectors from two fixed sine patterns.
        let mut q = vec![0.0; n * n];
        for i in 0..n {
            q[i * n + i] = 1.0;
        }
        for k in 1..=2 {
            let v: Vec<f64> = (0..n).map(|i| ((i + 1) as f64 * k as f64).sin()).collect();
            let vv: f64 = v.iter().map(|x| x * x).sum();
            // q ← q (I − 2vvᵀ/vᵀv)
            for r in 0..n {
                let qv: f64 = (0..n).map(|c| q[r * n + c] * v[c]).sum();
                for c in 0..n {
                    q[r * n + c] -= 2.0 * qv * v[c] / vv;
                }
            }
        }
        let mut a = vec![0.0; n * n];
        for r in 0..n {
            for c in 0..n {
                a[r * n + c] = (0..n).map(|k| q[r * n + k] * eig[k] * q[c * n + k]).sum();
            }
        }
        let b: Vec<f64> = (0..n).map(|i| 1.0 + 0.5 * (i as f64).cos()).collect();
        let qtb: Vec<f64> = (0..n)
            .map(|k| (0..n).map(|r| q[r * n + k] * b[r]).sum::<f64>() / eig[k])
            .collect();
        let solution = (0..n)
            .map(|r| (0..n).map(|k| q[r * n + k] * qtb[k]).sum())
            .collect();
        Quadratic { a, b, solution, n }
    }
}

impl<F: Real> Objective<F> for Quadratic {
    fn num_params(&self) -> usize {
        self.n
    }
    fn cost_grad(&mut self, x: &[F], g: &mut [F]) -> F {
        let n = self.n;
        let mut f = 0.0;
        for r in 0..n {
            let ax: f64 = (0..n).map(|c| self.a[r * n + c] * x[c].as_f64()).sum();
            f += 0.5 * x[r].as_f64() * ax - self.b[r] * x[r].as_f64();
            g[r] = F::lit(ax - self.b[r]);
        }
        F::lit(f)
    }
}

impl<F: Real> BatchObjective<F> for Quadratic {
    fn num_examples(&self) -> usize {
        1
    }
    fn cost_grad_batch(&mut self, x: &[F], g: &mut [F], _rows: &[usize]) -> F {
        self.cost_grad(x, g)
    }
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}
