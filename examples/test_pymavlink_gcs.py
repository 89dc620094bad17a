"""The pymavlink ground station against three real vehicles: what it believes is what happened."""
import numpy as np
import pytest

from pymavlink_gcs import fly


@pytest.mark.swarm(count=3, speedup=10)
def test_every_vehicle_ends_where_the_ground_station_believes(swarm):
    believed = fly([v.url for v in swarm], alt=3.0, north=2.0, tol=0.1)
    # the agents share one LOCAL_NED origin, the swarm frame: each should hold start + (2 N, 3 up)
    want = {v.sysid: np.add(v.start_ned, (2.0, 0.0, -3.0)) for v in swarm}
    swarm.wait_until(lambda s: all(np.allclose(p, want[k], atol=0.03) for k, p in s.positions().items()),
                     sim_s=10.0, what="every vehicle holding within 3 cm of its target")
    for k, p in swarm.positions().items():
        assert np.allclose(believed[k], p, atol=0.1 + 0.03), (k, believed[k], p)
    assert swarm.min_separation() > 1.8          # 2 m apart on the line, and they moved in parallel
