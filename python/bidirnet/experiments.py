"""The experiments of ``experiments/``, run by the library as the CLI runs them
(``bidirnet poc --test N --out DIR [--quick]``, ``bidirnet reproduce --out DIR``)."""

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
) -> Dict[str, Any]:
    """Runs the experiment ``name`` ("poc", with ``test`` 1 or 2, or "reproduce") into the
    folder ``out`` and returns its summary (the ``summary.json`` / ``report.json`` it
    writes). ``seed=None`` is the experiment's own seed. Ctrl-C stops it with
    ``KeyboardInterrupt``. Runs on ``n_threads`` threads (the CLI's ``--threads``; None: the
    process's limit); the results do not depend on it."""
    n_threads = check_n_threads(n_threads)
    return json.loads(
        _native.run_experiment(
            str(name), os.fspath(out), bool(quick), seed, int(test), bool(verbose),
            n_threads=n_threads,
        )
    )
