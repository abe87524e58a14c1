//! Bidirectional association: Kosko's BAM and the thesis' scene–object association and fusion.
//!
//! References: B. Kosko, "Bidirectional associative memories", *IEEE Transactions on Systems,
//! Man, and Cybernetics* 18(1), 1988, pp. 49–60; *Modelling of a Bidirectional Network* (2017),
//! section 3.1 (BAM), 3.3 (proposed model), 3.4 (Algorithms 1 and 2), chapter 5 (Cases 1, 2).
//!
//! # Kosko's BAM ([`Bam`], section 3.1)
//!
//! Binary patterns `A_i ∈ {0,1}^x`, `B_i ∈ {0,1}^y` (rows of `A`, `B`) become bipolar
//! (`2v − 1`) and are stored in `M = Σ_i A_iᵀ B_i = AᵀB` (`x × y`). Recall thresholds
//! `B = sign(A M)` and `A = sign(B Mᵀ)`, back and forth until neither changes; a unit whose net
//! input is 0 keeps its previous state (a one-shot pass has no previous state and sends ties to
//! `+1`). The energy `E(a, b) = −a M bᵀ` never rises along recall. The thesis quotes a reliable
//! capacity of `min(x, y)` pairs; orthogonal patterns reach it exactly.
//!
//! # Algorithm 1: the association ([`Association`])
//!
//! The pseudo-code is ambiguous; this is the reading implemented, line by line.
//!
//! - **Input.** Each training sample has one scene label `s ∈ 0..S` (`L1`) and a set of object
//!   labels `⊂ 0..O` (`L2`); an object listed twice in one sample counts once (presence).
//! - **Lines 4–9 (counting).** Line 5 adds the sample's scene to `M1`: `count_s`, the samples
//!   of scene `s`. Line 7 adds its objects to `M2`: `n(s, o)`, the samples of scene `s` in
//!   which `o` occurs.
//! - **Lines 10, 13 (`M1`).** `A` is "the number of instances of each scene", i.e. `count_s`,
//!   so `M1(s, s) = count_s / count_s`: 1 for every scene with samples and 0 for a scene with
//!   none. This is the identity matrix `A` of section 3.3.
//! - **Line 14 (`M2`, first normalization).** `M2(s, ·) / count_s`: the rate `P(o | s)` of each
//!   object in the samples of scene `s`.
//! - **Lines 11, 16 (`M2`, second normalization).** `B` is "the number of instances of each
//!   object"; section 3.3 says why: "if an object is likely to be common in other scenes as
//!   well, its probability drops". We divide by `Σ_s' P(o | s')`: the instances of `o` counted
//!   with every scene weighted equally. Why this one: (1) when all scenes have the same number
//!   `N` of samples it equals the total frequency of `o` divided by `N`, i.e. the literal
//!   line 11 up to a constant; (2) it does not let a scene with many samples count more than
//!   one with few; (3) the result `P(o | s) / Σ_s' P(o | s')` is the posterior `P(s | o)` under
//!   a uniform scene prior: every entry is already in `[0, 1]` (chapter 5, "normalized to remain
//!   between 0 and 1") and each seen object's column sums to 1, so `M · pred_o` is a probability
//!   over scenes on the same scale as `pred_s` in Algorithm 2. For that reason no further
//!   rescaling (e.g. by the largest entry) is applied. An object never seen keeps a 0 column.
//! - **Line 19 (`M3`).** The number of non-zero entries of each row of `M2`: the number of
//!   distinct objects seen with each scene.
//! - **Line 20 (`M`).** The pseudo-code says `M ← M1/M2`, which is undefined for matrices of
//!   shapes `S × S` and `S × O` (and would divide by the zeros of `M2`); section 3.3 says "the
//!   relational matrix M … can be obtained by multiplying matrix A and B", as in the BAM's
//!   `M = AᵀB`. We therefore take `M = M1ᵀ · M2` (`S × O`), which equals `M2` with the rows of
//!   scenes without samples zeroed (they are zero already).
//!
//! # Algorithm 2: fusion ([`Association::fuse`], chapter 5 Case 2)
//!
//! - **Lines 2–3.** `pred_s` (length `S`, the scene classifier's softmax) and `pred_o` (length
//!   `O`, the object scores) are each divided by their sum; an all-zero vector means "no
//!   evidence" and stays zero. Negative or non-finite scores are rejected.
//! - **Line 4.** The `top_k` (default [`DEFAULT_TOP_K`] = 3, `max3`) largest entries of
//!   `pred_s` are the candidates; equal values are ranked by lower index first.
//! - **Line 6.** With `A = pred_s` and `B = pred_o` (the names of the inputs of the BAM), each
//!   candidate `i` scores `M1(i,i)·pred_s(i) + M1(i,i)·(M·pred_o)(i)`. Since `M1` is 0/1 this is
//!   `pred_s(i) + (M·pred_o)(i)` for scenes with training samples and 0 otherwise.
//! - **Line 8.** The prediction is the candidate with the highest score; ties go to the lowest
//!   scene index. [`Association::fuse_scores`] returns the scores with `f64::NEG_INFINITY` for
//!   non-candidates (so that a candidate scoring 0 is still told apart from a non-candidate).
//!
//! A right scene outside the top `k` of `pred_s` cannot be recovered, whatever the objects say.
//!
//! # Case 1 ([`Association::predict_from_objects`])
//!
//! Only `M` and the object scores: `argmax_s (M · normalized(pred_o))(s)` over all scenes.
//! It is not weighted by `M3`: with the posterior normalization above, the columns of `M` are
//! already comparable across scenes, and dividing by `M3` would favour scenes seen with few
//! object kinds regardless of the evidence.
//!
//! # Both directions
//!
//! [`Association::transposed`] swaps the roles: objects become the "scenes" (a sample counts
//! once for each distinct object it contains) and lines 10–20 are recomputed from the same
//! counts, so `transposed().fuse(pred_o, pred_s, k)` predicts an object from scene evidence.
//! For the proof of concept (one label on each side, [`Association::from_pairs`]) the two
//! directions are symmetric; an identity pairing of 9 classes gives `M = I`, and the fusion is
//! the sum of the two probability vectors restricted to the top 3 scene candidates.

pub mod association;
pub mod kosko;

pub use association::{Association, DEFAULT_TOP_K, FORMAT_VERSION};
pub use kosko::{to_binary, to_bipolar, Bam, MAX_RECALL_ROUNDS};
