"""Real ArduCopter SITL instances for tests and benchmarks (the peer in ../shared/peers).

    from tests.arducopter import arducopter_or_skip, start_arducopters

    binary = arducopter_or_skip()                 # pytest.skip with a one-line reason if absent
    with start_arducopters(binary, homes, port, speedup=10) as procs:
        ...   # every instance sends MAVLink 2 to udp 127.0.0.1:port (a GCS listens: udpin)

Where the binary comes from: $ARDUCOPTER_BIN, else shared/peers/arducopter beside the
repository (or beside one of its parent folders, as for a git worktree). In CI (CI=true) the
binary is always provided, so a missing one is a failure there, not a skip. Each instance runs in its own temporary directory (it writes eeprom.bin, logs/ and
terrain/), with its own -I instance number, sysid and home (its home is also its EKF origin).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import tempfile

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _peers_dir() -> str:
    """The nearest shared/peers beside the repository or one of its parents (a git worktree sits deeper)."""
    d = REPO
    while True:
        parent = os.path.dirname(d)
        cand = os.path.join(parent, "shared", "peers")
        if os.path.isdir(cand) or parent == d:
            return cand
        d = parent


PEERS = _peers_dir()
HOW_TO_GET = ("set ARDUCOPTER_BIN to an ArduCopter SITL binary (ArduPilot: ./waf configure --board sitl "
              "&& ./waf copter), or place one in ../shared/peers/arducopter")


def arducopter_binary() -> str | None:
    path = os.environ.get("ARDUCOPTER_BIN") or os.path.join(PEERS, "arducopter")
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


def defaults_file() -> str:
    """ArduPilot's own copter.parm beside the binary (sim_vehicle.py's defaults), if there is one."""
    b = arducopter_binary()
    for d in (os.path.dirname(b) if b else "", PEERS):
        f = os.path.join(d, "copter.parm")
        if d and os.path.isfile(f):
            return f
    return ""


def arducopter_or_skip() -> str:
    b = arducopter_binary()
    if b is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"no ArduCopter SITL binary in CI: {HOW_TO_GET}")
        pytest.skip(f"no ArduCopter SITL binary: {HOW_TO_GET}")
    return b


def _instance_free(i: int) -> bool:
    """SITL instance i uses TCP 5760+10i.. and UDP 5501+10i..: all must be free."""
    for port, kind in ((5760 + 10 * i, socket.SOCK_STREAM), (5501 + 10 * i, socket.SOCK_DGRAM),
                       (5502 + 10 * i, socket.SOCK_DGRAM)):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_instances(n: int, start: int = 20) -> list[int]:
    out, i = [], start + (os.getpid() % 200)
    while len(out) < n and i < 3000:
        if _instance_free(i):
            out.append(i)
        i += 1
    return out


@contextlib.contextmanager
def start_arducopters(binary: str, homes, gcs_port: int, speedup: float = 10, sysid0: int = 1, extra_parm: str = ""):
    """One ArduCopter per home (lat, lon, alt_m, heading_deg); sysids sysid0..; all stream to gcs_port.

    extra_parm: parameter lines appended to the defaults (later wins), e.g. "SIM_FLOAT_EXCEPT 0"."""
    dirs, procs = [], []
    try:
        for k, (home, inst) in enumerate(zip(homes, free_instances(len(homes))), sysid0):
            d = tempfile.mkdtemp(prefix=f"arducopter{k}-")
            dirs.append(d)
            defaults = [f for f in (defaults_file(),) if f]
            if extra_parm:
                extra = os.path.join(d, "extra.parm")
                with open(extra, "w", encoding="utf-8") as f:
                    f.write(extra_parm.strip() + "\n")
                defaults.append(extra)
            cmd = [binary, "-w", "--model", "quad", "--speedup", f"{speedup:g}", "-I", str(inst), "--sysid", str(k),
                   "--home", ",".join(f"{v:.9f}" if i < 2 else f"{v:g}" for i, v in enumerate(home)),
                   "--sim-address=127.0.0.1", "--serial0", f"udpclient:127.0.0.1:{gcs_port}"]
            if defaults:
                cmd += ["--defaults", ",".join(defaults)]
            log = open(os.path.join(d, "stdout.log"), "w")
            procs.append(subprocess.Popen(cmd, cwd=d, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
            log.close()
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
