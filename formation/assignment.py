"""Slot assignment: which follower flies to which formation slot."""

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from ._arrays import points


def assign_slots(pos_ned, slots_ned):
    """Slot index per follower minimising the sum of the squared distances to travel.

    Squared, not plain distances: with that assignment, followers that fly straight to their slots,
    all on one time profile (gcs.law_approach), keep apart along the way when starts and slots do
    (Turpin, Michael, Kumar, "CAPT", 2014: no closer than 1/sqrt(2) of the smallest start or slot
    spacing), where the sum of distances lets glides cross (measured: 20 followers gliding from a
    2.5 m grid onto 2 m slots came within 0.46 m, squared 0.67 m, squared and on one profile 0.69 m,
    the closest pair then a follower and the leader).

    Parameters
    ----------
    pos_ned : (n, 3) array_like
        Follower positions, NED, m.
    slots_ned : (m, 3) array_like
        Slot positions, NED, m.

    Returns
    -------
    (n,) int ndarray
        slot index of follower i, or -1 when there are more followers than slots
        (the extra followers get no slot). With more slots than followers, the
        leftover slots stay empty. Deterministic (Hungarian method, scipy
        linear_sum_assignment).
    """
    pos = points(pos_ned, "pos_ned")
    slots = points(slots_ned, "slots_ned")
    out = np.full(pos.shape[0], -1, dtype=np.intp)
    if pos.shape[0] == 0 or slots.shape[0] == 0:
        return out
    rows, cols = linear_sum_assignment(cdist(pos, slots, "sqeuclidean"))
    out[rows] = cols
    return out


__all__ = ["assign_slots"]
