"""The MAVSDK script against one real vehicle: its altitude is the simulator's, and it lands."""
import pytest

pytest.importorskip("mavsdk")
from mavsdk_takeoff import takeoff_and_land  # noqa: E402


@pytest.mark.swarm(count=1, speedup=4)
def test_mavsdk_script_takes_off_to_its_altitude_and_lands(swarm):
    peak_believed = takeoff_and_land(swarm[1].mavsdk_url, alt=3.0)
    rec = swarm.record()                             # every ground-truth state the agent published
    peak_true = -rec["d"].min()
    assert abs(peak_true - 3.0) < 0.15               # the takeoff altitude, with the reference's overshoot
    assert abs(peak_believed - peak_true) < 0.05     # MAVSDK's view is the simulator's
    # MAVSDK saw the disarm in a HEARTBEAT; the published state that says so may still be on its way
    swarm.wait_until(lambda s: not s.states()[1]["armed"], 2.0, "the disarm in the published state")
    assert abs(swarm.states()[1]["pos_ned"][2]) < 0.02
