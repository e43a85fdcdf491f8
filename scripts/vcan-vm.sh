#!/usr/bin/env bash
# Run a command in a small VM whose kernel has vcan (issue 18; README "The bus on vcan").
#   scripts/vcan-vm.sh [COMMAND [ARG...]]   default: scripts/vm/suite.sh
# The VM boots Debian's generic kernel (it has CAN, vcan and 9p; the -cloud- one has not)
# with a busybox initramfs (scripts/vm/init). Its root is this machine's root, shared
# read-only over 9p under a tmpfs overlay, so the repository, its .venv and every tool
# installed here are there at the same paths; writes are thrown away, except in
# out/vm/run/, which is shared writable. COMMAND runs in the repository as root; its exit
# code is this script's. Installs what it needs with apt (qemu, busybox, can-utils) and
# keeps the kernel in out/vm/cache/.
# Environment: VM_ACCEL=auto|kvm|tcg (auto: KVM if it reaches /init within VM_KVM_PROBE_S
# (10), else software emulation), VM_CPUS (2), VM_MEM (4G), VM_TIMEOUT_S (1800, the run).
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
out=$here/out/vm
cache=$out/cache
scratch=$out/run
accel=${VM_ACCEL:-auto}
cpus=${VM_CPUS:-2}
mem=${VM_MEM:-4G}
timeout_s=${VM_TIMEOUT_S:-1800}
kvm_probe_s=${VM_KVM_PROBE_S:-10}
modules=(virtio_pci 9pnet_virtio 9p overlay can can-raw can-bcm can-gw vcan)

die() {
    echo "vcan-vm: $*" >&2
    exit 1
}
say() { echo "vcan-vm: $*" >&2; }
[[ $accel =~ ^(auto|kvm|tcg)$ ]] || die "VM_ACCEL must be auto, kvm or tcg, not '$accel'"
[[ $timeout_s =~ ^[1-9][0-9]*$ ]] || die "VM_TIMEOUT_S must be a whole number of seconds"

# ------------------------------------------------------------------ what it needs
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
[[ -x /bin/busybox ]] && /bin/busybox --list | grep -qx insmod || need+=(busybox-static)
command -v candump >/dev/null || need+=(can-utils)
command -v modprobe >/dev/null && command -v depmod >/dev/null || need+=(kmod)
if ((${#need[@]})); then
    [[ $EUID -eq 0 ]] || die "needs ${need[*]} installed (as root: apt-get install ${need[*]})"
    say "installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
ldd /bin/busybox >/dev/null 2>&1 && die "/bin/busybox is not static (apt-get install busybox-static)"

# The kernel: whatever Debian's linux-image-amd64 points at, unpacked once.
mkdir -p "$cache"
pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
if [[ -z $pkg ]]; then
    apt-get update -qq
    pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
fi
[[ -n $pkg ]] || die "apt knows no linux-image-amd64 (is a Debian package source configured?)"
kver=${pkg#linux-image-}
kroot=$cache/$pkg
if [[ ! -e $kroot/boot/vmlinuz-$kver ]]; then
    say "fetching $pkg"
    rm -rf "$kroot" "$cache"/*.deb
    (cd "$cache" && apt-get download -q "$pkg" 2>/dev/null) || die "apt-get download $pkg failed"
    dpkg-deb -x "$cache/${pkg}"_*.deb "$kroot.part"
    depmod -b "$kroot.part" "$kver"
    mv "$kroot.part" "$kroot"
    rm -f "$cache"/*.deb
fi

# The initramfs: busybox, the modules in load order, /init.
ird=$(mktemp -d)
trap 'rm -rf "$ird"' EXIT
mkdir -p "$ird"/{bin,modules,proc,sys,dev}
cp /bin/busybox "$ird/bin/"
for a in $(/bin/busybox --list); do [[ $a == busybox ]] || ln -s busybox "$ird/bin/$a"; done
n=0
declare -A seen=()
for m in "${modules[@]}"; do
    while read -r verb ko _; do
        [[ $verb == insmod && -z ${seen[$ko]:-} ]] || continue
        seen[$ko]=1
        n=$((n + 1))
        cp "$ko" "$(printf '%s/modules/%02d-%s' "$ird" "$n" "$(basename "$ko")")"
    done < <(modprobe -d "$kroot" -S "$kver" --show-depends "$m")
done
install -m 755 "$here/scripts/vm/init" "$ird/init"
(cd "$ird" && find . | /bin/busybox cpio -o -H newc 2>/dev/null | gzip -1) >"$out/initrd.gz"

# ------------------------------------------------------------------ the job
rm -rf "$scratch"
mkdir -p "$scratch"
cmd=("$@")
((${#cmd[@]})) || cmd=(scripts/vm/suite.sh)
{
    echo "cd $(printf %q "$here") || exit 1"
    echo "export HOME=/root PATH=$(printf %q "$PATH") ASR_VM=1 VM_SCRATCH=$(printf %q "$scratch")"
    printf '%q ' "${cmd[@]}"
    echo
} >"$scratch/job.sh"

qemu() { # qemu ACCEL TIMEOUT_S KERNEL_ARG...: the VM, its console on stdout
    local accel=$1 limit=$2 a
    shift 2
    if [[ $accel == kvm ]]; then a="-accel kvm -cpu host"; else a="-accel tcg,thread=multi -cpu max"; fi
    # shellcheck disable=SC2086
    timeout "$limit" qemu-system-x86_64 $a -smp "$cpus" -m "$mem" -nographic -nic none -no-reboot \
        -kernel "$kroot/boot/vmlinuz-$kver" -initrd "$out/initrd.gz" \
        -append "console=ttyS0 quiet panic=-1 $*" \
        -virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap" \
        -virtfs "local,path=$scratch,mount_tag=scratch,security_model=none" </dev/null
}

t0=$(date +%s.%N)
if [[ $accel == auto ]]; then
    accel=tcg
    if [[ -r /dev/kvm && -w /dev/kvm ]]; then
        # where KVM works the kernel reaches /init in a second or two; on this project's
        # 2-core hosts it hangs before the kernel prints anything
        qemu kvm "$kvm_probe_s" asr.probe >"$out/kvm-probe.log" 2>&1 || true
        if grep -q 'asr-vm: init' "$out/kvm-probe.log"; then accel=kvm; else
            say "KVM did not reach /init within ${kvm_probe_s} s: software emulation (TCG)"
        fi
    fi
fi
say "booting $pkg under $accel, $cpus CPUs, $mem"
qemu "$accel" "$timeout_s" "asr.scratch=$scratch" 2>&1 | tee "$out/console.log" ||
    say "the VM ended with status ${PIPESTATUS[0]} (124: VM_TIMEOUT_S=$timeout_s reached)"
t1=$(date +%s.%N)
[[ -s $scratch/rc ]] || die "the job left no exit code (see $out/console.log)"
rc=$(<"$scratch/rc")
say "$(printf '%s under %s: exit %s in %.0f s' "${cmd[*]}" "$accel" "$rc" "$(awk "BEGIN {print $t1 - $t0}")")"
exit "$rc"
