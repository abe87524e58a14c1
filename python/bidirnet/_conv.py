"""A scikit-learn transformer over a features directory (``bidirnet features --out``): the
pooled convolutional features of images, for a head trained elsewhere, on one machine or
chunk by chunk on a Dask cluster (``dask.array.map_blocks``), with the same bits either way.

Each image is encoded on its own (the library's ``network::conv::ConvFeatures``), and the
standardization fitted once is element-wise, so any split of the rows into chunks gives the
rows one call gives.
"""

from __future__ import annotations

import os
from typing import Optional, Tuple

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from . import _native
from ._threads import check_n_threads


def _is_dask(X) -> bool:
    return type(X).__module__.split(".")[0] == "dask" and hasattr(X, "map_blocks")


class ConvFeatures(TransformerMixin, BaseEstimator):
    r"""The features of a features directory as a transformer: for each image (a row of
    ``height · width · channels`` values in [0, 1], channels last, as :func:`load_dataset`
    reads it), the maps of the directory's filters (contrast normalization, ZCA, the encoder:
    the soft threshold :math:`\max(0, \hat w_k \cdot \tilde x - \alpha)` or the sigmoid)
    pooled over a g × g grid, then standardized with the mean and σ of each pooled feature
    over the images ``fit`` saw: the inputs of ``train --features-from``'s head.

    Parameters
    ----------
    features_from : path
        A features directory (``bidirnet features --out``, :func:`learn_features`). On a
        cluster every worker reads it: put it where they all see it (a shared file system).
    image_shape : (int, int), default (32, 32)
        The images' height and width.
    n_threads : int or None, default None
        Threads of ``fit`` and ``transform``; None: the process's limit (1 in a Dask
        worker, whose nanny sets ``OMP_NUM_THREADS=1``). The results do not depend on it.

    Attributes
    ----------
    feature_mean_, feature_std_ : ndarray (n_features_out_,), float32 — the standardization
    features_sha256_ : str — the sha256 of the directory's ``features.safetensors`` that
        ``fit`` used; ``transform`` refuses the directory once it has changed
    n_features_in_ : int — height · width · channels
    n_features_out_ : int — (maps) · g²

    ``transform`` of a ``dask.array`` returns a ``dask.array``: each block of rows encoded
    where it lies (``map_blocks``), the columns in one chunk.
    """

    def __init__(
        self,
        features_from: "os.PathLike[str] | str" = None,
        image_shape: Tuple[int, int] = (32, 32),
        n_threads: Optional[int] = None,
    ):
        self.features_from = features_from
        self.image_shape = image_shape
        self.n_threads = n_threads

    def _shape(self) -> Tuple[int, int]:
        try:
            h, w = (int(v) for v in self.image_shape)
        except (TypeError, ValueError):
            raise ValueError(f"image_shape must be (height, width), got {self.image_shape!r}") from None
        if h < 1 or w < 1:
            raise ValueError(f"image_shape must be positive, got {self.image_shape!r}")
        return h, w

    def _path(self) -> str:
        if self.features_from is None:
            raise ValueError("features_from: give a features directory (bidirnet features --out)")
        return os.fspath(self.features_from)

    def _fit(self, X):
        X = validate_data(self, X, dtype=np.float32)
        h, w = self._shape()
        t, features = _native.ConvTransform.fit(
            self._path(), X, h, w, n_threads=check_n_threads(self.n_threads)
        )
        self.feature_mean_ = t.feature_mean
        self.feature_std_ = t.feature_std
        self.features_sha256_ = t.sha256
        self.n_features_out_ = t.n_features_out
        self._cached = t
        return features

    def fit(self, X, y=None):
        """Fits the standardization on the images X (y is ignored). Returns self."""
        self._fit(X)
        return self

    def fit_transform(self, X, y=None, **fit_params):
        """``fit(X).transform(X)``, encoding X once."""
        return self._fit(X)

    def _transform(self) -> "_native.ConvTransform":
        """The native transform: the one ``fit`` built, or rebuilt from the fitted
        statistics (after unpickling, in a worker)."""
        check_is_fitted(self, "feature_mean_")
        t = self.__dict__.get("_cached")
        if t is None:
            h, w = self._shape()
            t = _native.ConvTransform.rebuild(
                self._path(),
                h,
                w,
                np.ascontiguousarray(self.feature_mean_, dtype=np.float32),
                np.ascontiguousarray(self.feature_std_, dtype=np.float32),
                self.features_sha256_,
            )
            self._cached = t
        return t

    def transform(self, X):
        """The standardized pooled features of the images X: float32 (n, n_features_out_); a
        ``dask.array`` for a ``dask.array`` X, encoded block by block."""
        t = self._transform()
        if _is_dask(X):
            X = X.astype(np.float32).rechunk({1: -1})
            return X.map_blocks(
                self._transform_block,
                chunks=(X.chunks[0], (self.n_features_out_,)),
                dtype=np.float32,
            )
        X = validate_data(self, X, dtype=np.float32, reset=False)
        return t.transform(X, n_threads=check_n_threads(self.n_threads))

    def _transform_block(self, block):
        """One block of rows of a ``dask.array``, where it lies."""
        return self._transform().transform(
            np.ascontiguousarray(block, dtype=np.float32), n_threads=check_n_threads(self.n_threads)
        )

    def __getstate__(self):
        state = super().__getstate__()
        state.pop("_cached", None)  # the native transform is rebuilt where it is unpickled
        return state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float32"]
        return tags
