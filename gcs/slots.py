"""Membership: which followers fly, the shape they form, and which slot each one holds.

Slots are assigned by minimum sum of squared distances (formation.assign_slots) at the start and
whenever the follower set changes (a late joiner, a vehicle lost or back); each assignment
is a new, frozen `Formation`, so a law can tell a fresh assignment by its identity.
`--slots SYSID:SLOT,...` pins followers to slots (numbered as the shape lists them, from 0)
whatever the distance, and the rest share the other slots by minimum distance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadswarm import formation as fm

from .choice import choice


@dataclass(frozen=True)
class ShapeConfig:
    """The formation's shape.

    shape : a formation.ShapeKind;  size : m (circle radius, polygon side, or spacing)
    offsets_file : body offsets 'x y z' per line, m (replaces shape and size)
    roll, pitch, yaw : the shape's attitude (thesis theta_x, theta_y, theta_z), rad
    heading_locked : the shape turns with the leader's heading
    wedge_angle : V half-angle, rad
    fixed_slots : ((sysid, slot), ...) followers pinned to slots (see the module docstring)
    """

    shape: fm.ShapeKind = fm.ShapeKind.CIRCLE
    size: float = 1.5
    offsets_file: str | None = None
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    heading_locked: bool = False
    wedge_angle: float = math.radians(30)
    fixed_slots: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "fixed_slots", tuple((int(a), int(b)) for a, b in self.fixed_slots))
        sysids, slots = [a for a, _ in self.fixed_slots], [b for _, b in self.fixed_slots]
        if len(set(sysids)) < len(sysids) or len(set(slots)) < len(slots) or min(slots, default=0) < 0:
            raise ValueError("--slots: each follower and each slot (from 0) at most once")
        object.__setattr__(self, "shape", choice(fm.ShapeKind, self.shape, "--shape"))
        if not (math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"--size must be > 0, got {self.size:g}")
        for name in ("roll", "pitch", "yaw", "wedge_angle"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"--{name.replace('_', '-')} must be finite")

    @property
    def ring(self) -> bool:
        """A ring (circle/polygon): the potential field uses the thesis's ring potential for it."""
        return self.shape.ring and not self.offsets_file

    def offsets(self, n: int) -> np.ndarray:
        """Body offsets of n followers, m (n, 3); ValueError if the shape cannot hold them."""
        if self.offsets_file:
            off = fm.offsets_from_file(self.offsets_file)
            if off.shape[0] < n:
                raise ValueError(f"offsets file has {off.shape[0]} slots for {n} followers")
            return off[:n]
        kw = {"angle_rad": self.wedge_angle} if self.shape.wedge else {}
        return fm.make_shape(self.shape, n, self.size, **kw)

    @staticmethod
    def parse_slots(text: str | None) -> tuple:
        """'SYSID:SLOT,...' -> ((sysid, slot), ...); ValueError with a one-line reason."""
        if not text:
            return ()
        try:
            return tuple((int(a), int(b)) for a, b in (part.split(":") for part in text.split(",")))
        except ValueError:
            raise ValueError(f"--slots must be SYSID:SLOT,..., got {text!r}") from None

    def spec(self, n: int) -> fm.ShapeSpec:
        return fm.ShapeSpec(self.offsets(n), self.roll, self.pitch, self.yaw, self.heading_locked)

    def check(self, n: int, d_safe: float):
        """Raise ValueError if n followers cannot fly the shape (coinciding slots, d_safe above the spacing)."""
        if self.shape is fm.ShapeKind.POLYGON and n < 2 and not self.offsets_file:
            n = 2
        off = self.spec(n).offsets_body
        if any(slot >= len(off) for _, slot in self.fixed_slots):
            raise ValueError(f"--slots: the shape has slots 0..{len(off) - 1} for {n} followers")
        dists = list(np.linalg.norm(off, axis=1))
        if n > 1:
            dd = np.linalg.norm(off[:, None] - off[None], axis=2)
            dists += list(dd[np.triu_indices(n, 1)])
        dmin = min(dists)
        if dmin < 1e-6:
            raise ValueError("impossible shape: two slots coincide (or a slot is on the leader)")
        if d_safe > dmin + 1e-9:
            raise ValueError(f"impossible shape: --d-safe {d_safe:g} m exceeds the closest slot spacing "
                             f"{dmin:.3f} m, so avoidance would keep the formation from forming")


@dataclass(frozen=True, eq=False)
class Formation:
    """One slot assignment, made at sim time t_assigned (s).

    followers : sysids, ascending;  shape : formation.ShapeSpec or None (no followers)
    slot_of : {sysid: slot index};  ring : the shape is a ring (see ShapeConfig.ring)
    pos_assigned, slots_assigned : (n, 3) swarm NED m — the followers' positions and their
        slots at the moment of assignment, rows as `followers`
    pinned : the followers that hold their slot by a pin (--slots), not by distance
    """

    followers: tuple
    shape: fm.ShapeSpec | None
    slot_of: dict
    ring: bool
    t_assigned: float
    pos_assigned: np.ndarray
    slots_assigned: np.ndarray
    pinned: frozenset = frozenset()

    @classmethod
    def assign(cls, cfg: ShapeConfig, followers, t: float, fleet, plan) -> "Formation":
        """Slots for `followers` around plan.anchor_ned by minimum sum of squared distances from where they are."""
        followers = tuple(sorted(followers))
        if not followers:
            return cls((), None, {}, cfg.ring, t, np.zeros((0, 3)), np.zeros((0, 3)))
        shape = cfg.spec(len(followers))
        slots = shape.targets(plan.anchor_ned, plan.yaw)
        pos = fleet.pos_ned[fleet.rows(followers)]
        # pinned followers first (a pin to a slot the present shape lacks is dropped), the rest by distance
        pinned = {s: k for s, k in cfg.fixed_slots if s in followers and k < len(slots)}
        a = np.array([pinned.get(s, -1) for s in followers], dtype=np.intp)
        free = np.flatnonzero(a < 0)
        open_slots = np.array([k for k in range(len(slots)) if k not in pinned.values()], dtype=np.intp)
        a[free] = open_slots[fm.assign_slots(pos[free], slots[open_slots])]
        return cls(followers, shape, {s: int(a[i]) for i, s in enumerate(followers)}, cfg.ring, t, pos,
                   slots[np.asarray(a)], frozenset(pinned))

    def slots_ned(self, sysids, plan) -> np.ndarray:
        """Slot positions of `sysids` (followers of this formation) around the plan's anchor, m (m, 3)."""
        sysids = tuple(sysids)
        idx = self._slot_index if sysids == self.followers else [self.slot_of[s] for s in sysids]
        return self.shape.targets(plan.anchor_ned, plan.yaw)[idx]

    def __post_init__(self):
        object.__setattr__(self, "_slot_index", np.array([self.slot_of[s] for s in self.followers], dtype=np.intp))
