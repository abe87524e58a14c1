"""Ctrl-C while training: KeyboardInterrupt within a fraction of a second, nothing left
behind (the estimator stays unfitted; a later fit works)."""

import _thread
import signal
import threading
import time

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

import bidirnet


def _interrupt_after(seconds):
    t = threading.Timer(seconds, _thread.interrupt_main)
    t.start()
    return t


@pytest.fixture
def sigint_raises():
    """Python's own Ctrl-C handler, as in a terminal or a notebook (a shell's background job
    starts with SIGINT ignored, and then `interrupt_main` does nothing)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("which", ["autoencoder", "classifier"])
def test_ctrl_c_stops_training(which, sigint_raises):
    rng = np.random.default_rng(0)
    X = rng.random((2000, 256), dtype=np.float32)
    y = rng.integers(0, 4, 2000)
    if which == "autoencoder":
        est = bidirnet.SparseAutoencoder(hidden_size=200, max_epochs=100000, random_state=0)
        args = (X,)
    else:
        est = bidirnet.StackedAutoencoderClassifier(hidden_sizes=(200,), max_epochs=100000, random_state=0)
        args = (X, y)
    timer = _interrupt_after(0.5)
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        est.fit(*args)
    elapsed = time.perf_counter() - start
    timer.join()
    assert elapsed < 5, f"training stopped {elapsed:.1f} s after start (interrupt at 0.5 s)"
    with pytest.raises(NotFittedError):
        est.predict(X[:1]) if which == "classifier" else est.transform(X[:1])
    # Nothing corrupt: the same estimator trains afterwards.
    est.set_params(max_epochs=2)
    est.fit(*args)
