"""The two geodesy models: ArduPilot's sphere (what ArduCopter and our agents compute) and WGS-84."""
from __future__ import annotations

import math

import pytest

from quadswarm.geodesy import ARDUPILOT, LATLON_TO_M, WGS84, Geodetic, for_autopilot

ORIGIN = Geodetic(47.397742, 8.545594, 488.0)

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("model", [ARDUPILOT, WGS84], ids=lambda m: m.name)
def test_round_trip(model):
    for ned in ((0, 0, 0), (10.0, -3.0, -2.0), (1234.5, 987.6, -50.0), (-20000.0, 15000.0, 30.0)):
        back = model.to_ned(model.to_geodetic(ned, ORIGIN), ORIGIN)
        assert back == pytest.approx(ned, abs=1e-6)


def test_ardupilot_sphere_is_ardupilots_arithmetic():
    # Location::get_distance_NE: 1e-7 deg of latitude is LATLON_TO_M metres; east scaled by the cos of
    # the mean latitude
    p = Geodetic(ORIGIN.lat + 1e-4, ORIGIN.lon + 2e-4, ORIGIN.alt + 3.0)
    n, e, d = ARDUPILOT.to_ned(p, ORIGIN)
    assert n == pytest.approx(1000 * LATLON_TO_M, rel=1e-9)
    assert e == pytest.approx(2000 * LATLON_TO_M * math.cos(math.radians(ORIGIN.lat + 0.5e-4)), rel=1e-9)
    assert d == pytest.approx(-3.0)


def test_the_models_differ_by_the_documented_amount_at_35_degrees():
    # peers/README: at latitude 35 the sphere is about +0.34 % north and -0.11 % east of WGS-84
    o = Geodetic(35.0, 149.0, 500.0)
    p = WGS84.to_geodetic((10.0, 10.0, 0.0), o)
    n, e, _ = ARDUPILOT.to_ned(p, o)
    assert (n / 10.0 - 1) * 100 == pytest.approx(0.34, abs=0.03)
    assert (e / 10.0 - 1) * 100 == pytest.approx(-0.11, abs=0.03)


def test_longitude_wraps_at_the_date_line():
    o = Geodetic(-17.0, 179.9999, 0.0)
    p = ARDUPILOT.to_geodetic((0.0, 50.0, 0.0), o)
    assert -180.0 <= p.lon < -179.99
    assert ARDUPILOT.to_ned(p, o) == pytest.approx((0.0, 50.0, 0.0), abs=1e-6)


def test_model_by_heartbeat_autopilot():
    assert for_autopilot(3) is ARDUPILOT and for_autopilot(None) is ARDUPILOT
    assert for_autopilot(12) is WGS84


@pytest.mark.parametrize("text", ["1,2", "a,b,c", "95,0,0", "0,200,0", "0,0,nan"])
def test_parse_refuses(text):
    with pytest.raises(ValueError):
        Geodetic.parse(text)
