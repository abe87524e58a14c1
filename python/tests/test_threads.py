"""Threads: `n_threads` (the CLI's --threads) does not change a result; threadpoolctl sees and
limits the library's pool; joblib's workers run each fit on their share of the cores."""

import os
import subprocess
import sys

import joblib
import numpy as np
import pytest
from sklearn.model_selection import GridSearchCV
from threadpoolctl import threadpool_info, threadpool_limits

import bidirnet

SMALL = dict(hidden_sizes=(24, 12), max_epochs=30, finetune_epochs=30, random_state=4)


def test_results_do_not_depend_on_n_threads(digits):
    X, y = digits
    X, y = X[:400], y[:400]
    fits = [
        bidirnet.StackedAutoencoderClassifier(**SMALL, n_threads=n).fit(X, y) for n in (1, 2, 3)
    ]
    assert [f.n_threads_ for f in fits] == [1, 2, 3]
    for f in fits[1:]:
        assert f.model_.to_bytes() == fits[0].model_.to_bytes()
        np.testing.assert_array_equal(f.predict_proba(X), fits[0].predict_proba(X))
        np.testing.assert_array_equal(f.hidden_features(X), fits[0].hidden_features(X))
    aes = [
        bidirnet.SparseAutoencoder(hidden_size=10, max_epochs=30, random_state=2, n_threads=n).fit(X)
        for n in (1, 3)
    ]
    np.testing.assert_array_equal(aes[1].encoder_weights_, aes[0].encoder_weights_)
    np.testing.assert_array_equal(aes[1].transform(X), aes[0].transform(X))
    np.testing.assert_array_equal(
        aes[1].inverse_transform(aes[1].transform(X)), aes[0].inverse_transform(aes[0].transform(X))
    )


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_n_threads_is_a_value_error(digits, bad):
    X, y = digits
    with pytest.raises(ValueError, match="n_threads"):
        bidirnet.StackedAutoencoderClassifier(**SMALL, n_threads=bad).fit(X[:50], y[:50])
    with pytest.raises(ValueError, match="n_threads"):
        bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=3, n_threads=bad).fit(X[:50])
    with pytest.raises(ValueError, match="n_threads"):
        bidirnet.experiments.run("poc", out="unused", quick=True, n_threads=bad)


def _controller():
    found = [i for i in threadpool_info() if i["internal_api"] == "bidirnet"]
    assert len(found) == 1, threadpool_info()
    return found[0]


def test_threadpoolctl_sees_and_limits_the_pool(digits):
    X, y = digits
    info = _controller()
    assert info["user_api"] == "bidirnet" and info["version"] == bidirnet.__version__
    assert info["filepath"].endswith(".so") and "_native" in info["filepath"]
    before = bidirnet.thread_limit()
    assert info["num_threads"] == before
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL)
    with threadpool_limits(limits=1):
        assert bidirnet.thread_limit() == 1 and _controller()["num_threads"] == 1
        assert clf.fit(X[:200], y[:200]).n_threads_ == 1
        # An explicit count is the caller's choice.
        assert clf.set_params(n_threads=2).fit(X[:200], y[:200]).n_threads_ == 2
        clf.set_params(n_threads=None)
    with threadpool_limits(limits=3, user_api="bidirnet"):
        assert clf.fit(X[:200], y[:200]).n_threads_ == 3
    assert bidirnet.thread_limit() == before
    assert clf.fit(X[:200], y[:200]).n_threads_ == before


def _limit_in(env):
    code = "import bidirnet; print(bidirnet.thread_limit())"
    full = {k: v for k, v in os.environ.items() if k not in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS")}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, check=True)
    return int(out.stdout)


def test_the_limit_comes_from_the_environment():
    # Every core: cgroup quotas and affinity counted, by joblib as by the library.
    assert _limit_in({}) == joblib.cpu_count()
    assert _limit_in({"OMP_NUM_THREADS": "1"}) == 1
    assert _limit_in({"OMP_NUM_THREADS": "3", "RAYON_NUM_THREADS": "junk"}) == 3


def _threads_used(estimator, X, y):
    """A scorer that reports the threads the fit ran on (it runs in the worker)."""
    return estimator.n_threads_


def test_grid_search_with_two_jobs_runs_each_fit_on_its_share_of_the_cores(digits):
    X, y = digits
    X, y = X[:300], y[:300]
    # joblib's loky workers get OMP_NUM_THREADS = cpu_count // n_jobs (or the parent's);
    # RAYON_NUM_THREADS, inherited as it is, would win. On 2 cores: 1 thread a fit.
    share = max(joblib.cpu_count() // 2, 1)
    expected = int(os.environ.get("RAYON_NUM_THREADS", os.environ.get("OMP_NUM_THREADS", share)))
    base = bidirnet.StackedAutoencoderClassifier(hidden_sizes=(16,), max_epochs=20, finetune_epochs=10, random_state=0)
    grid = {"l2_weight_regularization": [1e-4, 1e-3]}
    scoring = {"accuracy": "accuracy", "threads": _threads_used}
    two = GridSearchCV(base, grid, cv=2, n_jobs=2, scoring=scoring, refit="accuracy").fit(X, y)
    assert two.cv_results_["mean_test_threads"].tolist() == [expected] * 2
    one = GridSearchCV(base, grid, cv=2, n_jobs=1, scoring="accuracy").fit(X, y)
    np.testing.assert_array_equal(two.cv_results_["split0_test_accuracy"], one.cv_results_["split0_test_score"])
    np.testing.assert_array_equal(two.cv_results_["split1_test_accuracy"], one.cv_results_["split1_test_score"])
    assert two.best_params_ == one.best_params_


def test_n_threads_beyond_the_cap_is_a_value_error_before_any_thread_starts(digits):
    X, y = digits
    cap = bidirnet.max_threads()
    assert cap >= max(1024, 4 * joblib.cpu_count())
    for bad in (10**9, 100_000, cap + 1):
        with pytest.raises(ValueError, match=f"n_threads={bad}: at most {cap} threads"):
            bidirnet.StackedAutoencoderClassifier(**SMALL, n_threads=bad).fit(X[:50], y[:50])
        with pytest.raises(ValueError, match="at most"):
            bidirnet.load_dataset("unused", n_threads=bad)
    # Past the Python check, the native layer refuses it too.
    ae = bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=2, random_state=0).fit(X[:20])
    with pytest.raises(ValueError, match="at most"):
        ae._autoencoder().encode(X[:2].astype(np.float32), n_threads=10**9)


def test_threadpool_limits_beyond_the_cap_is_lowered_with_a_warning():
    cap = bidirnet.max_threads()
    with pytest.warns(RuntimeWarning, match=f"more than the cap of {cap}"):
        with threadpool_limits(limits=10**9, user_api="bidirnet"):
            assert bidirnet.thread_limit() == cap


def test_an_environment_limit_beyond_the_cap_is_lowered_with_one_warning():
    code = (
        "import warnings, numpy as np, bidirnet\n"
        "warnings.simplefilter('always')\n"
        "X = np.random.default_rng(0).random((20, 4))\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    bidirnet.SparseAutoencoder(hidden_size=2, max_epochs=2, random_state=0).fit(X)\n"
        "    bidirnet.SparseAutoencoder(hidden_size=2, max_epochs=2, random_state=0).fit(X)\n"
        "print(bidirnet.thread_limit(), bidirnet.max_threads())\n"
        "caps = [x for x in w if issubclass(x.category, RuntimeWarning) and 'cap of' in str(x.message)]\n"
        "print(len(caps)); print(caps[0].message)\n"
    )
    for var in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS"):
        env = {k: v for k, v in os.environ.items() if k not in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS")}
        env[var] = "100000"
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 0, out.stderr
        first, count, message = out.stdout.splitlines()
        limit, cap = first.split()
        assert limit == cap and count == "1", out.stdout
        assert message.startswith(f"{var}=100000: 100000 threads is more than the cap"), message
