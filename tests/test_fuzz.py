"""Link-level fuzz against a flying agent process (issue 9, "Bad input").

5 000 mixed datagrams from `tests/fuzz.py` (random bytes, truncated and bit-flipped frames, messages with
NaN / inf / absurd values in every field they use, NaN setpoints, messages for other systems and
components) against an agent holding a GUIDED point at 3 m. The vehicle must not notice: it still
heartbeats, answers a command, stays within 0.5 m of its point throughout, and counts exactly the
malformed datagrams in STAT_BADPKT.
"""
from __future__ import annotations

import math

import pytest

from tests.agentproc import MODES, Gcs, M
from tests.fuzz import Fuzzer, FuzzSender

HOLD_NED = (0.0, 0.0, -3.0)
DATAGRAMS = 5000
MAX_MOVE_M = 0.5


def fly_to_hold(g) -> None:
    g.wait_heartbeat()
    assert g.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
    assert g.arm().result == M.MAV_RESULT_ACCEPTED
    assert g.takeoff(-HOLD_NED[2]).result == M.MAV_RESULT_ACCEPTED
    g.wait_position(*HOLD_NED, tol=0.05, timeout=60)
    g.goto_local(*HOLD_NED)
    g.wait_sim(2.0)


def bad_packets(g) -> int:
    m = g.param_get("STAT_BADPKT")
    assert m is not None, "no PARAM_VALUE for STAT_BADPKT"
    return int(m.param_value)


class Excursion:
    """The farthest the vehicle got from a point, from the telemetry seen so far (m)."""

    def __init__(self, g, point):
        self.g, self.point, self.worst = g, point, 0.0

    def sample(self) -> None:
        while self.g.recv(0.001) is not None:
            p = self.g.position()
            if p is not None:
                self.worst = max(self.worst, math.dist(p, self.point))


@pytest.mark.swarm(count=1, speedup=10)
def test_a_flying_agent_shrugs_off_5000_hostile_datagrams(swarm):
    with Gcs(swarm[1].port) as g:
        fly_to_hold(g)
        before = bad_packets(g)
        fuzzer = Fuzzer(1, seed=9, hover_ned=HOLD_NED)
        sender = FuzzSender(fuzzer, swarm[1].port)
        excursion = Excursion(g, g.position())     # from where it was when the fuzz began
        t0 = g.sim_time
        try:
            sender.send(DATAGRAMS, on_chunk=excursion.sample)
        finally:
            sender.close()
        g.wait_sim(1.0)
        excursion.sample()
        assert swarm[1].alive
        hb = g.wait_heartbeat(5)
        assert hb.custom_mode == MODES["GUIDED"] and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert excursion.worst <= MAX_MOVE_M, f"moved {excursion.worst:.3f} m"
        assert math.dist(g.position(), HOLD_NED) <= MAX_MOVE_M              # and still at its point
        counted = bad_packets(g) - before
        print(f"fuzz: {sender.sent} datagrams ({dict(fuzzer.counts)}) over {g.sim_time - t0:.1f} sim s; "
              f"moved at most {excursion.worst * 1000:.1f} mm; STAT_BADPKT +{counted}")
        assert counted == fuzzer.garbage, (counted, fuzzer.garbage)
        # every refusal was a decision, not a handler's exception caught by the registry
        assert not [t for t in g.statustexts if "handling failed" in t], sorted(set(g.statustexts))
