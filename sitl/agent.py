"""`quadswarm agent`: one simulated vehicle, an ArduCopter-like MAVLink 2 SITL over UDP.

The process wires three pieces that meet at a small state snapshot (`VehicleState`):

    vehicle (sitl.vehicle, physics + LQR)  <-  autopilot (sitl.autopilot, modes, reference)
                                     \\-> VehicleState ->  MAVLink services (sitl.mavlink.*)

and runs them in one loop paced on SIM time: each wake-up integrates ``--wake-ms`` of sim
time (20 physics steps of 2 ms by default; while disarmed on the ground up to 100 ms), then sleeps until wall time catches up with
sim time / speedup (``--speedup max`` never sleeps). Every timestamp (time_boot_ms,
SYSTEM_TIME) and every flight timeout (GCS failsafe, disarm delay, waypoint hold) is sim time.
A later neighbour link (zenoh) is one more service reading the same snapshot.
"""
from __future__ import annotations

import hashlib
import math
import os
import signal
import socket
import sys
import time

from quadswarm.cli import Parser, parse_speedup, parse_triple, usage_error
from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN, Geodetic

from . import autopilot as apm
from .autopilot import Autopilot, Battery, Params, VehicleState

DEFAULT_BASE_PORT = 14560
DEFAULT_OUT = "udp:127.0.0.1:14550"
IDLE_WAKE_S = 0.1     # longest wake-up while disarmed on the ground (see Agent.next_dt)
FIRMWARE_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255   # reported as ArduCopter 4.5.0 "official"


# ---------------------------------------------------------------- flags
def build_parser(prog: str = "quadswarm agent") -> Parser:
    p = Parser(prog=prog, description="One simulated quadrotor speaking MAVLink 2 over UDP like an ArduCopter.")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id, 1..250 (default 1)")
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT,
                   help=f"port of sysid 1; sysid K listens on base+K-1 (default {DEFAULT_BASE_PORT})")
    p.add_argument("--port", type=int, help="UDP port to listen on (default base-port + sysid - 1)")
    p.add_argument("--bind", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--listen-all", action="store_true", help="listen on every interface (same as --bind 0.0.0.0)")
    p.add_argument("--out", action="append", metavar="udp:HOST:PORT",
                   help=f"also stream to this address (repeatable; default {DEFAULT_OUT}; 'none' for no target)")
    p.add_argument("--start", default="0,0,0", metavar="N,E,D", help="start position in the swarm frame, m")
    p.add_argument("--yaw", type=float, default=0.0, help="start heading, degrees")
    p.add_argument("--origin", default=f"{DEFAULT_ORIGIN.lat},{DEFAULT_ORIGIN.lon},{DEFAULT_ORIGIN.alt:g}",
                   metavar="LAT,LON,ALT",
                   help="the swarm's LOCAL_NED origin (deg, deg, m AMSL)")
    p.add_argument("--speedup", default="1", metavar="S|max", help="sim seconds per wall second (default 1)")
    p.add_argument("--params", metavar="FILE", help="parameter file to load at start and save on every PARAM_SET")
    p.add_argument("--wake-ms", type=float, default=40.0,
                   help="sim milliseconds integrated per wake-up, a multiple of 2 (default 40: streams up to 25 Hz; 20 for 50 Hz)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many sim seconds (0: run on)")
    return p


class AgentConfig:
    """Validated settings for one agent (built from flags by `config_from_args`, or by spawn)."""

    def __init__(self, sysid=1, port=None, base_port=DEFAULT_BASE_PORT, bind="127.0.0.1", outs=None,
                 start=(0.0, 0.0, 0.0), yaw_deg=0.0, origin=DEFAULT_ORIGIN, speedup=1.0, params_file=None,
                 wake_ms=40.0, duration=0.0):
        self.sysid = sysid
        self.port = port if port is not None else base_port + sysid - 1
        self.bind = bind
        self.outs = list(outs) if outs is not None else [DEFAULT_OUT]
        self.start = tuple(start)
        self.yaw_deg = yaw_deg
        self.origin = origin
        self.speedup = speedup
        self.params_file = params_file
        self.wake_ms = wake_ms
        self.duration = duration


def parse_origin(text: str) -> Geodetic:
    """--origin LAT,LON,ALT; raises ValueError naming the flag."""
    try:
        return Geodetic.parse(text)
    except ValueError as e:
        raise ValueError(f"--origin: {e}") from None


def config_from_args(a) -> AgentConfig:
    """Raises ValueError with a one-line message on any bad value."""
    from .mavlink.link import parse_endpoint
    if not 1 <= a.sysid <= 250:
        raise ValueError(f"--sysid must be 1..250, got {a.sysid}")
    if not 1 <= a.base_port <= 65535:
        raise ValueError(f"--base-port out of range: {a.base_port}")
    port = a.port if a.port is not None else a.base_port + a.sysid - 1
    if not 1 <= port <= 65535:
        raise ValueError(f"listen port out of range: {port}")
    outs = []
    for o in (a.out or [DEFAULT_OUT]):
        if o.strip().lower() == "none":
            continue
        outs.append(o)
        host, _ = parse_endpoint(o)
        try:
            socket.gethostbyname(host)
        except OSError:
            raise ValueError(f"--out {o}: cannot resolve {host!r}") from None
    start = parse_triple(a.start, "--start")
    if max(abs(v) for v in start) > apm.POS_LIMIT_M:
        raise ValueError("--start out of range")
    origin = parse_origin(a.origin)
    speedup = parse_speedup(a.speedup)
    if not math.isfinite(a.yaw):
        raise ValueError("--yaw must be finite")
    if not (math.isfinite(a.wake_ms) and 2 <= a.wake_ms <= 1000):
        raise ValueError("--wake-ms must be 2..1000")
    if not (math.isfinite(a.duration) and a.duration >= 0):
        raise ValueError("--duration must be >= 0")
    bind = "0.0.0.0" if a.listen_all else a.bind
    return AgentConfig(a.sysid, port, a.base_port, bind, outs, start, a.yaw, origin, speedup, a.params,
                       a.wake_ms, a.duration)


# ---------------------------------------------------------------- the agent
class Agent:
    def __init__(self, cfg: AgentConfig, vehicle=None):
        from .mavlink.command import CommandService
        from .mavlink.ftp import FtpService
        from .mavlink.link import UdpLink, parse_endpoint
        from .mavlink.mission import MissionService
        from .mavlink.param import ParamService
        from .mavlink.setpoints import SetpointService
        from .mavlink.telemetry import Telemetry
        self.cfg = cfg
        self.sysid = cfg.sysid
        self.origin = cfg.origin
        self.params = Params()
        self.params.force("SYSID_THISMAV", cfg.sysid)
        self.param_problems = []
        if cfg.params_file and os.path.exists(cfg.params_file):
            try:
                self.param_problems = self.params.load(cfg.params_file)
            except (OSError, UnicodeDecodeError) as e:
                raise ValueError(f"--params {cfg.params_file}: {e}") from None
        if vehicle is None:
            from .vehicle import Vehicle
            vehicle = Vehicle(pos_ned=cfg.start, yaw=math.radians(cfg.yaw_deg))
        self.vehicle = vehicle
        self.dt = round(cfg.wake_ms / 1000.0 / vehicle.dt) * vehicle.dt
        self.ap = Autopilot(vehicle, self.params, cfg.origin)
        self.battery = Battery(self.params["BATT_CAPACITY"])
        self.link = UdpLink(cfg.sysid, (cfg.bind, cfg.port), [parse_endpoint(o) for o in cfg.outs])
        self.mav = self.link.mav
        self.unix_epoch_us = int(time.time() * 1e6)
        self.uid = int.from_bytes(hashlib.blake2b(
            f"{socket.gethostname()}:{cfg.port}:{cfg.sysid}:{cfg.start}".encode(), digest_size=8).digest(), "little")
        self.load_permille = 0
        self.state = VehicleState()
        self._refresh_state()
        self.telemetry = Telemetry(self, self.dt)
        self.commands = CommandService(self)
        self.param_service = ParamService(self)
        self.missions = MissionService(self)
        self.setpoints = SetpointService(self)
        self.ftp = FtpService(self)
        self.running = True
        self.wakes = 0
        self._announced = (vehicle.armed, self.ap.mode, tuple(self.ap.home))
        # extra per-wake services (a zenoh neighbour link, a recorder): callables taking the agent,
        # run after the state snapshot is refreshed
        self.hooks: list = []
        ps, cs, ms = self.param_service, self.commands, self.missions
        self.dispatch = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": cs.handle, "COMMAND_INT": cs.handle,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": ps.handle, "PARAM_REQUEST_READ": ps.handle, "PARAM_SET": ps.handle,
            "MISSION_COUNT": ms.handle, "MISSION_ITEM_INT": ms.handle, "MISSION_ITEM": ms.handle,
            "MISSION_REQUEST_LIST": ms.handle, "MISSION_REQUEST_INT": ms.handle, "MISSION_REQUEST": ms.handle,
            "MISSION_CLEAR_ALL": ms.handle, "MISSION_SET_CURRENT": ms.handle, "MISSION_ACK": lambda m: None,
            "SET_POSITION_TARGET_LOCAL_NED": self.setpoints.handle,
            "SET_POSITION_TARGET_GLOBAL_INT": self.setpoints.handle,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
            "FILE_TRANSFER_PROTOCOL": self.ftp.handle,
        }
        for prob in self.param_problems:
            self.statustext(4, prob)

    # -- geometry helpers used by the services
    def ned_to_global(self, n, e, d):
        g = ARDUPILOT.to_geodetic((n, e, d), self.origin)
        return g.lat, g.lon, g.alt

    def global_to_ned_frame(self, lat, lon, alt, frame):
        """(n, e, d) in the swarm frame for a global position; alt per frame (AMSL or above home)."""
        n, e, d = ARDUPILOT.to_ned(Geodetic(lat, lon, alt), self.origin)
        if frame in (apm.FRAME_GLOBAL_REL, apm.FRAME_GLOBAL_REL_INT):
            d = self.ap.home[2] - alt
        elif frame not in (apm.FRAME_GLOBAL, apm.FRAME_GLOBAL_INT):
            return n, e, None
        return n, e, d

    # -- outgoing helpers
    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text.encode("ascii", "replace")[:50])

    def send_heartbeat(self) -> None:
        from .mavlink.heartbeat import send_heartbeat
        send_heartbeat(self.mav, self.vehicle.armed, self.ap.mode, self.ap.failsafe)

    def send_autopilot_version(self) -> None:
        from quadswarm.dialect import mavlink as M
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT |
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        uid2 = list(self.uid.to_bytes(8, "little")) + [self.sysid] + [0] * 9
        self.mav.autopilot_version_send(caps, FIRMWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                        self.uid, uid2)

    def after_command(self) -> None:
        self._drain_messages()

    def on_param_changed(self, name: str) -> None:
        if name == "BATT_CAPACITY":
            self.battery.capacity_mah = self.params[name]
        if self.cfg.params_file:
            try:
                self.params.save(self.cfg.params_file)
            except OSError as e:
                self.statustext(4, f"param save failed: {e.strerror}")

    def _drain_messages(self) -> None:
        msgs = self.ap.messages
        if msgs:
            for sev, text in msgs:
                self.statustext(sev, text)
            msgs.clear()

    # -- incoming handlers
    def _on_heartbeat(self, msg) -> None:
        from .mavlink.heartbeat import is_gcs_heartbeat
        if is_gcs_heartbeat(msg, int(self.params["SYSID_MYGCS"])):
            self.ap.gcs_heartbeat()

    def _on_set_mode(self, msg) -> None:
        from quadswarm.dialect import mavlink as M
        if msg.target_system != self.sysid:
            return
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            ok, _ = self.ap.set_mode(msg.custom_mode)
        else:
            ok = False
            self.statustext(4, "Mode change refused: custom mode flag not set")
        self.mav.command_ack_send(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED,
                                  0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._drain_messages()

    def _on_request_data_stream(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self.telemetry.request_data_stream(msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self.mav.timesync_send(int(self.vehicle.t * 1e9), msg.ts1)

    def _on_ping(self, msg) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.mav.ping_send(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())

    # -- the state snapshot
    def _refresh_state(self) -> None:
        v, ap, st, b = self.vehicle, self.ap, self.state, self.battery
        st.sysid = self.sysid
        st.t = v.t
        st.time_boot_ms = int(v.t * 1000.0) & 0xFFFFFFFF
        pos = v.pos_ned
        st.pos_ned = pos
        st.vel_ned = v.vel_ned
        st.euler = v.euler
        st.rates_body = v.rates_body
        st.armed = v.armed
        st.mode = ap.mode
        st.flying = ap.flying
        st.landed_state = ap.landed_state
        st.failsafe = ap.failsafe
        st.gps_ok = self.params["SIM_GPS_DISABLE"] < 1
        st.healthy = ap.healthy()
        st.lat, st.lon, st.alt_amsl = self.ned_to_global(*pos)
        st.alt_rel = ap.home[2] - pos[2]
        st.batt_volts = b.volts
        st.batt_amps = b.amps
        st.batt_consumed_mah = b.consumed_mah
        st.batt_energy_hj = b.energy_j / 100.0
        st.batt_remaining = b.remaining
        st.throttle_pct = 0.0
        if v.armed:
            volts = v.volts
            st.throttle_pct = 100.0 * (volts[0] + volts[1] + volts[2] + volts[3]) / (4 * 11.1)

    # -- one wake-up
    def receive(self) -> None:
        """Handle every datagram waiting on the socket."""
        for msg in self.link.poll():
            h = self.dispatch.get(msg.get_type())
            if h is not None:
                try:
                    h(msg)
                except Exception as e:   # a malformed but CRC-valid message must never kill the vehicle
                    self.statustext(3, f"{msg.get_type()} handling failed: {type(e).__name__}")
        self._announce_changes()

    def idle(self) -> bool:
        """Disarmed and standing on the ground: nothing moves, so the agent may wake less often."""
        v = self.vehicle
        return not v.armed and v.landed

    def next_dt(self) -> float:
        """Sim seconds the next wake-up integrates: --wake-ms, or while idle up to IDLE_WAKE_S but never
        longer than the fastest enabled telemetry stream's interval (rates hold on the ground too)."""
        if not self.idle():
            return self.dt
        fastest = min((iv for iv in self.telemetry.interval.values() if iv > 0), default=IDLE_WAKE_S)
        n = int(min(IDLE_WAKE_S, fastest) / self.dt + 1e-9)
        return self.dt * max(1, n)

    def refresh_stats(self) -> None:
        """The read-only STAT_ parameters, brought up to date when one is sent."""
        self.params.force("STAT_BADPKT", self.link.bad_packets)
        self.params.force("STAT_RUNTIME", int(self.vehicle.t))

    def _announce_changes(self) -> None:
        """A mode / arming change goes out as a HEARTBEAT at once (GCSs wait for it), a new home as HOME_POSITION."""
        now = (self.vehicle.armed, self.ap.mode, tuple(self.ap.home))
        if now != self._announced:
            if now[:2] != self._announced[:2]:
                self.send_heartbeat()
            if now[2] != self._announced[2]:
                self.telemetry.home_position()
            self._announced = now

    def wake(self, dt: float | None = None, look: bool = True) -> None:
        link = self.link
        if look and link.wait_readable(0):
            self.receive()
        ap, v = self.ap, self.vehicle
        dt = self.dt if dt is None else dt
        ap.update(dt)
        v.advance(dt)
        self.battery.update(v.power_w if v.armed else 0.0, dt)
        ap.battery_volts = self.battery.volts
        ap.post()
        self._refresh_state()
        for hook in self.hooks:
            hook(self)
        self._drain_messages()
        self._announce_changes()
        self.wakes += 1
        self.missions.tick()
        self.param_service.tick()
        self.telemetry.tick(v.t)
        link.flush()

    def run(self) -> None:
        """Run until ``self.running`` is cleared (signal) or --duration sim seconds have passed."""
        speedup = self.cfg.speedup
        paced = math.isfinite(speedup)
        end_t = self.cfg.duration if self.cfg.duration > 0 else math.inf
        v = self.vehicle
        wall0 = time.monotonic()
        sim0 = v.t
        busy_acc = 0.0
        win0 = wall0
        perf = time.perf_counter
        while self.running and v.t < end_t - 1e-9:
            w0 = perf()
            # paced: datagrams were handled while waiting for this tick, no need to look again
            self.wake(self.next_dt(), look=not paced)
            busy_acc += perf() - w0
            if paced:
                now = time.monotonic()
                delay = wall0 + (v.t - sim0) / speedup - now
                if delay < -1.0:            # fell more than 1 s behind: drop the debt, do not burst
                    wall0 -= delay
                # sleep until the next tick in poll(): a datagram that arrives meanwhile is handled at
                # once (replies and ACKs go out without waiting for the tick; physics waits for it)
                while delay > 0:
                    if not self.link.wait_readable(int(delay * 1000.0) + 1):
                        break
                    self.receive()
                    self.link.flush()
                    delay = wall0 + (v.t - sim0) / speedup - time.monotonic()
                if now - win0 >= 2.0:
                    self.load_permille = int(1000 * busy_acc / (now - win0))
                    busy_acc, win0 = 0.0, now
            elif self.wakes % 500 == 0:
                now = time.monotonic()
                self.load_permille = int(1000 * busy_acc / max(now - win0, 1e-9))
                busy_acc, win0 = 0.0, now

    def close(self) -> None:
        self.link.close()


def run_config(cfg: AgentConfig, install_signals: bool = True) -> int:
    """Build and run one agent; returns an exit code. Used by `main` and by spawn's forked children."""
    try:
        agent = Agent(cfg)
    except ValueError as e:
        print(f"quadswarm agent: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"quadswarm agent: error: sysid {cfg.sysid}: cannot listen on {cfg.bind}:{cfg.port}: "
              f"{e.strerror or e}", file=sys.stderr)
        return 1
    for prob in agent.param_problems:
        print(f"quadswarm agent: warning: {prob}", file=sys.stderr)

    def stop(signum, frame):
        agent.running = False
    if install_signals:
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
    try:
        agent.run()
    finally:
        agent.close()
    return 0


def single_threaded_numerics() -> None:
    """Agents do no linear algebra: keep numpy's BLAS pool at one thread (less memory, and a spawn
    parent with no helper threads forks safely). Must run before numpy is imported."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def main(argv: list[str] | None = None) -> int:
    single_threaded_numerics()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
    except ValueError as e:
        return usage_error(parser.prog, str(e))
    if cfg.params_file and os.path.exists(cfg.params_file) and not os.access(cfg.params_file, os.R_OK):
        return usage_error(parser.prog, f"--params {cfg.params_file}: not readable")
    return run_config(cfg)


if __name__ == "__main__":
    sys.exit(main())
