"""A stand-in fleet of MAVLink vehicles for testing and benchmarking the ground station.

Not a simulator of the thesis's quadrotor (that is `quadswarm agent`): each vehicle is a
point mass whose acceleration tracks the GUIDED setpoint (position + velocity and
acceleration feed-forward) as a critically damped second-order loop. It speaks the subset of the
ArduCopter personality the GCS uses, over real UDP sockets (vehicle K on base_port+K-1,
answering whoever sends it a datagram), so the GCS runs exactly the code path it runs
against real agents. One process hosts N vehicles (vectorised), cheap enough for a
100-vehicle benchmark on two cores.

    python -m quadswarm.gcs.fakefleet --count 100 --base-port 15560 [--speedup S] [--start FILE]
"""
from __future__ import annotations

import argparse
import math
import select
import socket
import sys
import time

import numpy as np

from quadswarm.dialect import mavlink
from quadswarm.geodesy import DEFAULT_ORIGIN, for_autopilot


class FakeFleet:
    """`count` point-mass vehicles, sysid sysid0.. on base_port + sysid - 1; `autopilot` is the HEARTBEAT
    autopilot they announce (3 ArduPilot, 12 PX4), and their GLOBAL_POSITION_INT is their origin plus
    their local position in that autopilot's geodesy (quadswarm.geodesy.for_autopilot)."""

    def __init__(self, count, base_port=15560, speedup=1.0, starts=None, origins=None, wn=2.0,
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
        self.stop = False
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

    def run(self, duration=None):
        dt = 0.01
        wall0 = time.monotonic()
        self.stop = False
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
    ap = argparse.ArgumentParser(prog="quadswarm.gcs.fakefleet")
    ap.add_argument("--count", type=int, default=4)
    ap.add_argument("--base-port", type=int, default=15560)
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
