"""Plain float code compiled by numba when it is installed, run as pure Python when it is not.

`jit(fn)` compiles fn with numba (cached on disk beside the source), or returns fn unchanged with
``QUADSWARM_NO_JIT=1`` or without numba: the same source either way, only slower as Python.
"""
from __future__ import annotations

import os


def jit(fn):
    if os.environ.get("QUADSWARM_NO_JIT") == "1":
        return fn
    try:
        import numba
    except ImportError:  # the pure-Python path is the same code, only slower
        return fn
    return numba.njit(cache=True, fastmath=False)(fn)
