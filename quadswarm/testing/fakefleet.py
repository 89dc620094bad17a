"""`FakeFleet`: a stand-in fleet of MAVLink vehicles, for testing a ground station fast and by the hundred.

    from quadswarm.testing import FakeFleet

    with FakeFleet(count=4, base_port=free_port_block(4), speedup=10).start() as fleet:
        ...                     # the ground station under test talks MAVLink to 127.0.0.1:base_port + K - 1
        fleet.pos[k], fleet.mode[k], fleet.armed[k]     # ground truth of vehicle sysid0 + k (swarm NED, m)
        fleet.silent.add(k)     # vehicle k neither answers nor streams (a lost link) until discarded

One process (or thread) hosts every vehicle, vectorised, over real UDP sockets: vehicle K listens on
base_port + K - 1 and answers whoever sends it a datagram, so the ground station runs the code path it
runs against real vehicles, at a fraction of their cost (100 vehicles on two cores).

What it simulates: each vehicle is a point mass whose acceleration tracks the GUIDED setpoint (position,
velocity and acceleration feed-forward of SET_POSITION_TARGET_LOCAL_NED, its type_mask honoured) as a
critically damped second-order loop (`wn` 1/s), standing on its ground until it takes off; the
subset of the ArduCopter personality a formation service uses: COMMAND_LONG DO_SET_MODE, ARM_DISARM,
NAV_TAKEOFF (GUIDED and armed) and SET_MESSAGE_INTERVAL, each acknowledged (anything else UNSUPPORTED);
HEARTBEAT (ArduPilot, or PX4 with `autopilot=12`), GPS_GLOBAL_ORIGIN, SYS_STATUS, VFR_HUD, SYSTEM_TIME,
ATTITUDE and LOCAL_POSITION_NED at the agent's default rates, each vehicle at its own phase,
GLOBAL_POSITION_INT on request (its origin plus its local position, in its autopilot's geodesy), all on
sim time (`speedup` sim s per wall s, time_boot_ms from 0).

What it does not: the quadrotor's dynamics, attitude, battery or failsafes (that is `quadswarm agent`,
`Swarm`); flight modes other than GUIDED are accepted and reported but not flown (a vehicle put in LAND
or RTL holds its last setpoint; one disarmed in the air stays there); no PARAM, mission, COMMAND_INT,
TIMESYNC or signing; no Zenoh states, neighbours or on-board avoidance; no lockstep.

    python -m quadswarm.testing.fakefleet --count 100 --base-port 15560 [--speedup S] [--grid M] [--duration S]
"""
from __future__ import annotations

import argparse
import math
import select
import socket
import sys
import threading
import time

import numpy as np

from quadswarm.dialect import mavlink
from quadswarm.geodesy import DEFAULT_ORIGIN, for_autopilot
from quadswarm.ports import STAND_IN_BASE_PORT


class FakeFleet:
    """`count` point-mass vehicles, sysid sysid0.. on base_port + sysid - 1; `autopilot` is the HEARTBEAT
    autopilot they announce (3 ArduPilot, 12 PX4), and their GLOBAL_POSITION_INT is their origin plus
    their local position in that autopilot's geodesy (quadswarm.geodesy.for_autopilot).

    starts: (count, 3) NED start positions (each one's ground height is its D); origins: each vehicle's
    GPS_GLOBAL_ORIGIN (default: one shared origin). Row k of pos, vel, mode, armed, flying is vehicle
    sysid0 + k; a test may read them, or change them (a vehicle rebooted on the ground), between passes.
    `run` flies in the calling thread; `start` in a thread of its own, until `close` (or the with block)."""

    def __init__(self, count, base_port=STAND_IN_BASE_PORT, speedup=1.0, starts=None, origins=None, wn=2.0,
                 host="127.0.0.1", sysid0=1, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
        self.n = count
        self.speedup = float(speedup)
        self.wn = wn
        self.pos = np.zeros((count, 3)) if starts is None else np.array(starts, dtype=float)
        self.ground = self.pos[:, 2].copy()
        self.vel = np.zeros((count, 3))
        self.sp_pos = self.pos.copy()
        self.sp_vel = np.zeros((count, 3))
        self.sp_acc = np.zeros((count, 3))
        self.yaw = np.zeros(count)
        self.sp_yaw = np.zeros(count)
        self.mode = np.full(count, 5)    # LOITER
        self.armed = np.zeros(count, bool)
        self.flying = np.zeros(count, bool)
        self.origins = origins or [DEFAULT_ORIGIN] * count
        self.autopilot = int(autopilot)
        self.geodesy = for_autopilot(self.autopilot)
        self.socks, self.peers, self.mavs = [], [], []
        self.sysids = [sysid0 + k for k in range(count)]
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, base_port + self.sysids[k] - 1))
            s.setblocking(False)
            self.socks.append(s)
            self.peers.append(set())
            m = mavlink.MAVLink(None, srcSystem=self.sysids[k], srcComponent=1)
            self.mavs.append(m)
        self._idx = {s.fileno(): k for k, s in enumerate(self.socks)}
        self.parsers = [mavlink.MAVLink(None, srcSystem=255) for _ in range(count)]
        # the agent's default streams that the GCS does not ask for, so the GCS parses a realistic load
        self.interval = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
                         mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0, mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.25,
                         mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.1,
                         mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25}
        self.intervals = [dict(self.interval) for _ in range(count)]
        # each vehicle's streams run at their own phase, as independent agents' do
        rng = np.random.default_rng(sysid0)
        self.phase = rng.uniform(0.0, 0.05, count)
        self.next_due = [dict() for _ in range(count)]
        self.t_sim = 0.0
        self.setpoints = 0
        self.stop = False        # set: run returns at its next step, for good
        self._thread = None
        self.silent = set()      # vehicle indices that neither answer nor stream (a lost link)

    def _send(self, k, msg):
        buf = msg.pack(self.mavs[k])
        for p in self.peers[k]:
            try:
                self.socks[k].sendto(buf, p)
            except OSError:
                pass

    def _ack(self, k, cmd, result):
        self._send(k, self.mavs[k].command_ack_encode(cmd, result))

    def _handle(self, k, m):
        t = m.get_type()
        if t == "COMMAND_LONG":
            c = m.command
            if c == mavlink.MAV_CMD_DO_SET_MODE:
                mode = int(m.param2)
                ok = mode in (3, 4, 5, 6, 9, 17)
                if ok:
                    self.mode[k] = mode
                self._ack(k, c, 0 if ok else 2)
            elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed[k] = m.param1 > 0.5
                self._ack(k, c, 0)
            elif c == mavlink.MAV_CMD_NAV_TAKEOFF:
                if self.armed[k] and self.mode[k] == 4:
                    self.sp_pos[k] = self.pos[k]
                    self.sp_pos[k, 2] = self.ground[k] - m.param7
                    self.sp_vel[k] = 0
                    self.sp_acc[k] = 0
                    self.flying[k] = True
                    self._ack(k, c, 0)
                else:
                    self._ack(k, c, 4)
            elif c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                us = m.param2
                self.intervals[k][int(m.param1)] = (us / 1e6) if us > 0 else None
                self._ack(k, c, 0)
            else:
                self._ack(k, c, 3)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self.mode[k] == 4 and self.armed[k]:
                mask = m.type_mask
                if not mask & 7:
                    self.sp_pos[k] = (m.x, m.y, m.z)
                self.sp_vel[k] = (0, 0, 0) if mask & 56 else (m.vx, m.vy, m.vz)
                self.sp_acc[k] = (0, 0, 0) if mask & 448 else (m.afx, m.afy, m.afz)
                if not mask & 1024:
                    self.sp_yaw[k] = m.yaw
                self.flying[k] = True
                self.setpoints += 1

    def _stream(self, k, tb):
        for mid, per in self.intervals[k].items():
            if per is None:
                continue
            due = self.next_due[k].get(mid, self.phase[k])
            if self.t_sim + 1e-9 < due:
                continue
            self.next_due[k][mid] = max(due + per, self.t_sim)
            mv = self.mavs[k]
            if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed[k] else 0)
                msg = mv.heartbeat_encode(2, self.autopilot, base, int(self.mode[k]), 4 if self.armed[k] else 3)
            elif mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                p, v = self.pos[k], self.vel[k]
                msg = mv.local_position_ned_encode(tb, *p, *v)
            elif mid == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
                o = self.origins[k]
                msg = mv.gps_global_origin_encode(int(round(o.lat * 1e7)), int(round(o.lon * 1e7)), int(round(o.alt * 1e3)))
            elif mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                g = self.geodesy.to_geodetic(self.pos[k], self.origins[k])
                msg = mv.global_position_int_encode(tb, round(g.lat * 1e7), round(g.lon * 1e7), round(g.alt * 1e3),
                                                    int(-self.pos[k, 2] * 1e3), 0, 0, 0, 65535)
            elif mid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
                msg = mv.sys_status_encode(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0)
            elif mid == mavlink.MAVLINK_MSG_ID_VFR_HUD:
                msg = mv.vfr_hud_encode(0.0, 0.0, 0, 50, float(-self.pos[k, 2]), 0.0)
            elif mid == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
                msg = mv.system_time_encode(0, tb)
            elif mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                msg = mv.attitude_encode(tb, 0.0, 0.0, float(self.yaw[k]), 0, 0, 0)
            else:
                continue
            self._send(k, msg)

    def step(self, dt):
        wn = self.wn
        act = self.flying & self.armed
        acc = wn * wn * (self.sp_pos - self.pos) + 2 * wn * (self.sp_vel - self.vel) + self.sp_acc
        acc[~act] = 0
        self.vel += acc * dt
        self.vel[~act] = 0
        self.pos += self.vel * dt
        self.yaw[act] += (self.sp_yaw[act] - self.yaw[act]) * min(1.0, 2 * dt)
        ground = self.pos[:, 2] > self.ground
        self.pos[ground, 2] = self.ground[ground]
        self.t_sim += dt

    def start(self, duration=None) -> "FakeFleet":
        """Fly in a daemon thread for `duration` sim s (None: until `close`)."""
        self._thread = threading.Thread(target=self.run, kwargs={"duration": duration}, name="fakefleet", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop flying and close every vehicle's socket."""
        self.stop = True
        if self._thread is not None:
            self._thread.join(5)
        for sock in self.socks:
            sock.close()

    def __enter__(self) -> "FakeFleet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, duration=None):
        dt = 0.01
        wall0 = time.monotonic()
        while (duration is None or self.t_sim < duration) and not self.stop:
            target_wall = wall0 + (self.t_sim + dt) / self.speedup
            while True:
                to = target_wall - time.monotonic()
                r, _, _ = select.select(self.socks, [], [], max(0.0, to))
                for s in r:
                    k = self._idx[s.fileno()]
                    while True:
                        try:
                            data, addr = s.recvfrom(4096)
                        except (BlockingIOError, OSError):
                            break
                        if k in self.silent:
                            continue
                        self.peers[k].add(addr)
                        for m in self.parsers[k].parse_buffer(data) or []:
                            self._handle(k, m)
                if to <= 0:
                    break
            self.step(dt)
            tb = int(self.t_sim * 1000)
            for k in range(self.n):
                if self.peers[k] and k not in self.silent:
                    self._stream(k, tb)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="quadswarm.testing.fakefleet")
    ap.add_argument("--count", type=int, default=4)
    ap.add_argument("--base-port", type=int, default=STAND_IN_BASE_PORT)
    ap.add_argument("--sysid0", type=int, default=1)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=None, help="sim seconds, default forever")
    ap.add_argument("--grid", type=float, default=3.0, help="start spacing of a square grid, m")
    a = ap.parse_args(argv)
    side = int(math.ceil(math.sqrt(a.count)))
    starts = [(a.grid * (k // side), a.grid * (k % side), 0.0) for k in range(a.count)]
    fleet = FakeFleet(a.count, a.base_port, a.speedup, starts, sysid0=a.sysid0)
    try:
        fleet.run(a.duration)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
