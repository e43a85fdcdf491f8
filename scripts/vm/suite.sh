#!/bin/sh
# What `make test-vcan` runs inside the VM (scripts/vcan-vm.sh): the vcan tests, none of
# them skipped, then a short paper mission whose buses are the kernel's vcan1..vcan3.
#   suite.sh          both
#   suite.sh tests    the tests only (CI's share: about two minutes under emulation)
set -eu
out=${VM_SCRATCH:?run this through scripts/vcan-vm.sh}
what=${1:-all}
robots=3
case $what in all | tests) ;; *)
    echo "usage: $0 [all|tests]" >&2
    exit 2
    ;;
esac

# before vcan.sh makes vcan1..: the script's own test wants to make and remove them
.venv/bin/pytest -p no:cacheprovider -m vcan --junitxml="$out/vcan.xml" \
    tests/system/test_vcan.py tests/system/test_bus_tools.py
.venv/bin/python - "$out/vcan.xml" <<'PY'
import sys
import xml.etree.ElementTree as ET

suite = ET.parse(sys.argv[1]).getroot().find("testsuite")
n, skipped = int(suite.get("tests")), int(suite.get("skipped"))
print(f"vcan tests: {n} run, {skipped} skipped")
sys.exit(1 if skipped or n == 0 else 0)
PY

[ "$what" = all ] || exit 0

scripts/vcan.sh up "$robots"
# into a file, not the VM's console (a terminal): plain progress lines, shown after
status=0
CAN_INTERFACE=socketcan .venv/bin/asr-swarm mission --scenario scenarios/paper-short.toml \
    --out "$out/mission" >"$out/mission.out" 2>&1 || status=$?
cat "$out/mission.out"
[ "$status" -eq 0 ] || exit "$status"
# the mission locked (exit 0); each robot's agent and the sim said which bus they opened
for k in $(seq 1 "$robots"); do
    grep -q "SocketcanBus: socketcan channel 'vcan$k'" "$out/mission/logs/agent$k.log" || {
        echo "agent $k did not ride vcan$k"
        exit 1
    }
done
echo "paper-short mission locked on socketcan vcan1..vcan$robots"
