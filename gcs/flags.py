"""`quadswarm gcs` flags, grouped by stage, and their translation into a service `Config`.

`--config RUN.toml` supplies any flag (keys are flag names; tables only group them; the
command line overrides the file). A demo scenario file (gcs/scenarios/*.toml) is a run file
too: gcs reads its `[gcs]` tables and leaves the `[demo]` table to `quadswarm demo`.
Degrees and the flags' text forms are turned into radians, arrays and dicts here; each
stage's config then validates itself, so a mistake is one line and exit code 2.
"""
from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import tomllib

from quadswarm import formation as fm
from quadswarm.cli import Parser, add_config_flag, parse_args_with_config, usage_error
from quadswarm.geodesy import Geodetic
from quadswarm.ports import BASE_PORT
from quadswarm.signing import key_from_flags

from .bringup import BringupConfig
from .choice import values
from .config import Config, RunConfig
from .fleet import DEFAULT_LINK_TIMEOUT_S, LINK_TIMEOUT_MIN_WALL_S
from .hub import LinkConfig
from .law_approach import ApproachConfig, ApproachKind
from .law_avoid import AvoidConfig
from .law_potential import Feedback, PotentialConfig
from .law_trim import TrimConfig
from .laws import METHODS, LawConfig, Method
from .membership import LeaderLoss, MembershipConfig
from .mission_plan import check_mission_file
from .path import Heading, parse_waypoints, read_path_file
from .plan import Anchor, PlanConfig
from .report import OnExit, ReportConfig
from .setpoints import OutputConfig
from .slots import ShapeConfig
from .view.server import parse_address


class _Parser(Parser):
    """The gcs parser; its errors about the copy of a scenario file name the file itself."""

    shown: dict = {}

    def error(self, message: str):
        for copy, name in self.shown.items():
            message = message.replace(copy, name)
        super().error(message)


def build_parser(prog="quadswarm gcs") -> Parser:
    # a default of 0 is given as the string "0" (argparse converts it), so that --help shows it:
    # the shared formatter leaves falsy defaults out
    p = _Parser(prog=prog, description="Fly N MAVLink vehicles in leader-follower formation.")
    g = p.add_argument_group("vehicles")
    g.add_argument("--count", type=int, default="0", help="vehicles on base-port .. base-port+count-1")
    g.add_argument("--base-port", type=int, default=BASE_PORT)
    g.add_argument("--host", default="127.0.0.1")
    g.add_argument("--url", action="append", default=[], help="udpout:HOST:PORT or udpin:HOST:PORT (repeatable)")
    g.add_argument("--expect", type=int, default="0", help="vehicles to wait for before starting (0: all addressed)")
    g.add_argument("--leader", type=int, default=None, help="leader sysid (unset: the lowest)")
    g.add_argument("--start-timeout", type=float, default=20.0,
                   help="wall s to wait for all vehicles before starting with those ready")
    g.add_argument("--swarm-origin", default=None, help="LAT,LON,ALT of the swarm frame (unset: the leader's origin)")
    g.add_argument("--shared-frame", action="store_true", help="treat every vehicle's LOCAL_NED as the swarm frame")
    g.add_argument("--takeoff-alt", default="2", help="m above ground; one value or SYSID:ALT,... (SYSID 0: the rest)")
    g.add_argument("--takeoff-clearance", type=float, default=1.0,
                   help="m: a vehicle takes off only while no flying vehicle of the swarm is this near its column "
                        "horizontally (0: off)")
    g.add_argument("--speedup-hint", type=float, default=1.0, help="expected sim speedup until it is measured")
    g.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key, 32 raw bytes: sign everything "
                   "sent, refuse unsigned telemetry (the agents' key)")
    g.add_argument("--signing-passphrase", metavar="TEXT", help="signing key = SHA-256 of TEXT (MAVProxy's)")
    g = p.add_argument_group("lost vehicles")
    g.add_argument("--link-timeout", type=float, default=DEFAULT_LINK_TIMEOUT_S,
                   help="sim s without a heartbeat or position after which a vehicle is lost "
                        f"(and at least {LINK_TIMEOUT_MIN_WALL_S:g} wall s, except with --lockstep)")
    g.add_argument("--leader-timeout", type=float, default=3.0,
                   help="sim s the followers hold after the leader is lost before --on-leader-loss acts")
    g.add_argument("--on-leader-loss", choices=values(LeaderLoss), default=LeaderLoss.PROMOTE.value,
                   help="promote: the lowest remaining sysid leads on along the path; land: the swarm lands")
    s = p.add_argument_group("shape")
    s.add_argument("--shape", choices=values(fm.ShapeKind), default=fm.ShapeKind.CIRCLE.value)
    s.add_argument("--size", type=float, default=1.5, help="circle radius / polygon side / spacing, m")
    s.add_argument("--offsets", default=None, help="file of body offsets 'x y z' per line (replaces --shape)")
    s.add_argument("--roll", type=float, default="0", help="shape roll theta_x, degrees")
    s.add_argument("--pitch", type=float, default="0", help="shape pitch theta_y, degrees")
    s.add_argument("--yaw", type=float, default="0", help="shape yaw theta_z, degrees")
    s.add_argument("--heading-locked", action="store_true", help="turn the shape with the leader's heading")
    s.add_argument("--wedge-angle", type=float, default=30.0, help="V half-angle, degrees")
    s.add_argument("--slots", default=None, help="pin followers to slots SYSID:SLOT,... (from 0; unset: by distance)")
    f = p.add_argument_group("formation law")
    f.add_argument("--method", choices=[str(m) for m in METHODS], default=Method.GEOMETRIC.value)
    f.add_argument("--approach", choices=values(ApproachKind), default=ApproachKind.SMOOTH.value,
                   help="geometric: a follower glides onto a newly assigned slot along a jerk-limited "
                        "profile (smooth), or its target steps there (step, the thesis's literal eq 6.2)")
    f.add_argument("--d-safe", type=float, default=1.0, help="collision avoidance distance, m")
    f.add_argument("--k-avoid", type=float, default=1.0, help="avoidance gain, m per m of intrusion")
    f.add_argument("--trim-gain", type=float, default=0.5,
                   help="1/s, integral on each vehicle's steady position error while at rest (0: off)")
    f.add_argument("--trim-leader-gain", type=float, default=0.1,
                   help="1/s, the leader's trim (it moves the whole formation onto the plan)")
    f.add_argument("--trim-limit", type=float, default=0.05, help="m, bound of that trim")
    f.add_argument("--hold-damping", type=float, default="0",
                   help="s: at rest each setpoint leads against the vehicle's velocity (from its positions) by this")
    f.add_argument("--rate", type=float, default=20.0, help="setpoint and record rate, Hz (sim time)")
    q = p.add_argument_group("potential field (--method potential)")
    q.add_argument("--k-att", type=float, default=5.0, help="attraction gain, 1/s")
    q.add_argument("--k-rep", type=float, default=30.0, help="repulsion gain (gradient form), 1/s")
    q.add_argument("--k-damp", type=float, default=0.2, help="relative-velocity damping, [0,1)")
    q.add_argument("--pf-mode", choices=values(fm.FieldMode), default=fm.FieldMode.TWO_D.value,
                   help="2d (common altitude), 3d, or 3d_yaw (the thesis's 4-D distance)")
    q.add_argument("--pf-feedback", choices=values(Feedback), default=Feedback.REFERENCE.value,
                   help="evaluate the field on the generated reference paths or on measured positions")
    q.add_argument("--pf-max-speed", type=float, default=2.0, help="speed bound, m/s")
    lp = p.add_argument_group("leader path")
    lp.add_argument("--path", default=None, help="waypoints N,E,D;N,E,D;... (NED m; D<0 above ground)")
    lp.add_argument("--path-file", default=None, help="file of 'N E D [DWELL]' lines")
    lp.add_argument("--dwell", type=float, default=5.0, help="s at each waypoint")
    lp.add_argument("--max-speed", type=float, default=0.5, help="leader path speed limit, m/s")
    lp.add_argument("--max-accel", type=float, default=0.5, help="m/s^2")
    lp.add_argument("--max-jerk", type=float, default=1.0, help="m/s^3 (0: trapezoidal profile)")
    lp.add_argument("--path-yaw", default="0", help="leader heading: degrees, or 'follow' (along each leg)")
    lp.add_argument("--max-yaw-rate", type=float, default=30.0, help="leader heading rate limit, deg/s")
    lp.add_argument("--mission", default=None,
                    help="upload this mission (QGC WPL or 'N E D [HOLD]' lines) and fly it in AUTO")
    lp.add_argument("--anchor", choices=values(Anchor), default=Anchor.PLAN.value,
                    help="place the shape around the leader's plan or its measured position")
    lp.add_argument("--anchor-slack", type=float, default=0.5,
                    help="m the measured leader may stray from its plan before the anchor follows it")
    lp.add_argument("--anchor-lag", type=float, default=1.0,
                    help="s of the plan's speed added to the slack (a leader trailing its plan at speed)")
    r = p.add_argument_group("run and report")
    r.add_argument("--duration", type=float, default=None, help="sim s after the start (unset: the path; 0: forever)")
    r.add_argument("--record", default=None, help="CSV of the run")
    r.add_argument("--record-keep", type=float, default=600.0,
                   help="with --duration 0 (no end): sim s of the record held in memory for the report and the live "
                        "view; older ticks go to a temporary file for --record, else are dropped; 0: hold all")
    r.add_argument("--tlog", default=None,
                   help="MAVLink telemetry log of every packet seen and sent (MAVProxy/QGroundControl .tlog)")
    r.add_argument("--settle-band", type=float, default=0.05, help="settle band around the slot, m")
    r.add_argument("--converge-band", type=float, default=0.01, help="convergence band on R_i and d_ij, m")
    r.add_argument("--max-wall", type=float, default=None, help="stop after this many wall seconds")
    r.add_argument("--lockstep", metavar="BOARD", default=None,
                   help="step on the swarm clock of `quadswarm spawn --lockstep --lockstep-gcs --board BOARD`: the "
                        "agents wait for each pass of the service, and the same run gives the same CSV")
    r.add_argument("--on-exit", choices=values(OnExit), default=OnExit.HOLD.value,
                   help="what the vehicles do when the service ends (hold: keep the last setpoint in GUIDED)")
    r.add_argument("--quiet", action="store_true")
    r.add_argument("--view", nargs="?", const="127.0.0.1:8080", default=None, metavar="[HOST:]PORT",
                   help="serve a live view of the swarm on http://HOST:PORT/ (flag alone: 127.0.0.1:8080; no HOST: loopback; 0.0.0.0: every interface)")
    add_config_flag(r)
    return p


def _number(text: str, flag: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{flag} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{flag} must be finite, got {text!r}")
    return v


def _takeoff_alt(text: str):
    if ":" not in text:
        return _number(text, "--takeoff-alt")
    alts = {}
    for part in text.split(","):
        k, _, v = part.partition(":")
        try:
            alts[int(k)] = _number(v, "--takeoff-alt")
        except ValueError:
            raise ValueError(f"--takeoff-alt must be ALT or SYSID:ALT,..., got {text!r}") from None
    return alts


def _plan(a) -> PlanConfig:
    if a.path and a.path_file:
        raise ValueError("give --path or --path-file, not both")
    waypoints, dwell = None, [a.dwell]
    if a.path:
        waypoints = parse_waypoints(a.path)
    elif a.path_file:
        waypoints, dws = read_path_file(a.path_file)
        dwell = [a.dwell if d is None else d for d in dws]
    if a.mission:
        check_mission_file(a.mission)
    follow = a.path_yaw.strip().lower() == Heading.FOLLOW
    return PlanConfig(waypoints, tuple(dwell), a.max_speed, a.max_accel, a.max_jerk or None,
                      Heading.FOLLOW if follow else math.radians(_number(a.path_yaw, "--path-yaw")),
                      math.radians(a.max_yaw_rate), a.mission, a.anchor, a.anchor_slack, a.anchor_lag)


def config_from_args(a) -> Config:
    """Parsed flags -> a Config; raises ValueError with a one-line reason."""
    potential = PotentialConfig(a.k_att, a.k_rep, a.k_damp, a.pf_mode, a.pf_max_speed, a.pf_feedback)
    law = LawConfig(a.method, ApproachConfig(a.approach), potential, AvoidConfig(a.d_safe, a.k_avoid),
                    TrimConfig(a.trim_gain, a.trim_leader_gain, a.trim_limit, damping=a.hold_damping))
    return Config(
        links=LinkConfig(a.count, a.base_port, a.host, tuple(a.url), a.speedup_hint,
                         key_from_flags(a.signing_key, a.signing_passphrase)),
        bringup=BringupConfig(_takeoff_alt(a.takeoff_alt), a.leader, a.expect, a.start_timeout,
                              Geodetic.parse(a.swarm_origin) if a.swarm_origin else None, a.shared_frame,
                              a.link_timeout, a.takeoff_clearance),
        membership=MembershipConfig(a.leader_timeout, a.on_leader_loss),
        shape=ShapeConfig(a.shape, a.size, a.offsets, math.radians(a.roll), math.radians(a.pitch),
                          math.radians(a.yaw), a.heading_locked, math.radians(a.wedge_angle),
                          ShapeConfig.parse_slots(a.slots)),
        law=law, plan=_plan(a), output=OutputConfig(a.rate),
        report=ReportConfig(a.record, a.settle_band, a.converge_band, on_exit=a.on_exit, tlog=a.tlog,
                            record_keep=a.record_keep),
        run=RunConfig(a.duration, a.max_wall, quiet=a.quiet, view=parse_address(a.view) if a.view else None,
                      lockstep=a.lockstep))


# ---- --config FILE, where FILE may be a demo scenario --------------------------------------
def read_toml(path: str) -> dict:
    """A TOML file as a dict; ValueError with a one-line reason."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ValueError(f"a setting must be a number, string, boolean or list, got {v!r}")


def _toml_text(table: dict, prefix: str = "") -> str:
    """A table of flag settings (values and sub-tables) as TOML text."""
    lines, subs = [], []
    for k, v in table.items():
        name = prefix + json.dumps(k)
        if isinstance(v, dict):
            subs.append(f"\n[{name}]\n" + _toml_text(v, name + "."))
        else:
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    return "\n".join(lines) + "".join(subs) + "\n"


def _without_demo(argv: list, tmpdir: str) -> tuple[list, dict]:
    """argv with a `--config FILE` that has a [demo] table pointed at a copy without it; {copy: FILE}."""
    for i, tok in enumerate(argv):
        inline = tok.startswith("--config=")
        path = tok.split("=", 1)[1] if inline else (argv[i + 1] if tok == "--config" and i + 1 < len(argv) else None)
        if path is None:
            continue
        data = read_toml(path)
        if "demo" not in data:
            return argv, {}
        copy = os.path.join(tmpdir, "run.toml")
        with open(copy, "w", encoding="utf-8") as fh:
            fh.write(_toml_text({k: v for k, v in data.items() if k != "demo"}))
        return argv[:i] + [f"--config={copy}"] + argv[i + (1 if inline else 2):], {copy: path}
    return argv, {}


def parse(argv, prog="quadswarm gcs"):
    """Flags (and --config FILE) -> argparse namespace; SystemExit as argparse (2 with one line)."""
    p = build_parser(prog)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            argv, p.shown = _without_demo(list(argv), tmp)
        except ValueError as exc:
            p.error(f"--config {exc}")
        return parse_args_with_config(p, argv)


def config_from_argv(argv, prog="quadswarm gcs"):
    """A Config from the command line, or the exit code (0 after --help, 2 after a mistake)."""
    try:
        a = parse(sys.argv[1:] if argv is None else argv, prog)
    except SystemExit as exc:          # --help (0) or a flag error already printed (2)
        return int(exc.code or 0)
    try:
        return config_from_args(a)
    except (ValueError, OSError) as exc:
        return usage_error(prog, str(exc))
