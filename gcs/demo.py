"""`quadswarm demo` (= `make demo`): the thesis's section 6.4 experiment, both methods.

The scenario is a TOML file (default: gcs/scenarios/thesis-6.4.toml, shipped in the package;
copy it and pass --scenario to change it). For each method it starts a leader and three
followers as `quadswarm agent` processes on the ground under the thesis's initial positions
(each takes off to its own altitude), flies the formation service in-process with the
scenario's `quadswarm gcs` flags (circle R = 1.5 m; leader path (1,0,2) -> ... -> (5,0,2),
altitude 2 m, with a dwell at each waypoint) faster than real time, then stops the agents.
It prints tables 6.1 and 6.2 beside the thesis's values, both methods' convergence times and
the followers' settle times, and writes the run CSVs, the plots and the tables into --out-dir.
Every agent also streams its telemetry to --gcs-out (default udp:127.0.0.1:14550, where
QGroundControl listens), so a ground station opened beside the demo shows the formation live;
`--gcs-out none` turns that off (the tests do).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

from quadswarm import formation as fm
from quadswarm.cli import Parser, usage_error
from quadswarm.ports import BASE_PORT, GCS_OUT, free_port_block
from quadswarm.signing import key_from_passphrase

from . import flags, tables
from .config import Config
from .laws import Method
from .plot import plot_compare, plot_run
from .service import FormationService

SCENARIO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scenarios", "thesis-6.4.toml")
BOTH = "both"             # --method: each of Method in turn


def check_gcs_out(text: str) -> str:
    """'none' or 'udp:HOST:PORT' (the agents' --out form); ValueError with a one-line reason."""
    if text == "none":
        return text
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--gcs-out must be udp:HOST:PORT or none, got {text!r}")
    return text


def _point(value, what: str) -> tuple:
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) for v in value)
            and all(math.isfinite(v) for v in value)):
        raise ValueError(f"{what} must be [x, y, altitude], got {value!r}")
    return tuple(float(v) for v in value)


@dataclasses.dataclass(frozen=True)
class Run:
    """One run of a scenario: the followers' starts (x, y, altitude) and its own gcs flags."""

    name: str
    followers_start: tuple
    gcs: dict

    def gcs_argv(self) -> list:
        """This run's gcs flags as command-line tokens (they override the scenario's [gcs] tables)."""
        out = [] if "method" in self.gcs else [f"--method={self.name}"]
        for key, value in self.gcs.items():
            if isinstance(value, bool):
                out += [f"--{key}"] if value else []
            elif isinstance(value, (int, float, str)):
                out.append(f"--{key}={value}")
            else:
                raise ValueError(f"runs.{self.name}.gcs.{key}: a value must be a number, string or boolean")
        return out


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A demo scenario file: [demo] (speedup, dwell-first, leader-start, runs.<name>) and [gcs] flags."""

    path: str
    speedup: float
    dwell_first: float
    leader_start: tuple
    runs: dict

    @classmethod
    def load(cls, path: str = SCENARIO) -> "Scenario":
        """Read and check a scenario; ValueError with a one-line reason."""
        demo = flags.read_toml(path).get("demo")
        if not isinstance(demo, dict):
            raise ValueError(f"{path}: no [demo] table")
        unknown = set(demo) - {"speedup", "dwell-first", "leader-start", "runs"}
        if unknown:
            raise ValueError(f"{path}: unknown [demo] setting {sorted(unknown)[0]!r}")
        runs = {}
        for name, r in demo.get("runs", {}).items():
            if not isinstance(r, dict) or set(r) - {"followers-start", "gcs"} or not isinstance(r.get("gcs", {}), dict):
                raise ValueError(f"{path}: [demo.runs.{name}] takes followers-start and gcs")
            starts = r.get("followers-start")
            if not isinstance(starts, list) or not starts:
                raise ValueError(f"{path}: demo.runs.{name}.followers-start must list [x, y, altitude] points")
            runs[name] = Run(name, tuple(_point(p, f"demo.runs.{name}.followers-start") for p in starts),
                             dict(r.get("gcs", {})))
        try:
            speedup, dwell_first = float(demo.get("speedup", 10.0)), float(demo.get("dwell-first", 15.0))
        except (TypeError, ValueError):
            raise ValueError(f"{path}: demo.speedup and demo.dwell-first must be numbers") from None
        return cls(path, speedup, dwell_first, _point(demo.get("leader-start"), "demo.leader-start"), runs)

    def run_for(self, method: str, pf_mode: str = fm.FieldMode.TWO_D) -> Run:
        """The run of `method` (a Method); the potential field in 3-D is a run of its own."""
        three_d = method == Method.POTENTIAL and pf_mode == fm.FieldMode.THREE_D
        name = "potential-3d" if three_d else str(method)
        if name not in self.runs:
            raise ValueError(f"{self.path}: no [demo.runs.{name}]")
        return self.runs[name]

    def starts(self, run: Run) -> list:
        """Leader then followers, (x, y, altitude) as the thesis gives them."""
        return [self.leader_start, *run.followers_start]

    def gcs_config(self, run: Run, base_port: int, record: str | None, quiet: bool = True,
                   speedup: float | None = None, dwell_first: float | None = None,
                   dwell: float | None = None) -> Config:
        """The service Config of one run: the [gcs] flags, the run's, then the demo's own.

        ValueError for a bad value; SystemExit(2) after a bad flag (the parser printed one line)."""
        starts = self.starts(run)
        argv = ["--config", self.path, f"--count={len(starts)}", f"--base-port={base_port}",
                "--takeoff-alt=" + ",".join(f"{k}:{p[2]:g}" for k, p in enumerate(starts, 1)),
                f"--speedup-hint={_hint(speedup or self.speedup):g}", *run.gcs_argv()]
        argv += (["--quiet"] if quiet else []) + ([f"--record={record}"] if record else [])
        argv += [f"--dwell={dwell:g}"] if dwell is not None else []
        cfg = flags.config_from_args(flags.parse(argv, "quadswarm demo"))
        dw = cfg.plan.dwell[-1]
        n = len(cfg.plan.waypoints) if cfg.plan.waypoints is not None else 1
        first = self.dwell_first if dwell_first is None else dwell_first
        return dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, dwell=(first,) + (dw,) * (n - 1)))


def _hint(speedup: float) -> float:
    """The service's speedup hint: a swarm at --speedup max runs at some tens, as measured here."""
    return speedup if math.isfinite(speedup) else 50.0


def start_swarm(positions_alt, base_port: int, speedup: float, layout_dir: str, extra=(),
                gcs_out: str = GCS_OUT) -> subprocess.Popen:
    """`quadswarm spawn` of one agent per position (x, y, altitude), on the ground under it: sysid 1.. on
    base_port.., with its own Zenoh router on a free loopback port (the demo's agents avoid each other on
    board, as any swarm does, and never join another swarm's key space), each also streaming to
    `gcs_out` (a ground station's udp:HOST:PORT, or none)."""
    layout = os.path.join(layout_dir, "layout.txt")
    with open(layout, "w", encoding="utf-8") as f:
        f.writelines(f"{x},{y},0\n" for x, y, _alt in positions_alt)
    router = f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}"
    pace = f"{speedup:g}" if math.isfinite(speedup) else "max"
    cmd = [sys.executable, "-m", "quadswarm", "spawn", "--count", str(len(positions_alt)), "--layout", layout,
           "--base-port", str(base_port), "--speedup", pace, "--out", gcs_out, "--router", router,
           "--swarm", f"demo{os.getpid()}", "--quiet", *extra]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL)


def stop_swarm(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def fly(scenario: Scenario, method: str, out_dir: str | None = None, base_port=None, quiet=True, log=print,
        pf_mode=fm.FieldMode.TWO_D, speedup=None, dwell_first=None, dwell=None, gcs_out: str = GCS_OUT, lockstep=False,
        signing_passphrase: str | None = None):
    """Spawn the agents (streaming to `gcs_out` as well), fly one run of the scenario with `method`,
    stop them; returns the service Result. With `lockstep` the agents and the service step on one
    swarm clock (gcs.lockstep), and the run is repeatable: the same CSV every time. With
    `signing_passphrase` everything is MAVLink 2 signed with its key (as MAVProxy's `signing setup`)."""
    run = scenario.run_for(method, pf_mode)
    speedup = speedup or scenario.speedup
    base = base_port or free_port_block(len(scenario.starts(run)))
    rec = os.path.join(out_dir, f"run_{method}.csv") if out_dir else None
    cfg = scenario.gcs_config(run, base, rec, quiet, speedup, dwell_first, dwell)
    tmp = tempfile.mkdtemp(prefix="quadswarm-demo-")
    extra = ()
    if lockstep:
        board = os.path.join(tmp, "swarm.board")
        extra = ("--lockstep", "--lockstep-gcs", "--board", board)
        cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, lockstep=board))
    if signing_passphrase:
        extra += ("--signing-passphrase", signing_passphrase)
        cfg = dataclasses.replace(cfg, links=dataclasses.replace(cfg.links, signing_key=key_from_passphrase(
            signing_passphrase)))
    swarm = start_swarm(scenario.starts(run), base, speedup, tmp, extra, gcs_out=gcs_out)
    try:
        t = time.monotonic()
        svc = FormationService(cfg)
        stop = threading.Event()

        def watchdog():   # a swarm that dies ends the run at once (instead of waiting for it)
            while not stop.wait(0.2):
                if swarm.poll() is not None:
                    svc.log(f"the swarm exited with code {swarm.returncode}")
                    svc.stop()
                    return

        th = threading.Thread(target=watchdog, daemon=True)
        th.start()
        try:
            res = svc.run()
        finally:
            stop.set()
        if swarm.poll() is not None:
            raise RuntimeError(f"[{method}] an agent process died: " + "; ".join(res.events[-3:]))
        log(f"[{method}] flew {res.record.times()[-1] if res.record.ticks else 0:.1f} s of sim time in "
            f"{time.monotonic() - t:.1f} s wall (speedup {speedup:g})")
    finally:
        stop_swarm(swarm)
        shutil.rmtree(tmp, ignore_errors=True)
    return res


def _parser(scn: Scenario, gcs_dwell: float):
    p = Parser(prog="quadswarm demo", description="The thesis's section 6.4 scenario with both formation methods.")
    p.add_argument("--scenario", default=SCENARIO, help="the scenario file; copy it to change anything")
    p.add_argument("--out-dir", default="out", help="where the CSVs, plots and tables go")
    p.add_argument("--speedup", type=float, default=scn.speedup, help="sim seconds per wall second")
    p.add_argument("--dwell-first", type=float, default=scn.dwell_first, help="s at the first waypoint (convergence)")
    p.add_argument("--dwell", type=float, default=gcs_dwell, help="s at each later waypoint")
    p.add_argument("--method", choices=[BOTH, *(m.value for m in Method)], default=BOTH)
    p.add_argument("--pf-mode", choices=[fm.FieldMode.TWO_D.value, fm.FieldMode.THREE_D.value],
                   default=fm.FieldMode.TWO_D.value,
                   help="potential field at a common altitude (2d, the thesis's comparison) or in 3-D "
                        "(from the thesis's 3-D initial positions)")
    p.add_argument("--base-port", type=int, default=None, help="first agent port (unset: a free block)")
    p.add_argument("--gcs-out", default=GCS_OUT,
                   help="every agent also streams here, so QGroundControl shows the formation live (none: off)")
    p.add_argument("--lockstep", action="store_true",
                   help="the agents and the service step on one swarm clock (gcs.lockstep): the same CSVs every run, "
                        "whatever else loads the machine")
    p.add_argument("--signing-passphrase", metavar="TEXT",
                   help="sign every agent's and the service's MAVLink with SHA-256 of TEXT (MAVProxy's `signing setup "
                        "TEXT`): a ground station without the key can watch but not command")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--verbose", action="store_true", help="print the service's log")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--scenario", default=SCENARIO)
    try:
        path = pre.parse_known_args(argv)[0].scenario
        scn = Scenario.load(path)
        gcs_dwell = flags.parse(["--config", path], "quadswarm demo").dwell
    except SystemExit as exc:          # the scenario's [gcs] part is wrong; the parser said why
        return int(exc.code or 2)
    except ValueError as exc:
        return usage_error("quadswarm demo", str(exc))
    p = _parser(scn, gcs_dwell)
    try:
        a = p.parse_args(argv)
    except SystemExit as exc:          # --help (0) or a flag error already printed (2)
        return int(exc.code or 0)
    if not (math.isfinite(a.speedup) and 0.1 <= a.speedup <= 100):
        return usage_error(p.prog, "--speedup must be in 0.1..100")
    if not (a.dwell_first >= 2 and a.dwell >= 2 and math.isfinite(a.dwell_first + a.dwell)):
        return usage_error(p.prog, "dwell times must be at least 2 s")
    try:
        check_gcs_out(a.gcs_out)
    except ValueError as exc:
        return usage_error(p.prog, str(exc))
    methods = list(Method) if a.method == BOTH else [Method(a.method)]
    try:
        for m in methods:
            scn.gcs_config(scn.run_for(m, a.pf_mode), BASE_PORT, None)     # every run's settings, before flying
        os.makedirs(a.out_dir, exist_ok=True)
    except SystemExit as exc:
        return int(exc.code or 2)
    except (ValueError, OSError) as exc:
        return usage_error(p.prog, str(exc))
    t_start = time.monotonic()
    if a.gcs_out != "none":
        print(f"every vehicle streams to {a.gcs_out}: open QGroundControl to watch the formation live")
    results = {}
    for m in methods:
        try:
            results[m] = fly(scn, m, a.out_dir, a.base_port, quiet=not a.verbose, pf_mode=a.pf_mode,
                             speedup=a.speedup, dwell_first=a.dwell_first, dwell=a.dwell, gcs_out=a.gcs_out,
                             lockstep=a.lockstep, signing_passphrase=a.signing_passphrase)
        except RuntimeError as exc:
            print(f"demo: {exc}", file=sys.stderr)
            return 1
        if not results[m].rows:
            print(f"demo: the {m} run reached no waypoint (see the log above; --verbose)", file=sys.stderr)
            return 1
    rows = {m: r.rows for m, r in results.items()}
    conv = {m: r.convergence for m, r in results.items()}
    text = [tables.format_comparison(rows, conv, "all R_i and d_ij within 1 cm of the shape")]
    for m, r in results.items():
        text.append(f"{m}: " + tables.format_settle(r.settle, 0.05,
                                                    "settle time to the slot" if m is Method.GEOMETRIC
                                                    else "settle time to the shape"))
    for m, r in results.items():
        worst = [max(st.values()) if st and all(math.isfinite(v) for v in st.values()) else math.nan
                 for st in r.leg_settle]
        text.append(f"{m}: shape back within 1 cm after each leg (slowest follower, s after the leader's "
                    "planned arrival): " + ", ".join("never" if not math.isfinite(w) else f"{w:.2f}" for w in worst))
    if len(results) == 2:
        g, q = conv[Method.GEOMETRIC], conv[Method.POTENTIAL]
        if math.isfinite(g) and math.isfinite(q):
            text.append(f"geometric converges faster than the potential field ({g:.2f} s vs {q:.2f} s), "
                        "as the thesis claims" if g < q else f"geometric did not converge faster ({g:.2f} s vs {q:.2f} s)")
    out = "\n".join(text) + "\n"
    print(out)
    with open(os.path.join(a.out_dir, "tables.txt"), "w", encoding="utf-8") as fh:
        fh.write(out)
    if not a.no_plots:
        for m in methods:
            files = plot_run(os.path.join(a.out_dir, f"run_{m}.csv"), a.out_dir, f"{m} method:")
            print(f"plots ({m}): " + ", ".join(files))
        if len(methods) == 2:
            files = plot_compare({m: os.path.join(a.out_dir, f"run_{m}.csv") for m in methods}, a.out_dir)
            print("plots (figures 6.25-6.36, both methods): " + ", ".join(files))
    print(f"demo finished in {time.monotonic() - t_start:.1f} s wall")
    return 0
