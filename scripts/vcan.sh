#!/usr/bin/env bash
# Create or delete the per-robot virtual CAN buses vcan1..vcanN (DESIGN.md §5).
#   scripts/vcan.sh up N     load the vcan module, add vcan1..vcanN and set them up
#   scripts/vcan.sh down N   delete vcan1..vcanN
# Idempotent: an existing interface is kept on up, a missing one is skipped on down.
# Needs root (or CAP_NET_ADMIN) and a kernel with the vcan module.
set -euo pipefail

usage() {
    echo "usage: $0 up|down N   (N >= 1 robots: vcan1..vcanN)" >&2
    exit 2
}
die() {
    echo "vcan.sh: $*" >&2
    exit 1
}

[[ $# -eq 2 && ( $1 == up || $1 == down ) && $2 =~ ^[1-9][0-9]*$ ]] || usage
action=$1
n=$2

command -v ip >/dev/null || die "'ip' not found (install iproute2)"
[[ $EUID -eq 0 ]] || die "needs root to change network interfaces (try: sudo $0 $*)"

exists() { [[ -e /sys/class/net/$1 ]]; }

if [[ $action == up ]]; then
    if ! command -v modprobe >/dev/null; then
        mod_err="modprobe not found"
    elif ! mod_err=$(modprobe vcan 2>&1); then
        mod_err="modprobe vcan: ${mod_err:-failed}"
    fi
    for k in $(seq 1 "$n"); do
        if ! exists "vcan$k" && ! err=$(ip link add dev "vcan$k" type vcan 2>&1); then
            die "cannot create vcan$k (ip: $err; ${mod_err:-vcan module loaded}): no vcan here, the buses fall back to asr_zenoh"
        fi
        ip link set up "vcan$k"
    done
    echo "vcan1..vcan$n up"
else
    for k in $(seq 1 "$n"); do
        if exists "vcan$k"; then ip link delete dev "vcan$k"; fi
    done
    echo "vcan1..vcan$n down"
fi
