"""Per-cycle cost of the formation computation, both methods, with collision avoidance.

Run: python -m tests.bench_formation
"""

import time

import numpy as np

from quadswarm import formation as F

SIZES = (10, 100, 250, 1000)
D_SAFE = 1.0
SPACING = 2.5


def _median_ms(fn, min_reps=200, min_time=0.3):
    fn()  # warm caches / imports
    times = []
    start = time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < min_time:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _cases(n, rng):
    leader = np.array([10.0, -3.0, -20.0])
    lvel = np.array([1.0, 0.5, 0.0])
    spec = F.ShapeSpec(F.make_shape("grid", n, SPACING), yaw=0.3, heading_locked=True)
    slots = spec.targets(leader, 0.2)
    noise = rng.normal(scale=0.3, size=(n, 3))
    pos_grid = slots + noise
    vel = rng.normal(scale=0.2, size=(n, 3))
    ring_r = F.polygon_radius(SPACING, n) if n >= 2 else SPACING
    ring = F.geometric_targets(leader, F.polygon_offsets(n, ring_r), np.eye(3)) + noise
    pot = F.PotentialParams(radius=ring_r, spacing=SPACING, mode="3d")
    dt = 0.05

    def geometric():
        tgt = spec.targets(leader, 0.2)
        return F.avoid(tgt, pos_grid, D_SAFE, 0.5)

    def potential_ring():
        tgt = F.potential_step(ring, vel, leader, lvel, pot, dt)
        return F.avoid(tgt, ring, D_SAFE, 0.5)

    def potential_slots():
        tgt = F.slot_potential_step(pos_grid, vel, spec.targets(leader, 0.2), lvel, pot, dt)
        return F.avoid(tgt, pos_grid, D_SAFE, 0.5)

    return {"geometric+avoid": geometric, "potential(ring)+avoid": potential_ring,
            "potential(slots)+avoid": potential_slots}


def main():
    rng = np.random.default_rng(0)
    print(f"formation cycle cost, median per call (d_safe={D_SAFE} m, spacing={SPACING} m)")
    print(f"{'followers':>9}  {'method':<24} {'ms/cycle':>9} {'us/follower':>12}")
    for n in SIZES:
        for name, fn in _cases(n, rng).items():
            ms = _median_ms(fn)
            print(f"{n:>9}  {name:<24} {ms:>9.3f} {1e3 * ms / n:>12.2f}")
    print("target: < 2 ms per cycle at 250 followers")


if __name__ == "__main__":
    main()
