#!/bin/sh
# One host of a swarm spread over several (docker/kubernetes/): `quadswarm spawn` for host number I,
# I read from the end of the host name (a StatefulSet's pods are NAME-0, NAME-1, ...) or given as
# QUADSWARM_HOST_INDEX. Host I flies sysids I*COUNT+1 .. I*COUNT+COUNT (agent K listens on UDP
# base-port + K - 1) with every start shifted I*SHIFT_N m north, so the hosts' layouts do not overlap.
#   quadswarm-host COUNT SHIFT_N [spawn flags...]      (installed in the image as /usr/local/bin/quadswarm-host)
# QUADSWARM_OUT (if set): one more --out, e.g. udp:QGC-ADDRESS:14550 (an environment variable, so one
# pod template serves every engine: podman kube play does not expand $(VAR) in args).
# QUADSWARM_HOST_DRY_RUN=1 prints the command, one word a line, instead of running it.
set -eu
if [ $# -lt 2 ]; then echo "usage: quadswarm-host COUNT SHIFT_N [spawn flags...]" >&2; exit 2; fi
count=$1; shift_n=$2; shift 2
host=${HOSTNAME:-$(cat /proc/sys/kernel/hostname)}
index=${QUADSWARM_HOST_INDEX:-${host##*-}}
case $index in
    ''|*[!0-9]*) echo "quadswarm-host: no host number at the end of '$host': set QUADSWARM_HOST_INDEX" >&2; exit 2;;
esac
while case $index in 0?*) true;; *) false;; esac; do index=${index#0}; done    # "08" -> 8, not octal
set -- quadswarm spawn --count "$count" --first-sysid "$((index * count + 1))" "--offset=$((index * shift_n)),0,0" "$@"
if [ -n "${QUADSWARM_OUT:-}" ]; then set -- "$@" --out "$QUADSWARM_OUT"; fi
if [ "${QUADSWARM_HOST_DRY_RUN:-}" = 1 ]; then printf '%s\n' "$@"; exit 0; fi
exec "$@"
