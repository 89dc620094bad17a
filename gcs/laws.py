"""The formation law stage: the chain of laws a run flies, built from its `LawConfig`.

    geometric:  GeometricLaw  -> ApproachLaw (--approach smooth) -> AvoidLaw
    potential:  PotentialReferenceLaw or PotentialMeasuredLaw     -> AvoidLaw

then, after the chain and for every steered vehicle (the leader too), the hold trim
(gcs.law_trim.HoldTrim, with --trim-gain > 0). A new method: a gcs/law_<name>.py from
gcs/law_template.py, a member of Method and one line in METHODS.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

from .law_approach import ApproachConfig, ApproachKind, ApproachLaw
from .law_avoid import AvoidConfig, AvoidLaw
from .law_geometric import GeometricLaw
from .law_potential import Feedback, PotentialConfig, PotentialMeasuredLaw, PotentialReferenceLaw
from .law_trim import HoldTrim, TrimConfig


class Method(enum.StrEnum):
    """A formation method (--method), each a key of METHODS."""
    GEOMETRIC = "geometric"
    POTENTIAL = "potential"


def _geometric(cfg, dt):
    if cfg.approach.kind is not ApproachKind.SMOOTH:
        return [GeometricLaw()]
    # the glides keep the avoidance's distance from the leader too (lifted over it: gcs.law_approach)
    return [GeometricLaw(), ApproachLaw(replace(cfg.approach, clearance=cfg.avoid.d_safe))]


def _potential(cfg, dt):
    if cfg.potential.feedback is Feedback.MEASURED:
        return [PotentialMeasuredLaw(cfg.potential, dt)]
    return [PotentialReferenceLaw(cfg.potential)]


# --method -> its laws (before avoidance and trim), from (LawConfig, setpoint period s)
METHODS = {Method.GEOMETRIC: _geometric, Method.POTENTIAL: _potential}


@dataclass(frozen=True)
class LawConfig:
    """method : a key of METHODS (a Method, or the name of a method added there), and the settings of
    each law of the chain."""

    method: str = Method.GEOMETRIC
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    potential: PotentialConfig = field(default_factory=PotentialConfig)
    avoid: AvoidConfig = field(default_factory=AvoidConfig)
    trim: TrimConfig = field(default_factory=TrimConfig)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {self.method!r}")


def build_chain(cfg: LawConfig, dt: float) -> list:
    """The laws of a run, in order; dt is the setpoint period, s."""
    return METHODS[cfg.method](cfg, dt) + [AvoidLaw(cfg.avoid)]


def build_trim(cfg: LawConfig) -> HoldTrim | None:
    """The hold trim of a run (None with --trim-gain 0)."""
    return HoldTrim(cfg.trim) if cfg.trim.gain > 0 else None
