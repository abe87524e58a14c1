"""Self-taught features from Python (issue #25): `learn_features` writes the features
directory `bidirnet features` writes, `features_from=` borrows it as `train --features-from`
does (the same model bytes as the CLI), the fitted model records it, scikit-learn's
`get_params` / `clone` carry it, and `experiments.run("office", features_from=...)` is
`bidirnet office --features-from`."""

import json
import os
import subprocess

import numpy as np
import pytest
from sklearn.base import clone

import bidirnet
from conftest import image_folder

SIDE = 16


@pytest.fixture(scope="module")
def feats(tmp_path_factory):
    """Gray quick features learned on 2 × 12 generated images, and their report."""
    root = tmp_path_factory.mktemp("self_taught")
    photos = image_folder(root / "photos", 12, SIDE, seed=1)
    out = root / "feats"
    report = bidirnet.learn_features(photos, out, size=SIDE, gray=True, quick=True, seed=3)
    return str(out), report


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    root = tmp_path_factory.mktemp("labelled")
    folder = image_folder(root / "data", 8, SIDE, seed=2)
    return folder, bidirnet.load_dataset(folder, size=SIDE)


def _clf(feats_dir, **kw):
    params = dict(hidden_sizes=(6,), max_epochs=6, finetune_epochs=4, image_shape=(SIDE, SIDE),
                  features_from=feats_dir, random_state=5)
    params.update(kw)
    return bidirnet.StackedAutoencoderClassifier(**params)


def test_learn_features_writes_a_features_directory(feats):
    out, report = feats
    for f in ("features.safetensors", "features.json", "filters.png", "report.json"):
        assert os.path.isfile(os.path.join(out, f)), f
    meta = json.load(open(os.path.join(out, "features.json")))
    assert meta["channels"] == 1 and meta["config"]["features"] == 32
    assert report["source"]["images"] == 24
    assert report == json.load(open(os.path.join(out, "report.json")))
    # The same seed learns the same features.
    again = os.path.join(os.path.dirname(out), "again")
    photos = os.path.join(os.path.dirname(out), "photos")
    r2 = bidirnet.learn_features([photos], again, size=SIDE, gray=True, quick=True, seed=3)
    assert r2["sha256"] == report["sha256"]


def test_learn_features_refuses_bad_input(tmp_path, feats):
    with pytest.raises(OSError, match="nowhere"):
        bidirnet.learn_features(tmp_path / "nowhere", tmp_path / "o", gray=True, quick=True)
    with pytest.raises(ValueError, match="max_images"):
        bidirnet.learn_features(tmp_path, tmp_path / "o", max_images=0)


def test_features_from_borrows_records_and_clones(feats, labelled):
    out, report = feats
    _, (X, y, names, shape) = labelled
    clf = _clf(out).fit(X, y)
    assert clf.features_from_["sha256"] == report["sha256"]
    assert os.path.isabs(clf.features_from_["path"])
    # Only the network was trained: no patch-features stage.
    assert all(s["stage"] != "patch features" for s in clf.stages_)
    assert clf.score(X, y) > 0.5
    # scikit-learn's contract: the parameter survives get_params / clone.
    assert clf.get_params()["features_from"] == out
    twin = clone(clf)
    assert twin.get_params()["features_from"] == out
    np.testing.assert_array_equal(twin.fit(X, y).predict_proba(X), clf.predict_proba(X))


def test_a_saved_borrowed_model_loads_with_its_features_from(tmp_path, feats, labelled):
    out, report = feats
    _, (X, y, names, shape) = labelled
    clf = _clf(out).fit(X, y)
    clf.save(tmp_path / "m")
    back = bidirnet.load(tmp_path / "m")
    assert back.features_from_ == clf.features_from_
    assert back.get_params()["features_from"] == clf.features_from_["path"]
    assert back.get_params()["conv_params"] is None
    np.testing.assert_array_equal(back.predict(X), clf.predict(X))
    # Refitting the loaded estimator borrows the same features again.
    refit = clone(back).fit(X, y)
    assert refit.features_from_["sha256"] == report["sha256"]


def test_features_from_gives_the_cli_s_model_bytes(tmp_path, feats, labelled, cli):
    out, _ = feats
    folder, (X, y, names, shape) = labelled
    subprocess.run(
        [cli, "train", "--data", folder, "--size", str(SIDE), "--features-from", out,
         "--hidden", "6", "--max-epochs", "6", "--finetune-epochs", "4", "--seed", "5",
         "--quiet", "--out", str(tmp_path / "cli_model")],
        check=True, capture_output=True,
    )
    clf = _clf(out).fit(X, np.array(names)[y])
    clf.save(tmp_path / "py_model")
    cli_bytes = (tmp_path / "cli_model" / "model.safetensors").read_bytes()
    assert (tmp_path / "py_model" / "model.safetensors").read_bytes() == cli_bytes
    # eval checks the recorded features of the Python model as of the CLI's.
    e = subprocess.run(
        [cli, "eval", "--model", str(tmp_path / "py_model"), "--data", folder],
        check=True, capture_output=True, text=True,
    )
    assert "unchanged" in e.stderr


def test_the_front_end_fields_are_the_cli_s(tmp_path, feats, labelled, cli):
    """pool_grid and finetune_features are --pool-grid and --finetune-features: the same model
    bytes as the CLI's, and a loaded model carries them back into get_params."""
    out, _ = feats
    folder, (X, y, names, shape) = labelled
    subprocess.run(
        [cli, "train", "--data", folder, "--size", str(SIDE), "--features-from", out,
         "--pool-grid", "3", "--finetune-features", "3", "--hidden", "6", "--max-epochs", "6",
         "--seed", "5", "--quiet", "--out", str(tmp_path / "cli_model")],
        check=True, capture_output=True,
    )
    clf = _clf(out, pool_grid=3, finetune_features=3).fit(X, np.array(names)[y])
    clf.save(tmp_path / "py_model")
    cli_bytes = (tmp_path / "cli_model" / "model.safetensors").read_bytes()
    assert (tmp_path / "py_model" / "model.safetensors").read_bytes() == cli_bytes
    plain = _clf(out).fit(X, np.array(names)[y])
    plain.save(tmp_path / "plain")
    assert (tmp_path / "plain" / "model.safetensors").read_bytes() != cli_bytes
    back = bidirnet.load(tmp_path / "py_model").get_params()
    assert (back["pool_grid"], back["finetune_features"]) == (3, 3)
    with pytest.raises(ValueError, match="pool-grid"):
        bidirnet.StackedAutoencoderClassifier(pool_grid=3).fit(X, y)


def test_features_from_refuses_what_does_not_fit(tmp_path, feats, labelled):
    out, _ = feats
    _, (X, y, names, shape) = labelled
    with pytest.raises(ValueError, match="conv_params"):
        _clf(out, conv_params={"features": 4}).fit(X, y)
    with pytest.raises(ValueError, match="image_shape"):
        _clf(out, image_shape=None).fit(X, y)
    X3 = np.repeat(X, 3, axis=1)
    with pytest.raises(ValueError, match="1-channel"):
        _clf(out, image_shape=(SIDE, SIDE, 3)).fit(X3, y)
    with pytest.raises(OSError, match="features.safetensors"):
        _clf(str(tmp_path / "none")).fit(X, y)
    # A refused fit leaves the estimator unfitted.
    est = _clf(str(tmp_path / "none"))
    with pytest.raises(OSError):
        est.fit(X, y)
    assert not hasattr(est, "model_")


def test_experiments_run_office_borrows_features(tmp_path, feats):
    out, report = feats
    s = bidirnet.experiments.run("office", tmp_path / "office", quick=True, features_from=out)
    assert s["table1"]["training_images"] > 0
    model = json.load(open(tmp_path / "office" / "model" / "model.json"))
    assert model["training"]["features_from"]["sha256"] == report["sha256"]
    with pytest.raises(ValueError, match="features_from"):
        bidirnet.experiments.run("poc", tmp_path / "poc", quick=True, features_from=out)
    with pytest.raises(ValueError, match="cifar"):
        bidirnet.experiments.run("office", tmp_path / "o2", quick=True, cifar=str(tmp_path))
