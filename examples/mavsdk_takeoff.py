"""A MAVSDK script: wait until the vehicle is healthy, take off, hover, land.

    python examples/mavsdk_takeoff.py --url udpout://127.0.0.1:14560 --alt 3

MAVSDK (pip `mavsdk`, the native binding) runs its own timers on the wall clock, so a simulator
under it should not run much faster than real time (test_mavsdk_takeoff.py uses --speedup 4).
"""
from __future__ import annotations

import sys
import time

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.telemetry.telemetry import Telemetry

from quadswarm.cli import Parser


def until(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out: {what}")
        time.sleep(0.05)


def takeoff_and_land(url: str, alt: float, hover_s: float = 1.0, timeout: float = 60.0) -> float:
    """Fly once; returns the highest relative altitude (m) MAVSDK reported."""
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        result = sdk.add_any_connection(url)
        if result != ConnectionResult.SUCCESS:
            raise RuntimeError(f"{url}: {result.name}")
        system = sdk.first_autopilot(15.0)
        if system is None:
            raise RuntimeError(f"{url}: no autopilot")
        tel, act = Telemetry(system), Action(system)
        until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(tel.health()),
              timeout, "healthy")
        act.set_takeoff_altitude(alt)
        act.arm()
        act.takeoff()
        until(lambda: tel.position().relative_altitude_m > alt - 0.1, timeout, f"at {alt} m")
        peak, end = 0.0, time.monotonic() + hover_s
        while time.monotonic() < end:
            peak = max(peak, tel.position().relative_altitude_m)
            time.sleep(0.02)
        act.land()
        until(lambda: not tel.armed(), timeout, "landed and disarmed")
        return peak
    finally:
        sdk.destroy()


def main(argv=None) -> int:
    p = Parser(prog="mavsdk_takeoff", description="Take off, hover and land one vehicle with MAVSDK.")
    p.add_argument("--url", default="udpout://127.0.0.1:14560", help="the vehicle, udpout://HOST:PORT")
    p.add_argument("--alt", type=float, default=3.0, help="takeoff altitude, m")
    a = p.parse_args(argv)
    try:
        print(f"peak altitude {takeoff_and_land(a.url, a.alt):.2f} m, landed")
    except RuntimeError as e:
        print(f"mavsdk_takeoff: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
