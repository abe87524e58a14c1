"""bidirnet: sparse stacked auto-encoders and bidirectional fusion of classifiers.

A thin Python front end over the bidirnet Rust library: every computation runs in the
library (the same code as the ``bidirnet`` CLI), this package converts numpy arrays, follows
scikit-learn's estimator conventions and maps errors onto Python exceptions
(``ValueError`` for bad arguments, ``OSError`` for file problems, ``KeyboardInterrupt`` when
Ctrl-C stops training).

- :class:`SparseAutoencoder`: one sparse auto-encoder (MATLAB ``trainAutoencoder``);
- :class:`StackedAutoencoderClassifier`: greedy layer-wise stacked auto-encoders under a
  softmax head, fine-tuned (MATLAB ``trainAutoencoder`` -> ``stack`` -> ``train``);
- :func:`load`: a model directory written by ``bidirnet train`` or by ``save``;
- :func:`load_dataset`: data read as the CLI's ``--data`` / ``--labels`` read it;
- :func:`learn_features`: convolutional features learned without labels (``bidirnet
  features``), for the classifier's ``features_from=``;
- :class:`ConvFeatures`: a features directory's pooled features as a transformer, chunk by
  chunk on a Dask cluster with the bits of one process.

Every entry point that computes takes ``n_threads`` (the CLI's ``--threads``; None: the
process's limit, :func:`thread_limit`, which threadpoolctl's ``threadpool_limits`` and the
``OMP_NUM_THREADS`` that joblib, Dask and Ray set in their workers lower); results do not
depend on it. Fusion, the BAM and the synthetic data run on one thread.
"""

from . import _native, _threads, experiments, fusion, synth, vision
from ._conv import ConvFeatures
from ._estimators import (
    SparseAutoencoder,
    StackedAutoencoderClassifier,
    learn_features,
    load,
    load_dataset,
)
from ._threads import thread_limit
from .vision import localize

__version__ = _native.__version__

__all__ = [
    "ConvFeatures",
    "SparseAutoencoder",
    "StackedAutoencoderClassifier",
    "load",
    "load_dataset",
    "learn_features",
    "localize",
    "thread_limit",
    "experiments",
    "fusion",
    "synth",
    "__version__",
]
