"""Unit tests of the potential field (chapter 5) and collision avoidance (eqs 6.5-6.8)."""

import numpy as np
import pytest

from quadswarm import formation as F

pytestmark = pytest.mark.fast  # pure functions: no processes, no sockets

R_THESIS = 1.5
D_THESIS = 2.0 * R_THESIS * np.sin(np.pi / 3)
# Tables 6.1/6.2, potential-field columns: the band every entry falls in.
R_BAND = (1.4992, 1.5024)
D_BAND = (2.5957, 2.5984)


def _fd_grad(fun, p, h=1e-6):
    g = np.zeros_like(p)
    for idx in np.ndindex(p.shape):
        e = np.zeros_like(p)
        e[idx] = h
        g[idx] = (fun(p + e) - fun(p - e)) / (2 * h)
    return g


@pytest.mark.parametrize("mode", ["2d", "3d", "3d_yaw"])
def test_force_is_minus_gradient_of_potential(mode):
    rng = np.random.default_rng({"2d": 1, "3d": 2, "3d_yaw": 3}[mode])
    params = F.PotentialParams(k_att=1.3, k_rep=2.7, radius=1.5, spacing=2.0, mode=mode)
    checked = 0
    for _ in range(20):
        pos = rng.uniform(-2, 2, (6, 3))
        p, po = F.potential_coordinates(pos, rng.uniform(-1, 1, 3), mode, yaw=rng.uniform(-1, 1, 6), leader_yaw=0.2)
        # finite differences are meaningless across the r = d kink
        r = np.linalg.norm(p[:, None] - p[None], axis=2)
        if np.any(np.abs(r[np.triu_indices(6, 1)] - params.spacing) < 1e-3):
            continue
        f = F.potential_force(p, po, params)
        g = _fd_grad(lambda q: F.potential_energy(q, po, params), p)
        np.testing.assert_allclose(f, -g, rtol=1e-6, atol=1e-6 * np.abs(g).max())
        checked += 1
        assert np.any(F.repulsive_force(p, params.spacing, params.k_rep) != 0)
    assert checked >= 10


def test_eq_5_21_and_5_25_forms():
    p = np.array([[3.0, 0.0, 0.0], [3.5, 0.0, 0.0]])
    f_att = F.attractive_force(p, np.zeros(3), 1.5, 2.0)
    np.testing.assert_allclose(f_att[0], [-2.0 * 1.5, 0, 0])
    f_rep = F.repulsive_force(p, 2.0, 3.0)
    # gradient form, no factor 2: |F| = k_rep (d - r)
    np.testing.assert_allclose(f_rep, [[-3.0 * 1.5, 0, 0], [3.0 * 1.5, 0, 0]])
    assert np.all(F.repulsive_force(p, 0.4, 3.0) == 0)


def _all_pairs_repulsion(pos, d, k):
    out = np.zeros_like(pos)
    for i in range(len(pos)):
        for j in range(len(pos)):
            if i != j:
                v = pos[i] - pos[j]
                r = np.linalg.norm(v)
                if r < d:
                    out[i] += k * (d - r) * v / r
    return out


@pytest.mark.parametrize("n,dim", [(2, 3), (40, 3), (300, 3), (200, 2)])
def test_neighbour_query_equals_all_pairs(n, dim):
    rng = np.random.default_rng(n)
    cloud = rng.uniform(0, 10, (n, dim))
    d = 1.5
    ref = _all_pairs_repulsion(cloud, d, 0.8)
    np.testing.assert_allclose(F.repulsive_force(cloud, d, 0.8), ref, atol=1e-12)
    if dim == 3:
        np.testing.assert_allclose(F.repulsion(cloud, d, 0.8), ref, atol=1e-12)
        got = {tuple(pq) for pq in F.pair_repulsion(cloud, d, 0.8)[0]}
        dist = np.linalg.norm(cloud[:, None] - cloud[None], axis=2)
        want = {(i, j) for i in range(n) for j in range(i + 1, n) if dist[i, j] < d}
        assert got == want


def test_repulsion_never_pulls_together():
    rng = np.random.default_rng(7)
    for _ in range(200):
        # two vehicles: the total force is the pair's force
        pos = rng.uniform(-1, 1, (2, 3))
        f = F.repulsion(pos, 2.0, 1.0)
        assert np.dot(f[0], pos[0] - pos[1]) >= 0
        assert np.dot(f[1], pos[1] - pos[0]) >= 0
        assert np.dot(F.repulsion_from(pos[0], pos[1:], 2.0, 1.0), pos[0] - pos[1]) >= 0
    for _ in range(50):
        # clouds: each pair's contribution on i points along P_i - P_j
        pos = rng.uniform(-2, 2, (30, 3))
        pairs, f_i = F.pair_repulsion(pos, 1.5, 1.0)
        assert len(pairs) > 0
        diff = pos[pairs[:, 0]] - pos[pairs[:, 1]]
        assert np.all(np.einsum("ij,ij->i", f_i, diff) >= 0)
        cross = np.cross(f_i, diff)
        np.testing.assert_allclose(cross, 0, atol=1e-12)
        # the field's repulsion (potential method) obeys the same rule
        f_pot = F.repulsive_force(pos, 1.5, 1.0)
        np.testing.assert_allclose(f_pot, F.repulsion(pos, 1.5, 1.0), atol=1e-12)


def test_repulsion_separates_coincident_vehicles_and_avoid():
    pos = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -2.0], [5.0, 0.0, -2.0]])
    f = F.repulsion(pos, 1.0, 1.0)
    assert f[0, 0] > 0 and f[1, 0] < 0 and np.all(f[2] == 0)
    tgt = np.zeros((3, 3))
    np.testing.assert_allclose(F.avoid(tgt, pos, 1.0, 1.0), f)
    leader = np.array([[4.5, 0.0, -2.0]])
    out = F.avoid(tgt, pos, 1.0, 1.0, others_ned=leader)
    assert out.shape == (3, 3) and out[2, 0] > 0
    assert np.all(F.repulsion_from(pos[0], np.empty((0, 3)), 1.0, 1.0) == 0)


def _kinematic_thesis_run(params, init_ned, hold=30.0, dt=0.02, leader_speed=0.5):
    """Followers are ideal integrators of the commanded velocity; the leader moves
    x 1 -> 5 m at leader_speed and holds `hold` s at each waypoint."""
    leader = np.array([1.0, 0.0, -2.0])
    pos = np.array(init_ned, dtype=float)
    vel = np.zeros_like(pos)
    rows = []
    for wx in range(1, 6):
        goal = np.array([wx, 0.0, -2.0])
        for _ in range(int(round((hold + (wx > 1) / leader_speed) / dt))):
            step = goal - leader
            dist = np.linalg.norm(step)
            lvel = step / dt if dist <= leader_speed * dt else step / dist * leader_speed
            tgt = F.potential_step(pos, vel, leader, lvel, params, dt)
            vel = (tgt - pos) / dt
            pos = tgt
            leader = leader + lvel * dt
        rows.append((leader.copy(), F.leader_distances(leader, pos), F.pair_distances(pos)[np.triu_indices(3, 1)]))
    return rows


def test_kinematic_thesis_scenario_2d_reaches_table_bands():
    init = [[0.5, -1.4, -2.0], [0.1, 1.2, -2.0], [2.5, 0.2, -2.0]]
    for leader, r_i, d_ij in _kinematic_thesis_run(F.PotentialParams(), init):
        assert np.all((r_i >= R_BAND[0]) & (r_i <= R_BAND[1])), (leader, r_i)
        assert np.all((d_ij >= D_BAND[0]) & (d_ij <= D_BAND[1])), (leader, d_ij)


def test_kinematic_thesis_scenario_3d_reaches_table_bands():
    init = [[2.2, 0.8, -1.8], [-0.3, 0.7, -2.1], [1.0, -1.5, -1.7]]
    # 3-D leaves the triangle's plane free, so its slow mode needs longer holds.
    for leader, r_i, d_ij in _kinematic_thesis_run(F.PotentialParams(mode="3d"), init, hold=60.0):
        assert np.all((r_i >= R_BAND[0]) & (r_i <= R_BAND[1])), (leader, r_i)
        assert np.all((d_ij >= D_BAND[0]) & (d_ij <= D_BAND[1])), (leader, d_ij)


def test_2d_mode_holds_leader_altitude():
    params = F.PotentialParams(mode="2d")
    pos = np.array([[0.0, 1.0, -1.0], [1.0, 0.0, -3.0]])
    tgt = F.potential_step(pos, np.zeros((2, 3)), np.array([0.0, 0.0, -2.0]), np.zeros(3), params, 0.05)
    np.testing.assert_allclose(tgt[:, 2], -2.0)


def test_max_speed_clip_and_feed_forward():
    params = F.PotentialParams(mode="3d", max_speed=1.0)
    pos = np.array([[30.0, 0.0, 0.0]])
    lvel = np.array([0.5, 0.2, 0.0])
    v = F.potential_velocity(pos, np.zeros((1, 3)), np.zeros(3), lvel, params)
    assert np.linalg.norm(v[0] - lvel) == pytest.approx(1.0)
    # at the equilibrium the command is the leader's velocity
    off = F.polygon_offsets(3, 1.5)
    v = F.potential_velocity(off, np.tile(lvel, (3, 1)), np.zeros(3), lvel, params)
    np.testing.assert_allclose(v, np.tile(lvel, (3, 1)), atol=1e-12)


def test_yaw_variant_and_slot_variant_converge():
    params = F.PotentialParams(mode="3d_yaw")
    leader = np.array([1.0, 0.0, -2.0])
    pos = np.array([[0.5, -1.4, -2.0], [0.1, 1.2, -2.0], [2.5, 0.2, -2.0]])
    yaw = np.array([0.3, -0.2, 0.1])
    vel = np.zeros_like(pos)
    for _ in range(2000):
        tgt, yaw = F.potential_step_yaw(pos, vel, yaw, leader, np.zeros(3), 0.0, params, 0.02)
        vel, pos = (tgt - pos) / 0.02, tgt
    p, po = F.potential_coordinates(pos, leader, "3d_yaw", yaw, 0.0)
    # the 4-D distance, not the metric one, is what converges to R
    np.testing.assert_allclose(np.linalg.norm(p - po, axis=1), 1.5, atol=2e-3)

    slots = F.ShapeSpec(F.grid_offsets(8, 2.0)).targets(leader)
    rng = np.random.default_rng(3)
    pos = slots + rng.normal(scale=0.5, size=slots.shape)
    pos = pos[np.argsort(F.assign_slots(pos, slots))]  # follower k -> slot k
    vel = np.zeros_like(pos)
    p2 = F.PotentialParams(mode="3d", spacing=1.5)
    for _ in range(500):
        tgt = F.slot_potential_step(pos, vel, slots, np.zeros(3), p2, 0.02)
        vel, pos = (tgt - pos) / 0.02, tgt
    np.testing.assert_allclose(pos, slots, atol=1e-4)


def test_params_validation():
    for kw in [dict(k_att=0), dict(k_rep=-1), dict(k_damp=1.0), dict(radius=0), dict(mode="4d"),
               dict(max_speed=float("nan"))]:
        with pytest.raises(ValueError):
            F.PotentialParams(**kw)
    with pytest.raises(ValueError):
        F.potential_step(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros(3), F.PotentialParams(), 0.1)
