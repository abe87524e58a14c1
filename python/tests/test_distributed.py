"""Searches on Dask and Ray (docs/src/guides/python.md, "Searches on many cores and many machines"): the
same results as joblib's loky workers, bit for bit, and no process left behind. Skipped
where dask.distributed (or ray) is not installed; python/requirements-test.txt installs
dask."""

import time

import numpy as np
import pytest
from joblib import parallel_config
from sklearn.model_selection import GridSearchCV, cross_val_score

import bidirnet

BASE = dict(hidden_sizes=(16,), max_epochs=20, finetune_epochs=10, random_state=0)
GRID = {"l2_weight_regularization": [1e-4, 1e-3], "sparsity_proportion": [0.1, 0.25]}


def _search(X, y, backend, **config):
    """The 4-setting search and a cross_val_score, on `backend`: every score, the best
    parameters, and the refitted model's bytes."""
    clf = bidirnet.StackedAutoencoderClassifier(**BASE)
    with parallel_config(backend=backend, n_jobs=2, **config):
        gs = GridSearchCV(clf, GRID, cv=2).fit(X, y)
        cv = cross_val_score(clf, X, y, cv=2)
    splits = [gs.cv_results_[f"split{i}_test_score"] for i in range(2)]
    return np.concatenate(splits + [cv]), gs.best_params_, gs.best_estimator_.model_.to_bytes()


def _children():
    import psutil

    return {p.pid for p in psutil.Process().children(recursive=True)}


def _wait_until_gone(pids, seconds=20):
    """The pids among `pids` still running after `seconds`."""
    import psutil

    deadline = time.monotonic() + seconds
    while True:
        alive = {p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE}
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.2)


@pytest.fixture(scope="module")
def small(digits):
    X, y = digits
    return X[:300], y[:300]


@pytest.fixture(scope="module")
def loky_results(small):
    return _search(*small, "loky")


def test_dask_gives_the_loky_results_bit_for_bit_and_leaves_no_process(small, loky_results):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    before = _children()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        # Each worker process runs the installed package (as each node of a real cluster must).
        versions = client.run(lambda: __import__("bidirnet").__version__)
        assert set(versions.values()) == {bidirnet.__version__} and len(versions) == 2
        # Dask's nanny starts its workers with OMP_NUM_THREADS=1: one thread a fit.
        limits = client.run(lambda: __import__("bidirnet").thread_limit())
        assert set(limits.values()) == {1}
        scores, best, model = _search(*small, "dask")
        started = _children() - before
    np.testing.assert_array_equal(scores, loky_results[0])
    assert best == loky_results[1] and model == loky_results[2]
    assert started, "the cluster started no process"
    assert not _wait_until_gone(started), "Dask left processes behind"


def test_ray_gives_the_loky_results_bit_for_bit(small, loky_results):
    ray = pytest.importorskip(
        "ray",
        reason="ray is not installed (pip install 'ray[default]'): the README's Ray recipe is untested here",
    )
    from ray.util.joblib import register_ray

    register_ray()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        # Ray starts its workers with OMP_NUM_THREADS = the task's CPUs, 1 by default.
        limit = ray.remote(lambda: __import__("bidirnet").thread_limit())
        assert ray.get(limit.remote()) == 1
        scores, best, model = _search(*small, "ray")
    finally:
        ray.shutdown()
    np.testing.assert_array_equal(scores, loky_results[0])
    assert best == loky_results[1] and model == loky_results[2]
