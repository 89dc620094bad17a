"""Input checks shared by the formation modules (private)."""

import numpy as np


def points(a, name, dim=3):
    """Return `a` as a float64 (n, dim) array, or raise ValueError naming `name`."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, dim)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (n, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def vector(a, name, dim=3):
    """Return `a` as a finite float64 (dim,) array, or raise ValueError naming `name`."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != (dim,):
        raise ValueError(f"{name} must have shape ({dim},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def positive(x, name):
    """Return `x` as a finite float > 0, or raise ValueError naming `name`."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {x!r}")
    return v


def count(n, name="n"):
    """Return `n` as an int >= 1, or raise ValueError naming `name`."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        if isinstance(n, (float, np.floating)) and np.isfinite(n) and float(n).is_integer():
            n = int(n)
        else:
            raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    if n < 1:
        raise ValueError(f"{name} must be >= 1, got {n}")
    return int(n)


def scatter_add(n, idx, values):
    """Sum rows of `values` (p, k) into an (n, k) array at row indices `idx` (p,).

    np.bincount per column is several times faster than np.add.at for this.
    """
    k = values.shape[1]
    out = np.empty((n, k))
    for c in range(k):
        out[:, c] = np.bincount(idx, weights=values[:, c], minlength=n)
    return out
