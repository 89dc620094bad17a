"""Telemetry: what the vehicle streams of its state, written into its row of the hub's FleetTable.

HEARTBEAT (mode, armed, which autopilot), LOCAL_POSITION_NED (in the vehicle's own LOCAL_NED, and in
the swarm frame once the link has placed it: gcs.frame_map), ATTITUDE (heading) and SYS_STATUS
(pre-arm health, battery). A position also feeds the hub's sim clock, which runs on the vehicles'
time_boot_ms.
"""
from __future__ import annotations

import numpy as np

from quadswarm.dialect import mavlink

from .client import LinkClient


class TelemetryClient(LinkClient):
    """The vehicle's last reported state.

    pos_local, vel_local : its LOCAL_NED position (m, (3,); None before the first) and velocity (m/s)
    t_boot : its time_boot of that position, s;  autopilot : HEARTBEAT's MAV_AUTOPILOT (None before one)
    sensors_present, sensors_health, have_sys_status : SYS_STATUS's sensor bits, and whether one came
    battery_remaining : SYS_STATUS's battery, % (-1: not reported)
    What the fleet view reads (swarm-frame position and velocity, yaw, mode, armed, when heard) goes
    into the link's FleetTable row instead.
    """

    def __init__(self, link):
        super().__init__(link)
        self._table, self._row = link.table, link.row
        self.autopilot = None
        self.pos_local = None
        self.vel_local = np.zeros(3)
        self.t_boot = 0.0
        self.sensors_present = 0
        self.sensors_health = 0
        self.have_sys_status = False
        self.battery_remaining = -1

    def register(self, reg) -> None:
        reg.on_message("LOCAL_POSITION_NED", self.on_local_position)
        reg.on_message("HEARTBEAT", self.on_heartbeat)
        reg.on_message("ATTITUDE", self.on_attitude)
        reg.on_message("SYS_STATUS", self.on_sys_status)

    def prearm_ok(self) -> bool:
        """PREARM_CHECK bit healthy when SYS_STATUS reports it (True if not reported)."""
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if not self.have_sys_status or not (self.sensors_present & bit):
            return True
        return bool(self.sensors_health & bit)

    def place(self) -> None:
        """Write the last position and velocity into the table in the swarm frame (the link's frame is known)."""
        if self.pos_local is None:
            return
        tb, r, fr = self._table, self._row, self.link.frame
        tb.pos_ned[r] = fr.to_swarm(self.pos_local)
        tb.vel_ned[r] = fr.vec_to_swarm(self.vel_local)
        tb.has_pos[r] = True

    def on_local_position(self, m, wall: float) -> None:
        tb, r, hub = self._table, self._row, self.link.hub
        self.pos_local = np.array((m.x, m.y, m.z))
        self.vel_local = np.array((m.vx, m.vy, m.vz))
        if self.link.frame is not None:
            self.place()
        self.t_boot = m.time_boot_ms * 1e-3
        tb.pos_wall[r], tb.pos_boot[r] = wall, self.t_boot
        tb.fresh[r] = True
        hub.on_time(self.link, self.t_boot, wall)
        tb.heard_t[r] = hub.clock.running(wall)

    def on_heartbeat(self, m, wall: float) -> None:
        tb, r = self._table, self._row
        tb.last_heartbeat[r] = wall
        tb.heard_t[r] = self.link.hub.clock.running(wall)
        tb.mode[r] = m.custom_mode
        tb.armed[r] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.autopilot = m.autopilot

    def on_attitude(self, m, wall: float) -> None:
        fr = self.link.frame
        self._table.yaw[self._row] = fr.yaw_to_swarm(m.yaw) if fr else m.yaw

    def on_sys_status(self, m, wall: float) -> None:
        self.sensors_present = m.onboard_control_sensors_present
        self.sensors_health = m.onboard_control_sensors_health
        self.have_sys_status = True
        self.battery_remaining = m.battery_remaining
