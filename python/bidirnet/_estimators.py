"""scikit-learn estimators over the bidirnet library.

``__init__`` stores its keyword arguments and nothing else; ``fit`` validates them (in the
library: the CLI's checks and messages), trains, sets the attributes ending in ``_`` and
returns ``self``. The names of the hyper-parameters are MATLAB's (``trainAutoencoder``), as on
the CLI (``--sparsity-proportion`` is ``sparsity_proportion``).

Numerics are float32, as on the CLI: a C-ordered float32 ``X`` is read in place, any other
dtype or layout is converted once; outputs are float32.
"""

from __future__ import annotations

import json
import numbers
import os
import stat
import tempfile
import warnings
from collections import abc
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, TransformerMixin
from sklearn.utils import check_random_state
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from . import _native
from ._threads import check_n_threads

_FLOATS = [np.float32, np.float64]

#: The file beside a saved model that records the dtype and values of ``classes_`` (the
#: model itself holds their text, as the CLI's models do).
CLASSES_FILE = "classes.json"


class _Atomic:
    """Restores an estimator's attributes if ``fit`` fails or is interrupted (``fit``'s
    validation sets ``n_features_in_`` before training): a stopped ``fit`` leaves the
    estimator as it was, unfitted or with its previous model."""

    def __init__(self, est):
        self.est = est
        self.saved = dict(vars(est))

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        if kind is not None:
            vars(self.est).clear()
            vars(self.est).update(self.saved)
        return False


def _seed(random_state: Any) -> int:
    """The library's u64 seed: an int as given (``random_state=1`` is the CLI's ``--seed 1``),
    else one draw from ``check_random_state(random_state)``."""
    if isinstance(random_state, (int, np.integer)) and not isinstance(random_state, bool):
        if random_state < 0:
            raise ValueError(f"random_state must be >= 0, got {random_state}")
        return int(random_state)
    return int(check_random_state(random_state).randint(0, np.iinfo(np.int32).max))


def _count(name: str, value: Any, minimum: int) -> int:
    """An integer hyper-parameter (a size, a number of epochs): an int >= ``minimum``, or a
    ``ValueError`` naming it (not the ``OverflowError`` of a negative number in the library,
    nor a silent ``int(2.5)``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"invalid parameter: {name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"invalid parameter: {name} must be >= {minimum}, got {value}")
    return int(value)


def _hidden_sizes(hidden) -> list:
    """``hidden_sizes`` as a list of ints >= 1: an int is one layer; a string is refused
    (``"64"`` would otherwise be the layers 6 and 4)."""
    if isinstance(hidden, numbers.Integral) and not isinstance(hidden, bool):
        hidden = (hidden,)
    if isinstance(hidden, (str, bytes)) or not isinstance(hidden, (abc.Sequence, np.ndarray)):
        raise ValueError(
            f"invalid parameter: hidden_sizes must be a tuple of ints such as (300, 300), "
            f"got {hidden!r}"
        )
    return [_count("hidden_sizes", h, 1) for h in hidden]


class SparseAutoencoder(TransformerMixin, BaseEstimator):
    r"""One sparse auto-encoder (MATLAB ``trainAutoencoder``), trained by the library's
    ``training::train::train_autoencoder``.

    Encoder :math:`H = \sigma(X W_1^\top + b_1)` with :math:`\sigma(z) = 1/(1+e^{-z})`;
    decoder :math:`\hat X = f(H W_2^\top + b_2)`, :math:`f` = ``decoder_transfer_function``
    (``"logsig"`` = σ or ``"purelin"`` = identity). The cost over the n rows of X is

    .. math::

        J = \frac{1}{2n}\sum_i \lVert \hat x_i - x_i\rVert^2
            + \frac{\lambda}{2}\left(\lVert W_1\rVert_F^2 + \lVert W_2\rVert_F^2\right)
            + \beta \sum_j \mathrm{KL}(\rho \,\Vert\, \hat\rho_j),\qquad
        \hat\rho_j = \frac{1}{n}\sum_i H_{ij},

    :math:`\mathrm{KL}(\rho\Vert\hat\rho) = \rho\log\frac{\rho}{\hat\rho}
    + (1-\rho)\log\frac{1-\rho}{1-\hat\rho}`.

    Parameters
    ----------
    hidden_size : int, default 10
        Number of hidden units h (MATLAB ``hiddenSize``).
    sparsity_proportion : float, default 0.05
        ρ, the target mean activation, in (0, 1) (MATLAB ``SparsityProportion``).
    sparsity_regularization : float, default 1.0
        β, weight of the sparsity penalty (MATLAB ``SparsityRegularization``).
    l2_weight_regularization : float, default 0.001
        λ, L2 weight decay (MATLAB ``L2WeightRegularization``).
    decoder_transfer_function : {"logsig", "purelin"}, default "logsig"
        MATLAB ``DecoderTransferFunction``.
    max_epochs : int, default 1000
        Optimizer iterations (MATLAB ``MaxEpochs``).
    optimizer : {"scg", "lbfgs", "adam"}, default "scg"
        MATLAB ``TrainingAlgorithm`` (``scg`` is ``trainscg``).
    random_state : int, RandomState or None
        Seed of the initial weights (and Adam's mini-batches); an int is the library's seed.
    verbose : bool, default False
        Print progress (at most once a second) while training.
    n_threads : int or None, default None
        Threads of ``fit``, ``transform`` and ``inverse_transform`` (CLI ``--threads``);
        None: the process's limit (every core, unless ``RAYON_NUM_THREADS``,
        ``OMP_NUM_THREADS`` or threadpoolctl's ``threadpool_limits`` lower it). The results do
        not depend on it.

    Attributes
    ----------
    encoder_weights_ : ndarray (h, n_features_in_), float32 — W₁
    encoder_biases_ : ndarray (h,) — b₁
    decoder_weights_ : ndarray (n_features_in_, h) — W₂
    decoder_biases_ : ndarray (n_features_in_,) — b₂
    loss_curve_ : list of float — J after every iteration
    n_iter_ : int
    report_ : dict — the library's stage report (optimizer, stop reason, seconds)
    n_threads_ : int — the threads the last ``fit`` ran on
    """

    def __init__(
        self,
        hidden_size: int = 10,
        sparsity_proportion: float = 0.05,
        sparsity_regularization: float = 1.0,
        l2_weight_regularization: float = 0.001,
        decoder_transfer_function: str = "logsig",
        max_epochs: int = 1000,
        optimizer: str = "scg",
        random_state: Any = None,
        verbose: bool = False,
        n_threads: Optional[int] = None,
    ):
        self.hidden_size = hidden_size
        self.sparsity_proportion = sparsity_proportion
        self.sparsity_regularization = sparsity_regularization
        self.l2_weight_regularization = l2_weight_regularization
        self.decoder_transfer_function = decoder_transfer_function
        self.max_epochs = max_epochs
        self.optimizer = optimizer
        self.random_state = random_state
        self.verbose = verbose
        self.n_threads = n_threads

    def fit(self, X, y=None):
        """Trains on the rows of X (y is ignored). Returns self."""
        with _Atomic(self):
            return self._fit(X)

    def _fit(self, X):
        X = validate_data(self, X, dtype=_FLOATS)
        ae, report, threads = _native.train_autoencoder(
            X,
            _count("hidden_size", self.hidden_size, 0),
            float(self.sparsity_proportion),
            float(self.sparsity_regularization),
            float(self.l2_weight_regularization),
            str(self.decoder_transfer_function),
            str(self.optimizer),
            _count("max_epochs", self.max_epochs, 0),
            _seed(self.random_state),
            bool(self.verbose),
            n_threads=check_n_threads(self.n_threads),
        )
        self.n_threads_ = threads
        self.encoder_weights_ = ae.w1
        self.encoder_biases_ = ae.b1
        self.decoder_weights_ = ae.w2
        self.decoder_biases_ = ae.b2
        self.report_ = json.loads(report)
        self.loss_curve_ = list(self.report_["optimization"]["history"])
        self.n_iter_ = int(self.report_["optimization"]["iterations"])
        return self

    def _autoencoder(self) -> "_native.Autoencoder":
        check_is_fitted(self)
        return _native.Autoencoder(
            self.encoder_weights_,
            self.encoder_biases_,
            self.decoder_weights_,
            self.decoder_biases_,
            self.decoder_transfer_function,
        )

    def transform(self, X):
        r"""Encodes: :math:`H = \sigma(X W_1^\top + b_1)`, float32 (n, h)."""
        ae = self._autoencoder()
        X = validate_data(self, X, dtype=_FLOATS, reset=False)
        return ae.encode(X, n_threads=check_n_threads(self.n_threads))

    def inverse_transform(self, H):
        r"""Decodes: :math:`\hat X = f(H W_2^\top + b_2)`, float32 (n, n_features_in_)."""
        ae = self._autoencoder()
        from sklearn.utils import check_array

        H = check_array(H, dtype=_FLOATS)
        return ae.decode(H, n_threads=check_n_threads(self.n_threads))

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # The library computes in float32: float32 in, float32 out.
        tags.transformer_tags.preserves_dtype = ["float32"]
        return tags


class StackedAutoencoderClassifier(ClassifierMixin, BaseEstimator):
    r"""Stacked sparse auto-encoders under a softmax head, fine-tuned: the thesis' classifier
    and ``bidirnet train`` (library: ``experiments::trained``; the same seed gives the same
    ``model.safetensors`` bytes as the CLI).

    1. auto-encoder l learns to reconstruct :math:`H_{l-1}` (:math:`H_0 = X`) with the cost of
       :class:`SparseAutoencoder`; :math:`H_l = \sigma(H_{l-1} W_1^{(l)\top} + b_1^{(l)})`;
    2. a softmax head on :math:`H_L`: :math:`p(k\mid x) = e^{z_k}/\sum_j e^{z_j}`,
       :math:`z = W h_L + b`, trained on the cross-entropy
       :math:`-\frac1n\sum_i \log p(y_i\mid x_i) + \frac{\lambda_s}{2}\lVert W\rVert_F^2`;
    3. fine-tuning: every encoder and the head together by back-propagation on that
       cross-entropy (``finetune_epochs`` iterations; 0 skips it).

    Parameters
    ----------
    hidden_sizes : tuple of int, default (300, 300)
        Hidden sizes h₁, …, h_L (CLI ``--hidden``).
    sparsity_proportion : float, default 0.25
        ρ (MATLAB ``SparsityProportion``).
    sparsity_regularization : float, default 1.0
        β (MATLAB ``SparsityRegularization``).
    l2_weight_regularization : float, default 0.003
        λ of the auto-encoders (MATLAB ``L2WeightRegularization``).
    softmax_l2 : float, default 1e-4
        λ_s of the softmax head (CLI ``--softmax-l2``).
    decoder_transfer_function : {"logsig", "purelin"} or None, default None
        The auto-encoders' decoder; None: "logsig", or with ``features="conv"`` the
        "purelin" of ``experiments/conv.toml`` (the pooled features are unbounded).
    optimizer : {"scg", "lbfgs", "adam"}, default "scg"
    max_epochs : int, default 400
        Iterations of each auto-encoder and of the softmax head (MATLAB ``MaxEpochs``).
    finetune_epochs : int, default 400
        Iterations of fine-tuning (0: none).
    features : {"dense", "conv"}, default "dense"
        The front end (CLI ``--features``): the pixels themselves, or convolutional features
        learned on whitened patches of the training images (UFLDL's linear decoder,
        convolution and pooling; ``experiments/conv.toml``): for every p×p×c patch x,
        :math:`f_k = \sigma(W_{f,k}\,\hat x + b_{f,k})` with :math:`\hat x` the
        contrast-normalized patch and :math:`W_f = W W_{zca}`, pooled over a g×g grid and
        standardized. Needs ``image_shape``.
    conv_params : dict or None
        Overrides of ``experiments/conv.toml``'s ``[features]`` keys for ``features="conv"``
        (``patch_size``, ``stride``, ``features``, ``grid``, ``pooling``, ``zca_epsilon``,
        ``contrast_epsilon``, ``patches``, ``sparsity_target``, ``sparsity_weight``,
        ``weight_decay``, ``optimizer``).
    features_from : str, path or None
        A features directory (``bidirnet features --out``, :func:`bidirnet.learn_features`):
        the CLI's ``train --features-from``. Its convolutional features (whitening, filters,
        encoder, pooling) are borrowed instead of learned: ``fit`` fits only their
        standardization on X and trains the network on top (with experiments/conv.toml's
        "purelin" decoder unless ``decoder_transfer_function`` is given). Needs
        ``image_shape`` with the features' channels; ``conv_params`` must be None (the
        features decide). The fitted model records the directory and the sha256 of its
        features (``features_from_``; ``bidirnet eval`` checks them).
    pool_grid : int or None
        With ``features_from``: pool the borrowed filters over a g×g grid of cells instead of
        the features directory's grid (CLI ``--pool-grid``).
    finetune_features : int or None
        Fine-tune the convolutional filters together with the network, through the pooling,
        for this many iterations of the fine-tuning optimizer, instead of ``finetune_epochs``
        of the network alone (CLI ``--finetune-features``); needs ``features="conv"`` or
        ``features_from``.
    image_shape : (int, int) or (int, int, int) or None
        When the rows are images of this (height, width) or (height, width, channels) —
        RGB rows hold the channels last, as ``load_dataset(..., color=True)`` gives —
        recorded in the saved model so that the CLI reads its images alike
        (``bidirnet eval --data FOLDER``); None: vectors.
    random_state : int, RandomState or None
        An int is the CLI's ``--seed`` (the CLI's default is 1).
    verbose : bool, default False
    n_threads : int or None, default None
        Threads of ``fit`` and of the predictions (CLI ``--threads``); None: the process's
        limit (every core, unless ``RAYON_NUM_THREADS``, ``OMP_NUM_THREADS`` or
        threadpoolctl's ``threadpool_limits`` lower it). The results do not depend on it.

    Attributes
    ----------
    classes_ : ndarray — the class labels (sorted), of y's dtype; after :func:`load`, as saved
        (the model's class names, str, for a model the CLI wrote)
    n_features_in_ : int
    n_threads_ : int — the threads the last ``fit`` ran on
    model_ : bidirnet._native.StackedModel — the trained network
    stages_ : list of dict — the library's report of every stage
    history_ : dict — stage name → loss after every iteration
    accuracy_before_finetune_, accuracy_after_finetune_ : float or None — accuracy on
        ``validation_data`` (given to ``fit``), else on the training data
    features_from_ : dict or None — ``{"path", "sha256"}`` of the borrowed features the model
        was trained on (its ``training.features_from``), None when it borrowed none
    """

    def __init__(
        self,
        hidden_sizes: Tuple[int, ...] = (300, 300),
        sparsity_proportion: float = 0.25,
        sparsity_regularization: float = 1.0,
        l2_weight_regularization: float = 0.003,
        softmax_l2: float = 1e-4,
        decoder_transfer_function: Optional[str] = None,
        optimizer: str = "scg",
        max_epochs: int = 400,
        finetune_epochs: int = 400,
        features: str = "dense",
        conv_params: Optional[dict] = None,
        features_from: "Optional[os.PathLike[str] | str]" = None,
        pool_grid: Optional[int] = None,
        finetune_features: Optional[int] = None,
        image_shape: Optional[Tuple[int, ...]] = None,
        random_state: Any = None,
        verbose: bool = False,
        n_threads: Optional[int] = None,
    ):
        self.hidden_sizes = hidden_sizes
        self.sparsity_proportion = sparsity_proportion
        self.sparsity_regularization = sparsity_regularization
        self.l2_weight_regularization = l2_weight_regularization
        self.softmax_l2 = softmax_l2
        self.decoder_transfer_function = decoder_transfer_function
        self.optimizer = optimizer
        self.max_epochs = max_epochs
        self.finetune_epochs = finetune_epochs
        self.features = features
        self.conv_params = conv_params
        self.features_from = features_from
        self.pool_grid = pool_grid
        self.finetune_features = finetune_features
        self.image_shape = image_shape
        self.random_state = random_state
        self.verbose = verbose
        self.n_threads = n_threads

    def _front_end(self) -> Tuple[str, Optional[str]]:
        """The front end's fields as the library's ``FrontEnd`` takes them (JSON; the CLI's
        ``--features``, ``--features-from``, ``--pool-grid``, ``--finetune-features``), and
        ``conv_params`` as JSON; the library resolves them (``bidirnet::experiments::front_end``)."""
        if self.features not in ("dense", "conv"):
            raise ValueError(f"features={self.features!r}: expected 'dense' or 'conv'")
        borrowed = self.features_from is not None
        if self.conv_params is not None:
            if borrowed:
                raise ValueError(
                    "conv_params: the borrowed features of features_from decide the front end "
                    "(as --conv-features with --features-from on the CLI)"
                )
            if self.features == "dense":
                raise ValueError("conv_params is for features='conv'")
        if self.image_shape is None and (borrowed or self.features == "conv"):
            which = "features_from" if borrowed else "features='conv'"
            raise ValueError(f"{which} needs image_shape=(height, width[, channels])")
        front_end = {
            # features="dense" is the default: beside features_from it chooses nothing.
            "kind": None if borrowed and self.features == "dense" else self.features,
            "features_from": os.fspath(self.features_from) if borrowed else None,
            "pool_grid": None if self.pool_grid is None else _count("pool_grid", self.pool_grid, 1),
            "finetune_features": None
            if self.finetune_features is None
            else _count("finetune_features", self.finetune_features, 0),
        }
        params = None if self.conv_params is None else json.dumps(self.conv_params)
        return json.dumps(front_end), params

    def _config_json(self, decoder: str) -> str:
        return _native.train_config_json(
            _hidden_sizes(self.hidden_sizes),
            float(self.sparsity_proportion),
            float(self.sparsity_regularization),
            float(self.l2_weight_regularization),
            float(self.softmax_l2),
            str(decoder),
            str(self.optimizer),
            _count("max_epochs", self.max_epochs, 0),
            _count("finetune_epochs", self.finetune_epochs, 0),
        )

    def fit(self, X, y, validation_data=None):
        """Trains on (X, y); ``validation_data=(X_val, y_val)`` is evaluated before and after
        fine-tuning (else the training data is). Returns self."""
        with _Atomic(self):
            return self._fit(X, y, validation_data)

    def _fit(self, X, y, validation_data):
        X, y = validate_data(self, X, y, dtype=_FLOATS)
        check_classification_targets(y)
        front_end, conv_params = self._front_end()
        config = self._config_json(self.decoder_transfer_function or "logsig")
        classes, labels = np.unique(y, return_inverse=True)
        names = [str(c) for c in classes]
        if validation_data is None:
            x_test, y_test = X, labels
        else:
            x_val, y_val = validation_data
            x_test = validate_data(self, x_val, dtype=_FLOATS, reset=False)
            index = {c: i for i, c in enumerate(classes.tolist())}
            try:
                y_test = np.array([index[c] for c in np.asarray(y_val).tolist()])
            except KeyError as e:
                raise ValueError(f"validation_data: class {e} is not in y") from None
        shape = None if self.image_shape is None else tuple(int(s) for s in self.image_shape)
        n_threads = check_n_threads(self.n_threads)
        model, report, threads = _native.train_classifier(
            X,
            [int(c) for c in labels],
            names,
            config,
            _seed(self.random_state),
            image_shape=shape,
            x_test=x_test,
            y_test=[int(c) for c in y_test],
            verbose=bool(self.verbose),
            front_end_json=front_end,
            conv_params_json=conv_params,
            decoder=self.decoder_transfer_function,
            n_threads=n_threads,
        )
        self.n_threads_ = threads
        self.classes_ = classes
        self._set_report(model, json.loads(report))
        return self

    def _set_report(self, model, report: Optional[dict]) -> None:
        self.model_ = model
        self.report_ = report
        stages = report["stages"] if report else []
        self.stages_ = stages
        self.history_ = {s["stage"]: list(s["optimization"]["history"]) for s in stages}

        def acc(key):
            e = report.get(key) if report else None
            return None if e is None else float(e["accuracy"])

        self.accuracy_before_finetune_ = acc("before_finetune")
        self.accuracy_after_finetune_ = acc("after_finetune")
        self.features_from_ = _recorded_features(model)

    def predict_proba(self, X):
        """Class probabilities, float32 (n, len(classes_)), columns in the order of classes_."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=_FLOATS, reset=False)
        return self.model_.predict_proba(X, n_threads=check_n_threads(self.n_threads))

    def predict(self, X):
        """The most probable class of every row."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=_FLOATS, reset=False)
        return self.classes_[self.model_.predict(X, n_threads=check_n_threads(self.n_threads))]

    def hidden_features(self, X):
        """The last hidden features h_L(x), float32 (n, h_L). (Not named ``transform``: a
        classifier with ``transform`` would be taken for a transformer by scikit-learn.)"""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=_FLOATS, reset=False)
        return self.model_.features(X, n_threads=check_n_threads(self.n_threads))

    def save(self, path: "os.PathLike[str] | str") -> None:
        """Writes a model directory (``model.safetensors``, ``model.json``) that
        ``bidirnet eval --model DIR`` reads, and ``classes.json``: the dtype and values of
        ``classes_``, so that :func:`load` gives back integer labels as integers (the model
        holds their text)."""
        check_is_fitted(self)
        path = os.fspath(path)
        self.model_.save(path)
        _write_classes(path, self.classes_)

    def __getstate__(self):
        state = super().__getstate__()
        if "model_" in state:
            state = dict(state)
            state["model_"] = self.model_.to_bytes()
        return state

    def __setstate__(self, state):
        if isinstance(state.get("model_"), (bytes, bytearray)):
            state = dict(state)
            state["model_"] = _native.StackedModel.from_bytes(state["model_"])
        super().__setstate__(state)


def _recorded_features(model) -> Optional[dict]:
    """The model's ``training.features_from`` (``{"path", "sha256"}``), or None."""
    training = json.loads(model.training_json) if model.training_json else None
    if isinstance(training, dict) and isinstance(training.get("features_from"), dict):
        return dict(training["features_from"])
    return None


def _classes_record(classes: np.ndarray) -> Optional[dict]:
    """``classes.json``'s content for ``classes_``, or None for labels JSON cannot hold
    exactly (mixed objects, non-finite floats)."""
    kind = classes.dtype.kind
    values = classes.tolist()
    if kind in "iub":
        pass
    elif kind == "f":
        if not np.all(np.isfinite(classes)):
            return None
    elif kind in "UO":
        if not all(isinstance(v, str) for v in values):
            return None
    else:
        return None
    return {"dtype": classes.dtype.str, "classes": values}


def _write_classes(path: str, classes: np.ndarray) -> None:
    """Writes ``path/classes.json`` atomically (a temporary file renamed), or removes an
    earlier one when ``classes_`` cannot be recorded."""
    target = os.path.join(path, CLASSES_FILE)
    record = _classes_record(np.asarray(classes))
    if record is None:
        if os.path.exists(target):
            os.remove(target)
        return
    fd, tmp = tempfile.mkstemp(dir=path, prefix=".classes.", suffix=".tmp")
    try:
        # mkstemp's file is private (0600): give it the mode of the model's own files.
        os.fchmod(fd, _output_mode(path))
        with os.fdopen(fd, "w") as f:
            json.dump(record, f)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _output_mode(path: str) -> int:
    """The permissions of the files the library wrote into ``path`` (``model.json``'s), else
    0666 under the umask."""
    try:
        return stat.S_IMODE(os.stat(os.path.join(path, "model.json")).st_mode)
    except OSError:
        # The umask is only read by setting it; set back at once.
        mask = os.umask(0o022)
        os.umask(mask)
        return 0o666 & ~mask


def _classes_array(dtype: str, values: list) -> np.ndarray:
    """The labels of a ``classes.json`` that the library's reader
    (``bidirnet::data::classes``) checked: a regular file of at most 16 MiB, one of the
    dtypes ``save`` writes (text at most 4096 characters wide, so that a 70-byte file cannot
    declare a 9 GB array), every value of its kind and range."""
    return np.array(values, dtype=np.dtype(dtype))


def _read_classes(path: str, names: Sequence[str]) -> np.ndarray:
    """``classes_`` of a model directory: from ``classes.json`` when it holds the model's
    class names (the text of its values), else the names themselves (a model written by the
    CLI, or a ``classes.json`` that another run left: a warning says so)."""
    target = os.path.join(path, CLASSES_FILE)
    if not os.path.lexists(target):
        return np.array(names)
    try:
        dtype, values = _native.read_classes(target)
        problem = "does not hold the model's class names"
        if len(values) == len(names):
            classes = _classes_array(dtype, values)
            if classes.ndim == 1 and [str(c) for c in classes] == list(names):
                return classes
    except (OSError, ValueError, TypeError, OverflowError) as e:
        problem = f"cannot be read ({e})"
    warnings.warn(f"{target} {problem}: classes_ are the model's class names (str)")
    return np.array(names)


def load(path: "os.PathLike[str] | str") -> StackedAutoencoderClassifier:
    """A model directory (written by ``bidirnet train``, any experiment, or
    :meth:`StackedAutoencoderClassifier.save`) as a fitted classifier. Its hyper-parameters
    come from the model's training record; ``classes_`` are the labels as ``save`` recorded
    them (integers stay integers), else the model's class names (str). A model trained on
    borrowed features gets ``features_from`` = the directory it recorded."""
    path = os.fspath(path)
    model = _native.StackedModel.load(path)
    est = StackedAutoencoderClassifier()
    training = json.loads(model.training_json) if model.training_json else None
    if isinstance(training, dict) and isinstance(training.get("config"), dict):
        c = training["config"]
        params = dict(
            hidden_sizes=tuple(c["hidden_sizes"]),
            sparsity_proportion=c["sparsity_target"],
            sparsity_regularization=c["sparsity_weight"],
            l2_weight_regularization=c["weight_decay"],
            softmax_l2=c["softmax_weight_decay"],
            decoder_transfer_function=c["decoder"],
            optimizer=c["pretrain"]["kind"],
            max_epochs=c["pretrain"]["max_iterations"],
            finetune_epochs=c["finetune"]["max_iterations"],
        )
        if c.get("finetune_features"):
            params["finetune_features"] = c["finetune"]["max_iterations"]
        if "seed" in training:
            params["random_state"] = int(training["seed"])
        f = training.get("features")
        borrowed = training.get("features_from")
        if model.has_conv_features and isinstance(borrowed, dict) and "path" in borrowed:
            # The features were borrowed: refitting borrows them again from where they were.
            params.update(features="conv", conv_params=None, features_from=borrowed["path"])
            if isinstance(f, dict) and f.get("pool_grid") is not None:
                params["pool_grid"] = int(f["pool_grid"])
        elif model.has_conv_features and isinstance(f, dict):
            defaults = json.loads(_native.conv_features_json("{}")[0])
            changed = {k: v for k, v in f.items() if k != "kind" and defaults.get(k) != v}
            params.update(features="conv", conv_params=changed or None)
        est.set_params(**params)
    kind, h, w, c = model.preprocessing
    if kind == "image" and h and w:
        est.set_params(image_shape=(h, w) if c == 1 else (h, w, c))
    est.classes_ = _read_classes(path, model.class_names)
    est.n_features_in_ = model.input_size
    est._set_report(model, None)
    return est


def load_dataset(path, labels=None, size: int = 50, color: bool = False, n_threads=None):
    """Data read as the CLI reads ``--data PATH --labels LABELS [--color]`` (an image folder,
    one sub-folder per class, resized to size × size, gray or with ``color`` RGB with the
    channels last; or IDX files): ``(X, y, class_names, image_shape)`` with X float32 (n, d)
    in [0, 1], y int64 indices into class_names, and image_shape (size, size) or, in colour,
    (size, size, 3). Read on ``n_threads`` threads (None: the process's limit)."""
    X, y, names, shape = _native.load_dataset(
        os.fspath(path),
        None if labels is None else os.fspath(labels),
        _count("size", size, 1),
        bool(color),
        n_threads=check_n_threads(n_threads),
    )
    if shape is not None and color:
        shape = (shape[0], shape[1], 3)
    return X, y, names, shape


def learn_features(
    data,
    out: "os.PathLike[str] | str",
    config: "Optional[os.PathLike[str] | str]" = None,
    size: Optional[int] = None,
    gray: bool = False,
    max_images: Optional[int] = None,
    conv_features: Optional[int] = None,
    patches: Optional[int] = None,
    quick: bool = False,
    seed: Optional[int] = None,
    verbose: bool = False,
    n_threads: Optional[int] = None,
) -> dict:
    """Learns convolutional features without labels and writes a features directory ``out``
    for ``features_from=`` (and the CLI's ``--features-from``): ``bidirnet features --data
    DATA.. --out OUT`` (library: ``experiments::self_taught::learn_features``), self-taught
    learning (Raina et al., ICML 2007).

    ``data`` is a path or a list of paths: image folders (labels, i.e. sub-folders, ignored)
    or CIFAR-10 batch folders. The images are read at the ``[data]`` size and colour of the
    experiment file ``config`` (default: the built-in experiments/cifar10.toml: 32 × 32 RGB,
    6 × 6 × 3 patches, 1600 filters, soft threshold with the polarity split, 2 × 2 sum
    pooling), its ``[features]`` learned; the other arguments override it as the CLI's options
    do (``size``, ``gray``: 1-channel features, ``max_images``: that many drawn with the
    seed, ``conv_features``: K, ``patches``, ``quick``: at most 32 features from 2000
    patches in 25 iterations, ``seed``: None is the file's). Ctrl-C stops it with
    ``KeyboardInterrupt``. Returns the directory's ``report.json`` (``sha256``, ``source``,
    ``stage``, ``seconds``)."""
    paths = [data] if isinstance(data, (str, bytes, os.PathLike)) else list(data)
    opt = lambda name, v, m: None if v is None else _count(name, v, m)  # noqa: E731
    report = _native.learn_features(
        [os.fspath(p) for p in paths],
        os.fspath(out),
        config=None if config is None else os.fspath(config),
        size=opt("size", size, 1),
        gray=bool(gray),
        max_images=opt("max_images", max_images, 1),
        conv_features=opt("conv_features", conv_features, 1),
        patches=opt("patches", patches, 1),
        quick=bool(quick),
        seed=opt("seed", seed, 0),
        verbose=bool(verbose),
        n_threads=check_n_threads(n_threads),
    )
    return json.loads(report)
