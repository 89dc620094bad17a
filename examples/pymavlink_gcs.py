"""A short pymavlink ground station: take every vehicle off, then move them all north together.

    python examples/pymavlink_gcs.py --url udpout:127.0.0.1:14560 --url udpout:127.0.0.1:14561 --alt 3 --north 2

It speaks to each vehicle as ArduCopter wants: GUIDED (custom mode 4), arm, NAV_TAKEOFF with the
altitude in param7, then SET_POSITION_TARGET_LOCAL_NED. It believes what LOCAL_POSITION_NED says;
a test (test_pymavlink_gcs.py) holds that belief against the simulator's ground truth.
Timeouts are wall seconds, as a ground station's are.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from quadswarm.cli import Parser  # noqa: E402 - one-line errors for bad flags

M = mavutil.mavlink
GUIDED = 4
POSITION_ONLY = 0b0000_1111_1111_1000          # type_mask: ignore velocity, acceleration, yaw


def connect(url: str, timeout: float = 15.0):
    if not url.startswith(("udpout:", "udpin:", "udp:", "tcp:")):    # pymavlink would open it as a serial port
        raise RuntimeError(f"{url}: expected udpout:HOST:PORT")
    try:
        link = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    except (OSError, ValueError) as e:
        raise RuntimeError(f"{url}: {e}") from None
    link.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)     # udpout: speak first
    if link.wait_heartbeat(timeout=timeout) is None:
        raise RuntimeError(f"{url}: no heartbeat")
    return link


def command(link, cmd: int, *params: float, timeout: float = 5.0) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    link.mav.command_long_send(link.target_system, 1, cmd, 0, *p)
    ack = link.recv_match(type="COMMAND_ACK", condition=f"COMMAND_ACK.command=={cmd}", blocking=True, timeout=timeout)
    if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"sysid {link.target_system}: command {cmd} refused ({ack and ack.result})")


def take_off(link, alt: float) -> None:
    command(link, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
    command(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(link, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)


def position(link, timeout: float = 5.0):
    """(n, e, d) m in the vehicle's LOCAL_NED, from its next LOCAL_POSITION_NED."""
    m = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=timeout)
    return None if m is None else (m.x, m.y, m.z)


def wait_near(link, target, tol: float, timeout: float) -> tuple:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        p = position(link)
        if p is not None and all(abs(a - b) <= tol for a, b in zip(p, target)):
            return p
    raise RuntimeError(f"sysid {link.target_system}: not within {tol} m of {target}")


def fly(urls: list[str], alt: float, north: float, tol: float = 0.1, timeout: float = 60.0) -> dict[int, tuple]:
    """Take every vehicle off to alt (m), then move each north (m); returns {sysid: believed position}."""
    links = [connect(u) for u in urls]
    starts = {}
    for link in links:
        starts[link.target_system] = position(link)
        take_off(link, alt)
    believed = {}
    for link in links:
        n, e, _ = starts[link.target_system]
        wait_near(link, (n, e, -alt), tol, timeout)
        link.mav.set_position_target_local_ned_send(0, link.target_system, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                    n + north, e, -alt, 0, 0, 0, 0, 0, 0, 0, 0)
    for link in links:
        n, e, _ = starts[link.target_system]
        believed[link.target_system] = wait_near(link, (n + north, e, -alt), tol, timeout)
        link.close()
    return believed


def main(argv=None) -> int:
    p = Parser(prog="pymavlink_gcs", description="Take off every vehicle and move them north together.")
    p.add_argument("--url", action="append", required=True, help="a vehicle, udpout:HOST:PORT (repeatable)")
    p.add_argument("--alt", type=float, default=3.0, help="takeoff altitude, m")
    p.add_argument("--north", type=float, default=2.0, help="distance to move north after takeoff, m")
    a = p.parse_args(argv)
    try:
        for sysid, pos in sorted(fly(a.url, a.alt, a.north).items()):
            print(f"sysid {sysid}: at N {pos[0]:.2f} E {pos[1]:.2f} D {pos[2]:.2f} m")
    except RuntimeError as e:
        print(f"pymavlink_gcs: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
