"""LOITER (5): hold position where the vehicle comes to a stop (no pilot sticks here to nudge it)."""
from __future__ import annotations

from quadswarm.dialect import COPTER_MODES

from .base import Mode, hold_where_flying


class Loiter(Mode):
    number = COPTER_MODES["LOITER"]
    name = "LOITER"
    armable = True

    def enter(self) -> None:
        hold_where_flying(self.ap)
