"""The agent's MAVLink side: one module per micro-service, each registering its own handlers.

    udp.py            the transport: one UDP socket, parse / pack, peers, bad-packet count
    registry.py       who handles which message and command; the "addressed to me" check
    host.py           what a service sees of the vehicle (snapshot, typed requests, encoder)
    link_service.py   LinkService, the base class; template.py is where a new service starts
    command.py        COMMAND_LONG / COMMAND_INT -> registered handler -> COMMAND_ACK
    action.py         arm, takeoff, modes, land, RTL, speed, reposition, yaw
    setpoints.py      SET_POSITION_TARGET_* (offboard);  global_frames.py: global positions -> LOCAL_NED
    mission_protocol.py  the mission protocol (upload, download, progress);  param.py: the PARAM protocol
    streams.py        telemetry rates and announcements; telemetry.py builds each message
    heartbeat.py      a ground station's HEARTBEAT;  timesync.py: TIMESYNC, PING
    ftp.py            FTP, refused at once;  statustext.py: the autopilot's own messages
"""
from __future__ import annotations

from .action import ActionService
from .command import CommandService
from .ftp import FtpService
from .heartbeat import HeartbeatService
from .mission_protocol import MissionService
from .param import ParamService
from .setpoints import SetpointService
from .statustext import StatusTextService
from .streams import StreamService
from .timesync import TimesyncService


def build_services(host, registry, wake_s: float) -> list:
    """Every service, registered. Order is the order of their per-wake work (STATUSTEXTs first,
    streams last, as a ground station reads a datagram top to bottom)."""
    services = [StatusTextService(host), HeartbeatService(host), CommandService(host), ActionService(host),
                SetpointService(host), MissionService(host), ParamService(host), TimesyncService(host),
                FtpService(host), StreamService(host, wake_s)]
    for s in services:
        s.register(registry)
    return services
