"""docker/compose.yaml and docker/Dockerfile, checked without a container engine (none runs here):
every service's `command:` is parsed and validated by the subcommand's own parser and config checks,
nothing is started; the services fit together (names, ports, counts). Whether an engine builds and
runs them is NOT verified (the README says so)."""
from __future__ import annotations

import os
import re
import tomllib

import pytest
import yaml

from tests.agentproc import REPO

pytestmark = pytest.mark.fast
DOCKER = os.path.join(REPO, "docker")


def _compose() -> dict:
    with open(os.path.join(DOCKER, "compose.yaml"), encoding="utf-8") as f:
        return yaml.safe_load(f)


def _validate(argv: list[str]):
    """Parse one container command as `quadswarm ARGV` would and run that subcommand's config checks
    (the parser's SystemExit or ValueError fail the test); returns the checked result."""
    sub, rest = argv[0], argv[1:]
    if sub == "router":
        from quadswarm.sitl import router
        return router.check_args(router.build_parser().parse_args(rest))
    if sub == "spawn":
        from quadswarm.sitl import spawn
        return spawn.configs_from_args(spawn.build_parser().parse_args(rest))
    if sub == "agent":
        from quadswarm.sitl import config
        return config.config_from_args(config.build_parser().parse_args(rest))
    if sub == "gcs":
        from quadswarm.gcs import flags
        return flags.config_from_args(flags.build_parser().parse_args(rest))
    raise AssertionError(f"no parser for subcommand {sub!r}")


def _commands():
    return [(name, svc["command"]) for name, svc in _compose()["services"].items()]


@pytest.mark.parametrize("name,command", _commands(), ids=[n for n, _ in _commands()])
def test_every_compose_command_is_accepted_by_the_cli(name, command):
    assert isinstance(command, list) and all(isinstance(t, str) for t in command), (name, command)
    try:
        _validate(command)
    except SystemExit as e:                  # argparse printed the reason
        pytest.fail(f"service {name}: `quadswarm {' '.join(command)}` refused by the parser (exit {e.code})")
    except ValueError as e:
        pytest.fail(f"service {name}: `quadswarm {' '.join(command)}`: {e}")


def test_the_validation_does_refuse_a_bad_command():
    with pytest.raises(ValueError):
        _validate(["spawn", "--count", "4", "--zenoh-connect", "router:7447"])
    with pytest.raises(SystemExit):
        _validate(["router", "--no-such-flag"])
    with pytest.raises(ValueError):
        _validate(["gcs", "--count", "4", "--size", "-1"])


def test_the_services_fit_together():
    services = _compose()["services"]
    assert {"router", "swarm", "gcs"} <= set(services)
    configs, router = _validate(services["swarm"]["command"])
    listen = _validate(services["router"]["command"])
    gcs = _validate(services["gcs"]["command"])
    # the agents join the router service by name, on the port it listens on; spawn starts none itself
    assert router is None
    port = listen[0].rsplit(":", 1)[1]
    assert all(c.zenoh_connect == (f"tcp/router:{port}",) for c in configs)
    assert all(c.bind == "0.0.0.0" for c in configs)                 # --listen-all
    assert all(c.outs == ["udp:host.docker.internal:14550"] for c in configs)
    assert "host.docker.internal:host-gateway" in services["swarm"]["extra_hosts"]
    # the formation service dials every agent of the swarm service
    links = gcs.links
    assert links.host == "swarm" and links.count == len(configs) and links.base_port == configs[0].port
    # every agent's MAVLink port is published for a ground station on the host
    published = set()
    for spec in services["swarm"]["ports"]:
        m = re.fullmatch(r"(?:[\d.]+:)?(\d+)(?:-(\d+))?:(\d+)(?:-(\d+))?/udp", spec)
        assert m, spec
        lo, hi = int(m.group(3)), int(m.group(4) or m.group(3))
        published |= set(range(lo, hi + 1))
    assert {c.port for c in configs} <= published
    for name, svc in services.items():
        assert svc.get("image") == "quadswarm:latest" or "build" in svc, name
    assert any("build" in svc for svc in services.values())


def test_the_dockerfile_copies_every_package_folder_and_runs_quadswarm():
    text = open(os.path.join(DOCKER, "Dockerfile"), encoding="utf-8").read()
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as f:
        folders = set(tomllib.load(f)["tool"]["setuptools"]["package-dir"].values())
    copied = set(re.findall(r"^COPY (\S+) ", text, re.M))
    assert folders <= copied, folders - copied
    assert re.search(r'^ENTRYPOINT \["quadswarm"\]', text, re.M)
