"""The thesis's section 6.4 scenario through a lossy, slow link (issue 9), beside the same run clean.

Between the formation service and the four agent processes sits tests/relay.py: 20 % of the
datagrams dropped in each direction, the rest delayed 50-150 ms of SIM time (uniform, so they
reorder), seeded. The agents fly at SPEEDUP, and the relay divides its delays by it, so the
vehicles see the delays the issue names in their own time. Only the MAVLink link is lossy; the
agents' Zenoh plane (their on-board avoidance) is not. Dwells are shortened to keep the test quick.

Tolerances, at each waypoint's table (the mean of the last 1 s of its dwell): the thesis's own
accuracy for the geometric method is 0.05 mm (1.5000 m / 2.5981 m to four places), and its
potential-field band is R 1.4992-1.5024 m, d 2.5957-2.5984 m. A setpoint that is lost is held by
the agent, and one 150 ms late comes from a position 150 ms old, but at rest neither moves the
vehicle, so the clean run's bands hold: 1 mm on R and 2 mm on d (tests/test_demo.py).
"""
from __future__ import annotations

import math
import shutil
import tempfile

import pytest

from quadswarm.gcs import demo
from quadswarm.gcs.service import FormationService
from quadswarm.ports import free_port_block
from tests.relay import LossyRelay
from tests.separation import assert_separated

SPEEDUP = 5.0
LOSS = 0.2
DELAY_S = (0.05, 0.15)        # sim s
DWELL_FIRST, DWELL = 15.0, 8.0
D = 1.5 * math.sqrt(3)
R_TOL, D_TOL = 0.001, 0.002


def _fly(method: str, lossy: bool):
    """One run of the scenario (spawned agents, the service in this process), through the relay if lossy.
    Returns (Result, relay counts or None)."""
    scn = demo.Scenario.load()
    run = scn.run_for(method)
    starts = scn.starts(run)
    agent_base = free_port_block(len(starts))
    tmp = tempfile.mkdtemp(prefix="quadswarm-lossy-")
    swarm = demo.start_swarm(starts, agent_base, SPEEDUP, tmp, gcs_out="none")
    relay = LossyRelay(agent_base, len(starts), LOSS, DELAY_S, SPEEDUP, seed=9).start() if lossy else None
    try:
        cfg = scn.gcs_config(run, relay.base_port if relay else agent_base, None, speedup=SPEEDUP,
                             dwell_first=DWELL_FIRST, dwell=DWELL)
        res = FormationService(cfg).run()
        assert swarm.poll() is None, "an agent died: " + "; ".join(res.events[-3:])
    finally:
        if relay:
            relay.stop()
        demo.stop_swarm(swarm)
        shutil.rmtree(tmp, ignore_errors=True)
    return res, (relay.counts if relay else None)


def _dwell_errors(res) -> list:
    """Per waypoint: the largest |R_i - 1.5| and |d_ij - D| of the table, m."""
    return [(max(abs(r - 1.5) for r in row["R"]), max(abs(d - D) for d in row["d"].values())) for row in res.rows]


@pytest.fixture(scope="module")
def runs():
    return {lossy: _fly("geometric", lossy) for lossy in (False, True)}


def test_the_relay_drops_a_fifth_and_reorders(runs):
    counts = runs[True][1]
    for seen, dropped in ((counts.up_in, counts.up_dropped), (counts.down_in, counts.down_dropped)):
        # binomial: thousands of datagrams each way, so 3 points is many standard deviations
        assert seen > 2000 and abs(dropped / seen - LOSS) < 0.03, (seen, dropped)
    assert counts.reordered > 100, counts


def test_geometric_converges_through_the_lossy_link(runs):
    (clean, _), (lossy, counts) = runs[False], runs[True]
    assert len(lossy.rows) == 5 and len(clean.rows) == 5, lossy.events
    # converged: every R_i and nearest d_ij within 1 cm of the shape during the first dwell
    assert math.isfinite(lossy.convergence) and lossy.convergence < DWELL_FIRST, lossy.convergence
    errors = {name: _dwell_errors(r) for name, r in (("clean", clean), ("lossy", lossy))}
    print(f"\nsection 6.4, geometric, speedup {SPEEDUP:g}; lossy: {LOSS:.0%} dropped each way, "
          f"{DELAY_S[0] * 1e3:.0f}-{DELAY_S[1] * 1e3:.0f} ms sim delay, {counts.reordered} reordered")
    print("waypoint  clean |R-1.5| |d-D| mm   lossy |R-1.5| |d-D| mm")
    for k, ((cr, cd), (lr, ld)) in enumerate(zip(errors["clean"], errors["lossy"]), 1):
        print(f"   {k}        {cr * 1e3:6.3f} {cd * 1e3:6.3f}          {lr * 1e3:6.3f} {ld * 1e3:6.3f}")
    print(f"convergence (1 cm band): clean {clean.convergence:.2f} s, lossy {lossy.convergence:.2f} s; "
          f"slowest settle to 5 cm: clean {max(clean.settle.values()):.2f} s, lossy {max(lossy.settle.values()):.2f} s; "
          f"closest pair: clean {clean.record.closest_pair()[0]:.3f} m, lossy {lossy.record.closest_pair()[0]:.3f} m")
    for k, (eR, ed) in enumerate(errors["lossy"]):
        assert eR <= R_TOL and ed <= D_TOL, (k, lossy.rows[k]["R"], lossy.rows[k]["d"])
    assert_separated(lossy)
    assert_separated(clean)
