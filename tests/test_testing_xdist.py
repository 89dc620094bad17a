"""Isolation: two pytest-xdist workers fly a swarm each at the same time, with no port or Zenoh key clash.

An inner `pytest -n 2` session runs two tests; each waits (with a deadline) until the other's swarm
is up too, so they provably overlap, then checks that everything its swarm heard is its own: the
two layouts differ (2 m and 5 m spacing), so a state from the other swarm's key space would show.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

INNER = '''
import json, os, pathlib, time
import numpy as np
import pytest

SYNC = pathlib.Path(os.environ["QS_SYNC_DIR"])


def _meet(name, other):
    (SYNC / name).touch()
    deadline = time.monotonic() + 120
    while not (SYNC / other).exists():
        assert time.monotonic() < deadline, f"{other} never ran alongside {name}"
        time.sleep(0.05)


def _check(swarm, spacing, me, other):
    _meet(me + ".up", other + ".up")           # both swarms run from here on
    swarm.wait_sim(2.0)
    want = {k: (0.0, spacing * (k - 1), 0.0) for k in (1, 2, 3)}
    assert {k: tuple(np.round(p, 3)) for k, p in swarm.positions().items()} == want
    rec = swarm.record()                        # every state this swarm ever heard
    assert set(np.round(rec["e"], 3)) == {spacing * k for k in range(3)}
    assert set(swarm.monitor.heard) == {1, 2, 3}
    (SYNC / f"{me}.json").write_text(json.dumps({
        "worker": os.environ.get("PYTEST_XDIST_WORKER"), "name": swarm.name, "router": swarm.router,
        "ports": [v.port for v in swarm], "monitor": swarm.monitor.endpoint}))
    _meet(me + ".done", other + ".done")       # the other still runs while this one checked


@pytest.mark.swarm(count=3, speedup=10, spacing=2.0)
def test_a(swarm):
    _check(swarm, 2.0, "a", "b")


@pytest.mark.swarm(count=3, speedup=10, spacing=5.0)
def test_b(swarm):
    _check(swarm, 5.0, "b", "a")
'''


def test_two_xdist_workers_fly_swarms_at_once_without_clashes(tmp_path):
    (tmp_path / "test_inner.py").write_text(INNER)
    sync = tmp_path / "sync"
    sync.mkdir()
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2", "-p", "no:cacheprovider", "test_inner.py"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, QS_SYNC_DIR=str(sync)))
    assert run.returncode == 0 and "2 passed" in run.stdout, run.stdout[-3000:] + run.stderr[-2000:]
    a, b = (json.loads((sync / f"{n}.json").read_text()) for n in "ab")
    assert {a["worker"], b["worker"]} == {"gw0", "gw1"}
    assert a["name"] != b["name"] and a["router"] != b["router"] and a["monitor"] != b["monitor"]
    assert not set(a["ports"]) & set(b["ports"])
