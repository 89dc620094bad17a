"""Potential-field formation method, thesis chapter 5, as a path generator for followers.

Potentials (eqs 5.7, 5.8), summed over followers i and unordered pairs (i, j):

    U_att = sum_i 1/2 k_att (r_oi - R)^2            r_oi = |P_i - P_o|
    U_rep = sum_ij 1/2 k_rep (r_ij - d)^2  if r_ij < d, else 0

Forces are their negative gradients with respect to P_i:

    F_o  = -k_att (r_oi - R) (P_i - P_o) / r_oi                       (eq 5.21)
    F_ij = -k_rep (r_ij - d) (P_i - P_j) / r_ij   for r_ij < d        (eq 5.25, errata 5)

Eq 5.25 prints [(P_i - P_j) - (P_j - P_i)] = 2 (P_i - P_j); this module uses the exact
gradient, i.e. WITHOUT that factor 2 (double k_rep to get the printed form).

Damping, the thesis's undefined "Da" of eq 5.9 (errata 6), is relative-velocity damping

    F_damp = -k_damp (v_i - v_L)

so the followers do not overshoot while the leader moves.

The "force" is used as a velocity command (m/s): v_cmd = v_L + clip(F, max_speed),
and a target is pos + dt v_cmd. P, the "position" the potentials see, depends on the mode:

    "3d"     P = (x, y, z)          NED m
    "2d"     P = (x, y)             z target = the leader's z (section 5.3.2)
    "3d_yaw" P = (x, y, z, psi)     the thesis's 4-D distance (eqs 5.13/5.24, errata 7);
                                    mixes m and rad, kept only as the thesis's variant

With the attraction fixing r_oi = R and the repulsion acting only below d, n followers on
the circle with d = polygon side (d = 2 R sin(pi/n)) have exactly one zero-force set: the
regular polygon (any rotation). slot_potential_step is the slot-aware variant for other
shapes: each follower is attracted to its own slot instead of to the ring.
"""

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy.spatial import cKDTree

from ._arrays import points, positive, scatter_add, vector


class FieldMode(StrEnum):
    """A potential-field variant: which coordinates the field acts on (not a flight mode); the values
    are the --pf-mode spellings."""
    THREE_D = "3d"
    TWO_D = "2d"
    THREE_D_YAW = "3d_yaw"


# Below this distance a direction is undefined; a fixed axis is used so coincident
# vehicles still separate deterministically.
_EPS = 1e-12


@dataclass(frozen=True)
class PotentialParams:
    """Gains and geometry of the potential-field method.

    Attributes
    ----------
    k_att : float
        Attractive gain, 1/s (velocity command per metre of radius error). Default 4.0.
    k_rep : float
        Repulsive gain, 1/s, gradient form (no factor 2). Default 4.0.
        Why so stiff: the ring potential fixes only r_oi, so the spacing of the followers
        around the ring is restored by the one-sided repulsion alone, and part of that
        push is absorbed by the radius giving way. Linearising the 3-follower ring gives
        a slowest rate of about (k_rep/4) / (1 + 1.5 k_rep/k_att) / (1 + k_damp), i.e.
        0.33 1/s at the defaults: the thesis's 2-D scenario settles into the band of
        tables 6.1/6.2 in about 21 s from its initial hover; with k_att = 1 it takes
        minutes. Explicit stepping stays stable for dt up to ~0.1 s at these gains.
    k_damp : float
        Relative-velocity damping, dimensionless in this velocity-command form, in
        [0, 1): the command is v_L + F - k_damp (v_i - v_L), where v_i is the measured
        velocity. Default 0.2. At 1 or more the loop through a velocity-tracking
        vehicle oscillates.
    radius : float
        Desired leader-follower distance R, m. Default 1.5 (thesis section 5.4).
    spacing : float
        Desired follower-follower distance d, m; repulsion acts below it. Default
        2 R sin(pi/3) = 2.5981 (three followers).
    max_speed : float
        Bound on the norm of the potential part of the velocity command, m/s (the
        leader feed-forward is added on top). Default 2.0.
    max_yaw_rate : float
        Bound on the yaw-rate command in mode "3d_yaw", rad/s. Default 1.0.
    mode : FieldMode (or its value)
        "2d" (default, the thesis's comparison case), "3d" or "3d_yaw".
    """

    k_att: float = 4.0
    k_rep: float = 4.0
    k_damp: float = 0.2
    radius: float = 1.5
    spacing: float = 3.0 * np.sin(np.pi / 3.0)
    max_speed: float = 2.0
    max_yaw_rate: float = 1.0
    mode: FieldMode = FieldMode.TWO_D

    def __post_init__(self):
        positive(self.k_att, "k_att")
        positive(self.radius, "radius")
        positive(self.spacing, "spacing")
        positive(self.max_speed, "max_speed")
        positive(self.max_yaw_rate, "max_yaw_rate")
        if not (np.isfinite(self.k_rep) and self.k_rep >= 0):
            raise ValueError(f"k_rep must be finite and >= 0, got {self.k_rep!r}")
        if not (np.isfinite(self.k_damp) and 0 <= self.k_damp < 1):
            raise ValueError(f"k_damp must be in [0, 1), got {self.k_damp!r}")
        object.__setattr__(self, "mode", field_mode(self.mode))

    @property
    def R(self):
        """Alias of radius, m."""
        return self.radius

    @property
    def d(self):
        """Alias of spacing, m."""
        return self.spacing


def field_mode(mode) -> FieldMode:
    """A FieldMode from itself or its value; ValueError naming the choices."""
    try:
        return FieldMode(mode)
    except ValueError:
        raise ValueError(f"unknown potential mode {mode!r}; expected one of {', '.join(FieldMode)}") from None


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def potential_coordinates(pos_ned, leader_pos_ned, mode, yaw=None, leader_yaw=0.0):
    """The "positions" P_i and P_o the potentials act on, for a mode.

    Parameters
    ----------
    pos_ned : (n, 3) array_like
        Follower positions, NED, m.
    leader_pos_ned : (3,) array_like
        Leader position, NED, m.
    mode : FieldMode or its value
        "3d" -> k = 3, "2d" -> k = 2 (x, y), "3d_yaw" -> k = 4 (x, y, z, psi).
    yaw : (n,) array_like, optional
        Follower headings, rad; required for "3d_yaw".
    leader_yaw : float
        Leader heading, rad.

    Returns
    -------
    p : (n, k) ndarray
    p_leader : (k,) ndarray
        In "3d_yaw" the psi column is leader_yaw + wrap(yaw - leader_yaw), so a heading
        that crossed +-pi does not look 2 pi away.
    """
    pos = points(pos_ned, "pos_ned")
    leader = vector(leader_pos_ned, "leader_pos_ned")
    mode = field_mode(mode)
    if mode is FieldMode.THREE_D:
        return pos, leader
    if mode is FieldMode.TWO_D:
        return pos[:, :2], leader[:2]
    if yaw is None:
        raise ValueError("mode '3d_yaw' needs the follower headings (yaw)")
    psi = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if psi.shape != (pos.shape[0],):
        raise ValueError(f"yaw must have shape ({pos.shape[0]},), got {psi.shape}")
    psi = float(leader_yaw) + _wrap(psi - float(leader_yaw))
    return np.column_stack([pos, psi]), np.append(leader, float(leader_yaw))


def _pk(p, p_leader=None):
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"p must have shape (n, k), got {p.shape}")
    if p_leader is None:
        return p
    return p, vector(p_leader, "p_leader", p.shape[1])


def _unit_rows(diff, r):
    u = np.zeros_like(diff)
    ok = r > _EPS
    u[ok] = diff[ok] / r[ok, None]
    u[~ok, 0] = 1.0
    return u


def attractive_potential(p, p_leader, radius, k_att):
    """Per-follower attractive potential 1/2 k_att (r_oi - R)^2, eq 5.12.

    Parameters
    ----------
    p : (n, k) array_like
        Follower coordinates (see potential_coordinates).
    p_leader : (k,) array_like
        Leader coordinates.
    radius : float
        R, m.
    k_att : float
        Gain, 1/s.

    Returns
    -------
    (n,) ndarray
    """
    p, po = _pk(p, p_leader)
    r = np.linalg.norm(p - po, axis=1)
    return 0.5 * k_att * (r - radius) ** 2


def attractive_force(p, p_leader, radius, k_att):
    """Attractive force F_o = -k_att (r_oi - R)(P_i - P_o)/r_oi, eq 5.21; shape (n, k).

    Pulls a follower in when r_oi > R and pushes it out when r_oi < R. A follower
    exactly on the leader is pushed along the first axis (+x).
    """
    p, po = _pk(p, p_leader)
    diff = p - po
    r = np.linalg.norm(diff, axis=1)
    return -k_att * (r - radius)[:, None] * _unit_rows(diff, r)


def neighbour_pairs(p, radius):
    """Unordered index pairs (i < j) with |p_i - p_j| <= radius, shape (m, 2) int.

    A k-d tree query (cKDTree.query_pairs), so cost grows with the number of close
    pairs, not n^2.
    """
    p = _pk(p)
    if p.shape[0] < 2:
        return np.empty((0, 2), dtype=np.intp)
    return cKDTree(p).query_pairs(float(radius), output_type="ndarray")


def _pair_terms(p, spacing):
    pairs = neighbour_pairs(p, spacing)
    i, j = pairs[:, 0], pairs[:, 1]
    diff = p[i] - p[j]
    r = np.linalg.norm(diff, axis=1)
    close = r < spacing
    return i[close], j[close], diff[close], r[close]


def repulsive_potential(p, spacing, k_rep):
    """Total repulsive potential sum_{i<j, r_ij<d} 1/2 k_rep (r_ij - d)^2, eq 5.22 (float)."""
    p = _pk(p)
    _, _, _, r = _pair_terms(p, spacing)
    return float(0.5 * k_rep * np.sum((r - spacing) ** 2))


def repulsive_force(p, spacing, k_rep):
    """Repulsive force on each follower, sum_j -k_rep (r_ij - d)(P_i - P_j)/r_ij, shape (n, k).

    Gradient form (errata 5, no factor 2); only pairs with r_ij < d act. Each pair's
    term on i points along P_i - P_j, i.e. away from j. Coincident pairs are split
    along the first axis, the lower index going +.
    """
    p = _pk(p)
    n = p.shape[0]
    i, j, diff, r = _pair_terms(p, spacing)
    f = (k_rep * (spacing - r))[:, None] * _unit_rows(diff, r)
    return scatter_add(n, i, f) - scatter_add(n, j, f)


def damping_force(vel, leader_vel, k_damp):
    """Relative-velocity damping -k_damp (v_i - v_L) (the thesis's "Da", errata 6), shape (n, k)."""
    vel = _pk(vel)
    return -k_damp * (vel - np.asarray(leader_vel, dtype=np.float64))


def potential_energy(p, p_leader, params):
    """Total potential U_att + U_rep of a configuration (float) for `params` (PotentialParams)."""
    return float(np.sum(attractive_potential(p, p_leader, params.radius, params.k_att))
                 + repulsive_potential(p, params.spacing, params.k_rep))


def potential_force(p, p_leader, params, vel=None, leader_vel=None):
    """Total force F_o + sum_j F_ij (+ damping if `vel` given), eq 5.9; shape (n, k).

    Parameters
    ----------
    p : (n, k) array_like
        Follower coordinates (potential_coordinates).
    p_leader : (k,) array_like
        Leader coordinates.
    params : PotentialParams
    vel, leader_vel : (n, k) and (k,) array_like, optional
        Velocities in the same coordinates; leader_vel defaults to zero.

    Returns
    -------
    (n, k) ndarray
        Without damping this is exactly -grad potential_energy.
    """
    p, po = _pk(p, p_leader)
    f = attractive_force(p, po, params.radius, params.k_att)
    f += repulsive_force(p, params.spacing, params.k_rep)
    if vel is not None:
        lv = np.zeros(p.shape[1]) if leader_vel is None else leader_vel
        f += damping_force(vel, lv, params.k_damp)
    return f


def _clip_norm(v, limit):
    speed = np.linalg.norm(v, axis=1)
    scale = np.minimum(1.0, limit / np.maximum(speed, _EPS))
    return v * scale[:, None]


def _command(p_force, vel, leader_pos, leader_vel, pos, params, spatial):
    """Velocity command (n, 3) NED from a force on the first `spatial` coordinates."""
    f = p_force[:, :spatial] + damping_force(vel[:, :spatial], leader_vel[:spatial], params.k_damp)
    cmd = np.tile(leader_vel, (pos.shape[0], 1))
    cmd[:, :spatial] += _clip_norm(f, params.max_speed)
    if spatial == 2:
        # 2-D generator: altitude is not part of the field; hold the leader's z.
        cmd[:, 2] += np.clip(params.k_att * (leader_pos[2] - pos[:, 2]), -params.max_speed, params.max_speed)
    return cmd


def _inputs(pos_ned, vel_ned, leader_pos_ned, leader_vel_ned):
    pos = points(pos_ned, "pos_ned")
    vel = points(vel_ned, "vel_ned")
    if vel.shape != pos.shape:
        raise ValueError(f"vel_ned shape {vel.shape} differs from pos_ned shape {pos.shape}")
    return pos, vel, vector(leader_pos_ned, "leader_pos_ned"), vector(leader_vel_ned, "leader_vel_ned")


def potential_velocity(pos_ned, vel_ned, leader_pos_ned, leader_vel_ned, params, yaw=None, leader_yaw=0.0):
    """Velocity command of each follower, NED m/s, shape (n, 3).

    v_cmd = v_L + clip(F_o + F_rep - k_damp (v_i - v_L), max_speed); in "2d" the z
    component instead drives z to the leader's z. Parameters as potential_step.
    """
    pos, vel, leader, lvel = _inputs(pos_ned, vel_ned, leader_pos_ned, leader_vel_ned)
    p, po = potential_coordinates(pos, leader, params.mode, yaw, leader_yaw)
    f = potential_force(p, po, params)
    return _command(f, vel, leader, lvel, pos, params, 2 if params.mode is FieldMode.TWO_D else 3)


def potential_step(pos_ned, vel_ned, leader_pos_ned, leader_vel_ned, params, dt, yaw=None, leader_yaw=0.0):
    """Follower targets for one GCS cycle: pos + dt * potential_velocity, NED m, (n, 3).

    Parameters
    ----------
    pos_ned, vel_ned : (n, 3) array_like
        Follower positions (m) and velocities (m/s), NED.
    leader_pos_ned, leader_vel_ned : (3,) array_like
        Leader position (m) and velocity (m/s), NED; the velocity is fed forward.
    params : PotentialParams
    dt : float
        Integration horizon, s, normally the cycle period. Send the targets with
        potential_velocity as velocity feed-forward.
    yaw : (n,) array_like, optional
        Follower headings, rad; needed in mode "3d_yaw".
    leader_yaw : float
        Leader heading, rad.

    Returns
    -------
    (n, 3) ndarray
        Target positions, NED, m. In "2d" the target z is the leader's z.
    """
    dt = positive(dt, "dt")
    pos = points(pos_ned, "pos_ned")
    targets = pos + dt * potential_velocity(pos, vel_ned, leader_pos_ned, leader_vel_ned, params, yaw, leader_yaw)
    if params.mode is FieldMode.TWO_D:
        targets[:, 2] = float(np.asarray(leader_pos_ned, dtype=np.float64)[2])
    return targets


def potential_step_yaw(pos_ned, vel_ned, yaw, leader_pos_ned, leader_vel_ned, leader_yaw, params, dt,
                       leader_yaw_rate=0.0):
    """Targets and headings for the thesis's 4-D variant (mode "3d_yaw"), eqs 5.13/5.24.

    Returns
    -------
    targets_ned : (n, 3) ndarray
        As potential_step, NED m.
    yaw_targets : (n,) ndarray
        yaw + dt (leader_yaw_rate + clip(F_psi, max_yaw_rate)), rad (not wrapped).
    """
    if params.mode is not FieldMode.THREE_D_YAW:
        raise ValueError(f"potential_step_yaw needs mode '3d_yaw', params has '{params.mode}'")
    dt = positive(dt, "dt")
    pos, vel, leader, lvel = _inputs(pos_ned, vel_ned, leader_pos_ned, leader_vel_ned)
    p, po = potential_coordinates(pos, leader, FieldMode.THREE_D_YAW, yaw, leader_yaw)
    f = potential_force(p, po, params)
    cmd = _command(f, vel, leader, lvel, pos, params, 3)
    yaw_rate = float(leader_yaw_rate) + np.clip(f[:, 3], -params.max_yaw_rate, params.max_yaw_rate)
    return pos + dt * cmd, np.asarray(yaw, dtype=np.float64).reshape(-1) + dt * yaw_rate


def slot_potential_velocity(pos_ned, vel_ned, slots_ned, leader_vel_ned, params):
    """Slot-aware variant: velocity command attracting each follower to its own slot, NED m/s, (n, 3).

    F = -k_att (P_i - S_i) + F_rep(d) - k_damp (v_i - v_L): eq 5.21 about the slot with
    R = 0 (the gradient of 1/2 k_att |P_i - S_i|^2). Unlike the ring potential this
    fixes the shape's orientation and works for any shape; keep params.spacing at or
    below the closest slot spacing or the repulsion displaces the equilibrium. Mode
    "2d" holds each slot's z; "3d_yaw" is treated as "3d".

    Parameters
    ----------
    pos_ned, vel_ned : (n, 3) array_like
        Follower positions (m) and velocities (m/s), NED.
    slots_ned : (n, 3) array_like
        Slot position of each follower, NED m (e.g. geometric_targets, ordered by assign_slots).
    leader_vel_ned : (3,) array_like
        Leader velocity, NED m/s, fed forward.
    params : PotentialParams
    """
    pos, vel, _, lvel = _inputs(pos_ned, vel_ned, np.zeros(3), leader_vel_ned)
    slots = points(slots_ned, "slots_ned")
    if slots.shape != pos.shape:
        raise ValueError(f"slots_ned shape {slots.shape} differs from pos_ned shape {pos.shape}")
    k = 2 if params.mode is FieldMode.TWO_D else 3
    f = -params.k_att * (pos[:, :k] - slots[:, :k]) + repulsive_force(pos[:, :k], params.spacing, params.k_rep)
    f += damping_force(vel[:, :k], lvel[:k], params.k_damp)
    cmd = np.tile(lvel, (pos.shape[0], 1))
    cmd[:, :k] += _clip_norm(f, params.max_speed)
    if k == 2:
        cmd[:, 2] += np.clip(params.k_att * (slots[:, 2] - pos[:, 2]), -params.max_speed, params.max_speed)
    return cmd


def slot_potential_step(pos_ned, vel_ned, slots_ned, leader_vel_ned, params, dt):
    """Targets for the slot-aware variant: pos + dt * slot_potential_velocity, NED m, (n, 3)."""
    dt = positive(dt, "dt")
    pos = points(pos_ned, "pos_ned")
    targets = pos + dt * slot_potential_velocity(pos, vel_ned, slots_ned, leader_vel_ned, params)
    if params.mode is FieldMode.TWO_D:
        targets[:, 2] = points(slots_ned, "slots_ned")[:, 2]
    return targets


__all__ = [
    "FieldMode", "field_mode", "PotentialParams", "potential_coordinates",
    "attractive_potential", "attractive_force",
    "repulsive_potential", "repulsive_force", "damping_force", "neighbour_pairs", "potential_energy",
    "potential_force", "potential_velocity", "potential_step", "potential_step_yaw",
    "slot_potential_velocity", "slot_potential_step",
]
