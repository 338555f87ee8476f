#!/usr/bin/env bash
# Run a command inside a VM whose kernel has CAN: a stock Debian kernel booted by virtme-ng under
# qemu's software emulation (-accel tcg: the paravirtual /dev/kvm here cannot boot a stock kernel),
# the host's root file system read-only, this work tree writable, vcan0 up before the command.
# Returns the command's exit status; a VM that does not finish within WMR_VM_TIMEOUT seconds
# (default 900) is stopped and its last console lines are printed.
#   bash tools/bench/vm_setup.sh && bash tools/bench/vm_run.sh -- .venv/bin/python -m pytest -m vcan
set -uo pipefail
cd "$(dirname "$0")/../.."
[ "${1:-}" = "--" ] && shift
[ $# -gt 0 ] || { echo "usage: tools/bench/vm_run.sh -- COMMAND..." >&2; exit 2; }
CACHE="${WMR_VM_CACHE:-$PWD/.cache/vm}"
kernel=$(cat "$CACHE/kernel" 2>/dev/null) || { echo "vm: run tools/bench/vm_setup.sh first" >&2; exit 2; }
cmd=$(printf '%q ' "$@")
inner="cd $(printf '%q' "$PWD") && .venv/bin/wmr-hil vcan up vcan0 >/dev/null && $cmd; echo \"vm-exit-status=\$?\""
log=$(mktemp)
PATH="$PWD/.venv/bin:$PATH" timeout --kill-after=10 "${WMR_VM_TIMEOUT:-900}" \
  vng --disable-kvm --cpus 1 --memory 2G --rwdir "$PWD" --rwdir /tmp --run "$kernel" --exec "$inner" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
status=$(grep -ao 'vm-exit-status=[0-9]*' "$log" | tail -1 | cut -d= -f2)
if [ -z "$status" ]; then
  echo "vm: no exit status from the guest (vng exit $rc); last console lines:" >&2
  tail -20 "$log" >&2
  rm -f "$log"
  exit 1
fi
rm -f "$log"
exit "$status"
