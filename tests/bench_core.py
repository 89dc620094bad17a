"""Flight-core benchmark: CPU per physics step (model + LQR + RK4) and per simulated second."""
from __future__ import annotations

import os
import subprocess
import sys

TARGET_US = 20.0  # issue 2: at most 20 µs per RK4 step in the hot loop

_PROBE = """
import time
from quadswarm.sitl.vehicle import Vehicle
v = Vehicle(); v.arm(); v.set_reference((0.0, 0.0, -3.0)); v.advance(0.2)  # compile / warm up
n = {n}
t0 = time.process_time(); v.step_n(n); cpu = time.process_time() - t0
chunked = Vehicle(); chunked.arm(); chunked.set_reference((0.0, 0.0, -3.0)); chunked.advance(0.2)
t0 = time.process_time()
for _ in range(int(10.0 / 0.02)):
    chunked.advance(0.02)  # the agent's wake: 10 physics steps a call
cpu_chunk = time.process_time() - t0
print(cpu / n * 1e6, cpu_chunk / 10.0)
"""


def measure(jit: bool) -> tuple[float, float]:
    env = {"QUADSWARM_NO_JIT": "0" if jit else "1"}
    out = subprocess.run([sys.executable, "-c", _PROBE.format(n=200_000 if jit else 20_000)],
                         env={**os.environ, **env}, capture_output=True, text=True, check=True)
    us, cpu_per_sim_s = map(float, out.stdout.split())
    return us, cpu_per_sim_s


def main() -> None:
    print("== flight core (one vehicle, 500 Hz physics, LQR every step) ==")
    for jit, name in ((True, "numba kernel"), (False, "pure-Python kernel")):
        us, per_s = measure(jit)
        print(f"{name:>20}: {us:7.2f} µs/step  ({us / TARGET_US:5.3f} x the 20 µs target), "
              f"{per_s * 1e3:7.2f} ms CPU per simulated s in 20 ms chunks "
              f"(= {1.0 / per_s:8.0f} x real time on one core)")


if __name__ == "__main__":
    main()
