"""The minimum-separation check every flight of several vehicles makes (issue 9).

    from tests.separation import assert_separated
    assert_separated(result)            # a FormationService Result, its Record, or a --record CSV's columns

The service records the closest pair of live vehicles (leader included, and any outside the
formation) at every record tick from the formation's start (gcs.record; the CSV's sep_min). The
airframe is 0.36 m across (rotor tip to rotor tip), so 0.5 m between centres leaves 14 cm of air.
"""
from __future__ import annotations

import math

import numpy as np

MIN_SEPARATION_M = 0.5


def assert_separated(run, min_m: float = MIN_SEPARATION_M) -> float:
    """Assert no two vehicles of `run` came closer than min_m (m); returns the closest distance."""
    if isinstance(run, dict):                        # gcs.record.read_csv columns
        sep = run["sep_min"]
        assert np.isfinite(sep).any(), "no two vehicles were ever recorded together"
        k = int(np.nanargmin(sep))
        d, what = float(sep[k]), f"two vehicles came within {sep[k]:.3f} m at {run['t'][k]:.2f} s"
    else:
        d, pair, t = getattr(run, "record", run).closest_pair()
        assert pair and math.isfinite(d), "no two vehicles were ever recorded together"
        what = f"vehicles {pair[0]} and {pair[1]} came within {d:.3f} m at {t:.2f} s"
    assert d >= min_m, f"{what} (limit {min_m} m)"
    return d
