"""The pytest plugin (entry point ``pytest11: quadswarm``): loads itself once quadswarm is installed.

Fixtures:

- ``swarm``: a running `quadswarm.testing.Swarm`, configured by the test's marker
  ``@pytest.mark.swarm(count=6, speedup=20, layout="circle", params={...})`` (any Swarm argument;
  without one: Swarm's defaults). Its workdir is under the test's ``tmp_path``, so logs and the
  recorded CSV outlive the test (pytest keeps the last three runs' directories).
- ``formation_service``: a factory, ``formation_service("--shape", "line", "--path", ...)``, that
  starts ``quadswarm gcs`` with those flags against that swarm (`FormationService`); every one it
  started is stopped after the test.

When a test using them fails, its report gets a "quadswarm" section: each vehicle's process,
last state and last STATUSTEXTs, and the paths of the recorded CSVs and logs.

Importing this module costs nothing: the swarm machinery loads when a test asks for it.
"""
from __future__ import annotations

import pytest

_USED = pytest.StashKey[list]()     # the swarms and services a test used, for its failure report


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "swarm(count=4, speedup=10, layout='line', params=None, **kw): "
                                       "settings of the quadswarm `swarm` fixture (any quadswarm.testing.Swarm argument)")


@pytest.fixture
def swarm(request, tmp_path):
    """N real quadswarm agents on loopback (see `quadswarm.testing.Swarm`); stopped after the test."""
    from quadswarm.testing import Swarm
    marker = request.node.get_closest_marker("swarm")
    kwargs = dict(marker.kwargs) if marker else {}
    kwargs.setdefault("workdir", tmp_path / "quadswarm")
    with Swarm(*(marker.args if marker else ()), **kwargs) as s:
        request.node.stash.setdefault(_USED, []).append(s)
        yield s


@pytest.fixture
def formation_service(swarm, request):
    """A factory: formation_service(*flags) starts `quadswarm gcs` with those flags on the swarm."""
    from quadswarm.testing.formation_service import FormationService
    started = []

    def start(*flags, record: bool = True) -> FormationService:
        svc = FormationService(swarm, flags, record)
        started.append(svc)
        request.node.stash.setdefault(_USED, []).append(svc)
        return svc
    yield start
    for svc in started:
        svc.stop()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    used = item.stash.get(_USED, [])
    if report.failed and used:
        report.sections.append(("quadswarm", "\n".join(u.report() for u in used)))
    return report
