"""Test your own ground station against real quadswarm vehicles on loopback.

`Swarm` starts N agents on free ports in a key space of their own and stops them all on exit;
the pytest plugin (`quadswarm.testing.plugin`, registered as a ``pytest11`` entry point, so it
loads by itself once quadswarm is installed) gives tests a ``swarm`` fixture configured with
``@pytest.mark.swarm(count=..., speedup=...)`` and a ``formation_service`` fixture (`quadswarm gcs` as a
process on that swarm, formation_service.py). `FakeFleet` (fakefleet.py) stands in for the vehicles
when a ground station is to be tested fast: point masses over MAVLink, a hundred in one process.

Names load on first use, so the plugin costs a pytest run nothing until a test asks for a swarm.
"""
from __future__ import annotations

import importlib

_WHERE = {"Swarm": "swarm", "SwarmError": "swarm", "Vehicle": "swarm", "LauncherError": "launcher",
          "FakeFleet": "fakefleet"}
__all__ = list(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'quadswarm.testing' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
