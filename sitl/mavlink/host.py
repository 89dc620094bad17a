"""What a MAVLink service sees of the vehicle: the one narrow interface.

    host.state       the VehicleState snapshot (sitl/state.py): read it, never write it
    host.autopilot   requests to the autopilot; each returns an Outcome (autopilot/results.py)
    host.params      the parameter table, to read (set through host.set_param)
    host.mav         the pymavlink encoder: host.mav.<message>_send(...) goes to every peer
    host.statustext(severity, text), host.set_param(name, value) -> Outcome,
    host.defer(fn)   run fn after the message being handled is done (a reply after its ACK),
                     when the snapshot's status already shows what the message changed

`host.autopilot` exposes the autopilot's request methods (REQUESTS) and nothing else, so a
service can not reach into the autopilot's internals even by accident.
"""
from __future__ import annotations

from collections.abc import Callable

REQUESTS = ("arm", "disarm", "set_mode", "takeoff", "set_guided_target", "set_heading", "change_speed",
            "set_mission", "mission_items", "set_mission_current", "gcs_heartbeat",
            "pop_messages", "pop_mission_events")


class Requests:
    """The autopilot's request methods, bound; nothing else of it."""
    __slots__ = REQUESTS

    def __init__(self, ap):
        for name in REQUESTS:
            setattr(self, name, getattr(ap, name))


class Host:
    def __init__(self, mav, state, ap, params, set_param: Callable):
        self.mav = mav
        self.state = state
        self.autopilot = Requests(ap)
        self.params = params
        self.set_param = set_param
        self._deferred: list[Callable[[], None]] = []

    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(int(severity), text.encode("ascii", "replace")[:50])

    def defer(self, fn: Callable[[], None]) -> None:
        self._deferred.append(fn)

    def run_deferred(self) -> None:
        while self._deferred:
            self._deferred.pop(0)()
