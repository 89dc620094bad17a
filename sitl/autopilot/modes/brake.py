"""BRAKE (17): stop as fast as the acceleration limits allow and hold there (MAVSDK's hold)."""
from __future__ import annotations

from quadswarm.dialect import COPTER_MODES

from .base import Mode, hold_where_flying


class Brake(Mode):
    number = COPTER_MODES["BRAKE"]
    name = "BRAKE"
    armable = True

    def enter(self) -> None:
        hold_where_flying(self.ap)
