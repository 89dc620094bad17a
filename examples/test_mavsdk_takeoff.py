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
    last = swarm.states()[1]
    assert not last["armed"] and abs(last["pos_ned"][2]) < 0.02
