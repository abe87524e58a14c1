"""Python and the CLI are one library: the same seed and settings give the same bytes of
`model.safetensors`, and a model trained by either predicts the same in the other."""

import json
import subprocess

import numpy as np
import pytest

import bidirnet
from conftest import write_idx

SETTINGS = dict(hidden=(16, 12), max_epochs=25, finetune_epochs=20, seed=7)


def _digits_idx(tmp_path, digits, n):
    X, y = digits
    images = np.rint(X[:n].reshape(-1, 8, 8) * 15 * 16).astype(np.uint8)
    labels = write_idx(tmp_path / "digits.idx", images, y[:n])
    return str(tmp_path / "digits.idx"), labels


def _cli_train(cli, data, labels, out):
    s = SETTINGS
    subprocess.run(
        [cli, "train", "--data", data, "--labels", labels,
         "--hidden", ",".join(map(str, s["hidden"])),
         "--max-epochs", str(s["max_epochs"]), "--finetune-epochs", str(s["finetune_epochs"]),
         "--seed", str(s["seed"]), "--quiet", "--out", str(out)],
        check=True, capture_output=True,
    )


def _cli_eval(cli, model, data, labels, json_path):
    subprocess.run(
        [cli, "eval", "--model", str(model), "--data", data, "--labels", labels,
         "--json", str(json_path)],
        check=True, capture_output=True,
    )
    return json.loads(json_path.read_text())


def test_same_seed_same_model_bytes_both_ways(tmp_path, digits, cli):
    data, labels = _digits_idx(tmp_path, digits, 400)
    _cli_train(cli, data, labels, tmp_path / "cli_model")

    X, y, names, shape = bidirnet.load_dataset(data, labels)
    assert names == [str(i) for i in range(10)] and shape == (8, 8)
    s = SETTINGS
    clf = bidirnet.StackedAutoencoderClassifier(
        hidden_sizes=s["hidden"], max_epochs=s["max_epochs"], finetune_epochs=s["finetune_epochs"],
        image_shape=shape, random_state=s["seed"],
    ).fit(X, y)
    clf.save(tmp_path / "py_model")
    cli_bytes = (tmp_path / "cli_model" / "model.safetensors").read_bytes()
    py_bytes = (tmp_path / "py_model" / "model.safetensors").read_bytes()
    assert py_bytes == cli_bytes

    # The Python model in the CLI: the same accuracy and confusion matrix as Python computes.
    report = _cli_eval(cli, tmp_path / "py_model", data, labels, tmp_path / "eval.json")
    assert abs(report["accuracy"] - clf.score(X, y)) < 1e-12
    # The CLI model in Python: the same predictions as the CLI's evaluation.
    loaded = bidirnet.load(tmp_path / "cli_model")
    assert loaded.get_params()["hidden_sizes"] == s["hidden"]
    assert loaded.get_params()["random_state"] == s["seed"]
    pred = loaded.predict(X)
    assert list(loaded.classes_) == names
    np.testing.assert_array_equal(pred, np.array(names)[clf.predict(X)])
    confusion = np.zeros((10, 10), dtype=int)
    for t, p in zip(y, pred.astype(int)):
        confusion[t, p] += 1
    np.testing.assert_array_equal(confusion, np.array(report["confusion"]))


def test_a_conv_model_predicts_the_same_in_python_and_the_cli(tmp_path, digits, cli):
    data, labels = _digits_idx(tmp_path, digits, 300)
    X, y, names, shape = bidirnet.load_dataset(data, labels)
    conv = dict(patch_size=3, features=8, patches=500, grid=2,
                optimizer=dict(kind="lbfgs", max_iterations=15))
    clf = bidirnet.StackedAutoencoderClassifier(
        hidden_sizes=(10,), max_epochs=15, finetune_epochs=5, features="conv",
        conv_params=conv, image_shape=shape, random_state=3,
    ).fit(X, y)
    assert clf.stages_[0]["stage"] == "patch features"
    assert clf.get_params()["decoder_transfer_function"] is None
    clf.save(tmp_path / "conv_model")
    meta = json.loads((tmp_path / "conv_model" / "model.json").read_text())
    assert meta["format_version"] == 3 and meta["features"]["patch_size"] == 3
    assert meta["layers"][0]["decoder_transfer"] == "purelin"
    report = _cli_eval(cli, tmp_path / "conv_model", data, labels, tmp_path / "eval.json")
    assert abs(report["accuracy"] - clf.score(X, y)) < 1e-12
    loaded = bidirnet.load(tmp_path / "conv_model")
    assert loaded.get_params()["features"] == "conv"
    assert loaded.get_params()["conv_params"]["patch_size"] == 3
    np.testing.assert_array_equal(loaded.predict_proba(X), clf.predict_proba(X))


def test_colour_folders_load_with_their_shape(tmp_path):
    for name, rgb in (("red", (250, 10, 10)), ("blue", (10, 10, 250))):
        (tmp_path / name).mkdir()
        # A 6 × 4 binary PPM (P6), one colour.
        (tmp_path / name / "a.ppm").write_bytes(b"P6 6 4 255\n" + bytes(rgb) * 24)
    X, y, names, shape = bidirnet.load_dataset(tmp_path, size=4, color=True)
    assert X.shape == (2, 48) and shape == (4, 4, 3) and names == ["blue", "red"]
    np.testing.assert_allclose(X[1].reshape(4, 4, 3)[..., 0], 250 / 255, rtol=1e-6)
    gray, _, _, gshape = bidirnet.load_dataset(tmp_path, size=4)
    assert gray.shape == (2, 16) and gshape == (4, 4)


def test_one_class_is_refused_with_the_cli_message(tmp_path, digits, cli):
    X, y = digits
    ones = np.flatnonzero(y == 1)[:40]
    data, labels = _digits_idx(tmp_path, (X[ones], y[ones]), len(ones))
    run = subprocess.run(
        [cli, "train", "--data", data, "--labels", labels, "--quiet", "--out", str(tmp_path / "m")],
        capture_output=True, text=True,
    )
    assert run.returncode != 0
    cli_message = run.stderr.strip().splitlines()[-1]
    assert f"{data}: the training examples are all of one class" in cli_message, cli_message
    clf = bidirnet.StackedAutoencoderClassifier(hidden_sizes=(8,), max_epochs=5, random_state=0)
    with pytest.raises(ValueError) as raised:
        clf.fit(X[ones], y[ones])
    # The same sentence after the name of the data (the CLI's file, Python's `y`); the class
    # names agree too (IDX label 1 is class "1", and so is y's 1).
    assert str(raised.value) == "y" + cli_message.split(data, 1)[1], (str(raised.value), cli_message)
    assert not hasattr(clf, "model_")
