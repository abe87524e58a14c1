"""The randomized block localizer of section 4.2 (library: ``bidirnet::vision::localize``):
square blocks of random position and side are cut from the scene, resized to the network's
input, and classified (``batch`` at a time) until one reaches ``threshold``."""

from __future__ import annotations

import json
from typing import Any, Dict, Optional

import numpy as np

from . import _native
from ._threads import check_n_threads

__all__ = ["localize"]


def localize(
    classifier,
    scene,
    input_side: Optional[int] = None,
    seed: int = 1,
    n_threads: Optional[int] = None,
    **config: Any,
) -> Dict[str, Any]:
    """Looks for an object in ``scene``, a grayscale uint8 image (H, W), with a fitted
    :class:`bidirnet.StackedAutoencoderClassifier` (or a loaded model). ``input_side`` is the
    side S of the network's S × S input (default: the classifier's ``image_shape``).
    ``config``: the library's ``LocalizerConfig`` fields — ``target`` (class index or None),
    ``threshold`` in (0, 1], ``max_blocks``, ``min_block`` / ``max_block`` (fractions of the
    scene's smaller side), ``batch``, ``resample`` ("area" or "exact"), ``background``.
    Returns the detection: ``found``, ``block`` ({x, y, w, h}), ``class``, ``probability``,
    ``blocks_tried``, ``elapsed_ms``, ``best``. Runs on ``n_threads`` threads (None: the
    process's limit); the detection does not depend on it."""
    model = getattr(classifier, "model_", None)
    if model is None:
        raise ValueError("localize needs a fitted classifier")
    if input_side is None:
        shape = getattr(classifier, "image_shape", None)
        if shape is None:
            raise ValueError("input_side is needed: the classifier has no image_shape")
        input_side = int(shape[0])
    scene = np.ascontiguousarray(scene)
    if scene.dtype != np.uint8 or scene.ndim != 2:
        raise ValueError(f"the scene must be a 2-D uint8 array, got {scene.dtype} {scene.shape}")
    n_threads = check_n_threads(n_threads)
    return json.loads(
        _native.localize(
            model, scene, int(input_side), json.dumps(config), int(seed), n_threads=n_threads
        )
    )
