"""Unit tests of formation/: shapes, geometric method, rotation, assignment, metrics."""

import itertools

import numpy as np
import pytest

from quadswarm import formation as F

pytestmark = pytest.mark.fast  # pure functions: no processes, no sockets

R_THESIS = 1.5
D_THESIS = 2.0 * R_THESIS * np.sin(np.pi / 3)


def test_polygon_radius_thesis_numbers():
    assert F.polygon_radius(D_THESIS, 3) == pytest.approx(1.5, abs=1e-12)
    assert F.polygon_radius(2.5981, 3) == pytest.approx(1.5, abs=1e-4)
    assert D_THESIS == pytest.approx(2.5981, abs=5e-5)


def test_polygon_offsets_follow_eq_6_3():
    off = F.polygon_offsets(3, 1.5)
    # theta_i = i 2pi/n, i = 1..n: the last follower is straight ahead.
    np.testing.assert_allclose(off[2], [1.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(off[0], [1.5 * np.cos(2 * np.pi / 3), 1.5 * np.sin(2 * np.pi / 3), 0], atol=1e-12)


@pytest.mark.parametrize("n", [3, 4, 7])
def test_geometric_targets_exact_R_and_d(n):
    d = 2.5981
    off = F.polygon_offsets(n, F.polygon_radius(d, n))
    leader = np.array([3.0, -1.0, -2.0])
    tgt = F.geometric_targets(leader, off, np.eye(3))
    np.testing.assert_allclose(F.leader_distances(leader, tgt), F.polygon_radius(d, n), atol=1e-9)
    pd = F.pair_distances(tgt)
    adjacent = [pd[i, (i + 1) % n] for i in range(n)]
    np.testing.assert_allclose(adjacent, d, atol=1e-9)


def test_geometric_thesis_positions_tables():
    spec = F.ShapeSpec(F.polygon_offsets(3, 1.5), pitch=np.deg2rad(-30))
    for x in range(1, 6):
        leader = np.array([x, 0.0, -2.0])
        tgt = spec.targets(leader)
        np.testing.assert_allclose(F.leader_distances(leader, tgt), 1.5, atol=1e-9)
        np.testing.assert_allclose(list(F.pair_distance_table(tgt).values()), D_THESIS, atol=1e-9)


def test_rotation_orthonormal_det1_and_zyx():
    rng = np.random.default_rng(1)
    for _ in range(50):
        r, p, y = rng.uniform(-np.pi, np.pi, 3)
        m = F.shape_rotation(r, p, y)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-12)
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        np.testing.assert_allclose(m, rz @ ry @ rx, atol=1e-12)
        # errata 4: element (2,2) is cos(theta_x) cos(theta_z) + sx sy sz
        assert m[1, 1] == pytest.approx(cr * cy + sr * sp * sy, abs=1e-12)


def test_rotation_preserves_distances():
    rng = np.random.default_rng(2)
    off = rng.normal(size=(6, 3))
    leader = rng.normal(size=3)
    base = F.pair_distances(F.geometric_targets(leader, off, np.eye(3)))
    for _ in range(20):
        rot = F.shape_rotation(*rng.uniform(-np.pi, np.pi, 3))
        tgt = F.geometric_targets(leader, off, rot)
        np.testing.assert_allclose(F.pair_distances(tgt), base, atol=1e-12)
        np.testing.assert_allclose(F.leader_distances(leader, tgt), np.linalg.norm(off, axis=1), atol=1e-12)


def test_heading_locked_turns_with_leader():
    off = F.wedge_offsets(4, 2.0, np.pi / 6)
    leader = np.array([0.0, 0.0, -2.0])
    fixed = F.ShapeSpec(off)
    locked = F.ShapeSpec(off, heading_locked=True)
    np.testing.assert_allclose(fixed.targets(leader, np.pi / 2), fixed.targets(leader), atol=1e-12)
    # Leader facing east: "behind" (-x body) becomes west (-y NED).
    tgt = locked.targets(leader, np.pi / 2)
    assert np.all(tgt[:, 1] < 0)
    np.testing.assert_allclose(tgt[:, 2], -2.0, atol=1e-12)


def test_shapes_geometry():
    line = F.line_offsets(5, 2.0)
    np.testing.assert_allclose(line[:, 1], [2, -2, 4, -4, 6])
    np.testing.assert_allclose(line[:, [0, 2]], 0)
    wedge = F.wedge_offsets(6, 1.0, np.pi / 4)
    assert np.all(wedge[:, 0] < 0)  # behind the leader
    assert np.sum(wedge[:, 1] > 0) == 3 and np.sum(wedge[:, 1] < 0) == 3
    np.testing.assert_allclose(np.linalg.norm(wedge[:2], axis=1), 1.0)
    grid = F.grid_offsets(8, 1.5)
    assert grid.shape == (8, 3)
    assert np.all(grid[:, 0] <= 0)
    assert not np.any(np.all(np.isclose(grid, 0.0), axis=1))  # the leader's cell is free
    assert len({tuple(r) for r in grid}) == 8
    assert F.make_shape("v", 4, 1.0).shape == (4, 3)
    np.testing.assert_allclose(F.make_shape("polygon", 3, D_THESIS), F.polygon_offsets(3, 1.5), atol=1e-12)


@pytest.mark.parametrize(
    "args,kw",
    [
        (("hexagon", 3, 1.0), {}),
        (("circle", 0, 1.0), {}),
        (("circle", -2, 1.0), {}),
        (("circle", 2.5, 1.0), {}),
        (("circle", True, 1.0), {}),
        (("circle", 3, 0.0), {}),
        (("circle", 3, -1.0), {}),
        (("circle", 3, float("nan")), {}),
        (("circle", 3, float("inf")), {}),
        (("line", 3, "wide"), {}),
        (("polygon", 1, 1.0), {}),
        (("wedge", 3, 1.0), {"angle_rad": 2.0}),
        (("grid", 3, 1.0), {"angle_rad": 0.3}),
    ],
)
def test_make_shape_rejects_bad_input(args, kw):
    with pytest.raises(ValueError):
        F.make_shape(*args, **kw)


def test_offsets_from_file(tmp_path):
    good = tmp_path / "s.txt"
    good.write_text("# x y z\n1, 0, 0\n\n-1 2.5 -0.5  # trailing comment\n")
    np.testing.assert_allclose(F.offsets_from_file(good), [[1, 0, 0], [-1, 2.5, -0.5]])
    for text in ["1 2\n", "1 2 x\n", "# only comments\n", "1 2 nan\n", "1 2 3 4\n"]:
        bad = tmp_path / "bad.txt"
        bad.write_text(text)
        with pytest.raises(ValueError):
            F.offsets_from_file(bad)
    with pytest.raises(ValueError):
        F.offsets_from_file(tmp_path / "missing.txt")


def _brute_force_cost(pos, slots):
    n, m = len(pos), len(slots)
    dist = np.sum((pos[:, None] - slots[None]) ** 2, axis=2)
    k = min(n, m)
    best = np.inf
    for rows in itertools.combinations(range(n), k):
        for cols in itertools.permutations(range(m), k):
            best = min(best, dist[list(rows), list(cols)].sum())
    return best


@pytest.mark.parametrize("n,m", [(1, 1), (3, 3), (5, 5), (6, 6), (4, 6), (6, 4), (2, 5)])
def test_assignment_optimal_vs_brute_force(n, m):
    rng = np.random.default_rng(100 * n + m)
    for _ in range(5):
        pos = rng.uniform(-5, 5, (n, 3))
        slots = rng.uniform(-5, 5, (m, 3))
        a = F.assign_slots(pos, slots)
        assert a.shape == (n,)
        used = a[a >= 0]
        assert len(set(used)) == len(used) == min(n, m)
        assert np.sum(a == -1) == max(0, n - m)
        cost = np.sum((pos[a >= 0] - slots[used]) ** 2)
        assert cost == pytest.approx(_brute_force_cost(pos, slots), rel=1e-12)
        np.testing.assert_array_equal(a, F.assign_slots(pos, slots))


def test_metrics_and_settle_time():
    lead = np.zeros(3)
    f = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(F.leader_distances(lead, f), [5.0, 2.0])
    assert F.pair_distances(f)[0, 1] == pytest.approx(np.sqrt(9 + 16 + 4))
    assert F.pair_distance_table(f) == {(0, 1): pytest.approx(np.sqrt(29))}
    t = np.arange(10.0)
    err = np.array([5, 3, 0.5, 2, 0.5, 0.1, -0.2, 0.05, 0.0, 0.01])
    assert F.settle_time(t, err, 0.6) == 4.0
    assert F.settle_time(t, err, 10.0) == 0.0
    assert np.isnan(F.settle_time(t, np.r_[err[:-1], 1.0], 0.6))
