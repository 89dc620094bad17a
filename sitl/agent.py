"""`quadswarm agent`: one simulated vehicle, an ArduCopter-like MAVLink 2 SITL over UDP.

The process wires three pieces that meet at the state snapshot (`sitl/state.py`):

    vehicle (physics + LQR)  <-  autopilot (sitl/autopilot/: modes, reference, missions)
                 \\-> VehicleState snapshot ->  MAVLink services (sitl/mavlink/), the neighbour link
    services  -> typed requests ->  autopilot

and runs them in one loop paced on SIM time (`pacer.Pacer`): each wake-up integrates ``--wake-ms``
of sim time (20 physics steps of 2 ms by default; while disarmed on the ground up to 100 ms), then
sleeps until wall time catches up with sim time / speedup (``--speedup max`` never sleeps),
answering datagrams as they come meanwhile. Every timestamp (time_boot_ms, SYSTEM_TIME) and every
flight timeout (GCS failsafe, disarm delay, waypoint hold) is sim time.

`Agent.services` is the per-wake list: each entry's `tick()` runs, in order, after the physics step
and the snapshot refresh. The MAVLink services with per-wake work are there, and the neighbour
link first: under spawn the host's board (`board_link.BoardLink`: the agent writes its slot every
wake-up and reads its neighbours there; it opens no Zenoh session, the host's session does that
for all of them), standalone a Zenoh session of its own (`zenoh_plane.NeighbourLink`).

MAVLink 2 signing: the transport's parser checks signatures and its encoder signs
(quadswarm.signing); `mavlink/signing.py` sets the key at start and on SETUP_SIGNING.
"""
from __future__ import annotations

import hashlib
import math
import os
import signal
import socket
import sys
import time

from quadswarm.cli import parse_args_with_config, usage_error

from .autopilot import Autopilot, Params, Severity
from quadswarm.board import SlotWriter

from .avoidance import compile_now
from .board_link import BoardLink
from .pacer import Pacer
from .config import AgentConfig, build_parser, config_from_args
from .mavlink import build_services
from .mavlink.host import Host
from .mavlink.registry import Registry
from .mavlink.link_service import overrides
from .mavlink.signing import SigningService, startup_key, streams_file
from .mavlink.streams import StreamService
from .mavlink.udp import UdpTransport, parse_endpoint
from .state import VehicleState
from .barrier import Lockstep
from .warmup import warm_up
from .zenoh_plane import NeighbourLink, PlaneSettings, ZenohPlane

IDLE_WAKE_S = 0.1     # longest wake-up while disarmed on the ground (see Agent.next_dt)


class Agent:
    def __init__(self, cfg: AgentConfig, vehicle=None, transport=None, board=None):
        """vehicle, transport: the agent builds its own (the physics, a UDP socket) unless given;
        board: the spawn's shared board (`board.py`), where the agent writes its slot every wake-up."""
        self.cfg = cfg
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
            vehicle = Vehicle(pos_ned=cfg.start_ned, yaw=math.radians(cfg.yaw_deg))
        self.vehicle = vehicle
        key, key_store = startup_key(cfg.signing_key_file, cfg.signing_passphrase, cfg.params_file)
        self.dt = round(cfg.wake_ms / 1000.0 / vehicle.dt) * vehicle.dt
        self.ap = Autopilot(vehicle, self.params, cfg.origin)
        self.transport = transport or UdpTransport(cfg.sysid, (cfg.bind, cfg.port),
                                                   [parse_endpoint(o) for o in cfg.outs])
        uid = int.from_bytes(hashlib.blake2b(
            f"{socket.gethostname()}:{cfg.port}:{cfg.sysid}:{cfg.start_ned}".encode(), digest_size=8).digest(), "little")
        epoch = cfg.epoch
        if epoch is not None:
            self.state = VehicleState(cfg.sysid, uid, cfg.origin, epoch.unix_us)
            self.pacer = Pacer(cfg.speedup, 0.0, epoch.monotonic())
        else:
            self.state = VehicleState(cfg.sysid, uid, cfg.origin, int(time.time() * 1e6))
            self.pacer = Pacer(cfg.speedup, vehicle.t)
        self.slot = SlotWriter(board, cfg.sysid, self.dt) if board is not None else None
        if cfg.lockstep and self.slot is None:
            raise ValueError("lockstep needs the swarm's board (spawn --lockstep)")
        self.lockstep = Lockstep(self.slot) if cfg.lockstep else None
        self._refresh_state()
        self.host = Host(self.transport.mav, self.state, self.ap, self.params, self.set_param)
        self.registry = Registry(cfg.sysid, lambda text: self.host.statustext(Severity.ERROR, text))
        self.signing = self.transport.signing
        if key is not None:
            self.signing.enable(key)
        mavlink_services = build_services(self.host, self.registry, self.dt)
        signing = SigningService(self.host, self.signing, key_store,
                                 streams_file(cfg.signing_key_file, cfg.params_file, cfg.sysid))
        signing.register(self.registry)
        mavlink_services.insert(0, signing)
        self._signing_service = signing
        self.streams = next(s for s in mavlink_services if isinstance(s, StreamService))
        self.services = [s for s in mavlink_services if overrides(s, "tick")]
        self._settlers = [s for s in mavlink_services if overrides(s, "settle")]
        # neighbours: on a spawn's board (its host session carries them to other hosts), or, standalone,
        # from a Zenoh session of the agent's own
        warn = lambda text: self.host.statustext(Severity.WARNING, text)  # noqa: E731
        self.neighbour_link = None
        if self.slot is not None:
            self.neighbour_link = BoardLink(self.slot, self.state, self.params, self.ap.set_neighbours,
                                            lockstep=cfg.lockstep, say=warn)
        elif cfg.zenoh_connect:
            compile_now()                        # not at the first neighbour, mid-flight
            plane = ZenohPlane(cfg.sysid, PlaneSettings(cfg.swarm, cfg.zenoh_connect, cfg.zenoh_config))
            self.neighbour_link = NeighbourLink(plane, self.state, self.params, self.ap.set_neighbours, warn)
        if self.neighbour_link is not None:
            self.services.insert(0, self.neighbour_link)
        self.running = True
        for prob in self.param_problems:
            self.host.statustext(Severity.WARNING, prob)

    def set_param(self, name: str, value: float):
        """PARAM_SET: the table checks and applies; a --params file is saved at once."""
        done = self.params.set(name, value)
        if done.ok and self.cfg.params_file:
            try:
                self.params.save(self.cfg.params_file)
            except OSError as e:
                self.host.statustext(Severity.WARNING, f"param save failed: {e.strerror}")
        return done

    def _refresh_status(self) -> None:
        self.state.refresh_status(self.ap)
        self._refresh_counts()

    def _refresh_state(self) -> None:
        self.state.refresh(self.ap)
        self._refresh_counts()
        self.state.load_permille = self.pacer.load_permille

    def _refresh_counts(self) -> None:
        st, tr = self.state, self.transport
        st.bad_packets, st.sign_refused, st.sign_replays = tr.bad_packets, tr.sign_refused, tr.signing.replays

    # -- one wake-up
    def receive(self) -> None:
        """Handle every datagram waiting on the socket."""
        for msg in self.transport.poll():
            if self.registry.dispatch(msg):
                self._refresh_status()
                self.host.run_deferred()
                for s in self._settlers:
                    s.settle()

    def idle(self) -> bool:
        """Disarmed and standing on the ground: nothing moves, so the agent may wake less often."""
        v = self.vehicle
        return not v.armed and v.landed

    def next_dt(self) -> float:
        """Sim seconds the next wake-up integrates: --wake-ms, or while idle up to IDLE_WAKE_S but never
        longer than the fastest enabled telemetry stream's or, while anyone reads its state, the plane's
        interval (rates hold on the ground too)."""
        if not self.idle() or self.lockstep is not None:    # lockstep: every agent on one grid
            return self.dt
        fastest = self.streams.fastest_interval()
        if self._published():                   # the plane publishes on the ground too
            fastest = min(fastest, 1.0 / self.params["ZN_RATE"])
        n = int(min(IDLE_WAKE_S, fastest) / self.dt + 1e-9)
        return self.dt * max(1, n)

    def _published(self) -> bool:
        """Someone may read this agent's state at ZN_RATE: its own Zenoh session's observers, or those of
        its host session while anyone subscribes to what it publishes (no Zenoh at all: no one)."""
        if isinstance(self.neighbour_link, BoardLink):
            return bool(self.cfg.zenoh_connect) and self.neighbour_link.listened
        return self.neighbour_link is not None

    def wake(self, dt: float | None = None, look: bool = True) -> None:
        if look and self.transport.wait_readable(0):
            self.receive()
        ap, v = self.ap, self.vehicle
        dt = self.dt if dt is None else dt
        ap.update(dt)
        v.advance(dt)
        ap.post()
        self._refresh_state()
        for s in self.services:
            s.tick()
        self.transport.flush()
        if self.slot is not None:
            self._write_slot()
            if self.lockstep is not None:
                self.lockstep.arrived(v.t)

    def _write_slot(self) -> None:
        st = self.state
        self.slot.write(st.t, st.pos_ned, st.vel_ned, st.euler[2], st.armed, st.mode)

    def serve(self, timeout_s: float) -> None:
        """Wait up to timeout_s for datagrams and answer them."""
        if self.transport.wait_readable(timeout_s):
            self.receive()
            self.transport.flush()

    def run(self) -> None:
        """Run until ``self.running`` is cleared (signal) or --duration sim seconds have passed."""
        v, pacer, transport = self.vehicle, self.pacer, self.transport
        if v.t == 0.0 and self.lockstep is not None:
            # in lockstep a swarm starts at 0 (the first forks wait at the barrier for the last); an agent
            # started again joins at the slowest live agent's time, on the same grid
            v.start_clock(round(self.lockstep.slowest() / v.dt))
        elif v.t == 0.0 and self.cfg.epoch is not None:
            v.start_clock(self.cfg.epoch.first_step(self.dt, v.dt))    # the swarm's time from the first wake-up
        if self.slot is not None:
            # the first write, once the agent is built: a barrier waits for an expected slot until then
            # (START_GRACE_S), and would drop one written early whose agent is slow to build (1 s)
            self._refresh_state()
            self._write_slot()
        end_t = v.t + self.cfg.duration if self.cfg.duration > 0 else math.inf
        perf = time.perf_counter
        while self.running and v.t < end_t - 1e-9:
            if self.lockstep is not None:
                self.lockstep.wait(v.t, self.serve, lambda: self.running)
                if not self.running:
                    break
            w0 = perf()
            # paced: datagrams were handled while waiting for this tick, no need to look again; in lockstep,
            # look: what a lockstep service sent before releasing this step must act in it, every run
            self.wake(self.next_dt(), look=not pacer.paced or self.lockstep is not None)
            delay = pacer.woke(perf() - w0, v.t)
            # sleep until the next tick in poll(): a datagram that arrives meanwhile is handled at
            # once (replies and ACKs go out without waiting for the tick; physics waits for it)
            while delay > 0:
                if not transport.wait_readable(delay):
                    break
                self.receive()
                transport.flush()
                delay = pacer.delay(v.t)

    def close(self) -> None:
        self._signing_service.save()
        if self.slot is not None:
            self.slot.stop()
        if isinstance(self.neighbour_link, NeighbourLink):
            self.neighbour_link.close()
        self.transport.close()


EXIT_SETTING, EXIT_PORT = 2, 3     # spawn's children: a setting refused, a port it cannot listen on (never flew)


def run_config(cfg: AgentConfig, install_signals: bool = True, board=None, prog: str = "quadswarm agent",
               port_exit: int = 1) -> int:
    """Build and run one agent until SIGTERM (and SIGINT, with install_signals); returns an exit code:
    EXIT_SETTING for a setting it refuses, port_exit for a port it cannot listen on (`quadswarm agent`
    exits 1; spawn's children EXIT_PORT, so spawn knows a restart would fail alike). Used by `main`, by
    spawn's children and by the test fork server (board: the host's shared board, see `Agent`); prog
    prefixes what it says on stderr."""
    child = prog != "quadswarm agent"       # a spawn says which of its agents it means
    try:
        if cfg.clock == "zenoh" and cfg.epoch is None:
            from .clock_server import fetch
            cfg.epoch = fetch(cfg.swarm, cfg.zenoh_connect, cfg.zenoh_config)
            warm_up()              # the kernel's first compile would otherwise put it a debt behind the epoch
            if cfg.epoch.speedup != cfg.speedup:
                raise ValueError(f"the swarm clock runs at speedup {cfg.epoch.speedup:g}, this agent at "
                                 f"{cfg.speedup:g}: give --speedup {cfg.epoch.speedup:g}")
        agent = Agent(cfg, board=board)
    except ValueError as e:
        print(f"{prog}: error: {f'agent sysid {cfg.sysid}: ' if child else ''}{e}", file=sys.stderr)
        return EXIT_SETTING
    except OSError as e:
        print(f"{prog}: error: {'agent ' if child else ''}sysid {cfg.sysid}: cannot listen on "
              f"{cfg.bind}:{cfg.port}: {e.strerror or e}", file=sys.stderr)
        return port_exit
    for prob in agent.param_problems:
        print(f"{prog}: warning: {prob}", file=sys.stderr)

    def stop(signum, frame):
        agent.running = False
    signal.signal(signal.SIGTERM, stop)
    if install_signals:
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
    args = parse_args_with_config(parser, argv)
    try:
        cfg = config_from_args(args)
    except ValueError as e:
        return usage_error(parser.prog, str(e))
    if cfg.params_file and os.path.exists(cfg.params_file) and not os.access(cfg.params_file, os.R_OK):
        return usage_error(parser.prog, f"--params {cfg.params_file}: not readable")
    return run_config(cfg)


if __name__ == "__main__":
    sys.exit(main())
