"""Failsafes: what the autopilot does on its own when something it relies on goes away.

The GCS failsafe (FS_GCS_*, ArduCopter's numbers): a ground station seen once and then silent for
FS_GCS_TIMEOUT s of sim time makes the vehicle RTL (1), LAND (5), or BRAKE (7); on the ground it
disarms; a landing already under way goes on. Its HEARTBEAT coming back clears it (the mode stays:
the ground station takes the vehicle back). Off by default (FS_GCS_ENABLE 0, as ArduCopter ships):
a ground station that heartbeats on wall time is seconds of sim time apart at a high speedup
(quadswarm's gcs heartbeats at 1 Hz of sim time).

Action 7 is ArduCopter's set_mode_brake_or_land_with_pause: BRAKE (LAND only where BRAKE cannot be
entered, without a position; this vehicle always has one). ArduCopter then holds in BRAKE for good;
quadswarm adds FS_GCS_HOLD, the sim s after which the braked vehicle lands (0: hold for good, as
ArduCopter), so a swarm whose ground station is gone does not hover until its batteries are flat.

A failsafe is an object with `active` and `check()` (called after every physics step); the
autopilot keeps them in `Autopilot.failsafes`, so a battery or neighbour-link failsafe is a sibling.
"""
from __future__ import annotations

from quadswarm.dialect import COPTER_MODES

from .results import Severity

RTL, LAND, BRAKE = COPTER_MODES["RTL"], COPTER_MODES["LAND"], COPTER_MODES["BRAKE"]
ACTION_RTL, ACTION_BRAKE_LAND = 1, 7      # FS_GCS_ENABLE; any other action lands


class GcsFailsafe:
    def __init__(self, ap):
        self.ap = ap
        self.seen = False           # a ground station has been heard at all
        self.last_t = 0.0           # sim time of its last HEARTBEAT
        self.active = False
        self._land_at = None        # action 7: sim time the BRAKE hold ends in LAND (None: it does not)

    def heartbeat(self) -> None:
        ap = self.ap
        self.seen = True
        self.last_t = ap.t
        if self.active:
            self.active = False
            self._land_at = None
            ap.say("GCS Failsafe Cleared", Severity.NOTICE)

    def check(self) -> None:
        ap = self.ap
        p = ap.params
        action = int(p["FS_GCS_ENABLE"])
        if self.active:
            if self._land_at is not None and ap.t >= self._land_at:
                self._land_at = None
                if ap.mode.number == BRAKE:
                    ap.set_mode(LAND)
            return
        if action == 0 or not self.seen or not ap.armed:
            return
        if ap.t - self.last_t < p["FS_GCS_TIMEOUT"]:
            return
        self.active = True
        if not ap.flying:
            ap.say("GCS Failsafe: disarming", Severity.CRITICAL)
            ap.disarm(reason="GCS failsafe")
            return
        if ap.mode.number == LAND:
            ap.say("GCS Failsafe: continuing LAND", Severity.CRITICAL)
            return
        if action == ACTION_RTL:
            ap.say("GCS Failsafe: RTL", Severity.CRITICAL)
            ap.set_mode(RTL)
        elif action == ACTION_BRAKE_LAND:
            hold = p["FS_GCS_HOLD"]
            ap.say("GCS Failsafe: BRAKE" + (f", LAND in {hold:.0f} s" if hold > 0 else ""), Severity.CRITICAL)
            ap.set_mode(BRAKE)
            self._land_at = ap.t + hold if hold > 0 else None
        else:
            ap.say("GCS Failsafe: LAND", Severity.CRITICAL)
            ap.set_mode(LAND)
