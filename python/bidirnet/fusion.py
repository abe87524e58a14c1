r"""The thesis' bidirectional association and fusion, and Kosko's BAM (library:
``bidirnet::fusion::bam``).

**Algorithm 1** (:meth:`Association.from_labels`, :meth:`Association.from_pairs`): from
training samples with a scene label s and a set of object labels each, with n(s, o) the
number of samples of scene s containing object o,

- :math:`M_1` (S × S) diagonal, 1 for the scenes with training samples;
- :math:`M_2(s, o) = P(o\mid s) / \sum_{s'} P(o\mid s')` with :math:`P(o\mid s) = n(s,o)/n(s)`;
- :math:`M_3(s)` the number of objects associated with scene s;
- :math:`M = M_1^\top M_2` (S × O).

**Algorithm 2** (:meth:`Association.fuse`): with both score vectors normalized to sum 1, the
fused score of each of the ``top_k`` most probable scenes i of ``pred_s`` is
:math:`M_1(i,i)\,\mathrm{pred}_s(i) + M_1(i,i)\,(M\,\mathrm{pred}_o)(i)`; the answer is the
candidate with the highest score (ties to the lowest index). Case 1
(:meth:`Association.predict_from_objects`): :math:`\arg\max_s (M\,\mathrm{pred}_o)(s)`.
:meth:`Association.transposed` swaps the roles (objects helped by scene evidence).

**BAM** (:class:`Bam`, Kosko 1988): :math:`M = \sum_i a_i^\top b_i` over bipolar (±1)
patterns; recall alternates :math:`b = \mathrm{sgn}(a M)`, :math:`a = \mathrm{sgn}(b M^\top)`
until stable; energy :math:`E(a, b) = -a M b^\top`.

Score arrays are float64 (n, S) and (n, O), one row per sample.
"""

from __future__ import annotations

import numpy as np

from ._native import Association, Bam

__all__ = ["Association", "Bam", "DEFAULT_TOP_K", "fuse", "association_from_pairs"]

#: The number of scene candidates Algorithm 2 keeps (``max3``).
DEFAULT_TOP_K = 3


def association_from_pairs(left, right, n_left: int, n_right: int) -> Association:
    """Algorithm 1 on paired labels (the proof of concept: sample i pairs left[i] with
    right[i]; left plays the scene role)."""
    return Association.from_pairs(
        [int(v) for v in left], [int(v) for v in right], int(n_left), int(n_right)
    )


def fuse(association: Association, pred_s, pred_o, top_k: int = DEFAULT_TOP_K) -> np.ndarray:
    """Algorithm 2 on every row of the score arrays ``pred_s`` (n, S) and ``pred_o`` (n, O):
    the fused scene index of each row (int64)."""
    s = np.ascontiguousarray(pred_s, dtype=np.float64)
    o = np.ascontiguousarray(pred_o, dtype=np.float64)
    if s.ndim != 2 or o.ndim != 2:
        raise ValueError("pred_s and pred_o must be 2-D (one row per sample)")
    return association.fuse(s, o, int(top_k))
