"""One run of the formation service as data: `Config` gathers each stage's own config (each
validates itself), `RunConfig` how long and how the loop runs. gcs.flags builds a Config from the
command line; gcs.service.FormationService flies one."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .bringup import BringupConfig
from .hub import LinkConfig
from .laws import LawConfig
from .membership import MembershipConfig
from .plan import PlanConfig
from .report import ReportConfig
from .setpoints import OutputConfig
from .slots import ShapeConfig


@dataclass(frozen=True)
class RunConfig:
    """duration : sim s after the start (None: until the plan ends; 0: forever)
    max_wall : give up after this many wall s (None: never)
    pass_gap : wall s between the loop's wake-ups, at most;  quiet : print nothing
    view : (host, port) to serve the live view on (gcs.view), or None
    lockstep : the swarm's board file to step on (gcs.lockstep), or None"""

    duration: float | None = None
    max_wall: float | None = None
    pass_gap: float = 0.005
    quiet: bool = False
    view: tuple | None = None
    lockstep: str | None = None

    def __post_init__(self):
        for name, v in (("--duration", self.duration), ("--max-wall", self.max_wall)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0")
        if not (math.isfinite(self.pass_gap) and self.pass_gap > 0):
            raise ValueError("pass_gap must be > 0")


@dataclass(frozen=True)
class Config:
    """One run of the service: each stage's own config (each validates itself)."""

    links: LinkConfig
    bringup: BringupConfig = field(default_factory=BringupConfig)
    membership: MembershipConfig = field(default_factory=MembershipConfig)
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    law: LawConfig = field(default_factory=LawConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self):
        # the shape as the expected followers will fly it, against the avoidance distance
        n = max(1, (self.bringup.expect or self.links.addressed) - 1)
        self.shape.check(n, self.law.avoid.d_safe)
