#!/bin/sh
# Reproduce the evaluation of virtme-ng as the SocketCAN VM runner (findings: scripts/socketcan_vm/NOTES.md).
#
#   make try-virtme-ng                       # installs virtme-ng into .venv (the `virtme` extra), runs this
#   TRY_VNG_UDEV=1 make try-virtme-ng        # also installs udev for the run (vng's --exec needs it)
#
# It boots Debian's kernel package (the one linux-image-amd64 depends on, unpacked with dpkg -x, its own
# modules) under TCG with vng, loads can/can-raw/vcan in the guest, creates vcan0 (MTU 72) and runs the
# SocketCAN-marked tests with the variables the tests expect. vng needs depmod and modprobe on the host
# (kmod) and, for --exec, udevd in the shared root: what this script installs for the run it removes again
# afterwards (TRY_VNG_KEEP=1 keeps it). Exit status: vng's (pytest's when vng passes it on).
set -u
VENV=$(realpath "${1:-.venv}")
REPO=$(pwd)
CACHE=${TDC_HIL_VM_CACHE:-$HOME/.cache/tdc-hil/socketcan-vm}
VNG="$VENV/bin/vng"
export DEBIAN_FRONTEND=noninteractive PATH="$VENV/bin:$PATH"  # vng runs virtme-run from PATH
say() { echo "[try-virtme-ng] $*"; }
[ -x "$VNG" ] || { say "no $VNG: run make try-virtme-ng"; exit 20; }
say "$("$VNG" --version)"

installed=""
need_pkg() {  # need_pkg BINARY PACKAGE[=VERSION] [keep]: install PACKAGE when BINARY is missing
  if [ -e "$1" ] || command -v "$1" >/dev/null 2>&1; then return 0; fi
  say "host lacks $1: apt-get install --no-install-recommends $2${3:+ (the runner's too: kept)}"
  apt-get install -y -q --no-install-recommends "$2" >/dev/null || exit 21
  [ -n "${3:-}" ] || installed="$installed ${2%%=*}"
}
cleanup() {
  [ -n "${WORK:-}" ] && rm -rf "$WORK"
  if [ -n "$installed" ] && [ -z "${TRY_VNG_KEEP:-}" ]; then
    say "removing what this run installed:$installed"
    # shellcheck disable=SC2086
    apt-get purge -y -q $installed >/dev/null
  fi
}
trap cleanup EXIT

need_pkg qemu-system-x86_64 qemu-system-x86 keep
need_pkg depmod kmod  # vng: "RuntimeError: Could not find ['depmod']", then the same for modprobe
if [ -n "${TRY_VNG_UDEV:-}" ]; then
  # udev of the installed libudev1's version: the newest one would upgrade the whole systemd family.
  need_pkg /lib/systemd/systemd-udevd "udev=$(dpkg-query -W -f '${Version}' libudev1)"
elif [ ! -e /lib/systemd/systemd-udevd ]; then
  say "no udevd in the shared root: expect 'cannot find script I/O ports' and status 255 (TRY_VNG_UDEV=1 installs it)"
fi

mkdir -p "$CACHE/tmp"
WORK=$(mktemp -d "$CACHE/tmp/virtme-ng-XXXXXX")
BB="$CACHE/busybox/busybox"
if [ ! -x "$BB" ]; then
  (cd "$WORK" && apt-get download -q busybox-static >/dev/null && dpkg -x busybox-static_*.deb bb) || exit 21
  BB="$WORK/bb/bin/busybox"
fi
PKG=$(apt-cache show --no-all-versions linux-image-amd64 | sed -n 's/^Depends: *\(linux-image-[^ ,]*\).*/\1/p')
say "kernel package $PKG (apt-get download, dpkg -x)"
(cd "$WORK" && apt-get download -q "$PKG" >/dev/null && dpkg -x "$PKG"_*.deb root) || exit 21
KVER=$(ls "$WORK/root/lib/modules")
KIMG="$WORK/root/boot/vmlinuz-$KVER"
# The runner's PVH vmlinux of the same kernel skips the emulated decompression; vng takes it as well.
for v in "$CACHE"/kernels/"$PKG"_*/vmlinux; do
  [ -f "$v" ] && cp "$v" "$WORK/root/boot/vmlinux-$KVER" && KIMG="$WORK/root/boot/vmlinux-$KVER"
done

cat > "$WORK/guest.sh" <<EOF
set -e
modprobe -a can can_raw can_bcm vcan
ip link add dev vcan0 type vcan
ip link set vcan0 mtu 72
ip link set vcan0 up
echo "[try-virtme-ng] guest: \$(uname -r), vcan0 mtu \$(cat /sys/class/net/vcan0/mtu)," \
  "rmem_default \$(cat /proc/sys/net/core/rmem_default), uptime \$(cut -d' ' -f1 /proc/uptime) s"
export TDC_HIL_SOCKETCAN=vm TDC_HIL_CAN_CHANNEL=vcan0 TDC_HIL_IN_VM=1
exec "$VENV/bin/python" -m pytest -m socketcan -q -rA tests
EOF
# --disable-kvm: /dev/kvm here is kvm-pvm (vng would pick it, and microvm: "KVM internal error").
# --force-9p: vng would start qemu 7.2's C virtiofsd with the Rust daemon's arguments, wait, and fall back.
set -- --run "$KIMG" --disable-kvm --force-9p --busybox "$BB" --cpus 2 --memory 1024 \
  --rwdir "$REPO" --append "sysctl.net.core.rmem_default=4194304" --exec "sh $WORK/guest.sh"
say "running: vng $*"
start=$(date +%s.%N)
"$VNG" "$@"
rc=$?
say "vng exited with status $rc after $(awk "BEGIN { printf \"%.1f\", $(date +%s.%N) - $start }") s"
exit $rc
