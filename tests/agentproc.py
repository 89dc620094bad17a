"""What our tests need besides `quadswarm.testing.Swarm`, which starts their swarms wherever it can
(N agents on loopback, their own Zenoh router, kill / restart / pause, sim time: see quadswarm/testing).
Each helper here is kept for something Swarm does not do, or does not mean to:

- `Gcs`: a pymavlink ground station on one vehicle (sends first, heartbeats from a thread, waits on the
  agent's sim time). Swarm ships vehicles, not a ground station: tests use it on `Gcs(v.port, v.sysid)`.
- `start_agents` (and its `Fleet`): standalone `quadswarm agent` processes started from their command
  line. Swarm's agents are forked onto a shared board behind one host session, so what only a
  standalone agent has runs here: its own Zenoh client session (--zenoh-connect, with `router`: the
  neighbour plane's own tests), a --params file as a user writes it, --signing-passphrase; and the fuzz
  bench, whose figure is measured on a standalone agent.
- `router`: a `quadswarm router` process of the test's own, which a test stops and starts again mid-flight.
- `agent_cmd`, `REPO`, `stop_process`: any quadswarm command as a process of its own, with the flags under
  test (spawn, gcs, agent; bad flags exit 2), stopped SIGTERM then SIGKILL.
- `InProcessAgent` (on `MemoryTransport`): the same agent (autopilot, physics, every MAVLink service) in
  this process, no socket, no wall clock: for fast unit tests of the services.
- `until`, `udp_listener` (a socket for --out), `free_port_block` (re-exported), `M`, `MODES`, `mavutil`.

    from tests.agentproc import Gcs

    with Swarm(count=2, speedup=20) as swarm, Gcs(swarm[1].port) as gcs:
        gcs.wait_heartbeat()
        gcs.arm(); gcs.set_mode("GUIDED"); ...

Assertions should use SIM time: ``Gcs.sim_time`` is the latest time_boot_ms seen, in seconds.
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from quadswarm.ports import free_port_block  # noqa: E402,F401 - re-exported for the tests

M = mavutil.mavlink
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
from quadswarm.dialect import COPTER_MODES as MODES  # noqa: E402


def agent_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadswarm", *args]


def until(pred, timeout: float, what: str, poll_s: float = 0.01) -> None:
    """Wait (wall clock) until pred() holds; AssertionError naming `what` after timeout s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out: {what}")


def stop_process(proc: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 10.0) -> int | None:
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


class Gcs:
    """A pymavlink ground station on one agent: sends first (udpout), heartbeats from a thread."""

    def __init__(self, port: int, sysid: int = 1, source_system: int = 255, heartbeat_hz: float = 10.0,
                 host: str = "127.0.0.1", signing_key: bytes | None = None, link_id: int = 0):
        """signing_key: sign everything sent and accept only frames signed with it (MAVLink 2 signing)."""
        self.target = sysid
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=source_system,
                                               source_component=190, dialect="ardupilotmega")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, link_id=link_id)
        self.conn.target_system, self.conn.target_component = sysid, 1
        self.mav = self.conn.mav
        self.sim_time = 0.0
        self.last = {}                      # message type -> last message
        self.statustexts: list[str] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._send_hb()
        self._hb = None
        if heartbeat_hz > 0:
            self._hb = threading.Thread(target=self._hb_loop, args=(1.0 / heartbeat_hz,), daemon=True)
            self._hb.start()

    def _send_hb(self):
        with self._lock:
            self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

    def _hb_loop(self, period):
        while not self._stop.wait(period):
            try:
                self._send_hb()
            except OSError:
                return

    def send(self, name: str, *args):
        with self._lock:
            getattr(self.mav, name + "_send")(*args)

    def stop_heartbeats(self):
        """Go silent (as a lost GCS) while still receiving telemetry."""
        self._stop.set()

    def close(self):
        self._stop.set()
        if self._hb:
            self._hb.join(2)
        self.conn.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- receiving
    def _note(self, m):
        t = m.get_type()
        self.last[t] = m
        if hasattr(m, "time_boot_ms") and m.get_srcSystem() == self.target:
            self.sim_time = max(self.sim_time, m.time_boot_ms / 1000.0)
        if t == "STATUSTEXT":
            self.statustexts.append(m.text)

    def recv(self, timeout: float = 0.5):
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is not None:
            self._note(m)
        return m

    def wait(self, mtype, cond=lambda m: True, timeout: float = 10.0):
        """The next message of type(s) mtype satisfying cond, within timeout wall seconds, else None."""
        types = {mtype} if isinstance(mtype, str) else set(mtype)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(min(0.5, max(0.01, deadline - time.monotonic())))
            if m is not None and m.get_type() in types and m.get_srcSystem() == self.target and cond(m):
                return m
        return None

    def wait_heartbeat(self, timeout: float = 15.0):
        m = self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout)
        assert m is not None, f"no heartbeat from sysid {self.target}"
        return m

    def drain(self, wall: float = 0.05):
        deadline = time.monotonic() + wall
        while time.monotonic() < deadline:
            if self.recv(0.01) is None:
                break

    def wait_sim(self, seconds: float, timeout: float = 60.0):
        """Let `seconds` of sim time pass (judged by the agent's time_boot_ms), receiving meanwhile."""
        start = self.sim_time
        deadline = time.monotonic() + timeout
        while self.sim_time < start + seconds:
            assert time.monotonic() < deadline, "sim time did not advance"
            self.recv(0.2)

    def wait_until(self, pred, timeout: float = 30.0, what: str = "condition"):
        """Receive until pred(self) holds (pred reads self.last etc.)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(self):
                return True
            self.recv(0.2)
        raise AssertionError(f"timed out waiting for {what}")

    # -- commands
    def command(self, cmd: int, *params: float, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.send("command_long", self.target, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def command_int(self, cmd: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, timeout=5.0):
        self.send("command_int", self.target, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def set_mode(self, name: str, timeout: float = 5.0):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[name], timeout=timeout)

    def arm(self, force: bool = False):
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989 if force else 0)

    def disarm(self, force: bool = False):
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, alt: float):
        return self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)

    def param_set(self, name: str, value: float, timeout: float = 5.0):
        self.send("param_set", self.target, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout)

    def param_get(self, name: str, timeout: float = 5.0):
        self.send("param_request_read", self.target, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout)

    def goto_local(self, n, e, d, yaw=None, mask=None):
        if mask is None:
            mask = 0b0000_1111_1111_1000 if yaw is None else 0b0000_1011_1111_1000
        self.send("set_position_target_local_ned", 0, self.target, 1, M.MAV_FRAME_LOCAL_NED, mask,
                  n, e, d, 0, 0, 0, 0, 0, 0, yaw or 0.0, 0)

    # -- state read-outs (from the latest telemetry)
    def position(self):
        m = self.last.get("LOCAL_POSITION_NED")
        return None if m is None else (m.x, m.y, m.z)

    def armed(self) -> bool:
        m = self.last.get("HEARTBEAT")
        return bool(m and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self):
        m = self.last.get("HEARTBEAT")
        return None if m is None else m.custom_mode

    def wait_position(self, n, e, d, tol: float, timeout: float = 60.0, settle_s: float = 0.0):
        """Until LOCAL_POSITION_NED is within tol (m, per axis) of (n, e, d)."""
        def near(g):
            p = g.position()
            return p is not None and all(abs(a - b) <= tol for a, b in zip(p, (n, e, d)))
        self.wait_until(near, timeout, f"position {n, e, d} +- {tol}")
        if settle_s:
            self.wait_sim(settle_s)


class Fleet:
    def __init__(self, base_port: int, count: int, procs):
        self.base_port = base_port
        self.count = count
        self.procs = procs            # sysid -> Popen
        self._gcs: list[Gcs] = []

    def port(self, sysid: int) -> int:
        return self.base_port + sysid - 1

    def gcs(self, sysid: int = 1, **kw) -> Gcs:
        g = Gcs(self.port(sysid), sysid, **kw)
        self._gcs.append(g)
        return g

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.procs.values())


@contextlib.contextmanager
def start_agents(count: int = 1, speedup="20", extra_args=(), per_agent_args=None, zenoh: str | None = None,
                 swarm: str = "test"):
    """Start `count` agent processes (sysid 1..count) on free ports, streaming nowhere (--out none, so
    nothing leaks to 14550); yields a Fleet; stops them all (SIGTERM, then SIGKILL).

    per_agent_args: {sysid: [args]} added per agent. zenoh: the router endpoint the agents join (see
    `router`), under key space `swarm`; None: no neighbour plane, so parallel tests never hear each other.
    """
    base = free_port_block(count)
    procs = {}
    fleet = None
    outs = ["--out", "none"]
    outs += ["--zenoh-connect", "none"] if zenoh is None else ["--zenoh-connect", zenoh, "--swarm", swarm]
    try:
        for k in range(1, count + 1):
            args = ["agent", "--sysid", str(k), "--base-port", str(base), "--speedup", str(speedup), *outs,
                    *extra_args, *(per_agent_args or {}).get(k, [])]
            procs[k] = subprocess.Popen(agent_cmd(*args), cwd=REPO, stdin=subprocess.DEVNULL)
        fleet = Fleet(base, count, procs)
        yield fleet
    finally:
        for g in (fleet._gcs if fleet is not None else []):
            with contextlib.suppress(Exception):
                g.close()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            stop_process(p)


@contextlib.contextmanager
def router(port: int | None = None):
    """A `quadswarm router` on a free loopback TCP port; yields its endpoint; stopped on exit."""
    endpoint = f"tcp/127.0.0.1:{port or free_port_block(1, socket.SOCK_STREAM)}"
    proc = subprocess.Popen(agent_cmd("router", "--listen", endpoint), cwd=REPO, stdout=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        line = proc.stdout.readline()
        assert "listening on" in line, line
        yield endpoint
    finally:
        stop_process(proc)


def udp_listener(port: int | None = None) -> tuple[socket.socket, int]:
    """A bound UDP socket for --out (port picked if None)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port or 0))
    return s, s.getsockname()[1]


class MemoryTransport:
    """The agent's transport without a socket: what the agent sends is kept in `sent` (bytes)."""

    def __init__(self, sysid: int):
        from quadswarm.signing import MAVLink, SigningState, share
        self.mav = MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.signing = SigningState()
        share(self.signing, self.mav)
        self.inbox: list = []
        self.sent = bytearray()
        self.bad_packets = self.sign_refused = 0

    def write(self, data: bytes) -> None:
        self.sent += data

    def flush(self) -> None:
        pass

    def poll(self) -> list:
        msgs, self.inbox = self.inbox, []
        return msgs

    def wait_readable(self, timeout_ms: int) -> bool:
        return bool(self.inbox)

    def close(self) -> None:
        pass


class InProcessAgent:
    """A real `Agent` driven by hand: `send` a message as a ground station (sysid 255), `wake` it,
    read what it answered with `replies`."""

    def __init__(self, sysid: int = 1, **cfg):
        from quadswarm.dialect import mavlink
        from quadswarm.sitl.agent import Agent
        from quadswarm.sitl.config import AgentConfig
        self.transport = MemoryTransport(sysid)
        cfg.setdefault("zenoh_connect", ())
        self.agent = Agent(AgentConfig(sysid=sysid, outs=[], **cfg), transport=self.transport)
        self.ap = self.agent.ap
        self._out = bytearray()
        self.gcs = mavlink.MAVLink(self, srcSystem=255, srcComponent=190)
        self._uplink, self._downlink = mavlink.MAVLink(None), mavlink.MAVLink(None)
        self._downlink.robust_parsing = True
        self.seen: list = []              # every message the agent sent, in order

    def write(self, data: bytes) -> None:     # the ground station's encoder writes here
        self._out += data

    def send(self, name: str, *args) -> None:
        """Encode a message as the ground station, parse it as the agent's transport would, queue it."""
        getattr(self.gcs, name + "_send")(*args)
        data, self._out = bytes(self._out), bytearray()
        self.transport.inbox += self._uplink.parse_buffer(data) or []

    def command(self, cmd: int, *params: float, target=(1, 1)):
        p = list(params) + [0.0] * (7 - len(params))
        self.send("command_long", target[0], target[1], cmd, 0, *p)
        return self.handle()

    def handle(self) -> list:
        """Handle the queued messages now (between wake-ups, as the paced loop does); the replies."""
        self.agent.receive()
        return self.replies()

    def wake(self, n: int = 1) -> list:
        for _ in range(n):
            self.agent.wake()
        return self.replies()

    def run_until(self, pred, sim_s: float) -> bool:
        """Wake until pred(self) holds, for at most sim_s of sim time."""
        end = self.agent.vehicle.t + sim_s
        while self.agent.vehicle.t < end:
            self.wake()
            if pred(self):
                return True
        return False

    def replies(self) -> list:
        data, self.transport.sent = bytes(self.transport.sent), bytearray()
        msgs = [m for m in self._downlink.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        self.seen += msgs
        return msgs

    def texts(self) -> list[str]:
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]
