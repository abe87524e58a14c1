//! Flat parameter vectors (UFLDL's θ) and the named matrices inside them.
//!
//! Optimizers see one contiguous θ; models see named blocks (`w1`, `b1`, …) as matrix views
//! into it. A [`Layout`] records the blocks in order; biases are blocks with one row.

use crate::kernels::real::Real;
use ndarray::{ArrayView2, ArrayViewMut2};

/// One named matrix inside θ.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    pub name: String,
    pub rows: usize,
    pub cols: usize,
    pub offset: usize,
}

/// The order and shapes of the blocks of θ.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    blocks: Vec<Block>,
    len: usize,
}

impl Layout {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }
    /// Appends a (rows, cols) block; returns its index.
    pub fn push(&mut self, name: impl Into<String>, rows: usize, cols: usize) -> usize {
        self.blocks.push(Block {
            name: name.into(),
            rows,
            cols,
            offset: self.len,
        });
        self.len += rows * cols;
        self.blocks.len() - 1
    }
    /// Total number of parameters.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The blocks, in order.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }
    /// Read-only views of every block of `theta`, in order.
    pub fn split<'a, F: Real>(&self, theta: &'a [F]) -> Vec<ArrayView2<'a, F>> {
        assert_eq!(
            theta.len(),
            self.len,
            "θ has the wrong length for this layout"
        );
        self.blocks
            .iter()
            .map(|b| {
                ArrayView2::from_shape(
                    (b.rows, b.cols),
                    &theta[b.offset..b.offset + b.rows * b.cols],
                )
                .expect("block fits")
            })
            .collect()
    }
    /// Mutable views of every block of `theta`, in order.
    pub fn split_mut<'a, F: Real>(&self, theta: &'a mut [F]) -> Vec<ArrayViewMut2<'a, F>> {
        assert_eq!(
            theta.len(),
            self.len,
            "θ has the wrong length for this layout"
        );
        let mut rest = theta;
        let mut views = Vec::with_capacity(self.blocks.len());
        for b in &self.blocks {
            let (head, tail) = rest.split_at_mut(b.rows * b.cols);
            views.push(ArrayViewMut2::from_shape((b.rows, b.cols), head).expect("block fits"));
            rest = tail;
        }
        views
    }
}

/// Σ w² over the blocks of `views` selected by `which`, in f64.
pub fn sum_squares<F: Real>(views: &[ArrayView2<F>], which: &[usize]) -> f64 {
    which
        .iter()
        .map(|&i| {
            views[i]
                .iter()
                .map(|w| w.as_f64() * w.as_f64())
                .sum::<f64>()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_contiguous_views() {
        let mut l = Layout::new();
        l.push("w", 2, 3);
        l.push("b", 1, 2);
        assert_eq!(l.len(), 8);
        let mut theta: Vec<f64> = (0..8).map(|x| x as f64).collect();
        let v = l.split(&theta);
        assert_eq!(v[0][[1, 2]], 5.0);
        assert_eq!(v[1][[0, 1]], 7.0);
        l.split_mut(&mut theta)[1][[0, 0]] = -1.0;
        assert_eq!(theta[6], -1.0);
    }
}
