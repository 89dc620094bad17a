"""One agent's settings (`AgentConfig`) and the flags `quadswarm agent` and `quadswarm spawn` share.

A whole run can be given as a TOML file (`--config RUN.toml`, keys are flag names, tables group
them as --help does); flags on the command line override it. A bad value is a one-line error
and exit code 2: the checks here raise ValueError naming the flag.
"""
from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field

from quadswarm.cli import Parser, add_config_flag, parse_speedup, parse_triple
from quadswarm.geodesy import DEFAULT_ORIGIN, Geodetic
from quadswarm.ports import BASE_PORT, GCS_OUT
from quadswarm.signing import key_from_flags

from .autopilot.control import POS_LIMIT_M
from .mavlink.udp import parse_endpoint
from .neighbours import check_swarm_name
from .epoch import SwarmEpoch
from .zenoh_session import DEFAULT_ENDPOINT, check_endpoint

DEFAULT_WAKE_MS = 40.0


@dataclass
class AgentConfig:
    """Validated settings for one agent (from flags by `config_from_args`, or built by spawn)."""
    sysid: int = 1
    port: int | None = None              # None: base_port + sysid - 1
    base_port: int = BASE_PORT
    bind: str = "127.0.0.1"
    outs: list = field(default_factory=lambda: [GCS_OUT])
    start_ned: tuple = (0.0, 0.0, 0.0)   # swarm frame, m; the ground height is start_ned[2]
    yaw_deg: float = 0.0
    origin: Geodetic = DEFAULT_ORIGIN    # the swarm's LOCAL_NED origin
    speedup: float = 1.0                 # sim s per wall s; inf: never sleep
    params_file: str | None = None
    wake_ms: float = DEFAULT_WAKE_MS
    duration: float = 0.0                # sim s; 0: run on
    swarm: str = "local"                 # the Zenoh key space: quadswarm/<swarm>/...
    zenoh_connect: tuple = (DEFAULT_ENDPOINT,)   # empty: no Zenoh plane
    zenoh_config: str | None = None      # JSON5 file of any Zenoh setting
    clock: str = "local"                 # local: own boot, or the epoch below; zenoh: fetch the swarm's epoch
    epoch: SwarmEpoch | None = None      # the swarm clock's epoch (spawn sets it before forking)
    lockstep: bool = False               # wait at the board's barrier every wake-up (spawn --lockstep)
    signing_key_file: str | None = None  # MAVLink 2 signing: 32 raw bytes (sitl/mavlink/signing.py)
    signing_passphrase: str | None = field(default=None, repr=False)   # or SHA-256 of this

    def __post_init__(self):
        if self.port is None:
            self.port = self.base_port + self.sysid - 1
        self.outs = list(self.outs)
        self.start_ned = tuple(self.start_ned)
        self.zenoh_connect = tuple(self.zenoh_connect)


# ---------------------------------------------------------------- flags both commands take
def add_network_flags(g) -> None:
    g.add_argument("--base-port", type=int, default=BASE_PORT,
                   help="port of sysid 1: sysid K listens on base-port + K - 1")
    g.add_argument("--bind", default="127.0.0.1", help="address to listen on")
    g.add_argument("--listen-all", action="store_true",
                   help="listen on every interface (same as --bind 0.0.0.0): anyone who can reach the port "
                        "can command the vehicle unless signing is on")
    g.add_argument("--out", action="append", metavar="udp:HOST:PORT",
                   help=f"also stream to this address; repeatable, 'none' for no target (default: {GCS_OUT})")


def add_signing_flags(g) -> None:
    g.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key, 32 raw bytes: sign everything sent, refuse unsigned or wrongly "
                        "signed commands; SETUP_SIGNING rewrites FILE. Neither flag: the key SETUP_SIGNING left "
                        "beside --params, if any, else unsigned")
    g.add_argument("--signing-passphrase", metavar="TEXT",
                   help="signing key = SHA-256 of TEXT, as MAVProxy's 'signing setup TEXT' (visible in ps: "
                        "prefer --signing-key)")


def parse_signing(a) -> tuple[str | None, str | None]:
    """(key file, passphrase) from the signing flags, checked; raises ValueError naming the flag."""
    key_from_flags(a.signing_key, a.signing_passphrase)
    return a.signing_key, a.signing_passphrase


def add_origin_flag(g) -> None:
    g.add_argument("--origin", default=f"{DEFAULT_ORIGIN.lat},{DEFAULT_ORIGIN.lon},{DEFAULT_ORIGIN.alt:g}",
                   metavar="LAT,LON,ALT", help="the swarm's shared LOCAL_NED origin (deg, deg, m AMSL)")


def add_time_flags(g) -> None:
    g.add_argument("--speedup", default="1", metavar="S|max", help="sim seconds per wall second; 'max' never sleeps")
    g.add_argument("--wake-ms", type=float, default=DEFAULT_WAKE_MS,
                   help="sim milliseconds integrated per wake-up, a multiple of 2 (streams run at up to "
                        "1000/MS Hz: 40 gives 25 Hz, 20 gives 50 Hz)")
    g.add_argument("--duration", type=float, default=0.0, help="stop after this many sim seconds, 0 runs on")
    g.add_argument("--clock", default="local", choices=("local", "zenoh"),
                   help="local: sim time from this process's start (spawn: one epoch for all its agents); "
                        "zenoh: join the swarm clock served on quadswarm/SWARM/clock (by quadswarm clock, or a spawn given "
                        "this, which serves its own if none answers within 3 s)")


def add_zenoh_flags(g) -> None:
    g.add_argument("--swarm", default="local", metavar="NAME",
                   help="the swarm's name: its Zenoh keys are quadswarm/NAME/...")
    g.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh router to connect to, repeatable; 'none' for no Zenoh (a spawn's agents still meet "
                        f"at its board) (default: {DEFAULT_ENDPOINT})")
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="JSON5 file of Zenoh settings (TLS, mTLS, ...); flags above fill what it leaves unset")


def parse_zenoh(a) -> tuple[str, tuple, str | None]:
    """(swarm, connect endpoints, config file) from the Zenoh flags; raises ValueError naming the flag."""
    try:
        swarm = check_swarm_name(a.swarm)
    except ValueError as e:
        raise ValueError(f"--swarm: {e}") from None
    given = a.zenoh_connect or [DEFAULT_ENDPOINT]
    connect = () if any(e.strip().lower() == "none" for e in given) else tuple(given)
    for e in connect:
        check_endpoint(e, "--zenoh-connect")
    cfg = a.zenoh_config
    if cfg is not None:
        try:
            with open(cfg, encoding="utf-8"):
                pass
        except OSError as e:
            raise ValueError(f"--zenoh-config {cfg}: {e.strerror}") from None
    return swarm, connect, cfg


def parse_origin(text: str) -> Geodetic:
    """--origin LAT,LON,ALT; raises ValueError naming the flag."""
    try:
        return Geodetic.parse(text)
    except ValueError as e:
        raise ValueError(f"--origin: {e}") from None


def parse_outs(outs, resolve: bool) -> list[str]:
    """--out values ('none' dropped); each checked, and its host looked up if resolve."""
    checked = []
    for o in (outs or [GCS_OUT]):
        if o.strip().lower() == "none":
            continue
        host, _ = parse_endpoint(o)
        if resolve:
            try:
                socket.gethostbyname(host)
            except OSError:
                raise ValueError(f"--out {o}: cannot resolve {host!r}") from None
        checked.append(o)
    return checked


def check_time(a) -> None:
    if not (math.isfinite(a.wake_ms) and 2 <= a.wake_ms <= 1000):
        raise ValueError("--wake-ms must be 2..1000")
    if not (math.isfinite(a.duration) and a.duration >= 0):
        raise ValueError("--duration must be >= 0")


# ---------------------------------------------------------------- quadswarm agent
def build_parser(prog: str = "quadswarm agent") -> Parser:
    p = Parser(prog=prog, description="One simulated quadrotor speaking MAVLink 2 over UDP like an ArduCopter.")
    add_config_flag(p)
    g = p.add_argument_group("identity and network")
    g.add_argument("--sysid", type=int, default=1, help="MAVLink system id, 1..250")
    g.add_argument("--port", type=int, help="UDP port to listen on (default: base-port + sysid - 1)")
    add_network_flags(g)
    add_signing_flags(p.add_argument_group("security (MAVLink 2 signing)"))
    g = p.add_argument_group("vehicle")
    g.add_argument("--start", default="0,0,0", metavar="N,E,D",
                   help="start position in the swarm frame, m; it stands on the ground there")
    g.add_argument("--yaw", type=float, default=0.0, help="start heading, degrees")
    add_origin_flag(g)
    g.add_argument("--params", metavar="FILE", help="parameter file to load at start and save on every PARAM_SET")
    add_time_flags(p.add_argument_group("time"))
    add_zenoh_flags(p.add_argument_group("neighbour plane (Zenoh)"))
    return p


def config_from_args(a) -> AgentConfig:
    """Raises ValueError with a one-line message on any bad value."""
    if not 1 <= a.sysid <= 250:
        raise ValueError(f"--sysid must be 1..250, got {a.sysid}")
    if not 1 <= a.base_port <= 65535:
        raise ValueError(f"--base-port out of range: {a.base_port}")
    port = a.port if a.port is not None else a.base_port + a.sysid - 1
    if not 1 <= port <= 65535:
        raise ValueError(f"listen port out of range: {port}")
    outs = parse_outs(a.out, resolve=True)
    start_ned = parse_triple(a.start, "--start")
    if max(abs(v) for v in start_ned) > POS_LIMIT_M:
        raise ValueError("--start out of range")
    origin = parse_origin(a.origin)
    speedup = parse_speedup(a.speedup)
    if not math.isfinite(a.yaw):
        raise ValueError("--yaw must be finite")
    check_time(a)
    swarm, connect, zconf = parse_zenoh(a)
    key_file, passphrase = parse_signing(a)
    bind = "0.0.0.0" if a.listen_all else a.bind
    if a.clock == "zenoh" and not connect:
        raise ValueError("--clock zenoh needs a Zenoh router (--zenoh-connect)")
    return AgentConfig(a.sysid, port, a.base_port, bind, outs, start_ned, a.yaw, origin, speedup, a.params,
                       a.wake_ms, a.duration, swarm, connect, zconf, clock=a.clock,
                       signing_key_file=key_file, signing_passphrase=passphrase)
