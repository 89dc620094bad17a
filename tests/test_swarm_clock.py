"""The swarm clock: one epoch for a spawn (and for agents that join it over Zenoh), lockstep.

Agents are real processes; the board (`spawn --board FILE`) is read the way a tool reads it. Lockstep
assertions are exact by construction (no agent may pass the slowest), so they hold on a loaded machine;
paced ones carry the load in their tolerance and say so.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from quadswarm.sitl.epoch import SwarmEpoch
from tests.agentproc import REPO, Gcs, agent_cmd, free_port_block, router, stop_process
from tests.swarmboard import spawned

WAKE_S = 0.04            # the default --wake-ms


def _advance(board, sysids, beyond, timeout=30.0):
    """Wait until every listed agent's sim time passed `beyond` (s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(board.slots["t"][k - 1] > beyond for k in sysids):
            return
        time.sleep(0.01)
    raise AssertionError(f"agents {sysids} did not pass t = {beyond}: {board.slots['t']}")


def test_lockstep_flat_out_keeps_every_agent_within_one_wake(tmp_path):
    with spawned(tmp_path, 4, "max", "--lockstep") as (_, board, _base):
        skews = []
        t0 = float(board.slots["t"].min())
        while float(board.slots["t"].min()) < t0 + 20.0:         # 20 s of sim time, flat out
            skews.append(board.skew())
        assert len(skews) > 100
        # no agent passes the slowest: the lead is at most the one wake-up it is integrating
        assert max(skews) <= WAKE_S + 1e-9, max(skews)


def test_a_frozen_agent_leaves_the_barrier_and_is_waited_for_again(tmp_path):
    with spawned(tmp_path, 3, "max", "--lockstep") as (_, board, _base):
        pid = int(board.slots["pid"][2])
        os.kill(pid, signal.SIGSTOP)
        try:
            frozen = float(board.slots["t"][2])
            # the others stop at the barrier, then drop it after STALL_S (1 s wall) and fly on
            _advance(board, (1, 2), frozen + 5.0)
            assert board.slots["t"][2] == frozen
        finally:
            os.kill(pid, signal.SIGCONT)
        # back: it is the slowest and runs free until it has caught up (the others, which count it stalled
        # until its first write, may have gone on a little past where they stood when it was thawed) ...
        _advance(board, (3,), float(board.slots["t"][:2].max()))
        deadline = time.monotonic() + 30
        while board.live(1.0).sum() < 3 or board.skew() > WAKE_S + 1e-9:
            assert time.monotonic() < deadline, f"the thawed agent did not catch up: {board.slots['t']}"
            time.sleep(0.001)
        # ... and the barrier holds again, over 2 s of sim time
        t0 = float(board.slots["t"].min())
        skews = []
        while float(board.slots["t"].min()) < t0 + 2.0:
            assert time.monotonic() < deadline, f"the swarm did not fly on: {board.slots['t']}"
            skews.append(board.skew())
        assert len(skews) > 100 and max(skews) <= WAKE_S + 1e-9, (len(skews), max(skews))


def test_paced_spawn_shares_one_epoch(tmp_path):
    # every agent's SYSTEM_TIME says the same epoch (time_unix_usec - time_boot_ms), to the millisecond of
    # time_boot_ms' resolution; their own boots, forked one after another, were milliseconds apart
    with spawned(tmp_path, 4, 5) as (_, board, base):
        gcss = [Gcs(base + k - 1, sysid=k) for k in (1, 2, 3, 4)]
        try:
            epochs = [(m.time_unix_usec - m.time_boot_ms * 1000) for m in (g.wait("SYSTEM_TIME", timeout=15)
                                                                           for g in gcss)]
        finally:
            for g in gcss:
                g.close()
        assert max(epochs) - min(epochs) <= 1000, epochs
        # and their sim times agree at one instant: within a wake-up or two when the machine keeps up (the
        # median bound is loose, 0.5 s, for a loaded machine; the README has the measured skew)
        skews = sorted(board.skew() for _ in range(200))
        assert skews[len(skews) // 2] <= 0.5, skews[len(skews) // 2]


def test_an_agent_joins_the_swarm_clock_over_zenoh():
    speedup = 10
    with router() as endpoint:
        clock = subprocess.Popen(agent_cmd("clock", "--swarm=clocktest", f"--zenoh-connect={endpoint}",
                                           f"--speedup={speedup}"), cwd=REPO, stdin=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        procs, gcss = [], []
        try:
            line = clock.stderr.readline()
            assert "epoch" in line, line
            epoch = int(line.split("epoch ")[1].split()[0])
            time.sleep(1.0)
            base = free_port_block(2)
            for k in (1, 2):
                procs.append(subprocess.Popen(agent_cmd(
                    "agent", f"--sysid={k}", f"--base-port={base}", f"--speedup={speedup}", "--out=none",
                    f"--zenoh-connect={endpoint}", "--swarm=clocktest", "--clock=zenoh"), cwd=REPO,
                    stdin=subprocess.DEVNULL))
                time.sleep(1.0)                     # the second starts 1 s (10 s of sim time) later
            gcss = [Gcs(base + k - 1, sysid=k) for k in (1, 2)]
            for g in gcss:
                g.wait_heartbeat()
            # SYSTEM_TIME: time_unix_usec - time_boot_ms is the epoch, the same for both
            for g in gcss:
                m = g.wait("SYSTEM_TIME", timeout=10)
                assert abs((m.time_unix_usec - m.time_boot_ms * 1000) - epoch) < 2000, (m, epoch)
            # and their sim clocks agree with the swarm's time now, though one booted 10 s of sim time later:
            # each ATTITUDE's time_boot_ms against (arrival - epoch) x speedup (the difference is the
            # message's latency and the pacing; without the epoch the two would differ by 10 s)
            lags = []
            for g in gcss:
                g.drain(0.2)
                m = g.wait("ATTITUDE", timeout=10)
                lags.append((time.time() * 1e6 - epoch) / 1e6 * speedup - m.time_boot_ms / 1000.0)
            # (bounds loose for a loaded machine: a second of wall latency is 10 s of sim; measured 0.02-0.3 s)
            assert abs(lags[0] - lags[1]) < 3.0 and all(-0.1 < lag < 5.0 for lag in lags), lags
            assert gcss[1].sim_time > 2 * speedup * 0.9        # it did not start at 0
        finally:
            for g in gcss:
                g.close()
            for p in procs:
                stop_process(p)
            stop_process(clock)


def test_clock_flag_errors_are_one_line():
    out = subprocess.run(agent_cmd("agent", "--clock=zenoh", "--zenoh-connect=none"), cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--clock zenoh needs a Zenoh router" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run(agent_cmd("spawn", "--count=2", "--clock=zenoh", "--router=none", "--zenoh-connect=none"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--clock zenoh" in out.stderr and "Traceback" not in out.stderr


def test_epoch_grid_and_json_round_trip():
    e = SwarmEpoch(int((time.time() - 3.0) * 1e6), 10.0)
    step = e.first_step(WAKE_S, 0.002)
    assert step % 20 == 0 and 29.9 <= step * 0.002 <= 31.0       # 3 s wall at 10x, on the 40 ms grid
    assert SwarmEpoch.from_json(e.to_json()) == e
    with pytest.raises(ValueError):
        SwarmEpoch.from_json({"epoch_unix_us": -1, "speedup": 1})
