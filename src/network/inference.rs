//! Repeated inference with a network's weights packed once for the GEMM.
//!
//! [`StackedNetwork::predict_proba`] computes a⁽ˡ⁾ = σ(a⁽ˡ⁻¹⁾ W⁽ˡ⁾ᵀ + b⁽ˡ⁾) and the head's
//! softmax(a⁽ᴸ⁾ Wᵀ + b), one GEMM per layer, and every GEMM packs its right operand W⁽ˡ⁾ᵀ into
//! micro-panels at each call (read through a transposed view, 16-lane gathers): for the
//! 1000-block forward pass of a 2500-300-300-8 network that is 3 MB of gathers per call, and
//! the localizer classifies its blocks 64 at a time. [`PackedNetwork`] packs every weight
//! matrix once ([`crate::kernels::gemm::PackedB`]); its outputs are those of `predict_proba`, bit for
//! bit, since the GEMM kernel reads the same panels.

use crate::kernels::gemm::{sgemm_packed, PackedB};
use crate::network::activation::bias_transfer;
use crate::network::activation::Transfer;
use crate::network::softmax::softmax_rows;
use crate::network::stack::{argmax_rows, StackedNetwork};
use ndarray::{Array2, ArrayView1, ArrayView2};

/// An f32 network with W⁽¹⁾ᵀ, …, W⁽ᴸ⁾ᵀ and the head's Wᵀ packed; borrowing the network keeps
/// its weights from changing under the packed copies.
pub struct PackedNetwork<'a> {
    network: &'a StackedNetwork<f32>,
    /// W⁽ˡ⁾ᵀ of each encoder, (h_{l−1}, h_l), then the head's Wᵀ, (h_L, k).
    weights: Vec<PackedB>,
}

impl<'a> PackedNetwork<'a> {
    /// Packs every weight matrix of `network` (≈ the size of its encoders' weights).
    pub fn new(network: &'a StackedNetwork<f32>) -> Self {
        let mut weights: Vec<PackedB> = network
            .autoencoders
            .iter()
            .map(|ae| PackedB::new(ae.w1.t()))
            .collect();
        weights.push(PackedB::new(network.softmax.w.t()));
        Self { network, weights }
    }
    /// The network the weights were packed from.
    pub fn network(&self) -> &StackedNetwork<f32> {
        self.network
    }
    /// The last hidden features a⁽ᴸ⁾, (N, h_L): [`StackedNetwork::features`].
    pub fn features(&self, x: ArrayView2<f32>) -> Array2<f32> {
        let encoders = &self.network.autoencoders;
        let mut a: Option<Array2<f32>> = None;
        for (ae, w) in encoders.iter().zip(&self.weights) {
            let input = a.as_ref().map_or(x, |a| a.view());
            a = Some(affine_packed(input, w, ae.b1.view(), Transfer::Logsig));
        }
        a.unwrap_or_else(|| x.to_owned())
    }
    /// Class probabilities, (N, k): [`StackedNetwork::predict_proba`].
    pub fn predict_proba(&self, x: ArrayView2<f32>) -> Array2<f32> {
        let head = self.weights.last().expect("the head is always packed");
        let features = self.features(x);
        let b = self.network.softmax.b.view();
        let mut z = affine_packed(features.view(), head, b, Transfer::Purelin);
        softmax_rows(&mut z);
        z
    }
    /// The most probable class of each row: [`StackedNetwork::predict`].
    pub fn predict(&self, x: ArrayView2<f32>) -> Vec<usize> {
        argmax_rows(self.predict_proba(x).view())
    }
}

/// f(X W + b) with W packed: X (N, in), W (in, out), b (out) → (N, out).
fn affine_packed(x: ArrayView2<f32>, w: &PackedB, b: ArrayView1<f32>, f: Transfer) -> Array2<f32> {
    let mut out = Array2::zeros((x.nrows(), w.dim().1));
    sgemm_packed(1.0, x, w, 0.0, &mut out.view_mut());
    bias_transfer(out.view_mut(), b, f);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::autoencoder::SparseAutoencoder;
    use crate::network::softmax::Softmax;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn packed_network_gives_the_bits_of_predict_proba() {
        // Layer sizes past the GEMM's k block (KC = 384) and n block (NC = 512), with edges.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let sizes = [700, 530, 37, 5];
        let aes = sizes[..3]
            .windows(2)
            .map(|p| {
                let mut ae = SparseAutoencoder::init(p[0], p[1], Transfer::Logsig, &mut rng);
                ae.b1.mapv_inplace(|_| rng.random_range(-0.5..0.5));
                ae
            })
            .collect();
        let mut head = Softmax::init(37, 5, &mut rng);
        head.b.mapv_inplace(|_| rng.random_range(-0.5..0.5));
        let net = StackedNetwork::new(aes, head).unwrap();
        let x = Array2::from_shape_simple_fn((77, 700), || rng.random_range(0.0f32..1.0));
        let packed = PackedNetwork::new(&net);
        let (want, got) = (net.predict_proba(x.view()), packed.predict_proba(x.view()));
        assert!(want
            .iter()
            .zip(&got)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(packed.predict(x.view()), net.predict(x.view()));
        // A head-only network: the features are the inputs.
        let bare = StackedNetwork::new(Vec::new(), Softmax::init(700, 3, &mut rng)).unwrap();
        let (want, got) = (
            bare.predict_proba(x.view()),
            PackedNetwork::new(&bare).predict_proba(x.view()),
        );
        assert!(want
            .iter()
            .zip(&got)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}
