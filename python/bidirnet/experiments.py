"""The experiments of ``experiments/``, run by the library as the CLI runs them
(``bidirnet poc --test N --out DIR [--quick]``, ``bidirnet office --out DIR [--quick]
[--features-from FEATURES_DIR]``, ``bidirnet reproduce --out DIR [--cifar DIR]``)."""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional

from . import _native
from ._threads import check_n_threads

__all__ = ["run"]


def run(
    name: str,
    out: "os.PathLike[str] | str",
    quick: bool = False,
    seed: Optional[int] = None,
    test: int = 1,
    verbose: bool = False,
    n_threads: Optional[int] = None,
    features_from: "Optional[os.PathLike[str] | str]" = None,
    cifar: "Optional[os.PathLike[str] | str | bool]" = None,
) -> Dict[str, Any]:
    """Runs the experiment ``name`` into the folder ``out`` and returns its summary:

    - "poc" (``test`` 1 or 2): ``summary.json``;
    - "office": the built-in office objects (Table 1) and the localizer, as ``bidirnet
      office``; ``features_from`` (a features directory, :func:`bidirnet.learn_features`)
      is ``--features-from``: the classifier borrows those features. Returns
      ``{"table1": table1.json, "localizer": localizer.json or None, "seconds"}``;
    - "reproduce": ``report.json``; ``cifar`` is ``--cifar`` (CIFAR-10's training photos for
      the self-taught row); None: the CLI's default (``../shared/data/cifar10/train`` when it
      is there, except with ``quick``); False: no self-taught row (``--no-cifar``).

    ``features_from`` goes only with "office" and ``cifar`` only with "reproduce" (a
    ``ValueError`` otherwise). ``seed=None`` is the experiment's own seed. Ctrl-C stops it
    with ``KeyboardInterrupt``. Runs on ``n_threads`` threads (the CLI's ``--threads``; None:
    the process's limit); the results do not depend on it."""
    n_threads = check_n_threads(n_threads)
    no_cifar = cifar is False
    if cifar is True:
        raise ValueError("cifar: give the folder of CIFAR-10's training photos, None or False")
    return json.loads(
        _native.run_experiment(
            str(name), os.fspath(out), bool(quick), seed, int(test), bool(verbose),
            n_threads=n_threads,
            features_from=None if features_from is None else os.fspath(features_from),
            cifar=None if cifar is None or no_cifar else os.fspath(cifar),
            no_cifar=no_cifar,
        )
    )
