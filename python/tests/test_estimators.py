"""The two estimators: shapes, dtypes and layouts, training history, pickling, bad input."""

import os
import pickle

import numpy as np
import pytest

import bidirnet

SMALL = dict(hidden_sizes=(16,), max_epochs=40, finetune_epochs=40, random_state=1)


def test_autoencoder_encodes_and_decodes(digits):
    X, _ = digits
    ae = bidirnet.SparseAutoencoder(hidden_size=12, max_epochs=50, random_state=0).fit(X[:300])
    assert ae.encoder_weights_.shape == (12, 64) and ae.encoder_biases_.shape == (12,)
    assert ae.decoder_weights_.shape == (64, 12) and ae.decoder_biases_.shape == (64,)
    assert ae.encoder_weights_.dtype == np.float32
    H = ae.transform(X[:10])
    assert H.shape == (10, 12) and H.dtype == np.float32 and np.all((H > 0) & (H < 1))
    Xh = ae.inverse_transform(H)
    assert Xh.shape == (10, 64)
    assert len(ae.loss_curve_) == ae.n_iter_ + 1 or len(ae.loss_curve_) >= ae.n_iter_
    assert ae.loss_curve_[-1] < ae.loss_curve_[0]
    # The encoder is σ(X W₁ᵀ + b₁) (checked here in float64).
    z = X[:10].astype(np.float64) @ ae.encoder_weights_.T + ae.encoder_biases_
    np.testing.assert_allclose(H, 1 / (1 + np.exp(-z)), rtol=1e-5, atol=1e-6)


def test_float64_and_fortran_order_give_the_same_result(digits):
    X, _ = digits
    X = X[:200]
    fits = [
        bidirnet.SparseAutoencoder(hidden_size=8, max_epochs=20, random_state=3).fit(x)
        for x in (X, X.astype(np.float64), np.asfortranarray(X))
    ]
    for f in fits[1:]:
        np.testing.assert_array_equal(f.encoder_weights_, fits[0].encoder_weights_)
        np.testing.assert_array_equal(f.transform(np.asfortranarray(X)), fits[0].transform(X))


def test_classifier_fits_predicts_and_reports(digits):
    X, y = digits
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:600], y[:600])
    assert list(clf.classes_) == list(range(10))
    p = clf.predict_proba(X[600:700])
    assert p.shape == (100, 10)
    np.testing.assert_allclose(p.sum(axis=1), 1, rtol=1e-5)
    np.testing.assert_array_equal(clf.predict(X[600:700]), clf.classes_[p.argmax(axis=1)])
    assert [s["stage"] for s in clf.stages_] == ["autoencoder 1", "softmax", "fine-tuning"]
    assert set(clf.history_) == {"autoencoder 1", "softmax", "fine-tuning"}
    assert 0 < clf.accuracy_before_finetune_ <= 1 and 0 < clf.accuracy_after_finetune_ <= 1
    assert clf.score(X[600:], y[600:]) > 0.8


def test_string_labels_and_validation_data(digits):
    X, y = digits
    names = np.array(["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"])
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL)
    clf.fit(X[:500], names[y[:500]], validation_data=(X[500:700], names[y[500:700]]))
    assert set(clf.predict(X[:5])) <= set(names)
    assert clf.accuracy_after_finetune_ == pytest.approx(clf.score(X[500:700], names[y[500:700]]), abs=1e-9)


def test_pickle_keeps_the_model(digits):
    X, y = digits
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:300], y[:300])
    again = pickle.loads(pickle.dumps(clf))
    np.testing.assert_array_equal(again.predict_proba(X[:50]), clf.predict_proba(X[:50]))
    ae = bidirnet.SparseAutoencoder(hidden_size=5, max_epochs=5, random_state=0).fit(X[:50])
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(ae)).transform(X[:5]), ae.transform(X[:5]))


@pytest.mark.parametrize(
    "params, message",
    [
        (dict(sparsity_proportion=1.5), "invalid parameter"),
        (dict(hidden_sizes=()), "at least one hidden layer"),
        (dict(optimizer="sgd"), "unknown optimizer"),
        (dict(decoder_transfer_function="tanh"), "unknown transfer function"),
        (dict(features="conv"), "features='conv' needs image_shape"),
        (dict(features="sift"), "expected 'dense' or 'conv'"),
        (dict(features="conv", image_shape=(8, 8), conv_params={"patch": 3}), "unknown key 'patch'"),
        (dict(features="conv", image_shape=(8, 8), conv_params={"patch_size": 0}), "patch_size"),
        (dict(conv_params={"patch_size": 3}), "conv_params is for features='conv'"),
    ],
)
def test_bad_arguments_raise_value_error_with_the_cli_message(digits, params, message):
    X, y = digits
    with pytest.raises(ValueError, match=message):
        bidirnet.StackedAutoencoderClassifier(**{**SMALL, **params}).fit(X[:50], y[:50])


def test_bad_autoencoder_arguments(digits):
    X, _ = digits
    with pytest.raises(ValueError, match="invalid parameter"):
        bidirnet.SparseAutoencoder(hidden_size=0).fit(X[:20])
    with pytest.raises(ValueError, match="NaN"):
        bidirnet.SparseAutoencoder().fit(np.full((5, 3), np.nan))
    ae = bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=3).fit(X[:20])
    with pytest.raises(ValueError, match="features"):
        ae.transform(X[:5, :10])


def test_file_problems_raise_os_error(tmp_path):
    with pytest.raises(OSError, match="model.safetensors"):
        bidirnet.load(tmp_path / "missing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "model.safetensors").write_bytes(b"not a model")
    with pytest.raises(OSError, match="model.safetensors"):
        bidirnet.load(tmp_path / "bad")


def test_verbose_prints_progress_through_python(digits, capsys):
    X, y = digits
    bidirnet.StackedAutoencoderClassifier(**{**SMALL, "verbose": True}).fit(X[:100], y[:100])
    out = capsys.readouterr().out
    assert "autoencoder 1: up to 40 iterations" in out and "fine-tuning:" in out
    bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:100], y[:100])
    assert capsys.readouterr().out == ""


def test_training_releases_the_gil():
    import threading

    rng = np.random.default_rng(0)
    X = rng.random((1500, 200), dtype=np.float32)
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)
            stop.wait(0.001)

    t = threading.Thread(target=count)
    t.start()
    try:
        bidirnet.SparseAutoencoder(hidden_size=100, max_epochs=60, random_state=0).fit(X)
    finally:
        stop.set()
        t.join()
    # With the GIL held for the whole fit the thread could not tick in between.
    assert len(ticks) > 20, len(ticks)


def test_load_dataset_errors(tmp_path):
    with pytest.raises(OSError, match="nope.idx"):
        bidirnet.load_dataset(tmp_path / "nope.idx")
    (tmp_path / "bad.idx").write_bytes(b"\x00\x00\x08\x03")
    with pytest.raises(OSError, match="bad.idx"):
        bidirnet.load_dataset(tmp_path / "bad.idx")


# Issue #26, 7: the Python front end as a new user tries it.


def test_a_string_of_hidden_sizes_is_refused(digits):
    X, y = digits
    with pytest.raises(ValueError, match="hidden_sizes must be a tuple of ints"):
        bidirnet.StackedAutoencoderClassifier(**{**SMALL, "hidden_sizes": "64"}).fit(X[:50], y[:50])
    # An int is one layer; a list or an array of ints is a stack.
    clf = bidirnet.StackedAutoencoderClassifier(**{**SMALL, "hidden_sizes": np.array([12, 8])}).fit(X[:60], y[:60])
    assert [a.w1.shape[0] for a in clf.model_.autoencoders] == [12, 8]


@pytest.mark.parametrize("where", ["fit", "predict"])
def test_float64_beyond_float32_is_refused(digits, where):
    X, y = digits
    X = X[:60].astype(np.float64)
    huge = X.copy()
    huge[3, 5] = 1e39  # finite in float64, +inf in float32
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL)
    message = r"the value 1e39 \(row 3, column 5\) is beyond float32's range"
    if where == "fit":
        with pytest.raises(ValueError, match=message):
            clf.fit(huge, y[:60])
        with pytest.raises(ValueError, match=message):
            bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=3).fit(huge)
    else:
        clf.fit(X, y[:60])
        for method in (clf.predict, clf.predict_proba, clf.hidden_features):
            with pytest.raises(ValueError, match=message):
                method(huge)
        ae = bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=3).fit(X)
        with pytest.raises(ValueError, match=message):
            ae.transform(huge)
    # The largest float32 itself is legal.
    edge = X.copy()
    edge[0, 0] = float(np.finfo(np.float32).max)
    if where == "predict":
        assert np.all(np.isfinite(clf.predict_proba(edge)))


@pytest.mark.parametrize(
    "estimator, params, name",
    [
        ("clf", dict(hidden_sizes=(-3,)), "hidden_sizes"),
        ("clf", dict(hidden_sizes=-3), "hidden_sizes"),
        ("clf", dict(max_epochs=-1), "max_epochs"),
        ("clf", dict(finetune_epochs=-1), "finetune_epochs"),
        ("clf", dict(max_epochs=2.5), "max_epochs"),
        ("ae", dict(hidden_size=-2), "hidden_size"),
        ("ae", dict(max_epochs=-10), "max_epochs"),
    ],
)
def test_negative_sizes_and_epochs_are_value_errors(digits, estimator, params, name):
    X, y = digits
    with pytest.raises(ValueError, match=f"invalid parameter: {name} must be"):
        if estimator == "clf":
            bidirnet.StackedAutoencoderClassifier(**{**SMALL, **params}).fit(X[:50], y[:50])
        else:
            bidirnet.SparseAutoencoder(**{"hidden_size": 3, "max_epochs": 3, **params}).fit(X[:50])


def test_max_epochs_0_names_the_parameter(digits):
    X, y = digits
    for est, args in [
        (bidirnet.StackedAutoencoderClassifier(**{**SMALL, "max_epochs": 0}), (X[:50], y[:50])),
        (bidirnet.SparseAutoencoder(hidden_size=3, max_epochs=0), (X[:50],)),
    ]:
        with pytest.raises(ValueError, match=r"max_epochs must be ≥ 1") as e:
            est.fit(*args)
        assert "max_iterations" not in str(e.value)


@pytest.mark.parametrize(
    "labels",
    [
        np.arange(4),  # int64
        np.arange(4, dtype=np.uint8) + 250,
        np.array([1.0, 2.0, 4.0, 8.0]),  # integral floats: classes, not a regression target
        np.array([False, True]),
        np.array(["cat", "dog", "eel", "fox"]),
        np.array(["1", "2", "3", "4"]),  # strings that look like numbers stay strings
    ],
    ids=lambda a: a.dtype.name,
)
def test_save_and_load_keep_the_label_dtype(digits, tmp_path, labels):
    X, y = digits
    Xs, ys = X[y < 4][:120], labels[y[y < 4][:120] % len(labels)]
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(Xs, ys)
    clf.save(tmp_path / "m")
    loaded = bidirnet.load(tmp_path / "m")
    assert loaded.classes_.dtype == clf.classes_.dtype
    np.testing.assert_array_equal(loaded.classes_, clf.classes_)
    pred = loaded.predict(Xs)
    assert pred.dtype == clf.predict(Xs).dtype
    np.testing.assert_array_equal(pred, clf.predict(Xs))
    assert loaded.score(Xs, ys) == clf.score(Xs, ys)


def test_a_classes_file_that_does_not_match_the_model_is_ignored(digits, tmp_path):
    X, y = digits
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:100], y[:100])
    clf.save(tmp_path / "m")
    other = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:100], y[:100] + 10)
    other.model_.save(str(tmp_path / "m"))  # the model replaced, classes.json left as it was
    with pytest.warns(UserWarning, match="does not hold the model's class names"):
        loaded = bidirnet.load(tmp_path / "m")
    assert loaded.classes_.tolist() == [str(c) for c in range(10, 20)]


def test_classes_json_is_saved_with_the_mode_of_the_other_outputs(digits, tmp_path):
    X, y = digits
    bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:100], y[:100]).save(tmp_path / "m")
    mode = lambda name: os.stat(tmp_path / "m" / name).st_mode & 0o777  # noqa: E731
    assert mode("classes.json") == mode("model.json"), oct(mode("classes.json"))
    assert mode("classes.json") != 0o600


@pytest.mark.parametrize(
    "kind",
    ["fifo", "dev_zero", "huge_dtype", "void_dtype", "too_large", "deep", "too_wide", "wrong_kind"],
)
def test_a_hostile_classes_json_is_a_warning_not_a_hang_or_an_allocation(digits, tmp_path, kind):
    X, y = digits
    clf = bidirnet.StackedAutoencoderClassifier(**SMALL).fit(X[:100], y[:100] % 2)
    clf.save(tmp_path / "m")
    target = tmp_path / "m" / "classes.json"
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)  # opened without O_NONBLOCK, the load blocked forever
    elif kind == "dev_zero":
        os.symlink("/dev/zero", target)  # read until MemoryError
    elif kind == "huge_dtype":
        # 70 bytes that asked numpy for 2 × 4 × 10⁹ bytes.
        target.write_text('{"dtype": "<U1000000000", "classes": ["0", "1"]}')
    elif kind == "void_dtype":
        target.write_text('{"dtype": "V1000000000", "classes": [0, 1]}')
    elif kind == "deep":
        # Python's json module raised RecursionError through load.
        target.write_text('{"dtype": "<i8", "classes": ' + "[" * 100_000 + "]" * 100_000 + "}")
    elif kind == "too_wide":
        # numpy cut "01" to "0", which then passed for the model's class name.
        target.write_text('{"dtype": "<U1", "classes": ["01", "1"]}')
    elif kind == "wrong_kind":
        # numpy read the text "0" and "1" as the integers 0 and 1.
        target.write_text('{"dtype": "<i8", "classes": ["0", "1"]}')
    else:
        target.write_bytes(b" " * (17 << 20) + b'{"dtype": "<i8", "classes": [0, 1]}')
    with pytest.warns(UserWarning, match="classes.json cannot be read"):
        loaded = bidirnet.load(tmp_path / "m")
    assert loaded.classes_.tolist() == ["0", "1"]
