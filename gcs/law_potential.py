"""The potential-field method (thesis ch. 5), in its two forms.

"reference" (--pf-feedback reference, default): the field is a path generator. Each follower
has a virtual follower, a reference point that moves at v_leader + F with F evaluated on the
references (not on the vehicles), integrated in Euler substeps of at most 10 ms so the stiff
repulsion stays stable at any call rate; the vehicle tracks its reference. What the vehicles
do cannot disturb the field, so the shape converges as the kinematic model does.

"measured" (--pf-feedback measured): the field acts on the measured positions one cycle ahead,
target = pos + F / rate (formation.potential_step), as the thesis's closed loop reads.

Ring shapes (circle/polygon) use the thesis's ring potential around the anchor (R, d from the
shape); any other shape the slot potential (each follower attracted to its own slot).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from quadswarm import formation as fm

from .choice import choice
from .law import LawInput, Targets

SUBSTEP_S = 0.01
MAX_STEP_S = 0.2          # a longer gap between ticks (a pause) is not integrated as one step


class Feedback(enum.StrEnum):
    """--pf-feedback: which positions the field is evaluated on (the module docstring)."""
    REFERENCE = "reference"
    MEASURED = "measured"


@dataclass(frozen=True)
class PotentialConfig:
    """k_att : attraction, 1/s;  k_rep : repulsion (gradient form, no factor 2), 1/s;
    k_damp : the thesis's "Da", -k_damp (v_i - v_L), in [0, 1);  mode : a formation.FieldMode;
    max_speed : bound of the field's velocity, m/s;  feedback : a Feedback."""

    k_att: float = 5.0
    k_rep: float = 30.0
    k_damp: float = 0.2
    mode: fm.FieldMode = fm.FieldMode.TWO_D
    max_speed: float = 2.0
    feedback: Feedback = Feedback.REFERENCE

    def __post_init__(self):
        for name, v in (("--k-att", self.k_att), ("--pf-max-speed", self.max_speed)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v:g}")
        if not (math.isfinite(self.k_rep) and self.k_rep >= 0):
            raise ValueError("--k-rep must be finite and >= 0")
        if not 0 <= self.k_damp < 1:
            raise ValueError("--k-damp must be in [0, 1)")
        object.__setattr__(self, "mode", choice(fm.FieldMode, self.mode, "--pf-mode"))
        object.__setattr__(self, "feedback", choice(Feedback, self.feedback, "--pf-feedback"))


def field_params(cfg: PotentialConfig, formation) -> fm.PotentialParams:
    """The field's R and d for a formation: the ring's radius and side, or (1, closest slot spacing)."""
    off = formation.shape.offsets_body
    n = len(off)
    if formation.ring:
        radius = float(np.linalg.norm(off[0]))
        spacing = 2 * radius * math.sin(math.pi / n) if n >= 2 else 2 * radius
    else:
        dd = np.linalg.norm(off[:, None] - off[None], axis=2) + np.eye(n) * 1e9
        radius, spacing = 1.0, float(dd.min()) if n > 1 else 1.0
    return fm.PotentialParams(cfg.k_att, cfg.k_rep, cfg.k_damp, radius, spacing, cfg.max_speed, mode=cfg.mode)


class _Field:
    """The field's velocity command for a formation (cached params per assignment)."""

    def __init__(self, cfg: PotentialConfig):
        self.cfg = cfg
        self._formation, self._params = None, None

    def velocity(self, formation, P, V, anchor, vel_anchor, yaw, slots):
        """v_leader + F at positions P (n, 3) m with velocities V (n, 3) m/s, swarm NED; (n, 3) m/s."""
        if formation is not self._formation:
            self._formation, self._params = formation, field_params(self.cfg, formation)
        if not formation.ring:
            return fm.slot_potential_velocity(P, V, slots, vel_anchor, self._params)
        if self.cfg.mode is fm.FieldMode.THREE_D_YAW:
            return fm.potential_velocity(P, V, anchor, vel_anchor, self._params, np.full(len(P), yaw), yaw)
        return fm.potential_velocity(P, V, anchor, vel_anchor, self._params)


class PotentialMeasuredLaw:
    """Method: the field on the measured positions, one setpoint period (`dt` s) ahead."""

    def __init__(self, cfg: PotentialConfig, dt: float):
        self.field, self.dt = _Field(cfg), dt

    def __call__(self, inp: LawInput, targets: Targets | None) -> Targets:
        plan = inp.plan
        vel = self.field.velocity(inp.formation, inp.pos_ned, inp.vel_ned, plan.anchor_ned, plan.vel_ned, plan.yaw,
                                  inp.slots_ned)
        pos = inp.pos_ned + self.dt * vel
        if self.field.cfg.mode is fm.FieldMode.TWO_D:
            pos[:, 2] = plan.anchor_ned[2] if inp.formation.ring else inp.slots_ned[:, 2]
        # the field's own rate of change depends on where the vehicles go next: only the leader's is known
        acc = np.tile(plan.acc_ned, (len(pos), 1))
        return Targets(inp.followers, pos, vel, np.full(len(pos), plan.yaw), acc)


class PotentialReferenceLaw:
    """Method: the field as a path generator, integrated on virtual followers (the targets)."""

    def __init__(self, cfg: PotentialConfig):
        self.field = _Field(cfg)
        # sysid -> [reference position (3,) m, its velocity (3,) m/s, last command m/s, its acceleration m/s^2]
        self._ref: dict = {}
        self._t = None              # sim time the references were last integrated to, s

    def __call__(self, inp: LawInput, targets: Targets | None) -> Targets:
        fol, plan = inp.followers, inp.plan
        for i, s in enumerate(fol):
            if s not in self._ref:
                self._ref[s] = [inp.pos_ned[i].copy(), inp.vel_ned[i].copy(), np.zeros(3), np.zeros(3)]
        P = np.array([self._ref[s][0] for s in fol])
        V = V0 = np.array([self._ref[s][1] for s in fol])
        dt = inp.t - self._t if self._t is not None else 0.0
        if dt > 0 or self._t is None:
            dt = min(dt, MAX_STEP_S)
            nsub = max(1, int(math.ceil(dt / SUBSTEP_S)))
            h = dt / nsub
            anchor, vel_anchor = plan.anchor_ned, plan.vel_ned
            for j in range(nsub):
                # the field sees the anchor where it was at this substep (constant-velocity back-step)
                back = dt - j * h
                vel = self.field.velocity(inp.formation, P, V, anchor - vel_anchor * back, vel_anchor, plan.yaw,
                                          inp.slots_ned - vel_anchor * back)
                if dt > 0:
                    P = P + h * vel
                    V = vel
            # the reference's acceleration over the step (its velocity's change), the setpoint's feed-forward
            acc = (vel - V0) / dt if dt > 0 else np.array([self._ref[s][3] for s in fol])
            for i, s in enumerate(fol):
                self._ref[s] = [P[i], vel[i], vel[i], acc[i]]
            self._t = inp.t
        else:
            vel = np.array([self._ref[s][2] for s in fol])
            acc = np.array([self._ref[s][3] for s in fol])
        return Targets(fol, P.copy(), vel, np.full(len(fol), plan.yaw), acc)
