"""The import rules of design.md as tests: the import-linter contracts in pyproject.toml, and no cycle
between any two modules.

lint-imports (and grimp under it) finds a package's modules in the package's folder, so the repository's
folders hold the installed tree: quadswarm/sitl, quadswarm/gcs and quadswarm/formation are links to the
top-level sitl/, gcs/ and formation/ (which [tool.setuptools.package-dir] maps for the wheel). So
`lint-imports` runs from the repository's root as it is; the planted-violation test lints a copy.

acyclic_siblings finds a cycle between the children of a package, not one that passes through the
package's own __init__ (gcs/__init__ -> gcs.service -> gcs.hub -> gcs/__init__): `module_cycles` finds
every cycle between modules, imports inside functions included.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PYPROJECT = os.path.join(REPO, "pyproject.toml")
LINT_IMPORTS = os.path.join(os.path.dirname(sys.executable), "lint-imports")


def stage(root) -> str:
    """The installed tree of quadswarm, copied under root (its links followed); returns root."""
    shutil.copytree(os.path.join(REPO, "quadswarm"), os.path.join(root, "quadswarm"),
                    ignore=shutil.ignore_patterns("__pycache__"))
    return str(root)


def lint(tree: str) -> subprocess.CompletedProcess:
    return subprocess.run([LINT_IMPORTS, "--no-cache", PYPROJECT], cwd=tree, capture_output=True, text=True,
                          timeout=120)


def module_cycles(package: str = "quadswarm") -> list[list[str]]:
    """One cycle (a, b, ..., a) per strongly connected set of modules of `package` (Tarjan's algorithm)."""
    import grimp
    graph = grimp.build_graph(package, cache_dir=None)
    order, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        order[v] = low[v] = len(order)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
            if w not in order:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], order[w])
        if low[v] == order[v]:
            members = set()
            while v not in members:
                members.add(stack.pop())
            on_stack.difference_update(members)
            if len(members) > 1:
                first = min(members)
                nxt = min(members & graph.find_modules_directly_imported_by(first))
                cycles.append([first, *graph.find_shortest_chain(importer=nxt, imported=first)])

    for m in sorted(graph.modules):
        if m not in order:
            visit(m)
    return cycles


def cycles_in(tree: str) -> list[list[str]]:
    """module_cycles of the tree at `tree`, found in a process that imports quadswarm from there."""
    code = "import json, tests.test_imports as t; print(json.dumps(t.module_cycles()))"
    p = subprocess.run([sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=REPO))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_every_import_contract_in_pyproject_is_kept():
    p = lint(REPO)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 broken" in p.stdout


def test_no_cycle_between_modules():
    cycles = cycles_in(REPO)
    assert cycles == [], "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_a_broken_rule_and_a_cycle_through_an_init_are_both_caught(tmp_path):
    """The checks see what they guard: gcs importing sitl breaks its contract, and a cycle that only
    passes through gcs/__init__ (which acyclic_siblings misses) is listed."""
    tree = stage(tmp_path)
    gcs = os.path.join(tree, "quadswarm", "gcs")
    with open(os.path.join(gcs, "__init__.py"), "a", encoding="utf-8") as f:
        f.write("\nfrom . import service\n")
    with open(os.path.join(gcs, "hub.py"), "a", encoding="utf-8") as f:
        f.write("\nimport quadswarm.gcs\nimport quadswarm.sitl.kernel\n")
    p = lint(tree)
    assert p.returncode == 1 and "quadswarm.gcs.hub -> quadswarm.sitl.kernel" in p.stdout, p.stdout
    cycles = cycles_in(tree)
    assert cycles and all(c[0] == c[-1] for c in cycles) and "quadswarm.gcs.hub" in cycles[0], cycles
