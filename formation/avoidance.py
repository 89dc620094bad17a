"""Collision avoidance shared by both formation methods, thesis eqs 6.5-6.8.

For every pair closer than d_safe the term on vehicle i is

    F_ij = -k_rep (r_ij - d_safe) (P_i - P_j) / r_ij = k_rep (d_safe - r_ij) u_ij,

u_ij the unit vector from j to i: the gradient of 1/2 k_rep (r - d_safe)^2 (errata 5,
no factor 2). Each term pushes i away from j and never pulls, and the forces vanish
continuously at r = d_safe. With k_rep dimensionless the result is a position
correction in metres added to a target (eq 6.5 adds it to the position error); with
k_rep in 1/s it is a velocity correction in m/s. Pure functions: the ground station
uses `avoid`, an on-board agent uses `repulsion_from` against its neighbour table.
"""

import numpy as np
from scipy.spatial import cKDTree

from ._arrays import points, positive, scatter_add, vector

_EPS = 1e-12


def _pair_push(diff, r, d_safe, k_rep):
    # Coincident vehicles have no direction; split them along +x / -x (lower index +).
    u = np.zeros_like(diff)
    ok = r > _EPS
    u[ok] = diff[ok] / r[ok, None]
    u[~ok, 0] = 1.0
    return (k_rep * (d_safe - r))[:, None] * u


def pair_repulsion(pos_ned, d_safe, k_rep):
    """Per-pair repulsion terms, for callers (and tests) that need them separately.

    Parameters
    ----------
    pos_ned : (n, 3) array_like
        Vehicle positions, NED, m.
    d_safe : float
        Safety distance, m; only pairs with r < d_safe act.
    k_rep : float
        Gain (>= 0); see the module docstring for units.

    Returns
    -------
    pairs : (m, 2) int ndarray
        Index pairs (i, j), i < j, closer than d_safe.
    force_on_i : (m, 3) ndarray
        Term on i of each pair, parallel to P_i - P_j; the term on j is its negative.
    """
    pos = points(pos_ned, "pos_ned")
    d_safe = positive(d_safe, "d_safe")
    if pos.shape[0] < 2:
        return np.empty((0, 2), dtype=np.intp), np.empty((0, 3))
    pairs = cKDTree(pos).query_pairs(d_safe, output_type="ndarray")
    diff = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    r = np.linalg.norm(diff, axis=1)
    close = r < d_safe
    pairs, diff, r = pairs[close], diff[close], r[close]
    return pairs, _pair_push(diff, r, d_safe, float(k_rep))


def repulsion(pos_ned, d_safe, k_rep):
    """Total repulsion on each vehicle from all neighbours closer than d_safe, shape (n, 3).

    Uses a k-d tree neighbour query (cKDTree.query_pairs), so 1000 vehicles cost about
    as much per vehicle as ten. Parameters as pair_repulsion.
    """
    pos = points(pos_ned, "pos_ned")
    pairs, f = pair_repulsion(pos, d_safe, k_rep)
    n = pos.shape[0]
    return scatter_add(n, pairs[:, 0], f) - scatter_add(n, pairs[:, 1], f)


def avoid(targets_ned, pos_ned, d_safe, k_rep, others_ned=None):
    """Targets corrected by the repulsion between the vehicles' current positions, (n, 3).

    Parameters
    ----------
    targets_ned : (n, 3) array_like
        Formation targets, NED, m (either method).
    pos_ned : (n, 3) array_like
        Current positions of the same vehicles, NED, m.
    d_safe : float
        Safety distance, m.
    k_rep : float
        Gain, dimensionless here (metres of correction per metre of intrusion).
    others_ned : (m, 3) array_like, optional
        Vehicles that repel but are not steered (e.g. the leader), NED, m.

    Returns
    -------
    (n, 3) ndarray
        targets + repulsion, NED, m.
    """
    targets = points(targets_ned, "targets_ned")
    pos = points(pos_ned, "pos_ned")
    if targets.shape != pos.shape:
        raise ValueError(f"targets_ned shape {targets.shape} differs from pos_ned shape {pos.shape}")
    n = pos.shape[0]
    if others_ned is not None:
        pos = np.vstack([pos, points(others_ned, "others_ned")])
    return targets + repulsion(pos, d_safe, k_rep)[:n]


def repulsion_from(own_pos_ned, neighbours_ned, d_safe, k_rep):
    """Repulsion on one vehicle from its neighbour table (on-board use), shape (3,).

    Parameters
    ----------
    own_pos_ned : (3,) array_like
        This vehicle's position, NED, m.
    neighbours_ned : (m, 3) array_like
        Neighbour positions, NED, m (m may be 0).
    d_safe, k_rep : float
        As repulsion.
    """
    own = vector(own_pos_ned, "own_pos_ned")
    nb = points(neighbours_ned, "neighbours_ned")
    d_safe = positive(d_safe, "d_safe")
    diff = own - nb
    r = np.linalg.norm(diff, axis=1)
    close = r < d_safe
    # Brute force: a neighbour table is short, a tree would cost more than it saves.
    return _pair_push(diff[close], r[close], d_safe, float(k_rep)).sum(axis=0)


__all__ = ["pair_repulsion", "repulsion", "avoid", "repulsion_from"]
