"""Observers of the service loop: what watches each pass without steering anything.

An observer is told when the formation starts, after every pass (with that pass's sim time
and fleet snapshot, and the service, whose public state it may read: plan, formation,
setpoints, t0), and when the run ends, before the report. The run record (gcs.record.
Recorder) and a mission's progress (gcs.mission_plan.MissionPlan) are observers; so can be a
benchmark's timer or a live display (pass them to FormationService(observers=...)).
"""
from __future__ import annotations


class Observer:
    """No-op base: override what you need."""

    def start(self, svc) -> None:
        """The formation started at sim time svc.t0."""

    def tick(self, t: float, fleet, svc) -> None:
        """A pass of the loop at sim time t (s), on the frozen `fleet` snapshot."""

    def finish(self, svc) -> None:
        """The run ended; the report is next."""
