#!/usr/bin/env python3
"""The speed-up of a 16-setting GridSearchCV of StackedAutoencoderClassifier on the cores of
this machine, on joblib's loky workers and on a Dask LocalCluster, against ``n_jobs=1``.

With ``n_jobs=1`` every fit runs on all the cores (the library's threads); with ``n_jobs=J``
(loky) or J single-threaded Dask workers, J fits run at once on one core each (loky's
workers get ``OMP_NUM_THREADS`` = cores // J, Dask's nanny sets 1, and the library takes its
thread count from it). Every search must give the same ``best_params_`` and the same score
of every setting and fold, bit for bit; the script fails otherwise.

    python python/benchmarks/search_speedup.py [--jobs 2] [--cv 3] [--backends loky,dask]

The 16 settings: λ ∈ {1e-4, 3e-4, 1e-3, 3e-3} × ρ ∈ {0.1, 0.25} × β ∈ {1, 3}, a 64-100-10
network on scikit-learn's 1797 digits (pixels / 16), 100 + 100 iterations.
"""

import argparse
import time

import numpy as np
from joblib import parallel_config
from sklearn.datasets import load_digits
from sklearn.model_selection import GridSearchCV, ParameterGrid

import bidirnet

GRID = {
    "l2_weight_regularization": [1e-4, 3e-4, 1e-3, 3e-3],
    "sparsity_proportion": [0.1, 0.25],
    "sparsity_regularization": [1.0, 3.0],
}
BASE = dict(hidden_sizes=(100,), max_epochs=100, finetune_epochs=100, random_state=0)


def search(X, y, cv, **config):
    """(seconds, best_params_, every setting's score on every fold)."""
    gs = GridSearchCV(bidirnet.StackedAutoencoderClassifier(**BASE), GRID, cv=cv, refit=False)
    start = time.perf_counter()
    with parallel_config(**config):
        gs.fit(X, y)
    seconds = time.perf_counter() - start
    scores = np.array([gs.cv_results_[f"split{i}_test_score"] for i in range(cv)])
    return seconds, gs.best_params_, scores


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2, help="parallel fits (default 2)")
    ap.add_argument("--cv", type=int, default=3, help="folds (default 3)")
    ap.add_argument("--backends", default="loky,dask", help="comma-separated: loky, dask")
    a = ap.parse_args()
    d = load_digits()
    X, y = (d.data / 16.0).astype(np.float32), d.target
    print(f"{len(ParameterGrid(GRID))} settings x {a.cv} folds, "
          f"thread limit {bidirnet.thread_limit()}", flush=True)
    runs = {"n_jobs=1": search(X, y, a.cv, backend="loky", n_jobs=1)}
    print(f"n_jobs=1: {runs['n_jobs=1'][0]:.1f} s", flush=True)
    for backend in a.backends.split(","):
        if backend == "loky":
            runs[f"loky n_jobs={a.jobs}"] = search(X, y, a.cv, backend="loky", n_jobs=a.jobs)
        elif backend == "dask":
            from distributed import Client, LocalCluster

            with LocalCluster(n_workers=a.jobs, threads_per_worker=1, dashboard_address=None) as cluster, Client(cluster):
                runs[f"dask {a.jobs} workers"] = search(X, y, a.cv, backend="dask")
        else:
            raise SystemExit(f"unknown backend {backend!r} (loky or dask)")
        name = list(runs)[-1]
        print(f"{name}: {runs[name][0]:.1f} s", flush=True)
    base_s, base_best, base_scores = runs["n_jobs=1"]
    same = True
    print(f"\n{'run':<18} {'seconds':>8} {'speed-up':>9}  same results")
    for name, (s, best, scores) in runs.items():
        ok = best == base_best and np.array_equal(scores, base_scores)
        same &= ok
        print(f"{name:<18} {s:8.1f} {base_s / s:8.2f}x  {'yes' if ok else 'NO'}")
    print(f"best_params_: {base_best}, mean score {base_scores.mean(axis=0).max():.4f}")
    if not same:
        raise SystemExit("the searches disagree")


if __name__ == "__main__":
    main()
