"""`bidirnet.ConvFeatures` (issue #32, scale-out): a features directory's pooled features as a
scikit-learn transformer; any split of the rows into chunks, a pickled copy, and a Dask
cluster's workers (`dask.array.map_blocks` on a `LocalCluster`) give the bits of one call."""

import pickle
import shutil

import numpy as np
import pytest
from sklearn.base import clone

import bidirnet
from conftest import image_folder

SIDE = 16


@pytest.fixture(scope="module")
def feats(tmp_path_factory):
    root = tmp_path_factory.mktemp("conv_features")
    photos = image_folder(root / "photos", 12, SIDE, seed=1)
    out = root / "feats"
    bidirnet.learn_features(photos, out, size=SIDE, gray=True, quick=True, seed=3)
    X, y, _, _ = bidirnet.load_dataset(image_folder(root / "data", 10, SIDE, seed=2), size=SIDE)
    return str(out), X, y


def test_fit_transform_chunks_and_pickles_give_the_same_bits(feats):
    path, X, _ = feats
    t = bidirnet.ConvFeatures(path, image_shape=(SIDE, SIDE))
    whole = t.fit_transform(X)
    assert whole.dtype == np.float32 and whole.shape == (len(X), t.n_features_out_)
    assert t.n_features_in_ == SIDE * SIDE and len(t.feature_mean_) == t.n_features_out_
    # Standardized over the images fit saw.
    np.testing.assert_allclose(whole.mean(axis=0), 0, atol=1e-4)
    assert whole.tobytes() == t.transform(X).tobytes()
    t.set_params(n_threads=1)
    chunks = np.concatenate([t.transform(X[i : i + 7]) for i in range(0, len(X), 7)])
    assert chunks.tobytes() == whole.tobytes()
    t.set_params(n_threads=None)
    copy = pickle.loads(pickle.dumps(t))
    assert "_cached" not in vars(copy)
    assert copy.transform(X[3:9]).tobytes() == whole[3:9].tobytes()
    assert clone(t).get_params() == t.get_params()


def test_bad_input_and_a_changed_directory_are_refused(feats, tmp_path):
    path, X, _ = feats
    with pytest.raises(ValueError, match="features_from"):
        bidirnet.ConvFeatures().fit(X)
    with pytest.raises(OSError):
        bidirnet.ConvFeatures(tmp_path / "none", image_shape=(SIDE, SIDE)).fit(X)
    with pytest.raises(ValueError):
        bidirnet.ConvFeatures(path, image_shape=(SIDE, SIDE + 1)).fit(X)
    t = bidirnet.ConvFeatures(path, image_shape=(SIDE, SIDE)).fit(X)
    with pytest.raises(ValueError):
        t.transform(X[:, :-1])
    # A copy of the directory, fitted, then replaced by other features: refused by sha256.
    moved = tmp_path / "feats"
    shutil.copytree(path, moved)
    t = bidirnet.ConvFeatures(moved, image_shape=(SIDE, SIDE)).fit(X)
    shutil.rmtree(moved)
    photos = image_folder(tmp_path / "photos", 12, SIDE, seed=4)
    bidirnet.learn_features(photos, moved, size=SIDE, gray=True, quick=True, seed=9)
    with pytest.raises(ValueError, match="changed"):
        pickle.loads(pickle.dumps(t)).transform(X)


def test_dask_workers_encode_chunk_by_chunk_with_the_bits_of_one_process(feats):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    import dask.array as da

    path, X, y = feats
    t = bidirnet.ConvFeatures(path, image_shape=(SIDE, SIDE)).fit(X)
    expected = t.transform(X)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster):
        lazy = t.transform(da.from_array(X, chunks=(6, 50)))
        assert lazy.chunks[1] == (t.n_features_out_,)
        got = lazy.compute()
    assert got.dtype == np.float32 and got.tobytes() == expected.tobytes()
    # The head trained on the result, as the README's example does.
    from sklearn.linear_model import LogisticRegression

    assert LogisticRegression(max_iter=200).fit(got, y).score(got, y) > 0.5
