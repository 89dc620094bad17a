"""Formation accuracy metrics (thesis tables 6.1 and 6.2)."""

import numpy as np
from scipy.spatial.distance import pdist, squareform

from ._arrays import points, vector


def leader_distances(leader_pos_ned, followers_ned):
    """R_i: distance of each follower from the leader, m, shape (n,).

    Parameters
    ----------
    leader_pos_ned : (3,) array_like
        Leader position, NED, m.
    followers_ned : (n, 3) array_like
        Follower positions, NED, m.
    """
    return np.linalg.norm(points(followers_ned, "followers_ned") - vector(leader_pos_ned, "leader_pos_ned"), axis=1)


def pair_distances(followers_ned):
    """d_ij: follower-to-follower distances, m, symmetric (n, n) array, zero diagonal."""
    f = points(followers_ned, "followers_ned")
    if f.shape[0] < 2:
        return np.zeros((f.shape[0], f.shape[0]))
    return squareform(pdist(f))


def pair_distance_table(followers_ned):
    """d_ij as a dict {(i, j): distance m} for i < j (0-based), in table order."""
    d = pair_distances(followers_ned)
    n = d.shape[0]
    return {(i, j): float(d[i, j]) for i in range(n) for j in range(i + 1, n)}


def settle_time(t, err, band):
    """First time after which |err| stays within `band` to the end of the record.

    Parameters
    ----------
    t : (k,) array_like
        Sample times, s, increasing.
    err : (k,) array_like
        Error samples (e.g. R_i - R), any unit.
    band : float
        Half-width of the band, same unit as err.

    Returns
    -------
    float
        t of the first sample of the final in-band stretch; nan if the last sample is
        out of band or the record is empty.
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    e = np.abs(np.asarray(err, dtype=np.float64).reshape(-1))
    if t.shape != e.shape:
        raise ValueError(f"t and err must have the same length, got {t.shape} and {e.shape}")
    inside = e <= band  # nan errors count as out of band
    if t.size == 0 or not inside[-1]:
        return float("nan")
    out = np.flatnonzero(~inside)
    return float(t[0] if out.size == 0 else t[out[-1] + 1])


__all__ = ["leader_distances", "pair_distances", "pair_distance_table", "settle_time"]
