"""Unit tests of the ground station's pure pieces: path generator, frames, tables, record."""
import math

import numpy as np
import pytest

from quadswarm.gcs.frame_map import FrameMap
from quadswarm.geodesy import ARDUPILOT, WGS84, Geodetic
from quadswarm.gcs.path import Path, SCurve, parse_waypoints

pytestmark = pytest.mark.fast  # pure functions: no processes, no sockets


@pytest.mark.parametrize("L", [0.0, 0.01, 0.3, 1.0, 4.0, 25.0])
@pytest.mark.parametrize("jmax", [None, 1.0, 5.0, 0.2])
def test_scurve_limits_and_endpoints(L, jmax):
    vmax, amax = 0.8, 0.5
    prof = SCurve(L, vmax, amax, jmax)
    ts = np.linspace(0, prof.duration, 2001)
    s = np.array([prof(t)[0] for t in ts])
    v = np.array([prof(t)[1] for t in ts])
    a = np.array([prof(t)[2] for t in ts])
    assert prof(prof.duration + 1)[0] == pytest.approx(L, abs=1e-12)
    assert s[-1] == pytest.approx(L, abs=1e-9)
    assert np.all(np.diff(s) >= -1e-12)
    assert v.max() <= vmax + 1e-9 and v.min() >= -1e-12
    assert np.abs(a).max() <= amax + 1e-9
    if jmax is not None and len(ts) > 2 and prof.duration > 0:
        da = np.diff(a) / np.diff(ts)
        assert np.abs(da).max() <= jmax * (1 + 1e-6) + 1e-6
    # velocity is the derivative of position
    if prof.duration > 0:
        dsdt = np.gradient(s, ts)
        assert np.allclose(dsdt[5:-5], v[5:-5], atol=2e-3 * max(1, vmax))


def test_path_timeline_positions_and_feedforward():
    wps = [[1, 0, -2], [2, 0, -2], [3, 0, -2]]
    p = Path(wps, dwell=4.0, max_speed=0.5, max_accel=0.5, max_jerk=1.0)
    assert p.arrive[0] == 0.0 and p.depart[0] == 4.0
    for i, w in enumerate(wps):
        smp = p.sample(p.depart[i] - 1e-6)
        assert np.allclose(smp.pos_ned, w, atol=1e-9) and smp.waypoint == i
        assert np.allclose(smp.vel_ned, 0)
    mid = p.sample(0.5 * (p.depart[0] + p.arrive[1]))
    assert mid.leg == 0 and mid.waypoint == -1
    assert 0 < mid.vel_ned[0] <= 0.5 + 1e-12
    ts = np.linspace(0, p.duration, 4001)
    pos = np.array([p.sample(t).pos_ned for t in ts])
    vel = np.array([p.sample(t).vel_ned for t in ts])
    assert np.allclose(np.gradient(pos[:, 0], ts)[3:-3], vel[3:-3, 0], atol=5e-3)
    assert p.sample(-5).pos_ned.tolist() == wps[0] and p.sample(1e9).pos_ned.tolist() == wps[-1]


def test_path_follow_heading_turns_in_dwell():
    sq = [[0, 0, -2], [5, 0, -2], [5, 5, -2], [0, 5, -2], [0, 0, -2]]
    p = Path(sq, dwell=1.0, yaw="follow", max_yaw_rate=math.radians(45))
    assert p.sample(p.depart[0] + 0.1).yaw == pytest.approx(0.0)
    assert p.sample(p.depart[1] + 0.1).yaw == pytest.approx(math.pi / 2)
    # a 90 deg turn at 45 deg/s takes more than 2 s, then the 1 s dwell
    assert p.depart[1] - p.arrive[1] > 3.0
    yaws = [p.sample(t).yaw for t in np.linspace(p.arrive[1], p.depart[1], 200)]
    assert np.all(np.diff(yaws) >= -1e-12)


def test_parse_waypoints_errors():
    assert parse_waypoints("1,0,-2; 2,0,-2").shape == (2, 3)
    for bad in ["", "1,2", "a,b,c", "1,2,nan"]:
        with pytest.raises(ValueError):
            parse_waypoints(bad)


@pytest.mark.parametrize("model", [ARDUPILOT, WGS84], ids=lambda m: m.name)
def test_frame_map_between_origins(model):
    swarm = Geodetic(47.397742, 8.545594, 488.0)
    veh = model.to_geodetic([150.0, -80.0, 1.0], swarm)
    fm = FrameMap.between(veh, swarm, model)
    # the vehicle's origin lies at its offset in the swarm frame
    assert np.allclose(fm.to_swarm([0, 0, 0]), [150.0, -80.0, 1.0], atol=1e-6)
    # a point given geodetically maps identically through both frames
    pt = model.to_geodetic([3.0, 4.0, -2.0], swarm)
    local = model.to_ned(pt, veh)
    assert np.allclose(fm.to_swarm(local), [3.0, 4.0, -2.0], atol=1e-6)
    assert np.allclose(fm.to_local(fm.to_swarm(local)), local, atol=1e-9)
    v = np.array([1.0, 2.0, 0.5])
    assert np.allclose(fm.vec_to_local(fm.vec_to_swarm(v)), v)
    assert fm.yaw_to_local(fm.yaw_to_swarm(0.3)) == pytest.approx(0.3)
    assert FrameMap.between(swarm, swarm).is_identity


def test_every_setting_given_as_text_is_read_into_its_enum_and_prints_as_given():
    from quadswarm.formation import FieldMode, ShapeKind
    from quadswarm.gcs import flags
    from quadswarm.gcs.law_approach import ApproachConfig, ApproachKind
    from quadswarm.gcs.law_potential import Feedback
    from quadswarm.gcs.membership import LeaderLoss
    from quadswarm.gcs.path import Heading
    from quadswarm.gcs.plan import Anchor
    from quadswarm.gcs.report import OnExit

    cfg = flags.config_from_argv(["--count", "3"])
    assert (cfg.shape.shape, cfg.law.approach.kind, cfg.law.potential.mode, cfg.law.potential.feedback,
            cfg.plan.anchor, cfg.plan.path_yaw, cfg.membership.on_leader_loss, cfg.report.on_exit) == (
        ShapeKind.CIRCLE, ApproachKind.SMOOTH, FieldMode.TWO_D, Feedback.REFERENCE, Anchor.PLAN, 0.0,
        LeaderLoss.PROMOTE, OnExit.HOLD)
    cfg = flags.config_from_argv(["--count", "3", "--shape", "v", "--approach", "step", "--pf-mode", "3d_yaw",
                                  "--pf-feedback", "measured", "--anchor", "measured", "--path-yaw", "Follow",
                                  "--on-leader-loss", "land", "--on-exit", "rtl"])
    assert cfg.shape.shape is ShapeKind.V and cfg.shape.shape.wedge and not cfg.shape.ring
    assert cfg.law.approach.kind is ApproachKind.STEP and cfg.law.potential.mode is FieldMode.THREE_D_YAW
    assert cfg.law.potential.feedback is Feedback.MEASURED and cfg.plan.anchor is Anchor.MEASURED
    assert cfg.plan.path_yaw is Heading.FOLLOW and cfg.membership.on_leader_loss is LeaderLoss.LAND
    assert cfg.report.on_exit is OnExit.RTL and cfg.report.on_exit.mode == "RTL" and OnExit.HOLD.mode is None
    # the log, the CSV and the tables print a state as the flag spells it
    assert f"{FieldMode.THREE_D_YAW} {Anchor.MEASURED:<9}|" == "3d_yaw measured |"
    with pytest.raises(ValueError, match="--approach must be one of smooth, step, got 'glide'"):
        ApproachConfig("glide")
