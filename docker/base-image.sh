#!/bin/sh
# A base image for docker/Dockerfile built from Debian's own packages, for a machine that reaches no
# image registry: debootstrap a minimal bookworm with python3, then import it into the engine.
# Cached there: a second run finds the image and returns at once (only the first pays, about 40 s).
#   sudo docker/base-image.sh [IMAGE]        # default localhost/debian-py:bookworm
#   podman build -f docker/Dockerfile --build-arg BASE=localhost/debian-py:bookworm -t quadswarm .
# Needs root, debootstrap and the engine (ENGINE, default podman; docker works too). An imported rootfs
# carries no ENV, CMD or USER: the Dockerfile sets PATH itself. MIRROR: a Debian mirror (default Debian's).
set -eu
IMAGE=${1:-localhost/debian-py:bookworm}
ENGINE=${ENGINE:-podman}
SUITE=bookworm

exists() { "$ENGINE" image inspect "$IMAGE" >/dev/null 2>&1; }

exists && { echo "$IMAGE: cached in $ENGINE"; exit 0; }
# one build at a time on this machine; whoever waited finds the image built
mkdir -p /var/tmp/quadswarm
exec 9>/var/tmp/quadswarm/base-image.lock
flock 9
exists && { echo "$IMAGE: cached in $ENGINE"; exit 0; }

ROOTFS=$(mktemp -d /var/tmp/quadswarm/rootfs.XXXXXX)
trap 'rm -rf "$ROOTFS"' EXIT INT TERM
debootstrap --variant=minbase --include=python3,python3-venv,python3-pip "$SUITE" "$ROOTFS" ${MIRROR:-} >"$ROOTFS.log" 2>&1 \
    || { tail -20 "$ROOTFS.log" >&2; rm -f "$ROOTFS.log"; exit 1; }
rm -f "$ROOTFS.log"
# what an image does not need: downloaded packages and package lists (90 MB)
rm -rf "$ROOTFS"/var/cache/apt/archives/*.deb "$ROOTFS"/var/lib/apt/lists/*
tar -C "$ROOTFS" -c . | "$ENGINE" import --message "debootstrap --variant=minbase $SUITE + python3" - "$IMAGE" >/dev/null
echo "$IMAGE: built with debootstrap and imported into $ENGINE"
