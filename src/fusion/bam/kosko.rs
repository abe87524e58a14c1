//! Kosko's bidirectional associative memory (thesis section 3.1; Kosko 1988).
//!
//! Patterns are rows: `A` is `p × x`, `B` is `p × y`, both converted to bipolar form
//! (`2v − 1`), and the memory is `M = AᵀB` (`x × y`). Recall thresholds `a M` (giving `b`) and
//! `b Mᵀ` (giving `a`); a unit whose net input is exactly 0 keeps its previous state (Kosko's
//! rule). Every half-step can only lower the energy `E(a, b) = −a M bᵀ`, so back-and-forth
//! recall settles on a stable pair.

use crate::error::{Error, Result};
use ndarray::{Array1, Array2, ArrayView1};

/// A safety bound on back-and-forth rounds. Kosko's energy argument guarantees that recall
/// settles long before this (the energy takes finitely many values and drops at every change).
pub const MAX_RECALL_ROUNDS: usize = 10_000;

/// Kosko's bidirectional associative memory: `M = AᵀB` over bipolar patterns.
#[derive(Debug, Clone, PartialEq)]
pub struct Bam {
    m: Array2<f64>,
}

/// A bipolar (`±1`) vector from a binary (`0/1`) one: `2v − 1`.
pub fn to_bipolar(bits: &[u8]) -> Vec<i8> {
    bits.iter().map(|&v| if v == 0 { -1 } else { 1 }).collect()
}

/// A binary (`0/1`) vector from a bipolar (`±1`) one: `(v + 1) / 2`.
pub fn to_binary(bipolar: &[i8]) -> Vec<u8> {
    bipolar.iter().map(|&v| u8::from(v > 0)).collect()
}

impl Bam {
    /// Stores the pairs `(A_i, B_i)` given as rows of binary (`0/1`) matrices.
    pub fn train(a: &Array2<u8>, b: &Array2<u8>) -> Result<Bam> {
        let a = binary_to_bipolar_matrix(a, "A")?;
        let b = binary_to_bipolar_matrix(b, "B")?;
        Self::train_bipolar(&a, &b)
    }

    /// Stores the pairs `(A_i, B_i)` given as rows of bipolar (`±1`) matrices.
    pub fn train_bipolar(a: &Array2<i8>, b: &Array2<i8>) -> Result<Bam> {
        check_bipolar(a, "A")?;
        check_bipolar(b, "B")?;
        if a.nrows() != b.nrows() {
            return Err(Error::Shape(format!(
                "A has {} patterns but B has {}",
                a.nrows(),
                b.nrows()
            )));
        }
        if a.nrows() == 0 || a.ncols() == 0 || b.ncols() == 0 {
            return Err(Error::InvalidParameter(
                "a BAM needs at least one pattern of at least one unit on each side".into(),
            ));
        }
        let m = a.mapv(f64::from).t().dot(&b.mapv(f64::from));
        Ok(Bam { m })
    }

    /// The memory matrix `M` (`x × y`).
    pub fn matrix(&self) -> &Array2<f64> {
        &self.m
    }

    /// `x`, the length of the `A` patterns.
    pub fn a_len(&self) -> usize {
        self.m.nrows()
    }

    /// `y`, the length of the `B` patterns.
    pub fn b_len(&self) -> usize {
        self.m.ncols()
    }

    /// One forward pass `b = sign(a M)`; a unit with net input 0 keeps `previous_b`.
    pub fn step_b(&self, a: &[i8], previous_b: &[i8]) -> Result<Vec<i8>> {
        self.check_a(a)?;
        self.check_b(previous_b)?;
        let net = bipolar_view(a).dot(&self.m);
        Ok(threshold_keeping_ties(&net, previous_b))
    }

    /// One backward pass `a = sign(b Mᵀ)`; a unit with net input 0 keeps `previous_a`.
    pub fn step_a(&self, b: &[i8], previous_a: &[i8]) -> Result<Vec<i8>> {
        self.check_b(b)?;
        self.check_a(previous_a)?;
        let net = self.m.dot(&bipolar_view(b));
        Ok(threshold_keeping_ties(&net, previous_a))
    }

    /// One forward pass from `a` with no previous `b`: ties go to `+1` (the previous state is
    /// taken to be all `+1`).
    pub fn recall_b(&self, a: &[i8]) -> Result<Vec<i8>> {
        self.step_b(a, &vec![1; self.b_len()])
    }

    /// One backward pass from `b` with no previous `a`: ties go to `+1`.
    pub fn recall_a(&self, b: &[i8]) -> Result<Vec<i8>> {
        self.step_a(b, &vec![1; self.a_len()])
    }

    /// Back-and-forth recall from `a0` until stable: `b0 = recall_b(a0)`, then rounds of
    /// `a ← step_a(b, a)`, `b ← step_b(a, b)`. Returns the stable `(a, b)` and the number of
    /// rounds that changed the state (0 when `a0` and its image already form a stable pair).
    pub fn recall_pair(&self, a0: &[i8]) -> Result<(Vec<i8>, Vec<i8>, usize)> {
        let b0 = self.recall_b(a0)?;
        Ok(self.settle(a0.to_vec(), b0, |_, _| ()))
    }

    /// [`Bam::recall_pair`] started from the `B` side: `a0 = recall_a(b0)`, then rounds.
    pub fn recall_pair_from_b(&self, b0: &[i8]) -> Result<(Vec<i8>, Vec<i8>, usize)> {
        let a0 = self.recall_a(b0)?;
        Ok(self.settle(a0, b0.to_vec(), |_, _| ()))
    }

    /// Every state `(a, b)` visited by [`Bam::recall_pair`], one per half-step, starting with
    /// `(a0, recall_b(a0))` and ending with the stable pair (repeated states are not recorded).
    pub fn recall_trajectory(&self, a0: &[i8]) -> Result<Vec<(Vec<i8>, Vec<i8>)>> {
        let b0 = self.recall_b(a0)?;
        let mut states = vec![(a0.to_vec(), b0.clone())];
        self.settle(a0.to_vec(), b0, |a, b| {
            states.push((a.to_vec(), b.to_vec()))
        });
        Ok(states)
    }

    /// The energy `E(a, b) = −a M bᵀ`.
    pub fn energy(&self, a: &[i8], b: &[i8]) -> Result<f64> {
        self.check_a(a)?;
        self.check_b(b)?;
        Ok(-bipolar_view(a).dot(&self.m).dot(&bipolar_view(b)))
    }

    /// Alternates backward and forward passes until neither changes the state; calls
    /// `on_change` with every new state (after each half-step that changed something).
    fn settle(
        &self,
        mut a: Vec<i8>,
        mut b: Vec<i8>,
        mut on_change: impl FnMut(&[i8], &[i8]),
    ) -> (Vec<i8>, Vec<i8>, usize) {
        let mut changed_rounds = 0;
        for _ in 0..MAX_RECALL_ROUNDS {
            let new_a = threshold_keeping_ties(&self.m.dot(&bipolar_view(&b)), &a);
            let a_changed = new_a != a;
            if a_changed {
                a = new_a;
                on_change(&a, &b);
            }
            let new_b = threshold_keeping_ties(&bipolar_view(&a).dot(&self.m), &b);
            let b_changed = new_b != b;
            if b_changed {
                b = new_b;
                on_change(&a, &b);
            }
            if !a_changed && !b_changed {
                break;
            }
            changed_rounds += 1;
        }
        (a, b, changed_rounds)
    }

    fn check_a(&self, a: &[i8]) -> Result<()> {
        check_vector(a, self.a_len(), "A")
    }

    fn check_b(&self, b: &[i8]) -> Result<()> {
        check_vector(b, self.b_len(), "B")
    }
}

/// `+1` where `net > 0`, `−1` where `net < 0`, `previous` where `net == 0`.
fn threshold_keeping_ties(net: &Array1<f64>, previous: &[i8]) -> Vec<i8> {
    net.iter()
        .zip(previous)
        .map(|(&n, &p)| match n.partial_cmp(&0.0) {
            Some(std::cmp::Ordering::Greater) => 1,
            Some(std::cmp::Ordering::Less) => -1,
            _ => p,
        })
        .collect()
}

fn bipolar_view(v: &[i8]) -> Array1<f64> {
    ArrayView1::from(v).mapv(f64::from)
}

fn binary_to_bipolar_matrix(m: &Array2<u8>, name: &str) -> Result<Array2<i8>> {
    if let Some(bad) = m.iter().find(|&&v| v > 1) {
        return Err(Error::InvalidParameter(format!(
            "{name} must be binary (0/1), found {bad}"
        )));
    }
    Ok(m.mapv(|v| if v == 0 { -1 } else { 1 }))
}

fn check_bipolar(m: &Array2<i8>, name: &str) -> Result<()> {
    match m.iter().find(|&&v| v != 1 && v != -1) {
        Some(bad) => Err(Error::InvalidParameter(format!(
            "{name} must be bipolar (±1), found {bad}"
        ))),
        None => Ok(()),
    }
}

fn check_vector(v: &[i8], len: usize, name: &str) -> Result<()> {
    if v.len() != len {
        return Err(Error::Shape(format!(
            "{name} vector has length {} but the BAM expects {len}",
            v.len()
        )));
    }
    check_bipolar_slice(v, name)
}

fn check_bipolar_slice(v: &[i8], name: &str) -> Result<()> {
    match v.iter().find(|&&x| x != 1 && x != -1) {
        Some(bad) => Err(Error::InvalidParameter(format!(
            "{name} vector must be bipolar (±1), found {bad}"
        ))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Sylvester's Hadamard matrix of order `2^k`: rows are mutually orthogonal ±1 vectors.
    fn hadamard(order: usize) -> Array2<i8> {
        assert!(order.is_power_of_two());
        let mut h = Array2::from_elem((1, 1), 1i8);
        while h.nrows() < order {
            let n = h.nrows();
            let mut next = Array2::zeros((2 * n, 2 * n));
            for ((i, j), &v) in h.indexed_iter() {
                next[[i, j]] = v;
                next[[i, j + n]] = v;
                next[[i + n, j]] = v;
                next[[i + n, j + n]] = -v;
            }
            h = next;
        }
        h
    }

    fn row(m: &Array2<i8>, i: usize) -> Vec<i8> {
        m.row(i).to_vec()
    }

    fn random_bipolar(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> Array2<i8> {
        Array2::from_shape_fn((rows, cols), |_| if rng.random_bool(0.5) { 1 } else { -1 })
    }

    #[test]
    fn memory_is_a_transpose_times_b_of_the_bipolar_patterns() {
        // A = [[1,0],[0,1]] → bipolar [[1,-1],[-1,1]]; B = [[1],[0]] → [[1],[-1]].
        // AᵀB = [[1·1 + (-1)(-1)], [(-1)·1 + 1·(-1)]] = [[2], [-2]].
        let a = Array2::from_shape_vec((2, 2), vec![1u8, 0, 0, 1]).unwrap();
        let b = Array2::from_shape_vec((2, 1), vec![1u8, 0]).unwrap();
        let bam = Bam::train(&a, &b).unwrap();
        assert_eq!(
            bam.matrix(),
            &Array2::from_shape_vec((2, 1), vec![2.0, -2.0]).unwrap()
        );
    }

    #[test]
    fn orthogonal_pairs_up_to_min_x_y_are_recalled_exactly_both_ways() {
        // x = 8, y = 16, p = min(x, y) = 8 pairs. A = H8 (all rows orthogonal), B = first 8
        // rows of H16 (orthogonal): a_i M = Σ_j (a_i·a_j) b_j = 8 b_i and
        // b_i Mᵀ = Σ_j (b_i·b_j) a_j = 16 a_i, so both thresholds are exact.
        let a = hadamard(8);
        let b = hadamard(16).slice(ndarray::s![0..8, ..]).to_owned();
        let bam = Bam::train_bipolar(&a, &b).unwrap();
        for i in 0..8 {
            assert_eq!(
                bam.recall_b(&row(&a, i)).unwrap(),
                row(&b, i),
                "pair {i} forward"
            );
            assert_eq!(
                bam.recall_a(&row(&b, i)).unwrap(),
                row(&a, i),
                "pair {i} backward"
            );
            let (ra, rb, rounds) = bam.recall_pair(&row(&a, i)).unwrap();
            assert_eq!((ra, rb, rounds), (row(&a, i), row(&b, i), 0));
            let (ra, rb, _) = bam.recall_pair_from_b(&row(&b, i)).unwrap();
            assert_eq!((ra, rb), (row(&a, i), row(&b, i)));
        }
    }

    #[test]
    fn binary_training_matches_bipolar_training() {
        let a = hadamard(8);
        let b = hadamard(8);
        let bits = |m: &Array2<i8>| m.mapv(|v| u8::from(v > 0));
        let from_bits = Bam::train(&bits(&a), &bits(&b)).unwrap();
        assert_eq!(from_bits, Bam::train_bipolar(&a, &b).unwrap());
        assert_eq!(to_bipolar(&to_binary(&row(&a, 3))), row(&a, 3));
    }

    #[test]
    fn one_flipped_bit_is_corrected() {
        // x = y = 16, 4 pairs from rows 1..5 of H16. With bit k of a_i flipped,
        // a'·a_i = 16 − 2 = 14 and |a'·a_j| = 2 for j ≠ i, so a' M = 14 b_i + Σ_{j≠i} ±2 b_j
        // has every entry of the sign of b_i (|error| ≤ 3·2 = 6 < 14).
        let h = hadamard(16);
        let a = h.slice(ndarray::s![1..5, ..]).to_owned();
        let b = h.slice(ndarray::s![5..9, ..]).to_owned();
        let bam = Bam::train_bipolar(&a, &b).unwrap();
        for i in 0..4 {
            for k in 0..16 {
                let mut noisy = row(&a, i);
                noisy[k] = -noisy[k];
                let (ra, rb, rounds) = bam.recall_pair(&noisy).unwrap();
                assert_eq!((ra, rb), (row(&a, i), row(&b, i)), "pair {i}, bit {k}");
                assert_eq!(rounds, 1, "one round repairs a, the next confirms");
            }
        }
    }

    #[test]
    fn energy_never_increases_along_recall() {
        // 10 random pairs in 12 × 10 units (beyond capacity, so recall wanders) and 20 random
        // starts; seed 1988 (the year of Kosko's paper) is arbitrary.
        let mut rng = ChaCha8Rng::seed_from_u64(1988);
        let bam = Bam::train_bipolar(
            &random_bipolar(&mut rng, 10, 12),
            &random_bipolar(&mut rng, 10, 10),
        )
        .unwrap();
        let mut longest = 0;
        for start in random_bipolar(&mut rng, 20, 12).rows() {
            let states = bam.recall_trajectory(start.as_slice().unwrap()).unwrap();
            longest = longest.max(states.len());
            let energies: Vec<f64> = states
                .iter()
                .map(|(a, b)| bam.energy(a, b).unwrap())
                .collect();
            for w in energies.windows(2) {
                assert!(w[1] <= w[0], "energy rose: {energies:?}");
            }
        }
        assert!(
            longest > 1,
            "some start should move, or the test checks nothing"
        );
    }

    #[test]
    fn recall_degrades_beyond_capacity() {
        // 40 random pairs in 8 × 8 units: five times min(x, y) = 8; crosstalk Σ_{j≠i} (a_i·a_j) b_j
        // (39 terms of typical size √8) swamps the signal 8 b_i. Seed 2017 (the thesis) is arbitrary.
        let mut rng = ChaCha8Rng::seed_from_u64(2017);
        let a = random_bipolar(&mut rng, 40, 8);
        let b = random_bipolar(&mut rng, 40, 8);
        let bam = Bam::train_bipolar(&a, &b).unwrap();
        let failures = (0..40)
            .filter(|&i| bam.recall_b(&row(&a, i)).unwrap() != row(&b, i))
            .count();
        assert!(failures >= 1, "no recall failed with 40 pairs in 8 units");
    }

    #[test]
    fn ties_keep_the_previous_state() {
        // M = [[2], [-2]] (see the first test); a = [1, 1] gives a M = [0]: a tie.
        let a = Array2::from_shape_vec((2, 2), vec![1u8, 0, 0, 1]).unwrap();
        let b = Array2::from_shape_vec((2, 1), vec![1u8, 0]).unwrap();
        let bam = Bam::train(&a, &b).unwrap();
        assert_eq!(bam.step_b(&[1, 1], &[-1]).unwrap(), vec![-1]);
        assert_eq!(bam.step_b(&[1, 1], &[1]).unwrap(), vec![1]);
        assert_eq!(bam.recall_b(&[1, 1]).unwrap(), vec![1]);
    }

    #[test]
    fn bad_inputs_are_rejected() {
        let a = Array2::from_shape_vec((1, 2), vec![1u8, 2]).unwrap();
        let b = Array2::from_shape_vec((1, 1), vec![1u8]).unwrap();
        assert!(matches!(
            Bam::train(&a, &b),
            Err(Error::InvalidParameter(_))
        ));
        let bam = Bam::train_bipolar(&hadamard(2), &hadamard(2)).unwrap();
        assert!(matches!(bam.recall_b(&[1]), Err(Error::Shape(_))));
        assert!(matches!(
            bam.recall_b(&[1, 0]),
            Err(Error::InvalidParameter(_))
        ));
        let three = Array2::from_elem((3, 2), 1i8);
        assert!(matches!(
            Bam::train_bipolar(&three, &hadamard(2)),
            Err(Error::Shape(_))
        ));
    }
}
