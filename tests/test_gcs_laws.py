"""The formation laws on synthetic fleet snapshots: pure functions of (t, snapshot, plan sample).

No sockets, no processes: a snapshot is built directly (or from real MAVLink messages handed
to a real VehicleLink), and each law of the chain is checked on its own.
"""
import math

import numpy as np
import pytest

from quadswarm import formation as fm
from quadswarm.dialect import mavlink
from quadswarm.gcs.bringup import BringupConfig, over_column
from quadswarm.gcs.fleet import FleetSnapshot, FleetView
from quadswarm.gcs.hub import Hub
from quadswarm.gcs.law import LawInput, Targets, run_chain
from quadswarm.gcs.law_approach import ApproachConfig, ApproachLaw
from quadswarm.gcs.law_avoid import AvoidConfig, AvoidLaw
from quadswarm.gcs.law_geometric import GeometricLaw
from quadswarm.gcs.law_potential import PotentialConfig, PotentialMeasuredLaw, PotentialReferenceLaw
from quadswarm.gcs.law_template import TemplateConfig, TemplateLaw
from quadswarm.gcs.law_trim import HoldTrim, TrimConfig
from quadswarm.gcs import laws
from quadswarm.gcs.plan import PlanSample
from quadswarm.gcs.slots import Formation, ShapeConfig
from quadswarm.gcs.vehicle_link import VehicleLink

pytestmark = pytest.mark.fast

LEADER = np.array([1.0, 0.0, -2.0])


def snapshot(pos, vel=None, t=0.0, fresh=True, leader=1):
    """Vehicles 1..n at `pos` (n, 3) swarm NED m, all alive and armed in GUIDED."""
    pos = np.asarray(pos, float)
    n = len(pos)
    vel = np.zeros((n, 3)) if vel is None else np.asarray(vel, float)
    fresh = np.full(n, fresh) if np.isscalar(fresh) else np.asarray(fresh)
    return FleetSnapshot(t, leader, tuple(range(1, n + 1)), np.ones(n, bool), pos, vel, np.zeros(n),
                         np.full(n, 4), np.ones(n, bool), np.ones(n, bool), fresh, np.full(n, t))


def plan(anchor=LEADER, vel=(0, 0, 0), yaw=0.0, yaw_rate=0.0, at_rest=True, acc=(0, 0, 0), yaw_acc=0.0):
    anchor = np.asarray(anchor, float)
    return PlanSample(anchor, np.asarray(vel, float), np.asarray(acc, float), anchor, yaw, yaw_rate,
                      0 if at_rest else -1, -1 if at_rest else 0, at_rest, True, yaw_acc)


def circle_fleet(err=0.0, shape=ShapeConfig(), t=0.0):
    """A leader at LEADER and three followers on (or `err` m north of) their circle slots."""
    slots = shape.spec(3).targets(LEADER, 0.0)
    return snapshot(np.vstack([LEADER, slots + [err, 0, 0]]), t=t)


def law_input(fleet, sample, shape=ShapeConfig(), formation=None):
    formation = formation or Formation.assign(shape, (2, 3, 4), fleet.t, fleet, sample)
    return LawInput.build(fleet.t, fleet, sample, formation)


def test_snapshot_is_frozen_and_law_input_takes_followers_with_a_position():
    fleet = circle_fleet()
    with pytest.raises(ValueError):
        fleet.pos_ned[0, 0] = 5.0
    inp = law_input(fleet, plan())
    assert inp.followers == (2, 3, 4) and inp.leader_pos_ned.tolist() == LEADER.tolist()
    assert np.allclose(inp.pos_ned, inp.slots_ned)      # the fleet stands on its slots
    empty = run_chain([GeometricLaw()], law_input(fleet, plan(), formation=Formation.assign(ShapeConfig(), (), 0, fleet, plan())))
    assert empty.sysids == () and empty.pos_ned.shape == (0, 3)


def test_fleet_view_from_real_mavlink_messages():
    """Links fed real encoded messages: swarm-frame positions, liveness decided at the snapshot's wall time."""
    hub = Hub(speedup_hint=1.0)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for sysid, x in ((1, 1.0), (2, -2.0)):
        link = VehicleLink(hub, sysid, 1, None, ("127.0.0.1", 1))
        link.set_frame(None, shared=True)
        hub.vehicles[sysid] = link
        hb = enc.heartbeat_encode(2, 3, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                  4, 4)
        link.handle(hb, wall=100.0)
        link.handle(enc.local_position_ned_encode(5000, x, 0.5, -2.0, 0.1, 0.0, 0.0), wall=100.0)
    fleet = FleetView(hub).snapshot(wall=101.0)
    assert fleet.sysids == (1, 2) and fleet.leader == 1
    assert fleet.pos_ned.tolist() == [[1.0, 0.5, -2.0], [-2.0, 0.5, -2.0]] and fleet.armed.all()
    assert fleet.alive.all() and list(fleet.mode) == [4, 4] and fleet.fresh.all()
    assert fleet.t_pos[0] == pytest.approx(fleet.t - 1.0)    # a position 1 wall s old at speedup 1
    assert not FleetView(hub).snapshot(wall=104.0).alive.any()   # no heartbeat for 4 s: lost


def test_geometric_targets_are_the_slots_with_the_shape_motion_fed_forward():
    locked = ShapeConfig(heading_locked=True)
    fleet = circle_fleet(shape=locked)
    inp = law_input(fleet, plan(vel=(0.5, 0, 0), yaw_rate=0.2), locked)
    tg = GeometricLaw()(inp, None)
    assert np.allclose(tg.pos_ned, inp.slots_ned) and np.allclose(tg.yaw, 0.0)
    # the feed-forward is the slots' velocity: d/dt of slot(anchor + v t, yaw + r t)
    spec, h = inp.formation.shape, 1e-6
    ahead = spec.targets(LEADER + [0.5 * h, 0, 0], 0.2 * h)[[inp.formation.slot_of[s] for s in inp.followers]]
    assert np.allclose(tg.vel_ned, (ahead - inp.slots_ned) / h, atol=1e-5)


def test_geometric_feeds_the_slots_acceleration_forward():
    """acc = d2/dt2 of slot(anchor(t), yaw(t)): the leader's acceleration plus the turning shape's
    tangential and centripetal terms (what ArduCopter flies as feed-forward)."""
    locked = ShapeConfig(heading_locked=True)
    v, a, w, dw = np.array([0.5, -0.2, 0.0]), np.array([0.3, 0.1, -0.05]), 0.2, 0.4
    spec = locked.spec(3)
    fleet = circle_fleet(shape=locked)
    formation = Formation.assign(locked, (2, 3, 4), 0.0, fleet, plan())
    order = [formation.slot_of[s] for s in (2, 3, 4)]

    def slots(tau):
        return spec.targets(LEADER + v * tau + a * tau * tau / 2, 0.3 + w * tau + dw * tau * tau / 2)[order]

    inp = LawInput.build(0.0, fleet, plan(vel=v, acc=a, yaw=0.3, yaw_rate=w, yaw_acc=dw), formation)
    tg = GeometricLaw()(inp, None)
    h = 1e-4
    assert np.allclose(tg.pos_ned, slots(0.0))
    assert np.allclose(tg.vel_ned, (slots(h) - slots(-h)) / (2 * h), atol=1e-6)
    assert np.allclose(tg.acc_ned, (slots(h) - 2 * slots(0.0) + slots(-h)) / h ** 2, atol=1e-4)
    # a shape that does not turn with the heading carries only the leader's acceleration
    inp = law_input(circle_fleet(), plan(vel=v, acc=a, yaw_rate=w, yaw_acc=dw))
    assert np.allclose(GeometricLaw()(inp, None).acc_ned, a)


def test_approach_glides_from_the_assignment_onto_the_slot():
    fleet = circle_fleet(err=0.8)
    sample = plan()
    formation = Formation.assign(ShapeConfig(), (2, 3, 4), 10.0, fleet, sample)
    law, geo = ApproachLaw(ApproachConfig()), GeometricLaw()
    ts = np.arange(10.0, 13.0, 0.01)
    out = []
    for t in ts:
        inp = LawInput.build(t, snapshot(fleet.pos_ned, t=t), sample, formation)
        out.append(law(inp, geo(inp, None)))
    pos = np.array([o.pos_ned for o in out])
    vel = np.array([o.vel_ned for o in out])
    assert np.allclose(pos[0], fleet.pos_ned[1:]) and np.allclose(pos[-1], inp.slots_ned)
    assert np.allclose(np.gradient(pos, ts, axis=0)[2:-2], vel[2:-2], atol=0.02)   # feed-forward = d target/dt
    acc = np.array([o.acc_ned for o in out])
    assert np.allclose(np.gradient(vel, ts, axis=0)[2:-2], acc[2:-2], atol=0.1)     # and its acceleration
    assert np.abs(acc).max() <= ApproachConfig().accel + 1e-9 and np.abs(acc).max() > 1.0
    assert np.abs(vel).max() <= ApproachConfig().speed + 1e-9
    # a new assignment (a new Formation object) starts new glides
    moved = Formation.assign(ShapeConfig(), (2, 3, 4), 13.0, snapshot(fleet.pos_ned, t=13.0), sample)
    inp = LawInput.build(13.0, snapshot(fleet.pos_ned, t=13.0), sample, moved)
    assert np.allclose(law(inp, geo(inp, None)).pos_ned, fleet.pos_ned[1:])


def _through_the_leader():
    """Follower 2 pinned to the rear-right slot, starting on the far side of the leader: its straight line runs
    through the leader (CAPT covers the followers, not the leader's fixed place); follower 4 3 m behind its
    slot ahead. Returns (slot 0, 2's start, the fleet, the plan sample, the formation)."""
    shape = ShapeConfig(fixed_slots=((2, 0),))
    slot0 = shape.spec(3).targets(LEADER, 0.0)
    start = LEADER - 4.0 * (slot0[0] - LEADER)
    fleet = snapshot(np.vstack([LEADER, start, slot0[1], slot0[2] + [3.0, 0, 0]]), t=10.0)
    sample = plan()
    formation = Formation.assign(shape, (2, 3, 4), 10.0, fleet, sample)
    assert formation.slot_of[2] == 0
    return slot0, start, fleet, sample, formation


def test_a_glide_through_the_leader_is_lifted_over_it_and_one_that_misses_is_not():
    slot0, start, fleet, sample, formation = _through_the_leader()
    cfg = ApproachConfig()
    law, geo = ApproachLaw(cfg), GeometricLaw()
    ts = np.arange(10.0, 20.0, 0.01)
    out = []
    for t in ts:
        inp = LawInput.build(t, snapshot(fleet.pos_ned, t=t), sample, formation)
        out.append(law(inp, geo(inp, None)))
    pos, vel, acc = (np.array([getattr(o, k) for o in out]) for k in ("pos_ned", "vel_ned", "acc_ned"))
    to_leader = np.linalg.norm(pos[:, 0] - LEADER, axis=1)
    straight = np.linalg.norm((pos[:, 0] - LEADER)[:, :2], axis=1)
    assert straight.min() < 0.05                                   # horizontally, right through it
    assert to_leader.min() >= 0.99 * cfg.clearance                 # lifted: never within the clearance
    assert pos[0, 0, 2] == start[2] and pos[-1, 0, 2] == pytest.approx(slot0[0][2])     # at its own height
    assert np.all(pos[:, 0, 2] <= start[2] + 1e-12)                # only ever up
    assert np.allclose(np.gradient(pos[:, 0, 2], ts)[2:-2], vel[2:-2, 0, 2], atol=0.02)  # fed forward
    assert np.allclose(np.gradient(vel[:, 0, 2], ts)[2:-2], acc[2:-2, 0, 2], atol=0.1)
    # follower 4 glides 3 m onto its slot ahead, away from the leader: flat
    assert np.all(pos[:, 2, 2] == LEADER[2])


def test_a_lift_stays_under_the_fence_ceiling():
    """The same glide through the leader under a FENCE_ALT_MAX 0.4 m above the glide: lifted to it, not beyond."""
    _, _, fleet, sample, formation = _through_the_leader()
    law, geo = ApproachLaw(ApproachConfig()), GeometricLaw()
    ceiling = LEADER[2] - 0.4
    z = []
    for t in np.arange(10.0, 20.0, 0.01):
        inp = LawInput.build(t, snapshot(fleet.pos_ned, t=t), sample, formation, {2: ceiling})
        z.append(law(inp, geo(inp, None)).pos_ned[0, 2])
    assert min(z) == pytest.approx(ceiling, abs=1e-6)         # lifted as far as the ceiling lets it


def test_avoidance_pushes_close_pairs_apart_and_leaves_the_rest():
    fleet = snapshot([LEADER, [0, 0, -2], [0, 0.6, -2], [-5, 0, -2]])
    inp = law_input(fleet, plan())
    tg = Targets(inp.followers, inp.pos_ned.copy(), np.zeros((3, 3)), np.zeros(3))
    out = AvoidLaw(AvoidConfig(d_safe=1.0, k_avoid=1.0))(inp, tg)
    d = out.pos_ned - inp.pos_ned
    assert d[0, 1] < -0.3 and d[1, 1] > 0.3            # 0.4 m of intrusion, split between the two
    assert np.allclose(d[2], 0)
    # the leader repels (1 m from follower 2 at d_safe 1.5) but is not part of the targets
    out = AvoidLaw(AvoidConfig(d_safe=1.5))(inp, tg)
    assert out.pos_ned[0, 0] < inp.pos_ned[0, 0]


def _hover(trim, bias, steps, sample=None, vel=None, t0=0.0, dt=0.05, fresh=True, formation=None):
    """Leader (sysid 1) and three followers that hold their setpoints `bias` (4, 3) m off, at once;
    `steps` passes of HoldTrim at 20 Hz. Returns the last (targets, leader setpoint, fleet positions)."""
    sample = sample or plan()
    slots = ShapeConfig().spec(3).targets(LEADER, 0.0)
    pos = np.vstack([LEADER, slots]) + bias
    formation = formation or Formation.assign(ShapeConfig(), (2, 3, 4), t0, snapshot(pos, t=t0), sample)
    for k in range(steps):
        t = t0 + dt * k
        fleet = snapshot(pos, vel=vel, t=t, fresh=fresh)
        inp = LawInput.build(t, fleet, sample, formation)
        targets, lead_sp = trim(t, fleet, sample, GeometricLaw()(inp, None))
        if lead_sp is not None:
            pos = np.vstack([lead_sp, targets.pos_ned]) + bias      # each sits `bias` off what it was sent
    return targets, lead_sp, pos


def test_trim_removes_every_vehicles_hold_offset_leader_included():
    """ArduCopter parks ~2 cm off its setpoint and reports a steady velocity while it does: the trim
    removes the offset of the leader and of each follower, whatever the reported velocity."""
    cfg = TrimConfig(gain=0.5, limit=0.05, hold_off=2.0)
    bias = np.array([[0.02, -0.015, 0], [-0.012, 0.02, 0.004], [0.0, 0.0, 0.0], [0.018, 0.01, -0.003]])
    vel = -bias * 1.0                     # the EKF's velocity that a P of 1/s balances with the offset
    trim = HoldTrim(cfg)
    _, _, pos = _hover(trim, bias, 30, vel=vel)          # 1.5 s: inside the hold-off, nothing integrated yet
    assert np.allclose(trim.trim_of(1), 0) and np.allclose(trim.trim_of(4), 0)
    trim = HoldTrim(cfg)
    _, lead_sp, pos = _hover(trim, bias, 400, vel=vel)    # 20 s: the shape is exact already ...
    want = np.vstack([LEADER, ShapeConfig().spec(3).targets(LEADER, 0.0)])
    R = np.linalg.norm(pos[1:] - pos[0], axis=1)
    assert np.allclose(R, 1.5, atol=1e-4), R
    assert np.linalg.norm(pos[0] - LEADER) > 1e-3        # ... while the slower leader trim still moves them all
    _, lead_sp, pos = _hover(HoldTrim(cfg), bias, 1600, vel=vel)    # 80 s
    assert np.abs(pos - want).max() < 1e-4, pos - want    # every vehicle where it is wanted, to 0.1 mm
    # the leader's trim is its offset; a follower's setpoint carries the leader's trim plus its own
    trim = HoldTrim(cfg)
    _hover(trim, bias, 1600, vel=vel)
    assert np.allclose(trim.trim_of(1), -bias[0], atol=1e-4)
    assert np.allclose(trim.trim_of(4) + trim.trim_of(1), -bias[3], atol=1e-4)
    # the limit bounds it per axis
    trim = HoldTrim(TrimConfig(gain=0.5, limit=0.01))
    _hover(trim, bias, 400)
    assert np.abs(trim.trim_of(1)).max() == pytest.approx(0.01)


def test_trim_integrates_only_holds_not_transients():
    bias = np.tile([0.02, 0.0, 0.0], (4, 1))
    # the plan moving: nothing
    trim = HoldTrim(TrimConfig())
    _hover(trim, bias, 200, sample=plan(at_rest=False))
    assert all(np.allclose(trim.trim_of(s), 0) for s in (1, 2, 3, 4))
    # positions already used (no fresh one): nothing
    trim = HoldTrim(TrimConfig())
    _hover(trim, bias, 200, fresh=False)
    assert all(np.allclose(trim.trim_of(s), 0) for s in (1, 2, 3, 4))
    # an error over the window (a vehicle still arriving): nothing for it, the others trimmed
    far = bias.copy()
    far[1] = [0.0, 0.02, 0.0]                # follower 2 holds off its slot, not as the leader does
    far[2] = [0.3, 0, 0]
    trim = HoldTrim(TrimConfig())
    _hover(trim, far, 200)
    assert np.allclose(trim.trim_of(3), 0) and not np.allclose(trim.trim_of(2), 0)
    # a vehicle still moving (arriving at 5 cm/s, by its positions): nothing, whatever velocity it reports
    trim = HoldTrim(TrimConfig())
    pos = np.vstack([LEADER, ShapeConfig().spec(3).targets(LEADER, 0.0)]) + [0.08, 0, 0]
    for k in range(100):
        t = 0.05 * k
        fleet = snapshot(pos - [0.0025 * k, 0, 0], vel=np.zeros((4, 3)), t=t)
        inp = LawInput.build(t, fleet, plan(), Formation.assign(ShapeConfig(), (2, 3, 4), 0.0, fleet, plan()))
        trim(t, fleet, plan(), GeometricLaw()(inp, None))
    assert all(np.allclose(trim.trim_of(s), 0) for s in (1, 2, 3, 4))
    # a target still moving (a follower gliding onto its slot): its hold clock does not run
    sample = plan()
    fleet0 = circle_fleet(err=0.8)
    formation = Formation.assign(ShapeConfig(), (2, 3, 4), 0.0, fleet0, sample)
    trim, glide, geo = HoldTrim(TrimConfig()), ApproachLaw(ApproachConfig()), GeometricLaw()
    for k in range(60):                      # 3 s: the glide of 0.8 m (about 1.5 s), then 1.5 s on the slot
        t = 0.05 * k
        fleet = snapshot(fleet0.pos_ned, t=t)
        inp = LawInput.build(t, fleet, sample, formation)
        trim(t, fleet, sample, glide(inp, geo(inp, None)))
    assert 1.0 < trim._still_since[trim._row[2]] < 2.0     # the hold clock restarted while the target moved
    assert np.allclose(trim.trim_of(2), 0)


def test_hold_damping_leads_against_the_horizontal_velocity_from_positions():
    trim = HoldTrim(TrimConfig(gain=0.0001, damping=1.0, vel_tau=0.01))
    slots = ShapeConfig().spec(3).targets(LEADER, 0.0)
    base = np.vstack([LEADER, slots])
    formation = Formation.assign(ShapeConfig(), (2, 3, 4), 0.0, snapshot(base), plan())
    v = np.array([0.01, -0.02, 0.03])            # every vehicle drifting at v, by its positions
    for k in range(10):
        t = 0.05 * k
        fleet = snapshot(base + v * t, vel=np.zeros((4, 3)), t=t)      # the velocity they report: none
        targets, lead_sp = trim(t, fleet, plan(), GeometricLaw()(LawInput.build(t, fleet, plan(), formation), None))
    assert np.allclose(lead_sp - LEADER, [-0.01, 0.02, 0.0], atol=1e-4)           # horizontal only
    assert np.allclose(targets.pos_ned - slots, [-0.01, 0.02, 0.0], atol=1e-4)
    # not while the plan moves
    targets, lead_sp = trim(0.5, fleet, plan(at_rest=False), GeometricLaw()(LawInput.build(0.5, fleet, plan(), formation),
                                                                             None))
    assert np.allclose(lead_sp, LEADER, atol=1e-4)


def test_trim_leaves_an_unsteered_leader_alone():
    """A leader flying its own mission gets no setpoint, so no trim; the followers are still trimmed."""
    sample = plan()
    sample = PlanSample(sample.pos_ned, sample.vel_ned, sample.acc_ned, sample.anchor_ned, 0.0, 0.0, 0, -1, True, False)
    trim = HoldTrim(TrimConfig())
    bias = np.array([[0.02, 0, 0], [0.0, 0.01, 0], [0, 0, 0], [0, 0, 0]])
    targets, lead_sp, _ = _hover(trim, bias, 100, sample=sample)
    assert lead_sp is None and np.allclose(trim.trim_of(1), 0) and not np.allclose(trim.trim_of(2), 0)


def test_potential_measured_is_one_period_of_the_field():
    fleet = circle_fleet(err=0.3)
    inp = law_input(fleet, plan(vel=(0.2, 0, 0)))
    out = PotentialMeasuredLaw(PotentialConfig(), dt=0.05)(inp, None)
    params = fm.PotentialParams(5.0, 30.0, 0.2, 1.5, 2 * 1.5 * math.sin(math.pi / 3), 2.0, mode="2d")
    v = fm.potential_velocity(inp.pos_ned, inp.vel_ned, LEADER, [0.2, 0, 0], params)
    assert np.allclose(out.vel_ned, v) and np.allclose(out.pos_ned[:, :2], inp.pos_ned[:, :2] + 0.05 * v[:, :2])
    assert np.allclose(out.pos_ned[:, 2], LEADER[2])       # 2-D field: the leader's altitude


def test_potential_reference_converges_to_the_ring_from_the_thesis_start():
    """The virtual followers alone (the vehicles do not move here) form the ring of section 6.4."""
    start = np.array([[0.5, -1.4, -2.0], [0.1, 1.2, -2.0], [2.5, 0.2, -2.0]])
    fleet0 = snapshot(np.vstack([LEADER, start]))
    law = PotentialReferenceLaw(PotentialConfig())
    formation = Formation.assign(ShapeConfig(), (2, 3, 4), 0.0, fleet0, plan())
    for k in range(int(40 / 0.05)):
        t = 0.05 * k
        out = law(LawInput.build(t, snapshot(fleet0.pos_ned, t=t), plan(), formation), None)
    R = np.linalg.norm(out.pos_ned - LEADER, axis=1)
    d = fm.pair_distances(out.pos_ned)[np.triu_indices(3, 1)]
    assert np.allclose(R, 1.5, atol=2e-3) and np.allclose(d, 1.5 * math.sqrt(3), atol=2e-3), (R, d)
    assert np.allclose(out.vel_ned, 0, atol=1e-2)


def test_potential_reference_feeds_its_references_acceleration_forward():
    start = np.array([[0.5, -1.4, -2.0], [0.1, 1.2, -2.0], [2.5, 0.2, -2.0]])
    fleet0 = snapshot(np.vstack([LEADER, start]))
    law = PotentialReferenceLaw(PotentialConfig())
    formation = Formation.assign(ShapeConfig(), (2, 3, 4), 0.0, fleet0, plan())
    ts = np.arange(0.0, 3.0, 0.05)
    out = [law(LawInput.build(t, snapshot(fleet0.pos_ned, t=t), plan(), formation), None) for t in ts]
    vel = np.array([o.vel_ned for o in out])
    acc = np.array([o.acc_ned for o in out])
    # each tick's acceleration is its reference velocity's change over the tick
    assert np.allclose(acc[1:], np.diff(vel, axis=0) / 0.05, atol=1e-9)
    assert np.abs(acc).max() > 0.5


def test_a_new_method_from_the_template_is_one_entry_in_the_chain(monkeypatch):
    monkeypatch.setitem(laws.METHODS, "template", lambda cfg, dt: [TemplateLaw(TemplateConfig(gain=2.0), dt)])
    chain = laws.build_chain(laws.LawConfig(method="template"), 0.05)
    assert [type(law).__name__ for law in chain] == ["TemplateLaw", "AvoidLaw"]
    fleet = circle_fleet(err=0.2)
    out = run_chain(chain, law_input(fleet, plan(at_rest=False)))
    assert np.allclose(out.vel_ned[:, 0], -0.4) and np.allclose(out.pos_ned[:, 0], fleet.pos_ned[1:, 0] - 0.02)
    with pytest.raises(ValueError, match="--template-gain"):
        TemplateConfig(gain=0)


def test_the_chains_of_both_methods():
    names = lambda cfg: [type(law).__name__ for law in laws.build_chain(cfg, 0.05)]  # noqa: E731
    assert names(laws.LawConfig()) == ["GeometricLaw", "ApproachLaw", "AvoidLaw"]
    assert names(laws.LawConfig(approach=ApproachConfig("step"))) == ["GeometricLaw", "AvoidLaw"]
    assert names(laws.LawConfig("potential")) == ["PotentialReferenceLaw", "AvoidLaw"]
    assert isinstance(laws.build_trim(laws.LawConfig()), HoldTrim) and laws.build_trim(
        laws.LawConfig(trim=TrimConfig(gain=0))) is None
    assert names(laws.LawConfig("potential", potential=PotentialConfig(feedback="measured")))[0] == "PotentialMeasuredLaw"
    with pytest.raises(ValueError, match="--method"):
        laws.LawConfig("sideways")


def test_a_take_off_waits_for_a_column_clear_of_flying_vehicles():
    """gcs.bringup.over_column: a vehicle on the ground at (0, 0) takes off only while no flying vehicle is
    within the clearance of its column horizontally, at any height, nor heading there within CLIMB_S."""
    ground = (0.0, 0.0, 0.0)
    fleet = snapshot([[5.0, 0.0, -2.0], [0.6, 0.3, -2.0], [3.0, 0.0, -2.0], [0.0, 4.0, -9.0]],
                     vel=[[0, 0, 0], [0, 0, 0], [-0.5, 0, 0], [0, 0, 0]])
    assert over_column(fleet, [2], ground, 1.0) == 2                    # hovering 0.67 m off the column
    assert over_column(fleet, [2], ground, 0.5) is None
    assert over_column(fleet, [3], ground, 1.0) is None                 # 3 m away at 0.5 m/s: 6 s out
    moving = snapshot([[1.2, 0.5, -2.0]], vel=[[-1.0, 0.0, 0.0]])
    assert over_column(moving, [1], ground, 1.0) == 1                   # passes 0.5 m from it in 1.2 s
    assert over_column(moving, [1], ground, 0.4) is None
    assert over_column(fleet, [1, 4], ground, 1.0) is None and over_column(fleet, [], ground, 1.0) is None
    with pytest.raises(ValueError, match="--takeoff-clearance"):
        BringupConfig(takeoff_clearance=-1.0)
