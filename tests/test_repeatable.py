"""Repeatable runs (issue 11): the agents and the formation service step on one swarm clock.

`spawn --lockstep --lockstep-gcs --board FILE` holds the agents at sim 0 until `gcs --lockstep FILE`
joins; then every pass of the service releases one wake-up. The service reads what the agents sent up
to that instant and nothing else, so the recorded CSV is a function of the scenario alone: the same bytes
run after run, at any speedup, on a loaded machine. Real agent processes, real UDP, a real service.
"""
from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from quadswarm.gcs import demo
from tests.agentproc import REPO, agent_cmd, stop_process, until
from tests.swarmboard import spawned, started

D = 1.5 * math.sqrt(3)


def _fly(tmp_path, method, speedup, name):
    out = tmp_path / name
    out.mkdir()
    res = demo.fly(demo.Scenario.load(), method, str(out), log=lambda *_: None, speedup=speedup,
                   dwell_first=6.0, dwell=3.0, gcs_out="none", lockstep=True)
    assert (out / f"run_{method}.csv").exists(), res.events[-8:]
    return res, (out / f"run_{method}.csv").read_bytes()


@pytest.mark.parametrize("method,speedups", [("geometric", (math.inf, math.inf, 10.0)),
                                             ("potential", (math.inf, math.inf))])
def test_the_same_lockstep_run_gives_the_same_csv_bit_for_bit(tmp_path, method, speedups):
    runs = [_fly(tmp_path, method, s, f"run{k}") for k, s in enumerate(speedups)]
    res, first = runs[0]
    # a real flight, not an empty file: the formation held the thesis's shape at the last waypoint
    assert len(res.rows) == 5 and len(res.record.ticks) > 500, res.events[-8:]
    assert np.all(np.abs(np.array(res.rows[-1]["R"]) - 1.5) <= 0.002), res.rows[-1]["R"]
    assert np.all(np.abs(np.array(list(res.rows[-1]["d"].values())) - D) <= 0.003), res.rows[-1]["d"]
    for k, (r, data) in enumerate(runs[1:], 1):
        notes = [e for rr, _ in (runs[0], (r, data)) for e in rr.events if e.startswith("lockstep:")]
        assert data == first, (f"run {k} (speedup {speedups[k]:g}) differs from run 0: "
                               f"{hashlib.sha1(data).hexdigest()} vs {hashlib.sha1(first).hexdigest()}; {notes}")


@contextlib.contextmanager
def _service(board, base, *flags):
    """`quadswarm gcs --lockstep` on the board, its output collected line by line; yields (process, lines)."""
    log: list = []
    gcs = subprocess.Popen(agent_cmd("gcs", "--count=4", f"--base-port={base}", "--duration=0", "--speedup-hint=20",
                                     f"--lockstep={board.path}", *flags),
                           cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def read():
        for line in gcs.stdout:
            log.append(line.rstrip())
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        yield gcs, log
    finally:
        stop_process(gcs, signal.SIGKILL)
        reader.join(5)


def test_the_swarm_waits_for_the_service_steps_with_it_and_flies_on_when_it_dies(tmp_path):
    with spawned(tmp_path, 4, "max", "--lockstep", "--lockstep-gcs", ready=started) as (_, board, base):
        # at speedup max, a second of wall time would be a minute of flight: the agents hold at sim 0
        time.sleep(1.0)
        assert float(board.slots["t"].max()) == 0.0
        with _service(board, base) as (gcs, log):
            until(lambda: float(board.service["t"][0]) > 8.0, 30, "the service stepping the swarm to sim 8 s")
            assert any(line.startswith("lockstep: stepping with the swarm from sim 0.00 s") for line in log), log
            # no agent ever stands past the service's release (read the agents first: the release only grows)
            for _ in range(500):
                t = board.slots["t"].copy()
                assert float(t.max()) <= float(board.service["t"][0]) + 1e-9
            assert any("formation started" in line for line in log), log[-5:]
            gcs.send_signal(signal.SIGKILL)
            gcs.wait(10)
            released = float(board.service["t"][0])
            # the dead service's slot goes stale; after the stall bound the agents fly on without it
            until(lambda: float(board.slots["t"].min()) > released + 5.0, 30, "the agents flying on without the service")


def test_in_lockstep_a_killed_follower_is_noticed_within_the_link_timeout_at_speedup_max(tmp_path):
    # paced, a vehicle must also be silent 0.5 wall s before it is lost (a loaded machine deschedules agents), which
    # above speedup 4 is more than the 2 s --link-timeout; in lockstep sim time waits for them, and the floor goes
    with spawned(tmp_path, 4, "max", "--lockstep", "--lockstep-gcs", ready=started) as (_, board, base):
        with _service(board, base) as (gcs, log):
            until(lambda: any("formation started" in line for line in log), 60, "the formation's start")
            started_at = float(re.search(r"started at sim ([0-9.]+) s", next(x for x in log if "formation started" in x))[1])
            until(lambda: float(board.service["t"][0]) > started_at + 3.0, 30, "3 s into the formation")
            os.kill(int(board.slots["pid"][2]), signal.SIGKILL)            # follower sysid 3
            t_kill = float(board.slots["t"][2])
            until(lambda: any(line.startswith("vehicle 3: lost") for line in log), 60, "vehicle 3 found lost")
            lost = next(line for line in log if line.startswith("vehicle 3: lost"))
            t_lost = float(re.search(r"sim ([0-9.]+) s", lost)[1])
            print(f"killed at sim {t_kill:.2f} s, noticed {t_lost - t_kill:.2f} s later")
            assert 0 < t_lost - t_kill <= 2.0 + 0.1, (t_kill, lost)         # --link-timeout 2 s, one pass late
            until(lambda: any("2 followers" in line for line in log), 30, "the n - 1 shape assigned")


def test_lockstep_flags_refuse_what_cannot_work(tmp_path):
    bad = subprocess.run(agent_cmd("spawn", "--count=2", "--lockstep-gcs", "--out=none", "--router=none"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--lockstep-gcs needs --lockstep and --board" in bad.stderr, bad.stderr
    assert "Traceback" not in bad.stderr
    nowhere = os.path.join(str(tmp_path), "no-such-dir", "swarm.board")
    bad = subprocess.run(agent_cmd("gcs", "--count=2", f"--lockstep={nowhere}"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--lockstep" in bad.stderr and "no such directory" in bad.stderr, bad.stderr
    assert "Traceback" not in bad.stderr
