"""Per-cycle cost of the formation computation, both methods, with collision avoidance; and of the
ground station's whole law chain on a synthetic fleet snapshot (the stage the service runs per pass).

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


def _chains(n):
    """The service's law chains (gcs.laws) for n followers standing near their grid slots, 20 Hz."""
    from quadswarm.gcs import laws
    from quadswarm.gcs.fleet import FleetSnapshot
    from quadswarm.gcs.law import LawInput, run_chain
    from quadswarm.gcs.law_potential import PotentialConfig
    from quadswarm.gcs.plan import PlanSample
    from quadswarm.gcs.slots import Formation, ShapeConfig

    rng = np.random.default_rng(1)
    shape = ShapeConfig("grid", size=SPACING)
    leader = np.array([10.0, -3.0, -20.0])
    plan = PlanSample(leader, np.array([1.0, 0.5, 0.0]), np.zeros(3), leader, 0.2, 0.0, -1, 0, False, True)
    pos = np.vstack([leader, shape.spec(n).targets(leader, 0.2) + rng.normal(scale=0.3, size=(n, 3))])
    m = n + 1

    def fleet(t):
        return FleetSnapshot(t, 1, tuple(range(1, m + 1)), np.ones(m, bool), pos, np.zeros((m, 3)), np.zeros(m),
                             np.full(m, 4), np.ones(m, bool), np.ones(m, bool), rng.random(m) < 0.4, np.full(m, t))

    formation = Formation.assign(shape, tuple(range(2, m + 1)), 0.0, fleet(0.0), plan)
    out = {}
    for name, cfg in (("geometric chain", laws.LawConfig()),
                      ("potential chain", laws.LawConfig("potential", potential=PotentialConfig(mode="3d")))):
        chain, clock = laws.build_chain(cfg, 0.05), [0.0]

        def tick(chain=chain, clock=clock):
            clock[0] += 0.05
            return run_chain(chain, LawInput.build(clock[0], fleet(clock[0]), plan, formation))
        out[name] = tick
    return out


def main():
    rng = np.random.default_rng(0)
    print(f"formation cycle cost, median per call (d_safe={D_SAFE} m, spacing={SPACING} m)")
    print(f"{'followers':>9}  {'method':<24} {'ms/cycle':>9} {'us/follower':>12}")
    for n in SIZES:
        for name, fn in _cases(n, rng).items():
            ms = _median_ms(fn)
            print(f"{n:>9}  {name:<24} {ms:>9.3f} {1e3 * ms / n:>12.2f}")
    print("target: < 2 ms per cycle at 250 followers")
    print()
    print("gcs law chain per tick (LawInput + laws; geometric: approach (glides end in the first ticks), "
          "avoidance, trim; potential: reference form, slot potential)")
    for n in SIZES[:3]:
        for name, fn in _chains(n).items():
            ms = _median_ms(fn)
            print(f"{n:>9}  {name:<24} {ms:>9.3f} {1e3 * ms / n:>12.2f}")


if __name__ == "__main__":
    main()
