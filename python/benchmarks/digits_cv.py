#!/usr/bin/env python3
"""5-fold cross-validated accuracy of StackedAutoencoderClassifier on scikit-learn's
`load_digits` (1797 8 × 8 images, pixels / 16).

The settings are chosen first on a held-out split, not on the reported folds: train on the
first 70% of the data in its order, validate on the last 30% (contiguous, as the folds of
`cv=5` are: a random split is much easier, 98-99% for every setting below, and does not tell
them apart); a small grid, best validation accuracy, ties to the first. Then
`cross_val_score(..., cv=5)` with the chosen settings is reported.

    python python/benchmarks/digits_cv.py [--skip-selection]
"""

import argparse
import itertools
import time

import numpy as np
from sklearn.datasets import load_digits
from sklearn.model_selection import cross_val_score

import bidirnet

# The settings the selection below chose (python/README and the README's "Python" section).
CHOSEN = dict(hidden_sizes=(100,), sparsity_proportion=0.1, sparsity_regularization=1.0,
              l2_weight_regularization=0.0001, max_epochs=200, finetune_epochs=200,
              random_state=0)

GRID = {
    "l2_weight_regularization": [0.0001, 0.0003, 0.001],
    "sparsity_proportion": [0.1, 0.25],
    "sparsity_regularization": [1.0, 3.0],
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-selection", action="store_true")
    a = ap.parse_args()
    d = load_digits()
    X, y = (d.data / 16.0).astype(np.float32), d.target
    chosen = dict(CHOSEN)
    if not a.skip_selection:
        n = int(0.7 * len(X))
        Xtr, Xva, ytr, yva = X[:n], X[n:], y[:n], y[n:]
        best = None
        for values in itertools.product(*GRID.values()):
            params = dict(zip(GRID, values), hidden_sizes=(100,), max_epochs=200,
                          finetune_epochs=200, random_state=0)
            t = time.perf_counter()
            acc = bidirnet.StackedAutoencoderClassifier(**params).fit(Xtr, ytr).score(Xva, yva)
            print(f"held-out {acc:.4f}  {params}  ({time.perf_counter() - t:.1f} s)", flush=True)
            if best is None or acc > best[0]:
                best = (acc, params)
        chosen = best[1]
        print("chosen:", chosen)
    t = time.perf_counter()
    scores = cross_val_score(bidirnet.StackedAutoencoderClassifier(**chosen), X, y, cv=5)
    print(f"cross_val_score cv=5: {scores.round(4).tolist()} mean {scores.mean():.4f} "
          f"± {scores.std():.4f} ({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
