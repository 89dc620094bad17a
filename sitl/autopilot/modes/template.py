"""A new flight mode starts here: copy this file, name the class and its number, fill in what it does.

Then add the class to MODE_CLASSES in `modes/__init__.py` (and its name to quadswarm.dialect's
COPTER_MODES if ArduCopter has it) and a fast test beside tests/test_agent_modes.py. Everything
is sim time; a mode sets the core's target (`self.ap.core`), never the reference. Delete the
hooks you do not need: the base class's defaults do nothing.
"""
from __future__ import annotations

from .base import Mode


class Template(Mode):
    number = 255                # ArduCopter's custom_mode number
    name = "TEMPLATE"
    armable = False             # may the vehicle be armed in this mode?

    def __init__(self, ap):
        super().__init__(ap)
        # per-mode state starts here: a fresh object every time the mode is entered

    def refuse_entry(self) -> str:
        return ""               # or why the mode can not be entered now ("Mode X refused: ...")

    def enter(self) -> None:
        core = self.ap.core
        core.hold_at(core.stopping_point(), core.ref_yaw)

    def update(self, dt: float) -> None:
        """Before the core shapes the reference: change phase, move the target."""

    def post(self) -> None:
        """After the physics step: arrivals (core.reached), timers (self.ap.t)."""
