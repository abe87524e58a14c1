"""scikit-learn's estimator contract: check_estimator, clone, Pipeline, GridSearchCV,
cross_val_score."""

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import MinMaxScaler
from sklearn.utils.estimator_checks import check_estimator

import bidirnet

# Small settings so that the ~50 checks run in seconds; the contract does not depend on size.
FAST_CLF = dict(hidden_sizes=(20,), max_epochs=100, finetune_epochs=100, random_state=0)
FAST_AE = dict(hidden_size=5, max_epochs=50, random_state=0)

# Checks that are expected to fail, with why (none at present; check_estimator runs them all).
EXPECTED_FAILED = {}
# Checks that scikit-learn itself may skip, with why:
MAY_SKIP = {
    # runs only with SCIPY_ARRAY_API=1 and an array-API library; the estimators take numpy
    # (the library computes on its own buffers), so array-API input is not supported.
    "check_array_api_input",
    # its pandas half is skipped where pandas is not installed (tests/run_all.sh installs it
    # for the notebooks, so there it runs).
    "check_classifier_data_not_an_array",
}


@pytest.mark.parametrize(
    "estimator",
    [
        bidirnet.SparseAutoencoder(**FAST_AE),
        bidirnet.StackedAutoencoderClassifier(**FAST_CLF),
    ],
    ids=lambda e: type(e).__name__,
)
def test_check_estimator(estimator):
    results = check_estimator(estimator, expected_failed_checks=EXPECTED_FAILED, on_fail=None)
    failed = [r for r in results if r["status"] == "failed"]
    assert not failed, [(r["check_name"], str(r["exception"])[:300]) for r in failed]
    skipped = {r["check_name"] for r in results if r["status"] == "skipped"}
    assert skipped <= MAY_SKIP, skipped - MAY_SKIP
    assert sum(r["status"] == "passed" for r in results) > 40


def test_params_clone_and_pipeline(digits):
    X, y = digits
    clf = bidirnet.StackedAutoencoderClassifier(**FAST_CLF)
    assert clf.get_params()["hidden_sizes"] == (20,)
    clf.set_params(max_epochs=30)
    c2 = clone(clf)
    assert c2.get_params() == clf.get_params() and not hasattr(c2, "model_")
    pipe = make_pipeline(MinMaxScaler(), bidirnet.SparseAutoencoder(hidden_size=24, max_epochs=60, random_state=0), clone(clf))
    pipe.fit(X[:500], y[:500])
    assert pipe.score(X[500:800], y[500:800]) > 0.7


def test_grid_search_and_cross_val_score(digits):
    X, y = digits
    X, y = X[:400], y[:400]
    base = bidirnet.StackedAutoencoderClassifier(hidden_sizes=(16,), max_epochs=30, finetune_epochs=30, random_state=0)
    gs = GridSearchCV(base, {"finetune_epochs": [0, 30]}, cv=2).fit(X, y)
    assert gs.best_params_["finetune_epochs"] in (0, 30)
    scores = cross_val_score(base, X, y, cv=3)
    assert scores.shape == (3,) and scores.mean() > 0.6
