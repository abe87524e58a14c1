"""The rest of the toolkit from Python: fusion (Algorithms 1 and 2), the BAM, the synthetic
data, the localizer and an experiment."""

import json

import numpy as np
import pytest

import bidirnet
from bidirnet import fusion


def test_association_and_fusion():
    # Scene 0 always with object 1, scene 1 always with object 0.
    a = fusion.association_from_pairs([0, 0, 1, 1], [1, 1, 0, 0], 2, 2)
    np.testing.assert_allclose(a.m, [[0, 1], [1, 0]])
    # The scene net is unsure (0.45 / 0.55); the object net is sure it sees object 1 → scene 0.
    fused = fusion.fuse(a, [[0.45, 0.55]], [[0.05, 0.95]], top_k=2)
    assert fused.tolist() == [0]
    assert a.predict_from_objects(np.array([[0.9, 0.1]])).tolist() == [1]
    scores = a.fuse_scores(np.array([[0.45, 0.55]]), np.array([[0.05, 0.95]]), 1)
    assert np.isneginf(scores[0, 0]) and scores[0, 1] == pytest.approx(0.55 + 0.05)
    with pytest.raises(ValueError, match="pred_s"):
        fusion.fuse(a, [[0.5, 0.3, 0.2]], [[0.5, 0.5]])


def test_bam_recalls_a_stored_pair():
    a = np.array([[1, 0, 1, 0, 1, 0], [1, 1, 1, 0, 0, 0]], dtype=np.uint8)
    b = np.array([[1, 1, 0, 0], [1, 0, 1, 0]], dtype=np.uint8)
    bam = fusion.Bam(a, b)
    ra, rb, _ = bam.recall_pair([1, -1, 1, -1, 1, -1])
    assert rb == [1, 1, -1, -1]
    assert bam.matrix.shape == (6, 4)


def test_synthetic_data():
    sets = bidirnet.synth.poc_data(seed=2, config={"train_per_class": 2, "test_per_class": 1, "size": 20})
    x, y = sets["shapes_train"]
    assert x.shape == (18, 20, 20) and x.dtype == np.uint8 and sorted(set(y.tolist())) == list(range(9))
    assert sets["patterns_test"][0].shape == (9, 20, 20)
    again = bidirnet.synth.poc_data(seed=2, config={"train_per_class": 2, "test_per_class": 1, "size": 20})
    np.testing.assert_array_equal(again["shapes_train"][0], x)
    with pytest.raises(ValueError, match="unknown field"):
        bidirnet.synth.poc_data(config={"no_such_field": 1})


def test_localize_on_an_image_array():
    sets = bidirnet.synth.poc_data(seed=1, config={"train_per_class": 20, "test_per_class": 1, "size": 16})
    x, y = sets["shapes_train"]
    clf = bidirnet.StackedAutoencoderClassifier(
        hidden_sizes=(20,), max_epochs=30, finetune_epochs=30, image_shape=(16, 16), random_state=0
    ).fit(x.reshape(len(x), -1) / 255.0, y)
    scene = np.zeros((60, 80), dtype=np.uint8)
    scene[10:42, 20:52] = np.kron(x[0], np.ones((2, 2), dtype=np.uint8))
    det = bidirnet.localize(clf, scene, threshold=0.5, max_blocks=200, seed=3)
    assert set(det) >= {"found", "block", "class", "probability", "blocks_tried"}
    assert 1 <= det["blocks_tried"] <= 200
    with pytest.raises(ValueError, match="unknown field"):
        bidirnet.localize(clf, scene, no_such_option=1)
    with pytest.raises(ValueError, match="uint8"):
        bidirnet.localize(clf, scene.astype(np.float32))


def test_experiment_poc_quick(tmp_path):
    s = bidirnet.experiments.run("poc", out=tmp_path / "poc", quick=True)
    assert 0 <= s["shapes_accuracy"] <= 1 and 0 <= s["fused_shapes_accuracy"] <= 1
    summary = json.loads((tmp_path / "poc" / "summary.json").read_text())
    assert summary["shapes_accuracy"] == s["shapes_accuracy"]
    with pytest.raises(ValueError, match="unknown experiment"):
        bidirnet.experiments.run("nope", out=tmp_path / "x")
