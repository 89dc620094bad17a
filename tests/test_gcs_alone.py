"""The ground station without the simulator: with quadswarm.sitl unimportable, every module of
quadswarm.gcs imports and `quadswarm gcs` flies the stand-in fleet in formation.

The import-linter contract (tests/test_imports.py) reads the imports written in the code; this runs
it, so an import made some other way (importlib, a plug-in) would fail here too.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from quadswarm.gcs.record import read_csv
from quadswarm.ports import free_port_block
from quadswarm.testing.fakefleet import FakeFleet
from tests.agentproc import REPO

# `python -m quadswarm ARGS` in a process where any import of quadswarm.sitl raises ImportError
WITHOUT_SITL = """
import importlib, importlib.abc, pkgutil, runpy, sys

class NoSimulator(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "quadswarm.sitl" or name.startswith("quadswarm.sitl."):
            raise ImportError(f"{name}: the simulator is not importable here")
        return None

sys.meta_path.insert(0, NoSimulator())
import quadswarm.gcs
for mod in pkgutil.walk_packages(quadswarm.gcs.__path__, "quadswarm.gcs."):
    importlib.import_module(mod.name)
sys.argv = ["quadswarm", *sys.argv[1:]]
runpy.run_module("quadswarm", run_name="__main__", alter_sys=True)
"""


def test_in_that_process_the_simulator_does_not_import():
    p = subprocess.run([sys.executable, "-c", WITHOUT_SITL, "agent", "--help"], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 1 and "quadswarm.sitl: the simulator is not importable here" in p.stderr, p.stderr


def test_quadswarm_gcs_flies_the_stand_in_fleet_with_the_simulator_unimportable(tmp_path):
    base, rec = free_port_block(3), tmp_path / "run.csv"
    with FakeFleet(3, base_port=base, speedup=10, starts=[(0.0, 3.0 * k, 0.0) for k in range(3)]).start(300):
        p = subprocess.run([sys.executable, "-c", WITHOUT_SITL, "gcs", "--count", "3", "--base-port", str(base),
                            "--speedup-hint", "10", "--shape", "line", "--size", "2", "--path", "0,0,-2;2,0,-2",
                            "--dwell", "3", "--record", str(rec), "--quiet", "--max-wall", "90"],
                           cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout[-1000:] + p.stderr[-2000:]
    cols = read_csv(str(rec))
    assert cols["R_2"][-1] == pytest.approx(2.0, abs=0.05) and cols["R_3"][-1] == pytest.approx(2.0, abs=0.05)
