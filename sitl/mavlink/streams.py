"""What goes out unasked: telemetry streams at their rates, and HEARTBEAT / HOME_POSITION on a change.

Rates are per agent (all peers share them) and settable by SET_MESSAGE_INTERVAL 511 (per message)
and REQUEST_DATA_STREAM (ArduPilot's stream groups); REQUEST_MESSAGE 512, GET_HOME_POSITION 410
and REQUEST_AUTOPILOT_CAPABILITIES 520 send one message after their ACK. All times are sim time:
at ``--speedup 20`` a 10 Hz stream is 10 messages per simulated second, 200 per wall second. A
stream can not run faster than the agent wakes (one message per wake-up at most).

A mode or arming change goes out as a HEARTBEAT at once (ground stations wait for it to confirm
a command), a new home as HOME_POSITION.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

from ..autopilot import Outcome
from . import telemetry as T
from .command import Command
from .link_service import LinkService
from .registry import To

# default interval (sim s; 0 = off) of every streamable message
DEFAULT_INTERVALS = {
    T.HEARTBEAT: 1.0,
    T.SYS_STATUS: 1.0,
    T.EXTENDED_SYS_STATE: 1.0,
    T.GPS_RAW_INT: 1.0,
    T.MISSION_CURRENT: 1.0,
    T.ATTITUDE: 0.1,
    T.LOCAL_POSITION_NED: 0.25,
    T.GLOBAL_POSITION_INT: 0.25,
    T.VFR_HUD: 0.25,
    T.BATTERY_STATUS: 1.0,
    T.SYSTEM_TIME: 1.0,
    T.HOME_POSITION: 5.0,
    T.GPS_GLOBAL_ORIGIN: 5.0,
}

# REQUEST_DATA_STREAM groups (ArduPilot's MAV_DATA_STREAM assignment)
STREAM_GROUPS = {
    1: (),                                                                   # RAW_SENSORS
    2: (T.SYS_STATUS, T.EXTENDED_SYS_STATE, T.GPS_RAW_INT, T.MISSION_CURRENT),  # EXTENDED_STATUS
    3: (), 4: (),                                                            # RC_CHANNELS, RAW_CONTROLLER
    6: (T.GLOBAL_POSITION_INT, T.LOCAL_POSITION_NED),                        # POSITION
    10: (T.ATTITUDE,),                                                       # EXTRA1
    11: (T.VFR_HUD,),                                                        # EXTRA2
    12: (T.SYSTEM_TIME, T.BATTERY_STATUS, T.HOME_POSITION, T.GPS_GLOBAL_ORIGIN),  # EXTRA3
}
STREAM_GROUPS[0] = tuple(m for g in STREAM_GROUPS.values() for m in g)


class StreamService(LinkService):
    def __init__(self, host, min_interval: float):
        super().__init__(host)
        self.min_interval = min_interval      # sim s: one wake-up
        self.interval = dict(DEFAULT_INTERVALS)
        self.next_due = {m: 0.0 for m in self.interval}
        self._next_any = 0.0
        self._announced = self._status()

    def register(self, reg) -> None:
        reg.on_message("REQUEST_DATA_STREAM", self.on_request_data_stream, to=To.SYSTEM)
        reg.on_command(M.MAV_CMD_SET_MESSAGE_INTERVAL, self.set_message_interval)
        reg.on_command(M.MAV_CMD_REQUEST_MESSAGE, self.request_message)
        reg.on_command(M.MAV_CMD_GET_HOME_POSITION, self.get_home_position)
        reg.on_command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self.request_capabilities)

    def send(self, msgid: int) -> None:
        T.BUILDERS[msgid](self.host.mav, self.host.state)

    # -- what goes out on its own
    def tick(self) -> None:
        self.settle()
        now = self.host.state.t
        if now < self._next_any:
            return
        nxt = math.inf
        mav, st = self.host.mav, self.host.state
        for msgid, iv in self.interval.items():
            if iv <= 0.0:
                continue
            due = self.next_due[msgid]
            if now >= due:
                T.BUILDERS[msgid](mav, st)
                due += iv
                if due <= now:
                    due = now + iv
                self.next_due[msgid] = due
            if due < nxt:
                nxt = due
        self._next_any = nxt

    def _status(self):
        st = self.host.state
        return st.armed, st.mode, st.home_ned

    def settle(self) -> None:
        now = self._status()
        if now != self._announced:
            if now[:2] != self._announced[:2]:
                self.send(T.HEARTBEAT)
            if now[2] != self._announced[2]:
                self.send(T.HOME_POSITION)
            self._announced = now

    def fastest_interval(self) -> float:
        """The shortest enabled stream interval, sim s (inf: none)."""
        return min((iv for iv in self.interval.values() if iv > 0), default=math.inf)

    # -- rates
    def set_interval(self, msgid: int, interval_s: float) -> bool:
        """interval_s < 0: off, 0: default, > 0: that interval (clamped to the wake period)."""
        if msgid not in DEFAULT_INTERVALS:
            return False
        if interval_s < 0:
            iv = 0.0
        elif interval_s == 0:
            iv = DEFAULT_INTERVALS[msgid]
        else:
            iv = max(interval_s, self.min_interval)
        self.interval[msgid] = iv
        self.next_due[msgid] = self.host.state.t
        self._next_any = 0.0
        return True

    def on_request_data_stream(self, msg) -> None:
        group = STREAM_GROUPS.get(msg.req_stream_id)
        if group is None:
            return
        rate, start = msg.req_message_rate, bool(msg.start_stop)
        for msgid in group:
            self.set_interval(msgid, 1.0 / rate if (start and rate > 0) else -1.0)

    def set_message_interval(self, c: Command) -> Outcome:
        msgid = c.integer(0, 0, 2**24 - 1, "message id")
        us = c.number(1, -1, 1e10, "interval")
        if not self.set_interval(msgid, -1.0 if us < 0 else us / 1e6):
            return Outcome.denied(f"SET_MESSAGE_INTERVAL: {msgid} not streamable")
        return Outcome.accepted()

    def request_message(self, c: Command) -> Outcome:
        msgid = c.integer(0, 0, 2**24 - 1, "message id")
        if msgid not in T.BUILDERS:
            return Outcome.denied(f"REQUEST_MESSAGE: {msgid} not available")
        self.host.defer(lambda: self.send(msgid))
        return Outcome.accepted()

    def get_home_position(self, c: Command) -> Outcome:
        self.host.defer(lambda: self.send(T.HOME_POSITION))
        return Outcome.accepted()

    def request_capabilities(self, c: Command) -> Outcome:
        if c.number(0, what="param1") >= 1:
            self.host.defer(lambda: self.send(T.AUTOPILOT_VERSION))
        return Outcome.accepted()
