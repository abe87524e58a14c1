"""The library's thread pool for threadpoolctl, and the ``n_threads`` argument.

Every call runs on ``n_threads`` threads (the CLI's ``--threads``; results do not depend on
it), or with ``n_threads=None`` on the process's limit: ``RAYON_NUM_THREADS``, else
``OMP_NUM_THREADS`` (which joblib's loky workers, Dask's nanny and Ray set in the processes
they start), else every core. The controller below lets threadpoolctl read and change that
limit, so ``threadpool_limits(1)`` limits the library as it limits BLAS and OpenMP, and
``threadpool_info()`` lists it (``internal_api`` "bidirnet").

Every count passes one cap, :func:`max_threads` (4 x the cores, at least 1024; the CLI's
``--threads`` has the same): an ``n_threads`` above it is a ``ValueError``, a limit above it
from the environment or ``threadpool_limits`` is lowered to it with a ``RuntimeWarning``.
"""

from __future__ import annotations

import ctypes
import os
import numbers
import warnings
from typing import Optional

import threadpoolctl

from . import _native


def check_n_threads(n_threads) -> Optional[int]:
    """``n_threads`` as the library takes it: None, or an int >= 1."""
    if n_threads is None:
        return None
    if isinstance(n_threads, bool) or not isinstance(n_threads, numbers.Integral):
        raise ValueError(
            f"invalid parameter: n_threads must be None or an integer >= 1, got {n_threads!r}"
        )
    if n_threads < 1:
        raise ValueError(
            f"invalid parameter: n_threads must be at least 1 (or None: every core), got {n_threads}"
        )
    if n_threads > max_threads():
        raise ValueError(
            f"invalid parameter: n_threads={n_threads}: at most {max_threads()} threads "
            f"(this machine has {os.cpu_count()} cores)"
        )
    return int(n_threads)


class BidirnetController(threadpoolctl.LibController):
    """threadpoolctl's view of the library's thread limit (``bidirnet._native``'s
    ``bidirnet_get_num_threads`` / ``bidirnet_set_num_threads``)."""

    user_api = "bidirnet"
    internal_api = "bidirnet"
    # The extension's file is `_native.abi3.so`; another library's `_native*` file lacks the
    # symbols, and threadpoolctl (>= 3.4) then passes it over.
    filename_prefixes = ("_native",)
    check_symbols = ("bidirnet_get_num_threads", "bidirnet_set_num_threads")

    def get_num_threads(self):
        return self.dynlib.bidirnet_get_num_threads()

    def set_num_threads(self, num_threads):
        n = int(num_threads)
        if n > max_threads():
            # Lowered here, before C's int could wrap it.
            warnings.warn(
                f"threadpool_limits({n}): {n} threads is more than the cap of {max_threads()}; "
                f"using {max_threads()}",
                RuntimeWarning,
                stacklevel=2,
            )
            n = max_threads()
        self.dynlib.bidirnet_set_num_threads(ctypes.c_int(n))

    def get_version(self):
        version = getattr(self.dynlib, "bidirnet_version", None)
        if version is None:
            return None
        version.restype = ctypes.c_char_p
        return version().decode()


def thread_limit() -> int:
    """The process's thread limit, what ``n_threads=None`` gets."""
    return _native.thread_limit()


def max_threads() -> int:
    """The most threads a call may take: 4 x the cores, at least 1024."""
    return _native.max_threads()


threadpoolctl.register(BidirnetController)
