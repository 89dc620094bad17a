"""Geometric (rigid-body) formation method, thesis section 6.2."""

import numpy as np

from ._arrays import points, vector


def geometric_targets(leader_pos_ned, offsets_body, rotation):
    """Follower target positions from the leader position, thesis eq 6.2.

    p_i = p_L + R_nb @ offset_i, vectorised over followers.

    Parameters
    ----------
    leader_pos_ned : (3,) array_like
        Leader position, NED, m.
    offsets_body : (n, 3) array_like
        Follower offsets in the shape body frame, m.
    rotation : (3, 3) array_like
        Body-to-NED rotation R_nb (e.g. from shape_rotation).

    Returns
    -------
    (n, 3) ndarray
        Target positions, NED, m.
    """
    leader = vector(leader_pos_ned, "leader_pos_ned")
    off = points(offsets_body, "offsets_body")
    rot = np.asarray(rotation, dtype=np.float64)
    if rot.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {rot.shape}")
    return leader + off @ rot.T


__all__ = ["geometric_targets"]
