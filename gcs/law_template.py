"""Template of a formation method: copy this file to gcs/law_<name>.py and fill it in.

A method is a callable `law(inp, targets) -> Targets` (gcs.law): it reads one tick's input,
`inp` (a gcs.law.LawInput: sim time t, the frozen fleet snapshot, the leader plan sample,
the slot assignment, and the followers' positions, velocities and slots as arrays), and
returns each follower's target position, velocity and acceleration feed-forward (the target's
first and second time derivatives; leave acceleration out and it is zero) and yaw. A method ignores
`targets` (it is the first of the chain); avoidance, then the hold trim, are applied after it.

To make it selectable as `--method <name>`, add one line to gcs.laws.METHODS. Give it a
frozen config dataclass that validates itself in __post_init__ (raise ValueError with a
one-line reason naming the flag: the command line turns it into exit code 2), and test it
on a synthetic LawInput (tests/test_gcs_laws.py shows how) — no sockets needed.

Rules the service relies on:
- frames and units: swarm NED, m, m/s, rad; arrays (n, 3) with rows as `inp.followers`;
- sim time only: read `inp.t`, never the wall clock; never touch a link or a socket;
- do not modify the input arrays (they are read-only); return new ones;
- state kept between ticks (an integrator) is keyed by follower sysid: followers come and go,
  and a new `inp.formation` object means a new slot assignment.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .law import LawInput, Targets


@dataclass(frozen=True)
class TemplateConfig:
    """gain : 1/s, how fast a follower's target closes on its slot."""

    gain: float = 1.0

    def __post_init__(self):
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"--template-gain must be > 0, got {self.gain:g}")


class TemplateLaw:
    """Example: targets one step of a first-order approach to the slots, plus the plan's velocity."""

    def __init__(self, cfg: TemplateConfig, dt: float):
        self.cfg, self.dt = cfg, dt

    def __call__(self, inp: LawInput, targets: Targets | None) -> Targets:
        n = len(inp.followers)
        error = inp.slots_ned - inp.pos_ned
        vel = np.tile(inp.plan.vel_ned, (n, 1)) + self.cfg.gain * error
        pos = inp.pos_ned + self.dt * vel
        acc = np.tile(inp.plan.acc_ned, (n, 1))          # the part of d(vel)/dt that is known ahead
        return Targets(inp.followers, pos, vel, np.full(n, inp.plan.yaw), acc)
