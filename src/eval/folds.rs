//! Stratified K-fold cross-validation: every sample is in the test part of exactly one of `K`
//! folds, and every class is spread over the folds as evenly as it can be.
//!
//! # Assignment
//!
//! The samples of each class are shuffled (with the caller's `rng`, class by class in label
//! order), then the classes are concatenated and dealt round-robin to the folds:
//! the `j`-th sample of the concatenation goes to fold `j mod K`. Hence
//!
//! - a class with `n_c` samples puts `⌊n_c/K⌋` or `⌈n_c/K⌉` of them in each fold;
//! - the folds' sizes differ by at most one;
//! - fold `f`'s training part is every sample not in fold `f`.
//!
//! A class with fewer than `K` samples is absent from some test folds (allowed; callers that
//! need every class in every fold check [`class_counts`](crate::data::Dataset::class_counts)
//! first).
//!
//! Reference: R. Kohavi, "A study of cross-validation and bootstrap for accuracy estimation
//! and model selection", IJCAI 1995 (stratified cross-validation).

use crate::error::{Error, Result};
use rand::seq::SliceRandom;
use rand::Rng;

/// The fold (`0..k`) whose test part holds each sample; `labels[i] < n_classes`.
///
/// # Errors
/// [`Error::InvalidParameter`] if `k < 2`, if there are fewer samples than folds (a fold
/// would have no test sample), or if a label is not below `n_classes`.
pub fn stratified_folds(
    labels: &[usize],
    n_classes: usize,
    k: usize,
    rng: &mut impl Rng,
) -> Result<Vec<usize>> {
    if k < 2 {
        return Err(Error::InvalidParameter(format!(
            "cross-validation needs at least 2 folds, got {k}"
        )));
    }
    if labels.len() < k {
        return Err(Error::InvalidParameter(format!(
            "{} samples cannot fill {k} folds",
            labels.len()
        )));
    }
    if let Some(&bad) = labels.iter().find(|&&l| l >= n_classes) {
        return Err(Error::InvalidParameter(format!(
            "label {bad} is not below the {n_classes} classes"
        )));
    }
    let mut fold_of = vec![0; labels.len()];
    let mut dealt = 0;
    for class in 0..n_classes {
        let mut members: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == class).collect();
        members.shuffle(rng);
        for i in members {
            fold_of[i] = dealt % k;
            dealt += 1;
        }
    }
    Ok(fold_of)
}

/// The (training, test) sample indices of `fold`, each in increasing order.
pub fn fold_split(fold_of: &[usize], fold: usize) -> (Vec<usize>, Vec<usize>) {
    (0..fold_of.len()).partition(|&i| fold_of[i] != fold)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// 3 classes of 12, 7 and 3 samples, interleaved.
    fn labels() -> Vec<usize> {
        let mut l = Vec::new();
        for i in 0..22 {
            l.push(match i % 4 {
                0 | 2 => 0,
                1 => 1,
                _ if i < 12 => 2,
                _ => 0,
            });
        }
        l
    }

    #[test]
    fn every_sample_is_tested_once_and_classes_are_balanced() {
        let labels = labels();
        let counts = [0, 1, 2].map(|c| labels.iter().filter(|&&l| l == c).count());
        assert_eq!(counts, [13, 6, 3]);
        let k = 5;
        let fold_of = stratified_folds(&labels, 3, k, &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        let mut tested = vec![0; labels.len()];
        let mut sizes = Vec::new();
        for f in 0..k {
            let (train, test) = fold_split(&fold_of, f);
            assert_eq!(train.len() + test.len(), labels.len());
            assert!(train.iter().all(|i| !test.contains(i)));
            test.iter().for_each(|&i| tested[i] += 1);
            sizes.push(test.len());
            for (c, &n_c) in counts.iter().enumerate() {
                let in_fold = test.iter().filter(|&&i| labels[i] == c).count();
                // ⌊n_c/K⌋ or ⌈n_c/K⌉: 13 → 2 or 3, 6 → 1 or 2, 3 → 0 or 1.
                assert!(
                    in_fold == n_c / k || in_fold == n_c.div_ceil(k),
                    "class {c}: {in_fold} of {n_c} in fold {f}"
                );
            }
        }
        assert!(tested.iter().all(|&t| t == 1), "{tested:?}");
        // 22 samples over 5 folds: sizes 5, 5, 4, 4, 4 in some order.
        assert_eq!(sizes.iter().sum::<usize>(), 22);
        assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1);
    }

    #[test]
    fn the_seed_fixes_the_folds() {
        let labels = labels();
        let draw = |seed| stratified_folds(&labels, 3, 4, &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(1).unwrap(), draw(1).unwrap());
        assert_ne!(draw(1).unwrap(), draw(2).unwrap());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (labels, classes, k) in [
            (vec![0, 1, 0], 2, 1),
            (vec![0, 1], 2, 3),
            (vec![0, 2], 2, 2),
        ] {
            assert!(matches!(
                stratified_folds(&labels, classes, k, &mut rng),
                Err(Error::InvalidParameter(_))
            ));
        }
    }
}
