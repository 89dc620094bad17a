"""Collision avoidance (thesis eqs 6.5-6.8) as a correction of any method's targets.

Every pair closer than d_safe (followers, and each follower against the leader, which
repels but is not steered) pushes the targets apart by k_avoid metres per metre of
intrusion, evaluated on the measured positions (formation.avoid, a k-d tree query).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadswarm import formation as fm

from .law import LawInput, Targets


@dataclass(frozen=True)
class AvoidConfig:
    """d_safe : m, the distance below which vehicles repel;  k_avoid : m of correction per m of intrusion."""

    d_safe: float = 1.0
    k_avoid: float = 1.0

    def __post_init__(self):
        if not (math.isfinite(self.d_safe) and self.d_safe > 0):
            raise ValueError(f"--d-safe must be > 0, got {self.d_safe:g}")
        if not (math.isfinite(self.k_avoid) and self.k_avoid >= 0):
            raise ValueError("--k-avoid must be finite and >= 0")


class AvoidLaw:
    """Correction: targets pushed apart where measured vehicles are closer than d_safe."""

    def __init__(self, cfg: AvoidConfig):
        self.cfg = cfg

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        others = inp.leader_pos_ned.reshape(1, 3) if inp.leader_pos_ned is not None else None
        pos = fm.avoid(targets.pos_ned, inp.pos_ned, self.cfg.d_safe, self.cfg.k_avoid, others)
        return targets.replace(pos_ned=pos)
