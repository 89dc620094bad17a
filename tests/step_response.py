"""The GUIDED step response, measured the same way on the in-process autopilot, on an agent process
and on a real ArduCopter SITL (tests/test_agent_steps.py, tests/bench_peer.py).

The experiment (issue 10): hover at 3 m, then one GUIDED setpoint (1 m north, 2 m east of the hover
point, position only) or a velocity command of (1, 2) m/s; from the first setpoint, on sim time:

- settling: the first time after which the horizontal error (to the target position, or to the
  commanded velocity) stays inside 2 % of the step's size (|(1, 2)| = 2.236: 4.5 cm, 4.5 cm/s);
- overshoot: the largest travel past the target along the step direction, share of the step;
- peak tilt (deg) and the largest altitude deviation from the hover height (m).

`StepRecorder` turns samples into those figures; `fly_step_in_process` flies it on the autopilot in
this process; `MavVehicle` flies it over MAVLink (pymavlink) on anything ArduCopter-like.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

STEP_NE = (1.0, 2.0)          # m, or m/s for the velocity step
HOVER_ALT = 3.0               # m
BAND = 0.02                   # settling band, share of the step
TARGETS = {"settle_s": 3.0, "overshoot": 0.02, "tilt_deg": 20.0, "alt_dev_m": 0.05}


@dataclass(frozen=True)
class StepFigures:
    settle_s: float           # nan: never settled within the record
    overshoot: float          # share of the step
    tilt_deg: float
    alt_dev_m: float

    def failures(self, targets=TARGETS) -> list[str]:
        """What misses issue 10's targets (empty: all met)."""
        out = []
        if not self.settle_s <= targets["settle_s"]:
            out.append(f"settle {self.settle_s:.2f} s > {targets['settle_s']} s")
        if not self.overshoot <= targets["overshoot"]:
            out.append(f"overshoot {100 * self.overshoot:.2f} % > {100 * targets['overshoot']:.0f} %")
        if not self.tilt_deg <= targets["tilt_deg"]:
            out.append(f"tilt {self.tilt_deg:.1f} deg > {targets['tilt_deg']} deg")
        if not self.alt_dev_m <= targets["alt_dev_m"]:
            out.append(f"altitude deviation {100 * self.alt_dev_m:.1f} cm > {100 * targets['alt_dev_m']:.0f} cm")
        return out

    def row(self) -> str:
        return (f"settle {self.settle_s:5.2f} s, overshoot {100 * self.overshoot:5.2f} %, "
                f"tilt {self.tilt_deg:5.1f} deg, altitude {100 * self.alt_dev_m:4.1f} cm")


class StepRecorder:
    """Samples of a step, times from the first setpoint (sim s).

    kind "position": the target is start + step (m); "velocity": the command is step (m/s)."""

    def __init__(self, kind: str, start_ne, step_ne=STEP_NE, hover_d: float = -HOVER_ALT):
        assert kind in ("position", "velocity")
        self.kind = kind
        self.start = (float(start_ne[0]), float(start_ne[1]))
        self.step = (float(step_ne[0]), float(step_ne[1]))
        self.hover_d = hover_d
        self.pos: list[tuple[float, float, float, float]] = []     # (t, n, e, d)
        self.vel: list[tuple[float, float, float]] = []            # (t, vn, ve)
        self.tilt: list[tuple[float, float]] = []                  # (t, rad)

    def add_position(self, t, pos_ned, vel_ned=None) -> None:
        self.pos.append((t, pos_ned[0], pos_ned[1], pos_ned[2]))
        if vel_ned is not None:
            self.vel.append((t, vel_ned[0], vel_ned[1]))

    def add_attitude(self, t, roll, pitch) -> None:
        self.tilt.append((t, math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))))

    def figures(self) -> StepFigures:
        size = math.hypot(*self.step)
        ux, uy = self.step[0] / size, self.step[1] / size
        if self.kind == "position":
            tn, te = self.start[0] + self.step[0], self.start[1] + self.step[1]
            series = [(t, math.hypot(n - tn, e - te), (n - self.start[0]) * ux + (e - self.start[1]) * uy)
                      for t, n, e, _ in self.pos]
        else:
            series = [(t, math.hypot(vn - self.step[0], ve - self.step[1]), vn * ux + ve * uy) for t, vn, ve in self.vel]
        settle = math.nan
        if series and series[-1][1] <= BAND * size:
            settle = 0.0
            for i in range(len(series) - 1, -1, -1):
                if series[i][1] > BAND * size:
                    settle = series[i + 1][0]
                    break
        overshoot = max(0.0, max((s[2] for s in series), default=0.0) - size) / size
        tilt = math.degrees(max((x for _, x in self.tilt), default=0.0))
        alt = max((abs(d - self.hover_d) for _, _, _, d in self.pos), default=0.0)
        return StepFigures(settle, overshoot, tilt, alt)


def fly_step_in_process(kind: str = "position", dt: float = 0.04, record_s: float = 8.0, step_ne=STEP_NE,
                        **params) -> StepFigures:
    """The step on the autopilot and vehicle model in this process (no sockets), wake-ups of dt s."""
    from quadswarm.sitl.autopilot import Autopilot, Params
    from quadswarm.sitl.state import LandedState
    from quadswarm.sitl.vehicle import Vehicle
    p = Params()
    p.set("GUID_TIMEOUT", 60)
    for k, v in params.items():
        assert p.set(k, v).ok, k
    ap = Autopilot(Vehicle(), p)
    v = ap.vehicle

    def wake():
        ap.update(dt)
        v.advance(dt)
        ap.post()
    assert ap.arm().ok and ap.takeoff(HOVER_ALT).ok
    while not (ap.landed_state == LandedState.IN_AIR and abs(v.pos_ned[2] + HOVER_ALT) < 0.02):
        wake()
        assert v.t < 60, "takeoff"
    for _ in range(int(round(5.0 / dt))):
        wake()
    here = v.pos_ned
    rec = StepRecorder(kind, here[:2], step_ne, hover_d=here[2])
    if kind == "position":
        assert ap.set_guided_target(pos_ned=(here[0] + step_ne[0], here[1] + step_ne[1], here[2])).ok
    else:
        assert ap.set_guided_target(vel_ned=(step_ne[0], step_ne[1], 0.0)).ok
    t0 = v.t
    while v.t - t0 < record_s - 1e-9:
        wake()
        rec.add_position(v.t - t0, v.pos_ned, v.vel_ned)
        roll, pitch, _ = v.euler
        rec.add_attitude(v.t - t0, roll, pitch)
    return rec.figures()


# ----------------------------------------------------------------------------- over MAVLink
class MavVehicle:
    """A pymavlink ground station on one ArduCopter-like vehicle (a quadswarm agent or ArduCopter SITL).

    url: "udpout:127.0.0.1:P" (a quadswarm agent listens there) or "udpin:127.0.0.1:P" (ArduCopter
    sends there with --serial0 udpclient)."""

    def __init__(self, url: str, sysid: int = 1):
        from pymavlink import mavutil
        self.M = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
        self.sysid = sysid
        self.t_boot = 0.0            # latest time_boot_ms seen, s
        self.last = {}
        self.texts: list[str] = []
        self._hb_wall = 0.0
        self.on_message = None       # callback(msg) for every message of this vehicle

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._hb_wall >= 0.5:
            self._hb_wall = now
            self.conn.mav.heartbeat_send(self.M.MAV_TYPE_GCS, self.M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def pump(self, timeout: float = 0.05):
        """Receive one message of this vehicle (or None)."""
        self.heartbeat()
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is None or m.get_srcSystem() != self.sysid or m.get_type() == "BAD_DATA":
            return None
        t = m.get_type()
        self.last[t] = m
        if hasattr(m, "time_boot_ms"):
            self.t_boot = max(self.t_boot, m.time_boot_ms / 1000.0)
        if t == "STATUSTEXT":
            self.texts.append(m.text)
        if self.on_message is not None:
            self.on_message(m)
        return m

    def wait(self, pred, wall_timeout: float, what: str):
        deadline = time.monotonic() + wall_timeout
        while time.monotonic() < deadline:
            self.pump()
            if pred(self):
                return
        raise AssertionError(f"timed out: {what} (last texts: {self.texts[-5:]})")

    def wait_sim(self, seconds: float, wall_timeout: float = 120.0) -> None:
        end = self.t_boot + seconds
        self.wait(lambda s: s.t_boot >= end, wall_timeout, f"{seconds} s of sim time")

    def command(self, cmd: int, *p: float, wall_timeout: float = 5.0):
        params = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *params)
        deadline = time.monotonic() + wall_timeout
        while time.monotonic() < deadline:
            m = self.pump()
            if m is not None and m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m.result
        return None

    def set_interval(self, msg_id: int, hz: float) -> None:
        self.command(self.M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def armable(self) -> bool:
        st = self.last.get("SYS_STATUS")
        bit = self.M.MAV_SYS_STATUS_PREARM_CHECK
        return st is not None and bool(st.onboard_control_sensors_health & bit)

    def position(self):
        m = self.last.get("LOCAL_POSITION_NED")
        return None if m is None else (m.x, m.y, m.z)

    def hover_at(self, alt: float = HOVER_ALT, wall_timeout: float = 180.0) -> tuple:
        """GUIDED, armed, up to alt m, settled; returns the hover position (LOCAL_NED)."""
        M = self.M
        self.wait(lambda s: "HEARTBEAT" in s.last, 30, "heartbeat")
        for msg_id in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE):
            self.set_interval(msg_id, 25.0)
        self.set_interval(M.MAVLINK_MSG_ID_SYS_STATUS, 2.0)
        self.wait(lambda s: s.armable(), wall_timeout, "pre-arm checks (SYS_STATUS)")
        assert self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == 0, "GUIDED"
        deadline = time.monotonic() + wall_timeout
        while self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:     # its EKF may still want a moment
            assert time.monotonic() < deadline, f"arming refused: {self.texts[-5:]}"
            self.wait_sim(1.0)
        assert self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0, "takeoff"
        self.wait(lambda s: s.position() is not None and abs(s.position()[2] + alt) < 0.1, wall_timeout, "climb")
        self.wait_sim(6.0)
        return self.position()

    def fly_step(self, kind: str = "position", record_s: float = 10.0, wall_timeout: float = 180.0,
                 sign: float = 1.0) -> StepFigures:
        """From the hover, the step (sign -1: the same step back); figures on the vehicle's own clock
        (time_boot_ms)."""
        M = self.M
        here = self.position()
        step = (sign * STEP_NE[0], sign * STEP_NE[1])
        rec = StepRecorder(kind, here[:2], step, hover_d=here[2])
        t0 = None

        def note(m):
            if t0 is None:
                return
            t = m.get_type()
            if t == "LOCAL_POSITION_NED":
                rec.add_position(m.time_boot_ms / 1000.0 - t0, (m.x, m.y, m.z), (m.vx, m.vy, m.vz))
            elif t == "ATTITUDE":
                rec.add_attitude(m.time_boot_ms / 1000.0 - t0, m.roll, m.pitch)
        self.on_message = note
        if kind == "position":
            mask = 0b0000_1111_1111_1000          # position only (ignore velocity, acceleration, yaw, yaw rate)
            args = (here[0] + step[0], here[1] + step[1], here[2], 0, 0, 0)
        else:
            mask = 0b0000_1111_1100_0111          # velocity only
            args = (0, 0, 0, step[0], step[1], 0)
        t0 = self.t_boot

        def send():
            self.conn.mav.set_position_target_local_ned_send(0, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, mask, *args,
                                                             0, 0, 0, 0, 0)
        send()
        next_send = time.monotonic() + 0.05
        deadline = time.monotonic() + wall_timeout
        while self.t_boot - t0 < record_s:
            assert time.monotonic() < deadline, "step record"
            self.pump()
            if kind == "velocity" and time.monotonic() >= next_send:   # a velocity command is a stream
                send()
                next_send += 0.05
        self.on_message = None
        if kind == "velocity":                   # stop: hold where it is
            self.conn.mav.set_position_target_local_ned_send(0, self.sysid, 1, M.MAV_FRAME_LOCAL_NED,
                                                             0b0000_1111_1100_0111, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        return rec.figures()
