"""`make bench`: every benchmark of the project, one after the other (figures printed as ratios)."""
from __future__ import annotations

import importlib

SUITES = ("tests.bench_core", "tests.bench_formation", "tests.bench_agent", "tests.bench_gcs", "tests.bench_plane",
          "tests.bench_fuzz", "tests.bench_peer", "tests.bench_clock", "tests.bench_testing", "tests.bench_signing",
          "tests.bench_view", "tests.bench_soak")


def main() -> None:
    for name in SUITES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            print(f"== {name}: not present ==")
            continue
        module.main()
        print()


if __name__ == "__main__":
    main()
