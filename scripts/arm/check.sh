#!/usr/bin/env bash
# arm64 check under emulation (issue 13): an emulated arm64 Debian 12 (qemu-user-static
# + debootstrap), the package installed there from aarch64 wheels, a representative
# test subset. Needs root (debootstrap, chroot, binfmt_misc). Slow: debootstrap ~4 min,
# pip installs and tests run emulated.
#
#   sudo bash scripts/arm/check.sh [ROOT]        # ROOT default /var/tmp/stereodist-arm64
#
# Steps follow FACTS.md ("Machine-independent speed"): binfmt registered by hand (no
# update-binfmts), the pip config and CA bundle copied into the chroot.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
ROOT="${1:-/var/tmp/stereodist-arm64}"
TESTS=(
  tests/geometry/test_triangulation.py
  tests/live/test_stereo.py
  tests/sources/test_decode_grey.py
  tests/targets/test_markers.py
)

log() { echo "arm-check: $*" >&2; }

if ! command -v qemu-aarch64-static >/dev/null || ! command -v debootstrap >/dev/null; then
  log "installing qemu-user-static and debootstrap"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-user-static debootstrap >/dev/null
fi

# binfmt_misc: mount it, register qemu-aarch64 from the package's own binfmt.d entry
if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
  mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
fi
if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
  conf="$(ls /usr/lib/binfmt.d/qemu-aarch64*.conf | head -1)"
  log "registering $conf"
  cat "$conf" > /proc/sys/fs/binfmt_misc/register
fi

if [ ! -x "$ROOT/usr/bin/python3" ]; then
  log "debootstrap arm64 bookworm into $ROOT (~4 min)"
  debootstrap --arch=arm64 --variant=minbase \
    --include=python3,python3-venv,python3-pip,ca-certificates bookworm "$ROOT" >/dev/null
fi

# network configuration for pip inside the chroot: the host's pip config and CA bundle
cp /etc/resolv.conf "$ROOT/etc/resolv.conf" 2>/dev/null || true
for f in /etc/pip.conf /etc/xdg/pip/pip.conf /etc/xdg/pip/constraints.txt \
  /root/.config/pip/pip.conf /root/.pip/pip.conf; do
  if [ -f "$f" ]; then mkdir -p "$ROOT$(dirname "$f")"; cp "$f" "$ROOT$f"; fi
done
if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
  cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
fi

log "copying the package into $ROOT/src/stereodist"
rm -rf "$ROOT/src/stereodist"
mkdir -p "$ROOT/src/stereodist"
(cd "$REPO" && tar -c --exclude=.git --exclude=.venv --exclude='*.pyc' pyproject.toml README.md src tests) \
  | tar -x -C "$ROOT/src/stereodist"

mount_chroot() {
  mountpoint -q "$ROOT/proc" || mount -t proc proc "$ROOT/proc"
  mountpoint -q "$ROOT/dev" || mount --bind /dev "$ROOT/dev"
}
umount_chroot() {
  umount "$ROOT/proc" 2>/dev/null || true
  umount "$ROOT/dev" 2>/dev/null || true
}
trap umount_chroot EXIT
mount_chroot

log "installing the package from aarch64 wheels (emulated)"
chroot "$ROOT" /bin/bash -c "
  set -e
  cd /src/stereodist
  [ -x /venv/bin/python ] || python3 -m venv /venv
  /venv/bin/pip install -q --only-binary=:all: -e . pytest
  /venv/bin/python -c 'import platform, cv2, numpy; print(\"arm-check:\", platform.machine(), \"OpenCV\", cv2.__version__, \"numpy\", numpy.__version__)'
"

log "tests (emulated): ${TESTS[*]}"
chroot "$ROOT" /bin/bash -c "cd /src/stereodist && /venv/bin/python -m pytest -x -q -p no:cacheprovider ${TESTS[*]}"

log "benchmark correctness check (emulated): the sparse path on rendered pairs"
chroot "$ROOT" /bin/bash -c "cd /src/stereodist && /venv/bin/python -c '
from stereodist.bench import live
r = live.run(kinds=(\"markers\", \"circles\"), pairs=20, n_frames=4, two_cores=False)
for b in r:
    print(\"arm-check:\", b.kind, \"VALID fraction\", round(b.sparse.stage_ms[\"valid_fraction\"], 2))
    assert b.sparse.stage_ms[\"measured_fraction\"] == 1.0, b.kind
'"
log "passed"
