# One image for every role of docker/compose.yaml, docker/compose.hosts.yaml and docker/kubernetes/:
# router, spawn (the agents), gcs (the formation service). Build from the repository root:
#   docker build -f docker/Dockerfile -t quadswarm .                  # on python:3.11-slim-bookworm
#   podman build -f docker/Dockerfile -t quadswarm --build-arg BASE=localhost/debian-py:bookworm .
# BASE is any image with python3 (>= 3.11, with venv) on PATH or in /usr/bin: the official slim image
# for a machine that reaches a registry, or the Debian rootfs docker/base-image.sh imports for one that
# does not (tests/test_containers.py builds on that). Built, run and flown in podman 4.3 (docs/containers.md).
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}
# An imported rootfs carries no ENV at all, so PATH is set here in full (the venv first).
# NUMBA_CACHE_DIR: numba's compiled kernels, written below at build time as the image's user.
ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    LANG=C.UTF-8 \
    HOME=/home/quadswarm \
    MAVLINK20=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/quadswarm/numba-cache
# A venv, so the same steps work on Debian's python3 (externally managed, PEP 668) and on python:slim.
RUN python3 -m venv /opt/venv \
    && useradd --uid 10001 --user-group --create-home --home-dir /home/quadswarm --shell /usr/sbin/nologin quadswarm \
    && mkdir -p /opt/quadswarm/numba-cache && chown quadswarm:quadswarm /opt/quadswarm/numba-cache
# The dependencies first, from pyproject.toml alone: this layer is rebuilt only when they change.
# EXTRAS: optional groups of pyproject.toml to add, comma-separated (e.g. --build-arg EXTRAS=plots).
# The secret ca-bundle (optional): a CA bundle for pip, for a network whose HTTPS proxy re-signs PyPI
# (`--secret id=ca-bundle,src=/etc/ssl/certs/ca-certificates.crt`); it is mounted for this step only
# and stays out of the image.
ARG EXTRAS=""
COPY pyproject.toml /opt/src/pyproject.toml
RUN --mount=type=secret,id=ca-bundle \
    if [ -s /run/secrets/ca-bundle ]; then export PIP_CERT=/run/secrets/ca-bundle; fi \
    && python -c "import sys, tomllib; p = tomllib.load(open('/opt/src/pyproject.toml', 'rb'))['project']; \
extras = [e for e in sys.argv[1].split(',') if e]; \
print('\n'.join(p['dependencies'] + [d for e in extras for d in p['optional-dependencies'][e]]))" "$EXTRAS" \
        > /opt/src/requirements.txt \
    && pip install --no-cache-dir -r /opt/src/requirements.txt 'setuptools>=68' wheel
COPY README.md /opt/src/README.md
COPY quadswarm /opt/src/quadswarm
COPY sitl /opt/src/sitl
COPY formation /opt/src/formation
COPY gcs /opt/src/gcs
# The package itself, built offline with the setuptools installed above (Dockerfile.dockerignore keeps
# the host's __pycache__ folders out of the context).
RUN pip install --no-cache-dir --no-deps --no-build-isolation /opt/src && rm -rf /opt/src
# one host of a multi-host swarm: its sysids from the number in its host name (docker/kubernetes/)
COPY docker/swarm-host.sh /usr/local/bin/quadswarm-host
RUN chmod 0755 /usr/local/bin/quadswarm-host
USER 10001:10001
WORKDIR /home/quadswarm
# Compile every numba kernel an agent runs into NUMBA_CACHE_DIR, as the image's user: spawn's
# warm-up in a container then loads them (0.2 s) instead of compiling them (1.9 s, measured here).
# numba keys the cache by CPU model: on a host with another CPU a container compiles once, and runs.
RUN python -c "from quadswarm.sitl.warmup import warm_up; warm_up()"
# 7447: the router; 14560-14563: four agents' MAVLink (spawn --count 4, base port 14560)
EXPOSE 7447/tcp 14560-14563/udp
ENTRYPOINT ["quadswarm"]
CMD ["--help"]
