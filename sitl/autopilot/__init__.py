"""The autopilot: ArduCopter's modes, arming, reference shaping, missions, failsafes (`copter.py` first).

Pure logic on sim time. Requests return an `Outcome` (`results.py`); the MAVLink services and
the tests use only what this package exports.
"""
from __future__ import annotations

from quadswarm.dialect import COPTER_MODES

from .copter import FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC, Autopilot
from .mission_items import MissionItem
from .params import PARAM_DEFS, Params
from .results import Outcome, Result, Severity

AUTO, GUIDED, LOITER, RTL, LAND, BRAKE = (COPTER_MODES[n] for n in ("AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE"))

__all__ = ["Autopilot", "Outcome", "Result", "Severity", "MissionItem", "Params", "PARAM_DEFS",
           "FORCE_ARM_MAGIC", "FORCE_DISARM_MAGIC", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE"]
