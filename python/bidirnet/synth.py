"""The synthetic data of the proof of concept (the ``synth`` crate): noisy shapes (Figure 5)
and patterns (a shape in its box of a 3 × 3 grid, Figure 6), nine classes each."""

from __future__ import annotations

import json
from typing import Dict, Optional, Tuple

import numpy as np

from . import _native

__all__ = ["poc_data"]


def poc_data(seed: int = 1, config: Optional[dict] = None) -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
    """The four sets of the proof of concept, as ``bidirnet synth poc`` draws them: a dict
    ``{"shapes_train", "shapes_test", "patterns_train", "patterns_test"}`` of
    ``(images uint8 (n, size, size), labels int64 (n,))``. ``config`` overrides fields of the
    library's ``PocConfig`` (``train_per_class``, ``test_per_class``, ``size``,
    ``train_noise``, ``test_noise``, ``jitter``); unknown fields raise ``ValueError``.
    Pixels / 255 are the networks' inputs."""
    text = "" if config is None else json.dumps(config)
    return {name: (x, y) for name, x, y in _native.poc_data(text, int(seed))}
