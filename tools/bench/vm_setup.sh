#!/usr/bin/env bash
# Prepare the VM runner for kernels without CAN (tools/bench/vm_run.sh): Debian's qemu, udev, kmod,
# busybox and can-utils; the stock Debian kernel (which has vcan, can-raw and 9p as modules),
# downloaded with apt-get and unpacked, its modules installed under /lib/modules/<version>;
# virtme-ng in the project's venv. Idempotent. Needs root (as CI and this workplace run).
#   bash tools/bench/vm_setup.sh [--system-only]   (--system-only: all but virtme-ng, so that it can run
#                                            before the venv exists, e.g. beside the host tests)
set -euo pipefail
system_only=0
[ "${1:-}" = "--system-only" ] && system_only=1
cd "$(dirname "$0")/../.."
CACHE="${WMR_VM_CACHE:-$PWD/.cache/vm}"
mkdir -p "$CACHE"
need=()
for bin in qemu-system-x86_64:qemu-system-x86 udevadm:udev depmod:kmod busybox:busybox-static candump:can-utils; do
  command -v "${bin%%:*}" >/dev/null || need+=("${bin##*:}")
done
if [ ${#need[@]} -gt 0 ]; then
  apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${need[@]}" >/dev/null
fi
pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
if [ -z "$pkg" ]; then apt-get update -q >/dev/null; pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/ {print $2; exit}'); fi
ver=${pkg#linux-image-}
if [ ! -f "$CACHE/root/boot/vmlinuz-$ver" ]; then
  (cd "$CACHE" && rm -f linux-image-*.deb && apt-get download -q "$pkg" >/dev/null 2>&1 && dpkg -x linux-image-*.deb root)
fi
if [ ! -d "/lib/modules/$ver/kernel/drivers/net/can" ]; then
  mkdir -p /lib/modules
  cp -r "$CACHE/root/lib/modules/$ver" /lib/modules/
  depmod "$ver"
fi
echo "$CACHE/root/boot/vmlinuz-$ver" > "$CACHE/kernel"
if [ "$system_only" = 1 ]; then echo "vm: kernel $ver unpacked (virtme-ng not installed yet)"; exit 0; fi
[ -x .venv/bin/vng ] || .venv/bin/pip install -q "virtme-ng>=1.30"
echo "vm: kernel $ver ready"
